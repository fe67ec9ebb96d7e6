"""Benchmark: SuperLU factorisation of ``K − τA`` in the file's vertex order, after RCM, and
after a random renumbering.

The fast eigen-solver (``torch_awft.geometry.eigen``, method ``"fast"``) renumbers the
vertices by reverse Cuthill–McKee before SuperLU's minimum-degree ordering (``_preorder``);
``"fast-v1"`` does not. This script measures why, side by side in one process: for each mesh,
the isotropic cotangent operator at the solver's first shift (Weyl estimate of λ_{0.6k}) is
factored in each order (alternated, ``--repeats`` times, median CPU seconds), with the time of
the renumbering itself, the fill (nnz of L + U), the inertia count, the time of one
8-column solve and the factorisation time as a multiple of the RCM one.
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


ORDERS = ("file order", "RCM", "random")


def _permutation(order: str, stiff) -> np.ndarray | None:
    if order == "RCM":
        return eigen._preorder(stiff)
    if order == "random":
        return np.random.default_rng(0).permutation(stiff.shape[0])
    return None


def factor_once(path: str, k: int, order: str) -> dict:
    with threadpool_limits(1):
        stiff, mass, shift = operator(path, k)
        t = time.process_time()
        perm = _permutation(order, stiff)
        renumber = time.process_time() - t
        t = time.process_time()
        lu, count = eigen._factor(stiff, mass, shift, perm)
        seconds = time.process_time() - t
        inner = lu if perm is None else lu.lu
        rhs = np.random.default_rng(0).standard_normal((mass.size, 8))
        t = time.process_time()
        lu.solve(rhs)
        solve = time.process_time() - t
    return {"renumber_cpu_s": renumber, "factor_cpu_s": seconds, "solve8_cpu_s": solve,
            "count": count, "fill": int(inner.L.nnz + inner.U.nnz), "n": int(mass.size)}


def _child(queue, path, k, order):
    queue.put(factor_once(path, k, order))


def timed(path: str, k: int, order: str, limit: float) -> dict | None:
    """``factor_once`` in a child process, or None past ``limit`` seconds."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, path, k, order))
    proc.start()
    proc.join(limit)
    if proc.is_alive():
        proc.terminate()
        proc.join()
        return None
    return queue.get()


def _median(runs: list[dict]) -> dict | None:
    """Median times and the (order-independent) fill, count and N of the finished runs."""
    if not runs:
        return None
    times = ("renumber_cpu_s", "factor_cpu_s", "solve8_cpu_s")
    return ({key: statistics.median(r[key] for r in runs) for key in times}
            | {key: runs[0][key] for key in ("fill", "count", "n")})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--k", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--limit", type=float, default=900.0,
                    help="seconds after which a factorisation is stopped")
    args = ap.parse_args()
    print("| mesh | N | order | renumber CPU s | factor CPU s | fill (nnz L+U) "
          "| 8-column solve CPU s | inertia count | factor / RCM factor |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|")
    for path in args.meshes:
        finished: dict[str, list[dict]] = {order: [] for order in ORDERS}
        stopped: set[str] = set()
        for _ in range(args.repeats):
            for order in ORDERS:  # alternated, so that load changes hit every order alike
                if order in stopped:
                    continue
                r = timed(path, args.k, order, args.limit)
                if r is None:
                    stopped.add(order)
                else:
                    finished[order].append(r)
        med = {order: _median(rs) for order, rs in finished.items()}
        print(json.dumps({"mesh": path, "k": args.k, **med}), flush=True)
        name, rcm = path.rsplit("/", 1)[-1], med["RCM"]
        for order, m in med.items():
            if m is None:
                print(f"| {name} | | {order} | | > {args.limit:.0f} (stopped) | | | | |")
                continue
            ratio = f"{m['factor_cpu_s'] / rcm['factor_cpu_s']:.1f}" if rcm else "-"
            print(f"| {name} | {m['n']} | {order} | {m['renumber_cpu_s']:.4f} | "
                  f"{m['factor_cpu_s']:.2f} | {m['fill']:,} | {m['solve8_cpu_s']:.3f} | "
                  f"{m['count']} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
