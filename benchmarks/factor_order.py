"""Benchmark: SuperLU factorisation of ``K − τA`` in the file's vertex order and after RCM.

The fast eigen-solver (``torch_awft.geometry.eigen``, method ``"fast"``) renumbers the
vertices by reverse Cuthill–McKee before SuperLU's minimum-degree ordering (``_preorder``);
``"fast-v1"`` does not. This script measures why, side by side in one process: for each mesh,
the isotropic cotangent operator at the solver's first shift (Weyl estimate of λ_{0.6k}) is
factored both ways (alternated, ``--repeats`` times, median CPU seconds), with the fill
(nnz of L + U), the inertia count, the time of one 8-column solve and the ratio plain / RCM.
A factorisation that exceeds ``--limit`` CPU seconds is reported as such (it runs in a child
process that is stopped there).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/factor_order.py MESH [MESH ...] [--k 200] \\
        [--repeats 3] [--limit 900]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from torch_awft.geometry import eigen
from torch_awft.geometry.laplacian import cotangent_stiffness, lumped_mass
from torch_awft.geometry.mesh import load_mesh


def operator(path: str, k: int):
    mesh = load_mesh(path)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    stiff = (-cotangent_stiffness(v, f)).tocsr()  # positive semidefinite K = −W
    mass = lumped_mass(v, f)
    shift = 4.0 * math.pi * eigen._SHIFT_AT * k / mass.sum()
    return stiff, mass, shift


def factor_once(path: str, k: int, rcm: bool) -> dict:
    with threadpool_limits(1):
        stiff, mass, shift = operator(path, k)
        perm = eigen._preorder(stiff) if rcm else None
        t = time.process_time()
        lu, count = eigen._factor(stiff, mass, shift, perm)
        seconds = time.process_time() - t
        inner = lu.lu if rcm else lu
        rhs = np.random.default_rng(0).standard_normal((mass.size, 8))
        t = time.process_time()
        lu.solve(rhs)
        solve = time.process_time() - t
    return {"factor_cpu_s": seconds, "solve8_cpu_s": solve, "count": count,
            "fill": int(inner.L.nnz + inner.U.nnz), "n": int(mass.size)}


def _child(queue, path, k, rcm):
    queue.put(factor_once(path, k, rcm))


def timed(path: str, k: int, rcm: bool, limit: float) -> dict | None:
    """``factor_once`` in a child process, or None past ``limit`` seconds."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, path, k, rcm))
    proc.start()
    proc.join(limit)
    if proc.is_alive():
        proc.terminate()
        proc.join()
        return None
    return queue.get()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--k", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--limit", type=float, default=900.0,
                    help="seconds after which a factorisation is stopped")
    args = ap.parse_args()
    rows = []
    for path in args.meshes:
        runs: dict[str, list[dict]] = {"file order": [], "RCM": []}
        for _ in range(args.repeats):
            for label, rcm in (("file order", False), ("RCM", True)):
                r = timed(path, args.k, rcm, args.limit)
                runs[label].append(r if r is not None else {"timeout": args.limit})
                if r is None:
                    break
        med = {}
        for label, rs in runs.items():
            done = [r for r in rs if "timeout" not in r]
            med[label] = None if not done else {
                key: statistics.median(r[key] for r in done)
                for key in ("factor_cpu_s", "solve8_cpu_s")} | {
                key: done[0][key] for key in ("fill", "count", "n")}
        row = {"mesh": path, "k": args.k, **{lbl: m for lbl, m in med.items()}}
        print(json.dumps(row), flush=True)
        rows.append(row)
    print("\n| mesh | N | order | factor CPU s | fill (nnz L+U) | 8-column solve CPU s "
          "| inertia count | factor ratio file/RCM |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for row in rows:
        plain, rcm = row["file order"], row["RCM"]
        ratio = (f"{plain['factor_cpu_s'] / rcm['factor_cpu_s']:.1f}"
                 if plain and rcm else f"> {args.limit / rcm['factor_cpu_s']:.0f}" if rcm else "-")
        for label in ("file order", "RCM"):
            m = row[label]
            name = row["mesh"].rsplit("/", 1)[-1]
            if m is None:
                print(f"| {name} | | {label} | > {args.limit:.0f} (stopped) | | | | {ratio} |")
            else:
                print(f"| {name} | {m['n']} | {label} | {m['factor_cpu_s']:.2f} | {m['fill']:,} | "
                      f"{m['solve8_cpu_s']:.3f} | {m['count']} | {ratio} |")


if __name__ == "__main__":
    main()
