"""Full against sampled ZoomOut (``FmapSettings(zoomout_samples=S)``) on one pair of meshes
with the same connectivity (truth: the identity), e.g. subdivided FAUST 090 → 091 from
``benchmarks/large_meshes.py build``.

First one ``fmap`` match (bases and descriptors into the cache), then ``fmap+zoomout`` with
every vertex (unless ``--no-full``) and with each S given, side by side in one process:
CPU and wall seconds, the match's stage timings and the mean Euclidean error ×100 of √area.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/zoomout_samples.py SRC TGT CACHE [S ...] [--no-full]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from torch_awft import match
from torch_awft.geometry.mesh import load_mesh
from torch_awft.spectral.fmaps import FmapSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("cache")
    ap.add_argument("samples", nargs="*", type=int)
    ap.add_argument("--no-full", action="store_true", help="skip ZoomOut on every vertex")
    args = ap.parse_args()
    target = load_mesh(args.target)
    vy = np.asarray(target.vertices)
    scale = float(np.sqrt(target.area))
    t, w = time.process_time(), time.perf_counter()
    match(args.source, args.target, "awft", "fmap", cache=args.cache)
    print(f"fmap (no ZoomOut, bases + descriptors): CPU {time.process_time() - t:.1f} s "
          f"wall {time.perf_counter() - w:.1f} s", flush=True)
    for s in ([] if args.no_full else [None]) + args.samples:
        t, w = time.process_time(), time.perf_counter()
        c = match(args.source, args.target, "awft", "fmap+zoomout", cache=args.cache,
                  fmap_settings=FmapSettings(zoomout_samples=s))
        cpu, wall = time.process_time() - t, time.perf_counter() - w
        err = np.linalg.norm(vy[c.map] - vy, axis=1) / scale
        exact = np.mean(c.map == np.arange(len(vy)))
        print(f"samples={s}: CPU {cpu:.1f} s wall {wall:.1f} s  mean Euclidean error ×100 of "
              f"√area {100 * err.mean():.3f}  exact {exact:.3f}  timings {c.timings}",
              flush=True)


if __name__ == "__main__":
    main()
