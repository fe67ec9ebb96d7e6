"""AWFTLayer benchmark: the paper's 100-channel descriptor from cached bases.

Side by side in one run: the layer (float32/float64, forward and forward+backward, one
6890-vertex shape and a padded batch of 8) and the naive N×N formulation of the authors' code
(spec §10, one (τ, operator) block, extrapolated to all 20 blocks), with seconds, peak memory
(each variant in a fresh process: max RSS) and achieved GFLOP/s next to the measured matmul
peak of this machine.

    python benchmarks/layer.py [--threads 2] [--repeats 3]
    python benchmarks/layer.py --interleaved [--repeats 3]   # B=1 vs B=8 per shape, one process

``--interleaved`` alternates a matmul-peak probe, a B=1 and a B=8 forward (float32) in one
process, round after round, so that the per-shape ratio and each round's % of peak are
measured under the same load (this machine is shared and noisy).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import statistics
import time

import numpy as np
import torch

N, K, T, F, SLOTS = 6890, 200, 2, 5, 10  # paper-awft: 10 operator slots, 5 functions, 2 taus


def fake_bases(n=N, k=K, o=9, seed=0):
    """A-orthonormal random bases with a Laplacian-like spectrum (timing only)."""
    from torch_awft.geometry.bases import OperatorConfig, SpectralBases

    rng = np.random.default_rng(seed)
    mass = rng.uniform(0.5, 1.5, n) * (2.0 / n)
    evecs = np.empty((o, n, k))
    for i in range(o):
        q, _ = np.linalg.qr(rng.normal(size=(n, k)))
        evecs[i] = q / np.sqrt(mass)[:, None]  # approximately A-orthonormal
    evals = np.sort(rng.uniform(0, 600, (o, k)), axis=1)
    evals[:, 0] = 0
    thetas = (0.0, np.pi / 4, np.pi / 2, 3 * np.pi / 4)
    configs = [OperatorConfig(0.0, 0.0)] + [
        OperatorConfig(a, t) for t in thetas for a in (100.0, 300.0)
    ]
    return SpectralBases(mass, float(mass.sum()), configs[:o], evals, evecs)


def flops(batch=1):
    modulation = SLOTS * F * 2 * N * K * K
    coefficients = SLOTS * 2 * N * K * (T * F * K)
    return batch * (modulation + coefficients)


def _variant(name, dtype, batch, backward, threads, repeats, q):
    torch.set_num_threads(threads)
    from torch_awft.nn.batching import collate_bases
    from torch_awft.nn.descriptors import preset_layer

    dt = getattr(torch, dtype)
    b = fake_bases()
    layer = preset_layer("paper-awft").to(dt)
    f = torch.randn(batch, N, F, dtype=dt, requires_grad=backward)
    bb = collate_bases([b] * batch, dtype=dt) if batch > 1 else b
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = layer(f if batch > 1 else f[0], bb)
        if backward:
            out.sum().backward()
        times.append(time.perf_counter() - t)
    q.put({"variant": name, "dtype": dtype, "batch": batch, "backward": backward,
           "median_s": statistics.median(times), "all_s": [round(x, 3) for x in times],
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
           "channels": int(out.shape[-1])})


def _naive(dtype, threads, q):
    """The authors' N×N form (spec §10 steps 3–4) for one (τ, operator) block, 5 functions."""
    torch.set_num_threads(threads)
    dt = getattr(torch, dtype)
    b = fake_bases(o=1)
    phi = torch.as_tensor(b.evecs[0], dtype=dt)
    a = torch.as_tensor(b.mass, dtype=dt)
    g = torch.exp(-0.002 * b.area * torch.as_tensor(b.evals[0], dtype=torch.float64)).to(dt)
    f = torch.randn(N, F, dtype=dt)
    t = time.perf_counter()
    that = g[:, None] * phi.T  # K×N
    c = torch.sqrt(torch.diagonal(that.T @ that))  # N×N product for its diagonal
    that = that / c
    gamma = phi @ that  # N×N
    big_a = torch.diag(a)  # dense N×N mass, as the code does
    for j in range(F):
        m = ((phi * f[:, j:j + 1]).T @ big_a) @ gamma
        _ = m.T
    dt_s = time.perf_counter() - t
    q.put({"variant": "naive N×N, one block", "dtype": dtype, "batch": 1, "backward": False,
           "median_s": dt_s, "extrapolated_100ch_s": dt_s * SLOTS * T,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})


def matmul_peak(dtype, threads, n=2000, repeats=5):
    torch.set_num_threads(threads)
    x = torch.randn(n, n, dtype=getattr(torch, dtype))
    x @ x
    best = min(_timed(lambda: x @ x) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run_in_process(target, *args):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    p.start()
    res = q.get()
    p.join()
    return res


def interleaved(threads: int, repeats: int, batch: int = 8) -> None:
    torch.set_num_threads(threads)
    from torch_awft.nn.batching import collate_bases
    from torch_awft.nn.descriptors import preset_layer

    b = fake_bases()
    layer = preset_layer("paper-awft").float()
    one, many = collate_bases([b], dtype=torch.float32), collate_bases([b] * batch)
    f = torch.randn(batch, N, F)
    x = torch.randn(2000, 2000)
    print("| round | matmul peak GFLOP/s | B=1 s | B=1 % peak | B=8 s per shape | B=8 % peak "
          "| per-shape ratio B=8/B=1 |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in range(repeats):
        peak = 2 * 2000**3 / min(_timed(lambda: x @ x) for _ in range(3)) / 1e9
        t1 = _timed(lambda: layer(f[:1], one))
        t8 = _timed(lambda: layer(f, many)) / batch
        pc1, pc8 = (100 * flops() / t / 1e9 / peak for t in (t1, t8))
        print(f"| {r} | {peak:.0f} | {t1:.3f} | {pc1:.0f}% | {t8:.3f} | {pc8:.0f}% "
              f"| {t8 / t1:.2f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--interleaved", action="store_true",
                    help="B=1 vs B=8 float32 forward, alternated in one process")
    args = ap.parse_args()
    if args.interleaved:
        interleaved(args.threads, args.repeats)
        return
    peak = {d: matmul_peak(d, args.threads) for d in ("float32", "float64")}
    print(json.dumps({"matmul_2000_gflops": peak, "threads": args.threads}), flush=True)
    rows = []
    for dtype in ("float32", "float64"):
        for batch, backward in ((1, False), (1, True), (8, False)):
            name = f"layer B={batch}" + (" fwd+bwd" if backward else " fwd")
            r = run_in_process(_variant, name, dtype, batch, backward, args.threads, args.repeats)
            r["gflops"] = flops(batch) * (3 if backward else 1) / r["median_s"] / 1e9
            r["pct_peak"] = 100 * r["gflops"] / peak[dtype]
            rows.append(r)
            print(json.dumps(r), flush=True)
        r = run_in_process(_naive, dtype, args.threads)
        rows.append(r)
        print(json.dumps(r), flush=True)
    print(f"\nmatmul peak (2000², {args.threads} threads): float32 {peak['float32']:.0f}, "
          f"float64 {peak['float64']:.0f} GFLOP/s; descriptor ≈ {flops() / 1e9:.0f} GFLOP")
    print("| variant | dtype | s (median) | GFLOP/s | % of matmul peak | peak RSS MB |")
    print("|---|---|---:|---:|---:|---:|")
    for r in rows:
        s = r.get("extrapolated_100ch_s")
        sec = f"{r['median_s']:.3f}" + (f" (×20 blocks ≈ {s:.1f})" if s else "")
        gf = f"{r['gflops']:.0f}" if "gflops" in r else "-"
        pc = f"{r['pct_peak']:.0f}%" if "pct_peak" in r else "-"
        print(f"| {r['variant']} | {r['dtype']} | {sec} | {gf} | {pc} | {r['peak_rss_mb']:.0f} |")


if __name__ == "__main__":
    main()
