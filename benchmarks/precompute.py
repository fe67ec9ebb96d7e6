"""End-to-end precompute benchmark: mesh file -> SpectralBases for the paper's configuration.

Isotropic + α ∈ {100, 300} × θ ∈ {0, 45°, 90°, 135°}, K = 200 (9 operators), timed side by
side in one run (interleaved repeats, median) for the eigen-solver choices, on FAUST
tr_reg_090 (N = 6890) and on it subdivided once (N ≈ 27.5k), plus a cache hit.  Prints JSON
lines and a Markdown table.  Eigen-solver internals: benchmarks/precompute_eigen.py.

    OMP_NUM_THREADS=1 python benchmarks/precompute.py --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from threadpoolctl import threadpool_limits

from torch_awft import load_mesh, precompute

ROOT = Path(os.environ.get("AWFT_DATA_ROOT", Path(__file__).resolve().parents[2] / "shared/data"))
FAUST = ROOT / "MPI-FAUST/training/registrations/tr_reg_090.ply"


def run(mesh, method, jobs, cache=None):
    t = time.perf_counter()
    b = precompute(mesh, eigen_method=method, jobs=jobs, cache=cache)
    return time.perf_counter() - t, b


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-large", action="store_true")
    args = ap.parse_args()
    faust = load_mesh(FAUST)
    cases = [("FAUST tr_reg_090", faust, [("eigsh", 1), ("fast", 1), ("fast", 2)])]
    if not args.skip_large:
        big = trimesh.Trimesh(faust.vertices, faust.faces, process=False).subdivide()
        cases.append(("FAUST subdivided", load_mesh(big.vertices, big.faces), [("fast", 1),
                                                                              ("fast", 2)]))
    rows = []
    with threadpool_limits(1):
        for name, mesh, variants in cases:
            times = {v: [] for v in variants}
            evals = {}
            for _ in range(args.repeats if name.startswith("FAUST tr") else 1):
                for v in variants:
                    dt, b = run(mesh, *v)
                    times[v].append(dt)
                    evals[v] = b.evals
            ref = evals.get(("eigsh", 1), evals[variants[0]])
            for v in variants:
                rel = float((np.abs(evals[v][:, 1:] - ref[:, 1:]) / ref[:, 1:]).max())
                row = {"case": name, "N": mesh.n_vertices, "method": v[0], "jobs": v[1],
                       "median_s": round(statistics.median(times[v]), 3),
                       "all_s": [round(t, 3) for t in times[v]], "max_rel_eval_err": rel}
                rows.append(row)
                print(json.dumps(row), flush=True)
            with tempfile.TemporaryDirectory() as tmp:
                run(mesh, "fast", 1, cache=tmp)
                dt, _ = run(mesh, "fast", 1, cache=tmp)
                row = {"case": name, "N": mesh.n_vertices, "method": "cache hit", "jobs": 1,
                       "median_s": round(dt, 3)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    base = {r["case"]: r["median_s"] for r in rows if r["method"] == "eigsh"}
    print("\n| case | N | method | jobs | wall s (median) | vs eigsh | max rel λ err vs eigsh |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for r in rows:
        ratio = f"{base[r['case']] / r['median_s']:.2f}x" if r["case"] in base else "-"
        err = f"{r['max_rel_eval_err']:.1e}" if "max_rel_eval_err" in r else "-"
        print(f"| {r['case']} | {r['N']} | {r['method']} | {r['jobs']} | {r['median_s']} | "
              f"{ratio} | {err} |")


if __name__ == "__main__":
    main()
