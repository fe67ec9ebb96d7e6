"""Cost of ZoomOut with the network's features against plain ZoomOut, side by side.

Times :func:`torch_awft.nn.fmap_net.predict_shapes` (the map stage of ``match`` / ``evaluate``
for a learned model, the shapes' features computed once beforehand) on FAUST_r test pairs,
the two refinements interleaved pair by pair, and prints the median seconds and their ratio::

    python benchmarks/zoomout_features.py --cache /work/cache --data-root $AWFT_DATA_ROOT \\
        --ckpt faust_r --pairs 6
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ckpt", default="faust_r")
    ap.add_argument("--cache")
    ap.add_argument("--data-root")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--weight", type=float, default=0.75)
    ap.add_argument("--zoomout-to", type=int, default=125)
    ap.add_argument("--zoomout-start", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch
    from threadpoolctl import threadpool_limits

    from torch_awft.apps.correspondence import make_dataset
    from torch_awft.nn.fmap_net import load_fmap_checkpoint, predict_shapes, shape_for_mesh

    torch.set_num_threads(args.threads)
    model = load_fmap_checkpoint(args.ckpt)
    ds = make_dataset("faust_r", root=args.data_root, split="test", cache=args.cache)
    pairs = ds.pairs("80-99")[: args.pairs]
    used = sorted({i for p in pairs for i in p})
    shapes, feats = {}, {}
    with threadpool_limits(args.threads), torch.no_grad():
        for i in used:
            shapes[i] = shape_for_mesh(model, ds[i].mesh, cache=args.cache)
            feats[i] = model.features(shapes[i])
        secs = {0.0: [], args.weight: []}
        for x, y in pairs:
            for w in secs:
                t0 = time.perf_counter()
                predict_shapes(model, shapes[x], shapes[y], feat_x=feats[x], feat_y=feats[y],
                               zoomout=True, zoomout_to=args.zoomout_to,
                               zoomout_start=args.zoomout_start, zoomout_feature_weight=w)
                secs[w].append(time.perf_counter() - t0)
    plain, with_f = (statistics.median(secs[w]) for w in secs)
    print(f"{args.ckpt}, {len(pairs)} FAUST_r test pairs, ZoomOut "
          f"{args.zoomout_start}->{args.zoomout_to}, {args.threads} thread(s), median s/pair:")
    print(f"  plain ZoomOut          {plain:.2f}")
    print(f"  features, alpha={args.weight:g}  {with_f:.2f}")
    print(f"  ratio                  {with_f / plain:.2f}x")


if __name__ == "__main__":
    main()
