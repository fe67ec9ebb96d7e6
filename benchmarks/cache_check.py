"""Cost of the cache's content check on load (issue 15, item 6), side by side.

A FAUST-sized entry (N = 6890, 9 operators, K = 200, float32 eigenvectors, 50 MB) is written
once; then ``BasesCache.load`` is timed with and without :meth:`BasesCache.check_content`,
interleaved, ``--repeats`` times each.  Prints medians and the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np

from torch_awft.geometry.bases import OperatorConfig, SpectralBases
from torch_awft.geometry.cache import BasesCache


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=6890)
    ap.add_argument("--operators", type=int, default=9)
    ap.add_argument("--k", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    mass = rng.uniform(0.5, 1.5, args.n) / args.n
    evecs = np.stack([np.linalg.qr(rng.standard_normal((args.n, args.k)))[0]
                      / np.sqrt(mass)[:, None] for _ in range(args.operators)])
    evals = np.sort(rng.uniform(0, 100, (args.operators, args.k)), axis=1)
    configs = [OperatorConfig(0.0, 0.0)] + [OperatorConfig(100.0, 0.1 * i)
                                            for i in range(1, args.operators)]
    bases = SpectralBases(mass, float(mass.sum()), configs, evals, evecs)
    key = "ab" * 32
    with tempfile.TemporaryDirectory() as root:
        cache = BasesCache(root)
        cache.save(key, bases, {})
        checked = cache.check_content
        times: dict[str, list[float]] = {"load (with content check)": [],
                                         "load (content check off)": []}
        for _ in range(args.repeats):
            for label in times:
                cache.check_content = (lambda *a: None) if "off" in label else checked
                t = time.perf_counter()
                ok = cache.load(key, args.k)
                times[label].append(time.perf_counter() - t)
                assert ok is not None
        size = cache.path(key).stat().st_size / 1e6
    med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    base = med["load (content check off)"]
    print(f"entry N={args.n} O={args.operators} K={args.k} float32, {size:.0f} MB, "
          f"{args.repeats} interleaved repeats (median ms, ratio to the unchecked load)")
    for k, v in med.items():
        print(f"| {k} | {v:.2f} | {v / base:.3f} |")


if __name__ == "__main__":
    main()
