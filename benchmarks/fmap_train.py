"""Deep functional-map model (DiffusionNet features): seconds per training pair and per
inference pair at FAUST_r size (≈5k vertices), per input, 1 and 2 torch threads side by side.

Two FAUST_r *training* shapes (tr_reg_000, tr_reg_001) with their cached inputs
(:func:`torch_awft.training.fmap.prepare_shapes`: bases from the precompute cache, input
channels and gradient operators in ``<cache>/fmap_inputs``), the default model of
``configs/train_fmap.yaml``.  For every input and thread count: ``--repeats`` training steps
(forward of both shapes, both functional maps, supervised + coupling loss, backward, AdamW
step) and inference pairs (features, fmap, nearest-feature map), interleaved, median.  Prints
JSON lines and ratios to the 0.3 s-per-training-pair target; peak RSS at the end.

Also, per input: the floating-point work of the matrix products of one training step
(forward and backward; a sparse factor counted by its non-zeros; elementwise work not
counted, so a lower bound), and the float32
matmul peak measured in the same run at each thread count (best of 3 products of 2000²); their
ratio is the fastest the step could run on this machine, whatever the code.

    OMP_NUM_THREADS=2 python benchmarks/fmap_train.py --cache /work/cache \\
        --data-root $AWFT_DATA_ROOT --inputs awft,wks --repeats 5
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import torch
from torch.utils._python_dispatch import TorchDispatchMode

TARGET_S = 0.3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", required=True)
    ap.add_argument("--data-root")
    ap.add_argument("--inputs", default="awft,wks")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from torch_awft.nn.fmap_net import feature_point_map
    from torch_awft.training import fmap as T

    threads = [int(t) for t in args.threads.split(",")]
    rows = []
    for inp in args.inputs.split(","):
        cfg = T.load_fmap_config("configs/train_fmap.yaml",
                                 {"input": inp, "cache": args.cache, "data_root": args.data_root})
        ds = T.make_dataset(cfg)
        t0 = time.perf_counter()
        shapes = T.prepare_shapes(ds, [0, 1], cfg, progress=False)
        prep = time.perf_counter() - t0
        x, y = shapes[0], shapes[1]
        torch.manual_seed(0)
        model = T.build_model(cfg, T._in_channels(cfg, x))
        model.fit_normalization([x, y])
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
        gen = torch.Generator().manual_seed(0)
        times: dict[int, dict[str, list[float]]] = {t: {"train": [], "infer": []}
                                                    for t in threads}
        flops = _step_flops(T, model, x, y, cfg, inp)
        for _ in range(args.repeats):
            for t in threads:
                torch.set_num_threads(t)
                model.train()
                s = time.perf_counter()
                loss, _ = T.pair_loss(model, x, y, cfg["train"], gen=gen,
                                      rotate=inp == "xyz")
                opt.zero_grad()
                loss.backward()
                opt.step()
                times[t]["train"].append(time.perf_counter() - s)
                model.eval()
                s = time.perf_counter()
                with torch.no_grad():
                    fx, fy = model.features(x), model.features(y)
                    model.fmap(fx, fy, x, y)
                    feature_point_map(fx, fy)
                times[t]["infer"].append(time.perf_counter() - s)
        peaks = {t: _matmul_peak(t) for t in threads}
        for t in threads:
            tr = statistics.median(times[t]["train"])
            rows.append({"input": inp, "threads": t, "n_vertices": [x.ops.n_vertices,
                                                                  y.ops.n_vertices],
                         "train_s_per_pair": round(tr, 3),
                         "infer_s_per_pair": round(statistics.median(times[t]["infer"]), 3),
                         "ratio_to_target": round(tr / TARGET_S, 2),
                         "prepare_s_2_shapes": round(prep, 1),
                         "step_gflop_counted": round(flops / 1e9, 1),
                         "matmul_peak_gflops": round(peaks[t], 1),
                         "floor_s_at_peak": round(flops / 1e9 / peaks[t], 3),
                         "achieved_gflops": round(flops / 1e9 / tr, 1)})
            print(json.dumps(rows[-1]), flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"peak_rss_mb": round(rss)}))
    print("\n| input | threads | train s/pair | × target 0.3 s | inference s/pair | step GFLOP "
          "(counted) | matmul peak GFLOP/s | floor s at peak | achieved GFLOP/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['input']} | {r['threads']} | {r['train_s_per_pair']:.2f} | "
              f"{r['ratio_to_target']:.1f} | {r['infer_s_per_pair']:.2f} | "
              f"{r['step_gflop_counted']:.1f} | {r['matmul_peak_gflops']:.0f} | "
              f"{r['floor_s_at_peak']:.2f} | {r['achieved_gflops']:.0f} |")


class _MatmulFlops(TorchDispatchMode):
    """Counts the real floating-point operations of every matrix product dispatched inside it:
    2·m·k·n for a dense product, 2·nnz·n when one factor is sparse (torch's own
    ``FlopCounterMode`` counts a sparse factor as dense, 25× too much for DiffusionNet's
    gradient operators), ×4 for complex dtypes."""

    def __init__(self) -> None:
        super().__init__()
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        aten = torch.ops.aten
        if func in (aten.mm.default, aten.addmm.default, aten.bmm.default):
            a, b = args[-2], args[-1]
            work = 1
            if a.layout != torch.strided:
                work = a._nnz() * b.shape[-1]
            elif b.layout != torch.strided:
                work = b._nnz() * a.shape[-2]
            else:
                work = a.shape[-2] * a.shape[-1] * b.shape[-1] * (a.shape[0] if a.dim() == 3
                                                                  else 1)
            self.flops += 2 * work * (4 if a.is_complex() else 1)
        return out


def _step_flops(T, model, x, y, cfg, inp) -> float:
    """Real floating-point operations of the matrix products of one training step (forward
    and backward); elementwise work is not counted, so the figure is a lower bound."""
    model.train()
    counter = _MatmulFlops()
    with counter:
        loss, _ = T.pair_loss(model, x, y, cfg["train"], gen=torch.Generator().manual_seed(0),
                              rotate=inp == "xyz")
        loss.backward()
    model.zero_grad(set_to_none=True)
    return float(counter.flops)


def _matmul_peak(threads: int, n: int = 2000, tries: int = 3) -> float:
    """Best of ``tries`` float32 n × n products at ``threads`` threads, GFLOP/s."""
    torch.set_num_threads(threads)
    a = torch.randn(n, n)
    a @ a  # warm-up
    best = float("inf")
    for _ in range(tries):
        s = time.perf_counter()
        a @ a
        best = min(best, time.perf_counter() - s)
    return 2 * n**3 / best / 1e9


if __name__ == "__main__":
    main()
