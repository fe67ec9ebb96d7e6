"""AWFTLayer benchmark: the paper's 100-channel descriptor from cached bases.

Each variant (float32/float64; one 6890-vertex shape and a padded batch of 8; forward, and
the backward pass with respect to the input functions) runs in a fresh process (peak memory:
max RSS) and every repetition is framed by two matmul-peak probes (2000² products) in that
process, so each forward and backward time is a fraction of the peak measured next to it;
the table gives the median and the range over the repetitions (this machine is shared and
noisy). The naive N×N formulation of the authors' code (spec §10, one (τ, operator) block,
extrapolated to all 20 blocks) runs alongside.

    python benchmarks/layer.py [--threads 2] [--repeats 3]
    python benchmarks/layer.py --interleaved [--repeats 3]   # B=1 vs B=8 per shape, one process
    python benchmarks/layer.py --against main [--repeats 3]  # this revision vs another one

Flops: the forward's two products (modulation ``Φᵀ[a∘f ∘ Φ]`` and coefficients
``Φ_chunk · [ĝ C]``) over the 10 nominal operator slots (the layer computes the repeated
isotropic slot once: 9 operators). The backward with respect to ``f`` needs one product of
the same size per forward product (the gradient of the operand that depends on f; the
eigenvectors need none), so it is counted as the forward's flops again. B = 8 backward runs
with ``checkpoint=True`` (the chunk products are recomputed, not counted), since keeping
every chunk for the backward takes ~6 GB at B = 8.

``--interleaved`` alternates a matmul-peak probe, a B=1 and a B=8 forward (float32) in one
process, round after round, so that the per-shape ratio and each round's % of peak are
measured under the same load.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def _peak_probe(x: torch.Tensor, tries: int = 3) -> float:
    """Best of ``tries`` 2000² products, GFLOP/s."""
    n = x.shape[0]
    return 2 * n**3 / min(_timed(lambda: x @ x) for _ in range(tries)) / 1e9


def _variant(name, dtype, batch, backward, threads, repeats, q, root=None):
    if root is not None:  # another revision's package (``--against``)
        sys.path.insert(0, root)
    torch.set_num_threads(threads)
    from torch_awft.nn.batching import collate_bases
    from torch_awft.nn.descriptors import preset_layer

    dt = getattr(torch, dtype)
    b = fake_bases()
    layer = preset_layer("paper-awft").to(dt)
    layer.checkpoint = backward and batch > 1
    f = torch.randn(batch, N, F, dtype=dt, requires_grad=backward)
    bb = collate_bases([b] * batch, dtype=dt) if batch > 1 else b
    x = torch.randn(2000, 2000, dtype=dt)
    x @ x
    fwd, bwd, peaks = [], [], []
    for _ in range(repeats):
        before = _peak_probe(x)
        t = time.perf_counter()
        out = layer(f if batch > 1 else f[0], bb)
        fwd.append(time.perf_counter() - t)
        channels = int(out.shape[-1])
        if backward:
            loss = out.sum()
            t = time.perf_counter()
            loss.backward()
            bwd.append(time.perf_counter() - t)
            f.grad = None
        del out
        peaks.append((before + _peak_probe(x)) / 2)

    def pct(ts):
        return [100 * flops(batch) / s / 1e9 / p for s, p in zip(ts, peaks, strict=True)]

    q.put({"variant": name, "dtype": dtype, "batch": batch, "backward": backward,
           "checkpoint": layer.checkpoint, "fwd_s": fwd, "bwd_s": bwd, "peak_gflops": peaks,
           "fwd_pct": pct(fwd), "bwd_pct": pct(bwd) if backward else [],
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
           "channels": channels})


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


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run_in_process(target, *args, **kwargs):
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q), kwargs=kwargs)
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


def against(rev: str, threads: int, repeats: int) -> None:
    """This revision's layer and ``rev``'s, alternated process by process (float32)."""
    root = Path(__file__).resolve().parents[1]
    cases = ((8, False), (1, True))
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(wt), rev],
                       check=True)
        try:
            for r in range(repeats):
                for batch, backward in cases:
                    trees = [("this", None), (rev, str(wt))]
                    for label, tree in trees if r % 2 == 0 else trees[::-1]:
                        res = run_in_process(_variant, label, "float32", batch, backward,
                                             threads, 1, root=tree)
                        rows.setdefault((batch, backward, label), []).append(res)
                        print(json.dumps(res), flush=True)
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(wt)])
    print(f"\nfloat32, {threads} threads, this revision vs {rev} alternated process by process, "
          f"{repeats} rounds, load average at the end {os.getloadavg()[0]:.1f}; median (min–max)")
    print("| case | revision | forward s | forward % of peak | backward s | backward % of peak |")
    print("|---|---|---:|---:|---:|---:|")
    for (batch, backward, label), rs in rows.items():
        got = {key: [x for r in rs for x in r[key]] for key in ("fwd_s", "fwd_pct", "bwd_s",
                                                                 "bwd_pct")}
        case = f"B={batch} " + ("fwd+bwd" if backward else "fwd")
        print(f"| {case} | {label} | {_spread(got['fwd_s'], '.3f')} "
              f"| {_spread(got['fwd_pct'], '.0f')} | {_spread(got['bwd_s'], '.3f')} "
              f"| {_spread(got['bwd_pct'], '.0f')} |")
    for batch, backward in cases:
        mine, theirs = rows[(batch, backward, "this")], rows[(batch, backward, rev)]
        key = "bwd_s" if backward else "fwd_s"
        ratio = [a[key][0] / b[key][0] for a, b in zip(mine, theirs, strict=True)]
        print(f"B={batch} {'backward' if backward else 'forward'} time, this / {rev} per round: "
              + ", ".join(f"{x:.2f}" for x in ratio))


def _spread(values, fmt) -> str:
    """``median (min–max)`` of a list, each number formatted with ``fmt``."""
    if not values:
        return "-"
    med = statistics.median(values)
    return f"{med:{fmt}} ({min(values):{fmt}}–{max(values):{fmt}})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--interleaved", action="store_true",
                    help="B=1 vs B=8 float32 forward, alternated in one process")
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument("--no-naive", action="store_true", help="skip the naive N×N reference")
    ap.add_argument("--against", metavar="REV",
                    help="float32 B=8 forward and B=1 backward of this revision and of REV (a "
                         "temporary git worktree), alternated process by process")
    args = ap.parse_args()
    if args.interleaved:
        interleaved(args.threads, args.repeats)
        return
    if args.against:
        against(args.against, args.threads, args.repeats)
        return
    print(json.dumps({"threads": args.threads, "repeats": args.repeats,
                      "loadavg": os.getloadavg()}), flush=True)
    rows = []
    for dtype in args.dtypes.split(","):
        for batch, backward in ((1, False), (1, True), (8, False), (8, True)):
            name = f"layer B={batch}" + (" fwd+bwd" if backward else " fwd")
            r = run_in_process(_variant, name, dtype, batch, backward, args.threads, args.repeats)
            rows.append(r)
            print(json.dumps(r), flush=True)
        if not args.no_naive:
            r = run_in_process(_naive, dtype, args.threads)
            rows.append(r)
            print(json.dumps(r), flush=True)
    print(f"\n{args.threads} threads, {args.repeats} repetitions, load average at the end "
          f"{os.getloadavg()[0]:.1f}; descriptor ≈ {flops() / 1e9:.0f} GFLOP per shape and pass; "
          "median (min–max) over the repetitions")
    print("| variant | dtype | forward s | forward % of peak | backward s | backward % of peak "
          "| matmul peak GFLOP/s | peak RSS MB |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        if "fwd_s" not in r:  # naive
            s = r["median_s"]
            print(f"| {r['variant']} | {r['dtype']} | {s:.3f} (×20 blocks ≈ "
                  f"{r['extrapolated_100ch_s']:.1f}) | - | - | - | - | {r['peak_rss_mb']:.0f} |")
            continue
        bwd = _spread(r["bwd_s"], ".3f") + (" (ckpt)" if r["checkpoint"] else "")
        print(f"| {r['variant']} | {r['dtype']} | {_spread(r['fwd_s'], '.3f')} "
              f"| {_spread(r['fwd_pct'], '.0f')} | {bwd} | {_spread(r['bwd_pct'], '.0f')} "
              f"| {_spread(r['peak_gflops'], '.0f')} | {r['peak_rss_mb']:.0f} |")


if __name__ == "__main__":
    main()
