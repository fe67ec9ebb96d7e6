"""Benchmark of the AWFT transform: the O(N·K²) batched form vs the literal N×N form (spec §10).

Times :func:`torch_awft.nn.transform.total_weighted_power` at the paper's AWFT sizes (N = 6890,
K = 200, O = 9 operators, T = 2 scales, F = 5 functions) in float32 and float64, and, in the
same run, the literal N×N computation of spec §10 (T̂ = diag(ĝ)Φᵀ, diag(T̂ᵀT̂), Γ = ΦT̂,
M = ((ρ(Φ∘f)ᵀ)A)Γ, TWP, normalisation) for one (τ, operator) block of F functions, against the
fast form on the same block. Φ is a random exactly A-orthonormal basis (QR, then A^{-1/2}).

Prints one JSON line per measurement (N, K, threads, device, seconds) and a summary line.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/transform.py            # paper sizes, 1 thread, CPU
    python benchmarks/transform.py --n 2000 --k 100 --repeat 1  # quicker
    python benchmarks/transform.py --device cuda --threads 16
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch

from torch_awft.nn.transform import heat_window, total_weighted_power


def make_inputs(n: int, k: int, n_ops: int, n_funcs: int, seed: int = 0):
    """Random A-orthonormal ``evecs (1,O,N,K)``; ``evals (1,O,K)``, ``mass (1,N)``, ``f (1,N,F)``.

    Float64, on the CPU.
    """
    g = torch.Generator().manual_seed(seed)
    mass = (0.5 + torch.rand(n, generator=g, dtype=torch.float64)) * (2.0 / n)  # area ≈ 2
    area = mass.sum()
    evecs, evals = [], []
    for _ in range(n_ops):
        q, _ = torch.linalg.qr(torch.randn(n, k, generator=g, dtype=torch.float64))
        evecs.append(q / mass.sqrt()[:, None])  # Φᵀ A Φ = QᵀQ = I
        lam = 4 * math.pi * torch.arange(k, dtype=torch.float64) / area  # Weyl's law
        lam[1:] *= 1 + 0.1 * torch.rand(k - 1, generator=g, dtype=torch.float64)
        evals.append(lam.sort().values)
    f = torch.randn(n, n_funcs, generator=g, dtype=torch.float64)
    f[:, -1] = 1.0
    return torch.stack(evecs)[None], torch.stack(evals)[None], mass[None], f[None]


def literal_block(phi, lam, a, f, tau):
    """Spec §10 steps 1-6 for one (τ, operator) block, N×N matrices; returns (N, F)."""
    s_area = a.sum()
    taus = torch.tensor([tau], dtype=torch.float64)  # a float32 τ would shift ĝ by ~1e-8
    g = heat_window(lam[None, None], s_area[None], taus)[0, 0, 0].to(phi.dtype)
    t_hat = g[:, None] * phi.T  # K×N
    c = torch.sqrt(torch.diagonal(t_hat.T @ t_hat))  # the N×N product of the code
    t_hat = t_hat / c[None, :]
    gamma = phi @ t_hat  # N×N
    amat = torch.diag(a)  # dense N×N mass, as single(full(A))
    rho = torch.sqrt(s_area)
    w = (lam**2 / (lam**2).sum()).to(phi.dtype)
    cols = []
    for q in range(f.shape[1]):
        m = ((rho * (phi * f[:, q : q + 1]).T) @ amat) @ gamma  # K×N
        p = (m.T**2) @ w
        cols.append(p / torch.linalg.vector_norm(p))
    return torch.stack(cols, 1)


def best_time(fn, repeat: int, sync) -> float:
    best = math.inf
    for _ in range(repeat):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=6890)
    p.add_argument("--k", type=int, default=200)
    p.add_argument("--ops", type=int, default=9)
    p.add_argument("--taus", type=float, nargs="+", default=[0.002, 0.05])
    p.add_argument("--funcs", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    p.add_argument("--no-literal", action="store_true", help="skip the N×N form")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    ev64, la64, ma64, f64 = make_inputs(args.n, args.k, args.ops, args.funcs)
    base = {
        "N": args.n,
        "K": args.k,
        "O": args.ops,
        "T": len(args.taus),
        "F": args.funcs,
        "threads": torch.get_num_threads(),
        "device": str(dev),
        "torch": torch.__version__,
    }
    summary = {}
    for name in args.dtypes:
        dt = getattr(torch, name)
        ev, ma, f = ev64.to(dev, dt), ma64.to(dev, dt), f64.to(dev, dt)
        la = la64.to(dev)

        def full(ev=ev, la=la, ma=ma, f=f):
            return total_weighted_power(ev, la, ma, f, args.taus)

        def block(ev=ev, la=la, ma=ma, f=f):
            return total_weighted_power(ev[:, :1], la[:, :1], ma, f, args.taus[:1])

        full()  # warm-up
        t_full = best_time(full, args.repeat, sync)
        t_block = best_time(block, args.repeat, sync)
        rec = {
            **base,
            "dtype": name,
            "form": "O(NK^2) batched, all blocks",
            "channels": len(args.taus) * args.ops * args.funcs,
            "seconds": round(t_full, 4),
        }
        print(json.dumps(rec), flush=True)
        print(
            json.dumps(
                {
                    **base,
                    "dtype": name,
                    "form": "O(NK^2), one (tau, operator) block",
                    "channels": args.funcs,
                    "seconds": round(t_block, 4),
                }
            ),
            flush=True,
        )
        summary[name] = {"fast_all_s": round(t_full, 4), "fast_block_s": round(t_block, 4)}
        if args.no_literal:
            continue
        lit = lambda ev=ev, la=la, ma=ma, f=f: literal_block(  # noqa: E731
            ev[0, 0], la[0, 0], ma[0], f[0], args.taus[0]
        )
        t_lit = best_time(lit, 1, sync)
        diff = (lit() - block()[0]).abs().max().item()
        print(
            json.dumps(
                {
                    **base,
                    "dtype": name,
                    "form": "literal NxN (spec 10), one block",
                    "channels": args.funcs,
                    "seconds": round(t_lit, 4),
                    "max_abs_diff_vs_fast": diff,
                }
            ),
            flush=True,
        )
        summary[name].update(
            {
                "literal_block_s": round(t_lit, 4),
                "ratio_literal_over_fast_block": round(t_lit / t_block, 1),
                "literal_all_blocks_projected_s": round(t_lit * len(args.taus) * args.ops, 2),
            }
        )
    print(json.dumps({**base, "summary": summary}), flush=True)


if __name__ == "__main__":
    main()
