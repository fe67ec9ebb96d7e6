"""Collection throughput: shapes per minute in-process vs. a Dask LocalCluster, and Dask's cost.

Measured side by side in one run, each variant on a fresh cache folder (repeats interleaved,
median):

* ``serial``  — :func:`torch_awft.precompute_collection` with ``client="serial"`` (the same task
  functions in this process, one BLAS thread);
* ``jobs=2``  — the pre-collection path: :func:`torch_awft.precompute` shape after shape with
  two worker processes per shape (``torch-awft precompute --scheduler none --jobs 2``);
* ``dask``    — :func:`precompute_collection` on a ``LocalCluster`` of ``--workers`` processes
  (cluster start-up timed separately);
* ``rerun``   — the same collection again: served by the manifest, and without it (every
  entry read and validated on the workers).

Dask's overhead is given two ways: a no-op task (throughput of 400 mapped no-ops, and the
round trip of one), and from the collection run itself, ``(wall × workers − Σ task time) /
tasks`` (scheduling, transfers of matrices and eigenvectors, idle workers at the tail).

Shapes: FAUST registrations when ``$AWFT_DATA_ROOT`` is set (paper configuration, 9 operators,
K = 200), else synthetic humans (2402 vertices).  Prints JSON lines and a Markdown table.

    OMP_NUM_THREADS=1 python benchmarks/scale.py --shapes 8 --repeats 1
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from torch_awft import BasesCache, load_config, precompute
from torch_awft.parallel.collection import local_client, precompute_collection

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _noop(x):
    return x


def shapes(n: int):
    root = os.environ.get("AWFT_DATA_ROOT")
    if root:
        reg = Path(root) / "MPI-FAUST/training/registrations"
        paths = sorted(reg.glob("tr_reg_*.ply"))[:n]
        if len(paths) == n:
            return "FAUST registrations", [str(p) for p in paths]
    from torch_awft.data import SyntheticHumans

    ds = SyntheticHumans(n_subjects=max(1, (n + 3) // 4), n_poses=4, seed=0)
    return "synthetic humans", [ds[i].mesh for i in range(n)]


def dask_overhead(client, n: int = 400) -> dict[str, float]:
    t = time.perf_counter()
    futures = client.map(_noop, range(n), pure=False)
    client.gather(futures)
    per_task = (time.perf_counter() - t) / n
    del futures
    trips = []
    for i in range(20):
        t = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        trips.append(time.perf_counter() - t)
    return {"noop_ms_per_task": 1e3 * per_task, "roundtrip_ms": 1e3 * statistics.median(trips)}


def task_overhead(report, workers: int) -> dict[str, float]:
    busy = sum(r.seconds.get("prepare", 0) + r.seconds.get("eigen", 0)
               + r.seconds.get("assemble", 0) for r in report.records)
    n_ops = report.records[0].n_operators or 0
    tasks = len(report.records) * (n_ops + 3)  # prepare, summary, O eigen, assemble
    return {"busy_s": busy, "tasks": tasks,
            "overhead_ms_per_task": 1e3 * (report.wall_seconds * workers - busy) / tasks,
            "efficiency": busy / (report.wall_seconds * workers)}


def same_entries(items, config, a: Path, b: Path) -> bool:
    ca, cb = BasesCache(a, config.cache_dtype), BasesCache(b, config.cache_dtype)
    for item in items:
        x = precompute(item, config=config, cache=ca)
        y = precompute(item, config=config, cache=cb)
        if "cache_path" not in x.meta or "cache_path" not in y.meta:
            return False
        if not (np.array_equal(x.evals, y.evals) and np.array_equal(x.evecs, y.evecs)):
            return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--config", default=str(CONFIGS / "paper_matching.yaml"))
    ap.add_argument("--k", type=int, help="override K")
    ap.add_argument("--no-jobs2", action="store_true", help="skip the jobs=2 baseline")
    args = ap.parse_args()
    config = load_config(args.config).replace(k=args.k)
    kind, items = shapes(args.shapes)
    n = len(items)
    tmp = Path(tempfile.mkdtemp(prefix="awft-scale-"))
    t = time.perf_counter()
    client, cluster = local_client(args.workers)
    startup = time.perf_counter() - t
    over = dask_overhead(client)
    times: dict[str, list[float]] = {"serial": [], "jobs=2": [], "dask": []}
    last = {}
    try:
        for rep in range(args.repeats):
            for variant in times:
                if variant == "jobs=2" and args.no_jobs2:
                    continue
                cache = tmp / f"{variant}-{rep}"
                t = time.perf_counter()
                if variant == "jobs=2":
                    with threadpool_limits(1):
                        for item in items:
                            precompute(item, config=config, cache=cache, jobs=2)
                else:
                    with threadpool_limits(1):
                        last[variant] = precompute_collection(
                            items, cache, config,
                            client="serial" if variant == "serial" else client)
                times[variant].append(time.perf_counter() - t)
                print(json.dumps({"variant": variant, "repeat": rep, "shapes": n,
                                  "wall_s": round(times[variant][-1], 2)}), flush=True)
        dask_cache = tmp / f"dask-{args.repeats - 1}"
        t = time.perf_counter()
        again = precompute_collection(items, dask_cache, config, client=client)
        rerun_manifest = time.perf_counter() - t
        t = time.perf_counter()
        again2 = precompute_collection(items, dask_cache, config, client=client, manifest=False)
        rerun_read = time.perf_counter() - t
        assert len(again.cached) == n and len(again2.cached) == n
        overhead = task_overhead(last["dask"], args.workers)
        identical = same_entries(items, config, tmp / f"serial-{args.repeats - 1}", dask_cache)
        entry_mb = statistics.median(p.stat().st_size for p in dask_cache.glob("*.npz")) / 1e6
    finally:
        client.close()
        cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)  # ≈ 50 MB per FAUST entry and variant

    ops = last["dask"].records[0].n_operators
    nv = statistics.median(r.n_vertices for r in last["dask"].records)
    med = {k: statistics.median(v) for k, v in times.items() if v}
    result = {"shapes": kind, "n": n, "n_vertices": nv, "operators": ops, "k": config.k,
              "workers": args.workers, "load_avg": os.getloadavg()[0],
              "cluster_startup_s": startup, **over, **overhead,
              "rerun_manifest_s": rerun_manifest, "rerun_validated_s": rerun_read,
              "entry_mb": entry_mb, "identical_to_serial": identical,
              **{f"{k}_s": v for k, v in med.items()}}
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()}))

    print(f"\n{n} {kind} (N ≈ {nv:.0f}), {ops} operators, K = {config.k}, "
          f"{args.workers} workers, load average {result['load_avg']:.1f}\n")
    print("| variant | wall s | s per shape | shapes / min | vs serial |")
    print("|---|---:|---:|---:|---:|")
    for k, v in med.items():
        print(f"| {k} | {v:.1f} | {v / n:.2f} | {60 * n / v:.1f} | {med['serial'] / v:.2f}x |")
    print(f"| dask incl. cluster start ({startup:.1f} s) | {med['dask'] + startup:.1f} | "
          f"{(med['dask'] + startup) / n:.2f} | {60 * n / (med['dask'] + startup):.1f} | "
          f"{med['serial'] / (med['dask'] + startup):.2f}x |")
    print(f"| rerun, manifest | {rerun_manifest:.2f} | {rerun_manifest / n:.3f} | | |")
    print(f"| rerun, validated reads on workers | {rerun_read:.2f} | {rerun_read / n:.3f} | | |")
    print(f"\nDask overhead: no-op task {over['noop_ms_per_task']:.2f} ms (throughput), "
          f"{over['roundtrip_ms']:.1f} ms round trip; in the collection run "
          f"{overhead['overhead_ms_per_task']:.0f} ms per task over {overhead['tasks']} tasks "
          f"(worker efficiency {100 * overhead['efficiency']:.0f}%). Entries identical to "
          f"serial: {identical}. Entry size {entry_mb:.1f} MB.")


if __name__ == "__main__":
    main()
