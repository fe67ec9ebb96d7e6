"""Correspondence evaluation: the previous implementation against this one, side by side.

Runs ``evaluate_methods`` (descriptor pipeline: CMC, ROC, CQC, flip rate) and
``evaluate_maps`` (the per-pair cost after a point map: geodesic errors, CQC, flip rate) of
the library at ``--old-rev`` (exported with ``git archive``) and of this checkout on the same
pairs, the same descriptors and the same cached geodesic rows, alternating the two ``--repeats``
times in fresh processes (one BLAS thread each). Prints seconds per pair (CPU and wall, and
the lower quartile of the single pairs' CPU times, the steadiest figure under load), the
old/new ratio, and whether the written reports (``pairs.csv``, ``summary.csv``, ``summary.md``,
``curves.csv``) are byte-identical.

The geodesic rows are read into memory before the clock starts (the "geodesics cached" case);
their loading time is printed separately.  Descriptors are computed once, by this checkout,
through the bases cache (or read from ``--descriptors``, which keeps them between runs).

Example (FAUST test pairs, the paper's AWFT descriptor)::

    AWFT_DATA_ROOT=/work/shared/data python benchmarks/evaluate.py --dataset faust \\
        --protocol all_ordered --method awft --pairs 38 --cache /work/cache \\
        --geodesic-cache /work/cache/geodesics --repeats 2
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ("pairs.csv", "summary.csv", "summary.md", "curves.csv")


def _pairs(args):
    from torch_awft.correspondence import make_dataset

    ds = make_dataset(args.dataset, root=args.data_root, split="test")
    pairs = sorted(ds.pairs(args.protocol), key=lambda p: (p[1], p[0]))[: args.pairs]
    return ds, [tuple(map(int, p)) for p in pairs]


def worker(args) -> None:
    """One timed evaluation with the library found first on ``sys.path`` (``--tree``)."""
    import numpy as np
    from threadpoolctl import threadpool_limits
    from torch_awft.correspondence import evaluation_pairs

    from torch_awft.eval.report import EvaluationResults, evaluate_maps, evaluate_methods

    ds, pairs = _pairs(args)
    used = sorted({i for p in pairs for i in p})
    seq = [ds[i] if i in used else None for i in range(max(used) + 1)]
    desc = dict(np.load(args.descriptors))
    with threadpool_limits(1):
        t = time.perf_counter()
        ps = evaluation_pairs(seq, pairs, geodesic_cache=args.geodesic_cache)
        for p in ps:
            p.geodesic.prefetch(np.concatenate([p.gt, p.gt_sym]))
        geo = time.perf_counter() - t
        if args.mode == "nn":
            def one(p):
                return evaluate_methods({args.method: desc}, [p], progress=False).records
        else:
            maps = dict(np.load(args.maps))

            def one(p):
                return evaluate_maps({args.method: maps}, [p], progress=False).records
        records, per_pair = [], []
        c0, w0 = time.process_time(), time.perf_counter()
        for p in ps:  # pair by pair (the serial order), to read the CPU time of each
            c = time.process_time()
            records += one(p)
            per_pair.append(time.process_time() - c)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    EvaluationResults(records).write(args.out)
    print(json.dumps({"cpu": cpu, "wall": wall, "geodesics_s": geo, "n": len(ps),
                      "per_pair": per_pair}))


def _run(tree: Path, args, mode: str, out: Path, files: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--worker", "--tree", str(tree), "--mode", mode,
           "--out", str(out), "--descriptors", files["desc"], "--maps", files["maps"],
           "--dataset", args.dataset, "--protocol", args.protocol, "--method", args.method,
           "--pairs", str(args.pairs), "--geodesic-cache", args.geodesic_cache]
    if args.data_root:
        cmd += ["--data-root", args.data_root]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if r.returncode:
        sys.exit(f"worker failed ({tree}):\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--protocol", default="all_ordered")
    ap.add_argument("--method", default="awft", help="one descriptor method (default awft)")
    ap.add_argument("--pairs", type=int, default=38, help="first N pairs, grouped by target")
    ap.add_argument("--data-root", default=os.environ.get("AWFT_DATA_ROOT"))
    ap.add_argument("--cache", help="bases cache folder")
    ap.add_argument("--geodesic-cache", required=True, help="geodesic cache folder")
    ap.add_argument("--old-rev", default="6e525fd", help="git revision of the old library")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--descriptors", help="npz of this method's descriptors by shape name: "
                    "read when it holds every shape, else written after describing")
    ap.add_argument("--modes", default="nn,maps", help="nn (descriptors) and/or maps")
    # worker mode (internal)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tree", help=argparse.SUPPRESS)
    ap.add_argument("--mode", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--maps", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args)
        return 0
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import torch
    from torch_awft.correspondence import describe_samples, evaluation_pairs

    from torch_awft.eval.matching import nearest_neighbours

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="bench_eval_"))
    old = tmp / "old"
    old.mkdir()
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", args.old_rev, "torch_awft"],
                          capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=arch, check=True)
    ds, pairs = _pairs(args)
    used = sorted({i for p in pairs for i in p})
    names = [ds[i].name for i in used]
    kept = dict(np.load(args.descriptors)) if args.descriptors and Path(
        args.descriptors).exists() else {}
    if all(n in kept for n in names):
        desc = {n: kept[n] for n in names}
        print(f"{len(pairs)} {args.dataset} pairs ({len(used)} shapes), method {args.method}: "
              f"descriptors read from {args.descriptors}")
    else:
        t = time.perf_counter()
        desc = describe_samples([ds[i] for i in used], [args.method], cache=args.cache,
                                progress=False)[args.method]
        print(f"{len(pairs)} {args.dataset} pairs ({len(used)} shapes), method "
              f"{args.method}: described in {time.perf_counter() - t:.1f} s")
        if args.descriptors:
            np.savez(args.descriptors, **{**kept, **desc})
    files = {"desc": str(tmp / "desc.npz"), "maps": str(tmp / "maps.npz")}
    np.savez(files["desc"], **desc)
    seq = [ds[i] if i in used else None for i in range(max(used) + 1)]
    maps = {p.label: nearest_neighbours(desc[p.x], desc[p.y]) for p in evaluation_pairs(seq, pairs)}
    np.savez(files["maps"], **maps)

    try:
        return _compare(args, old, tmp, files)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _compare(args, old: Path, tmp: Path, files: dict) -> int:
    import numpy as np

    status = 0
    for mode in [m.strip() for m in args.modes.split(",") if m.strip()]:
        times: dict[str, list[dict]] = {"old": [], "new": []}
        for rep in range(args.repeats):
            for name, tree in (("old", old), ("new", ROOT)):
                times[name].append(_run(tree, args, mode, tmp / f"{mode}_{name}_{rep}", files))
        same = all(filecmp.cmp(tmp / f"{mode}_old_0" / f, tmp / f"{mode}_new_0" / f,
                               shallow=False) for f in REPORTS)
        n = times["new"][0]["n"]
        best = {k: min(r["cpu"] for r in v) / n for k, v in times.items()}
        wall = {k: min(r["wall"] for r in v) / n for k, v in times.items()}
        geo = min(r["geodesics_s"] for r in times["new"])
        # under load the fastest quarter of the single pairs is the steadiest figure
        quart = {k: float(np.quantile([t for r in v for t in r["per_pair"]], 0.25))
                 for k, v in times.items()}
        print(f"[{mode}] per pair, best of {args.repeats}: old {best['old']:.4f} s CPU "
              f"({wall['old']:.4f} s wall), new {best['new']:.4f} s CPU ({wall['new']:.4f} s "
              f"wall); old/new = {best['old'] / best['new']:.2f}x CPU, "
              f"{wall['old'] / wall['new']:.2f}x wall; single pairs, lower quartile of CPU: "
              f"old {quart['old']:.4f} s, new {quart['new']:.4f} s, "
              f"{quart['old'] / quart['new']:.2f}x; geodesic rows loaded in {geo:.1f} s; "
              f"reports identical: {same}")
        status |= not same
    return status


if __name__ == "__main__":
    if "--worker" in sys.argv:
        tree = sys.argv[sys.argv.index("--tree") + 1]
        sys.path.insert(0, tree)
    sys.exit(main())
