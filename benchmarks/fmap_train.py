"""Deep functional-map model (DiffusionNet features): seconds per training pair and per
inference pair at FAUST_r size (≈5k vertices), per input, 1 and 2 torch threads side by side.

Two FAUST_r *training* shapes (tr_reg_000, tr_reg_001) with their cached inputs
(:func:`torch_awft.training.fmap.prepare_shapes`: bases from the precompute cache, input
channels and gradient operators in ``<cache>/fmap_inputs``), the default model of
``configs/train_fmap.yaml``.  For every input and thread count: ``--repeats`` training steps
(forward of both shapes, both functional maps, supervised + coupling loss, backward, AdamW
step) and inference pairs (features, fmap, nearest-feature map), interleaved, median.  Prints
JSON lines and ratios to the 0.3 s-per-training-pair target; peak RSS at the end.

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
        for t in threads:
            tr = statistics.median(times[t]["train"])
            rows.append({"input": inp, "threads": t, "n_vertices": [x.ops.n_vertices,
                                                                  y.ops.n_vertices],
                         "train_s_per_pair": round(tr, 3),
                         "infer_s_per_pair": round(statistics.median(times[t]["infer"]), 3),
                         "ratio_to_target": round(tr / TARGET_S, 2),
                         "prepare_s_2_shapes": round(prep, 1)})
            print(json.dumps(rows[-1]), flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"peak_rss_mb": round(rss)}))
    print("\n| input | threads | train s/pair | × target 0.3 s | inference s/pair |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['input']} | {r['threads']} | {r['train_s_per_pair']:.2f} | "
              f"{r['ratio_to_target']:.1f} | {r['infer_s_per_pair']:.2f} |")


if __name__ == "__main__":
    main()
