"""Benchmark of the eigen-solvers of torch_awft.geometry.eigen (the paper's 9 operators).

Times, side by side in one run with interleaved repeats (medians reported):

* ``eigsh x9``          plain ARPACK shift-invert eigsh per operator, serial (the baseline)
* ``eigsh x9 jobs=2``   the same over 2 worker processes
* ``fast-v1 x9``        the fast method with its earlier settings (session 5), serial
* ``fast x9``           the fast block-Krylov method, serial, 1 BLAS thread
* ``fast x9 blas2``     the same with 2 BLAS threads in this process
* ``fast x9 jobs=2``    the fast method over 2 worker processes (pool start-up included)

on the 9 FAUST reference operators (``../shared/reference/faust_tr_reg_090/operators.npz``:
isotropic + α∈{100,300} × θ∈{45,90,135,180}, K = 200), and on a ≈27.5k-vertex case (FAUST
``tr_reg_090`` subdivided once: the cotangent W and a synthetic anisotropic variant whose edge
weights are perturbed symmetrically, zero row sums kept).  Ratios are to ONE plain isotropic
eigsh of the same mesh.  Errors are against the eigsh baseline: max relative eigenvalue error
for k ≥ 2 and the largest principal-angle sine between the two K-dimensional eigenspaces
(``--variants`` without ``"eigsh x9"``: one untimed eigsh per operator is the reference).

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/precompute_eigen.py \\
        [--repeats 3] [--k 200] [--skip-large] [--variants "fast-v1 x9,fast x9"]

Prints one JSON object per line (``{"case": ..., "variant": ..., ...}``) and a table, with
wall and CPU seconds (this process; pool variants: wall only) and both ratios.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from torch_awft.geometry.eigen import eigenpairs, eigenpairs_many

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference" / "faust_tr_reg_090"
FAUST_PLY = ROOT.parent / "shared" / "data" / "MPI-FAUST" / "training" / "registrations" / \
    "tr_reg_090.ply"
OPERATORS = ["iso"] + [f"a{a}_t{t}" for a in (100, 300) for t in (45, 90, 135, 180)]


def faust_operators():
    z = np.load(REFERENCE / "operators.npz")
    n = z["mass"].size
    ops = [sp.csr_matrix((z[f"W_{o}_vals"], (z[f"W_{o}_rows"], z[f"W_{o}_cols"])), shape=(n, n))
           for o in OPERATORS]
    return ops, z["mass"]


def large_operators():
    """Subdivided FAUST (≈27.5k vertices): cotangent W and a reweighted variant, mass."""
    import trimesh

    from torch_awft.geometry.laplacian import cotangent_stiffness, lumped_mass

    mesh = trimesh.load(FAUST_PLY, process=False).subdivide()
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    W = cotangent_stiffness(v, f)
    # synthetic anisotropy, NSD by construction: damp W, add a graph Laplacian whose (≥ 0)
    # weights favour edges along z
    off = sp.triu(W, 1).tocoo()
    e = v[off.col] - v[off.row]
    weight = 4.0 * np.maximum(off.data, 0.0) * e[:, 2] ** 2 / np.einsum("ij,ij->i", e, e)
    up = sp.csr_matrix((weight, (off.row, off.col)), shape=W.shape)
    lz = up + up.T
    W2 = (0.3 * W + lz - sp.diags(np.asarray(lz.sum(axis=1)).ravel())).tocsr()
    return [W, W2], lumped_mass(v, f)


def errors(results, baseline, mass):
    """Max relative eigenvalue error (k ≥ 2) and max sin Θ of the eigenspaces vs baseline."""
    ev, st = 0.0, 0.0
    for (lam, phi), (lam0, phi0) in zip(results, baseline, strict=True):
        ev = max(ev, float(np.max(np.abs(lam[1:] - lam0[1:]) / lam0[1:])))
        R = phi - phi0 @ (phi0.T @ (mass[:, None] * phi))  # part of phi outside span(phi0)
        gram = R.T @ (mass[:, None] * R)
        st = max(st, float(np.sqrt(max(0.0, np.linalg.eigvalsh(gram)[-1]))))
    return ev, st


def run_case(case, ops, mass, k, repeats, variants):
    """Interleaved repeats of every variant; returns the JSON records (errors vs eigsh).

    Besides wall time, the CPU time of this process (``time.process_time``; not for the
    worker-pool variants) is recorded: on a loaded machine it is the steadier measure.
    """
    times = {name: [] for name in variants}
    cpus = {name: [] for name in variants}
    unit, unit_cpu, outputs = [], [], {}
    for _ in range(repeats):
        with threadpool_limits(1):
            t, c = time.perf_counter(), time.process_time()
            eigenpairs(ops[0], mass, k, method="eigsh")
            unit.append(time.perf_counter() - t)
            unit_cpu.append(time.process_time() - c)
        for name, fn in variants.items():
            t, c = time.perf_counter(), time.process_time()
            outputs[name] = fn(ops, mass, k)
            times[name].append(time.perf_counter() - t)
            cpus[name].append(time.process_time() - c)
    one, one_cpu = statistics.median(unit), statistics.median(unit_cpu)
    records = [dict(case=case, variant="eigsh iso x1", n=mass.size, k=k, operators=1,
                    wall_s=round(one, 3), ratio=1.0, cpu_s=round(one_cpu, 3), cpu_ratio=1.0,
                    runs=[round(x, 3) for x in unit])]
    base = next((out for name, out in outputs.items() if name.startswith("eigsh x")), None)
    if base is None:  # reference for the errors only, untimed
        base = serial("eigsh")(ops, mass, k)
    for name in variants:
        med = statistics.median(times[name])
        cpu = None if "jobs" in name else statistics.median(cpus[name])
        ev, st = errors(outputs[name], base, mass)
        records.append(dict(case=case, variant=name, n=mass.size, k=k, operators=len(ops),
                            wall_s=round(med, 3), ratio=round(med / one, 2),
                            cpu_s=None if cpu is None else round(cpu, 3),
                            cpu_ratio=None if cpu is None else round(cpu / one_cpu, 2),
                            max_rel_eval_err=float(f"{ev:.2e}"), max_sin_theta=float(f"{st:.2e}"),
                            runs=[round(x, 3) for x in times[name]]))
    return records


def serial(method, blas=1):
    def fn(ops, mass, k):
        with threadpool_limits(blas):
            return eigenpairs_many(ops, mass, k, method=method, jobs=1)
    return fn


def parallel(method, jobs=2):
    def fn(ops, mass, k):
        return eigenpairs_many(ops, mass, k, method=method, jobs=jobs)
    return fn


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--k", type=int, default=200)
    p.add_argument("--skip-large", action="store_true", help="skip the ≈27.5k-vertex case")
    p.add_argument("--variants", help="comma-separated subset of the variants (default: all)")
    args = p.parse_args()
    variants = {
        "eigsh x9": serial("eigsh"),
        "eigsh x9 jobs=2": parallel("eigsh"),
        "fast-v1 x9": serial("fast-v1"),
        "fast x9": serial("fast"),
        "fast x9 blas2": serial("fast", blas=2),
        "fast x9 jobs=2": parallel("fast"),
    }
    if args.variants:
        chosen = [v.strip() for v in args.variants.split(",")]
        unknown = sorted(set(chosen) - set(variants))
        if unknown:
            p.error(f"unknown variants {unknown}; choose from {sorted(variants)}")
        variants = {name: variants[name] for name in chosen}
    ops, mass = faust_operators()
    records = run_case("faust N=6890", ops, mass, args.k, args.repeats, variants)
    for r in records:
        print(json.dumps(r), flush=True)
    if not args.skip_large:
        ops, mass = large_operators()
        big = {n.replace("x9", "x2"): f for n, f in variants.items() if "eigsh x9 jobs" not in n}
        more = run_case(f"faust-subdiv N={mass.size}", ops, mass, args.k,
                        max(1, args.repeats - 1), big)
        for r in more:
            print(json.dumps(r), flush=True)
        records += more
    print(f"\n{'case':<22}{'variant':<18}{'wall s':>8}{'ratio':>7}{'cpu s':>8}{'ratio':>7}"
          f"{'eval err':>10}{'sinΘ':>10}")
    for r in records:
        cpu = "" if r["cpu_s"] is None else f"{r['cpu_s']:>8.2f}{r['cpu_ratio']:>7.2f}"
        print(f"{r['case']:<22}{r['variant']:<18}{r['wall_s']:>8.2f}{r['ratio']:>7.2f}"
              f"{cpu:>15}{r.get('max_rel_eval_err', 0):>10.1e}{r.get('max_sin_theta', 0):>10.1e}")


if __name__ == "__main__":
    main()
