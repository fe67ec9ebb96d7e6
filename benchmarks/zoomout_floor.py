"""How low can ZoomOut go on FAUST_r? Spectral maps and ZoomOut started from the true map.

Issue #17: with ZoomOut, initial maps of 2.7–3.9 ×100 from five different networks all refine
to 1.75–1.81. This script measures what ZoomOut and the spectral map give when the start is
(nearly) perfect, on the same pairs and with the same metric as ``benchmarks/fmap_eval.py``
(heat geodesics on Y / √area(Y) at the ``vts`` rows):

* ``true map``: the ground-truth map itself (every vertex of X with a ``vts`` row sent to the
  row's vertex of Y, the other ~30 % of X to the match of their nearest such vertex);
* ``true C_k → point map``: that map projected to a k × k functional map on the isotropic
  eigenfunctions and converted back to points (:func:`~torch_awft.spectral.pointmaps.point_map`,
  what ZoomOut's last step does), k = 30, 100, 150, 200;
* ``true C_30 + ZoomOut 30→k``: ZoomOut (step 5) started from the true map's C_30;
* with ``--ckpt``: the trained model's map (nearest features) and ZoomOut (step 5, to the
  last ``--zoomout-to``) started from that map's C_k0 for each ``--starts`` k0, through
  :func:`~torch_awft.nn.fmap_net.predict_shapes` (``zoomout_start=k0``), the code behind
  ``fmap_eval.py --zoomout-start`` (the evaluation's default start is the model's k = 30).

If the true map, pushed through ZoomOut, lands about where the networks' maps do, ZoomOut's
result is set by ZoomOut and the basis, not by the network.

    python benchmarks/zoomout_floor.py --split train --shapes 70-79 --cache /work/cache \\
        --geodesic-cache /work/cache/geodesics --out runs/zoomout_floor
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def true_map(pair, vertices_x: np.ndarray) -> np.ndarray:
    """(N_x,) int64: the ground truth on the query rows, nearest query vertex elsewhere."""
    from scipy.spatial import cKDTree

    q, t = np.asarray(pair.queries), np.asarray(pair.gt)
    _, near = cKDTree(vertices_x[q]).query(vertices_x)
    out = t[near]
    out[q[::-1]] = t[::-1]  # the rows themselves (first row wins, as the dataset's gt)
    return out.astype(np.int64)


def main() -> None:
    from fmap_eval import pairs_within  # benchmarks/, the script's folder

    from torch_awft._atomic import atomic_write
    from torch_awft.apps.correspondence import make_dataset
    from torch_awft.apps.correspondence.describe import _isotropic_bases
    from torch_awft.apps.correspondence.evaluation import evaluation_pairs
    from torch_awft.eval.report import evaluate_maps
    from torch_awft.spectral.pointmaps import fmap_from_point_map, point_map
    from torch_awft.spectral.zoomout import zoomout

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="faust_r")
    ap.add_argument("--split", default="train")
    ap.add_argument("--protocol", default="all_ordered")
    ap.add_argument("--shapes", default="70-79", metavar="LO-HI")
    ap.add_argument("--data-root")
    ap.add_argument("--cache")
    ap.add_argument("--geodesic-cache")
    ap.add_argument("--ks", default="30,100,150,200")
    ap.add_argument("--zoomout-to", default="100,150")
    ap.add_argument("--ckpt", help="also start from this model's map (file or shipped name)")
    ap.add_argument("--starts", default="30,50,100", help="with --ckpt: ZoomOut start sizes")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()

    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache)
    index_pairs = pairs_within(ds.pairs(args.protocol), args.shapes)
    used = sorted({i for p in index_pairs for i in p})
    samples = {i: ds[i] for i in used}
    by_name = {s.name: s for s in samples.values()}
    seq = [samples.get(i) for i in range(max(used) + 1)]
    pairs = evaluation_pairs(seq, index_pairs, geodesic_cache=args.geodesic_cache)
    # (N, K) isotropic eigenvectors and (N,) masses, float64
    bases = {n: _isotropic_bases(s, "aligned", args.cache) for n, s in by_name.items()}
    phi = {n: b.evecs[0] for n, b in bases.items()}
    ks = [int(k) for k in args.ks.split(",")]
    tos = [int(k) for k in args.zoomout_to.split(",")]

    learned = {}  # name -> (FmapShape, features) of the model
    if args.ckpt:
        import torch

        from torch_awft.nn.fmap_net import load_fmap_checkpoint, predict_shapes, shape_for_mesh

        model = load_fmap_checkpoint(args.ckpt)
        for n, s in by_name.items():
            shape = shape_for_mesh(model, s.mesh, cache=args.cache, name=n)
            with torch.no_grad():
                learned[n] = (shape, model.features(shape))
    maps: dict[str, dict[str, np.ndarray]] = {}
    for p in pairs:
        px, py, mass_x = phi[p.x], phi[p.y], bases[p.x].mass
        m = true_map(p, by_name[p.x].mesh.vertices)
        maps.setdefault("true map", {})[p.label] = m
        true_c = {k: fmap_from_point_map(m, py[:, :k], px[:, :k], mass_x) for k in {*ks, 30}}
        for k in ks:
            maps.setdefault(f"true C_{k} -> point map", {})[p.label] = point_map(
                true_c[k], py[:, :k], px[:, :k])
        c30 = true_c[30]
        for to in tos:
            _, z = zoomout(c30, py, px, mass_x, k_final=to, step=5)
            maps.setdefault(f"true C_30 + ZoomOut 30->{to}", {})[p.label] = z
        if learned:
            (sx, fx), (sy, fy) = learned[p.x], learned[p.y]
            net, _ = predict_shapes(model, sx, sy, feat_x=fx, feat_y=fy)
            maps.setdefault("network map", {})[p.label] = net
            for k0 in (int(k) for k in args.starts.split(",")):
                z, _ = predict_shapes(model, sx, sy, feat_x=fx, feat_y=fy, zoomout=True,
                                      zoomout_to=tos[-1], zoomout_step=5, zoomout_start=k0)
                maps.setdefault(f"network C_{k0} + ZoomOut {k0}->{tos[-1]}", {})[p.label] = z
    res = evaluate_maps(maps, pairs, progress=False)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = {}
    print(f"{len(pairs)} pairs ({args.dataset} {args.split} {args.shapes})")
    print("| start | mean err ×100 | PCK@0.025 |")
    print("|---|---:|---:|")
    for method in maps:
        rs = [r for r in res.records if r.method == method]
        err = 100 * float(np.mean([r.metrics["mean_error"] for r in rs]))
        pck = float(np.mean([np.interp(0.025, *r.curves["cqc"]) for r in rs]))
        table[method] = {"mean_error_x100": err, "pck@0.025": pck, "n_pairs": len(rs)}
        print(f"| {method} | {err:.2f} | {pck:.3f} |")
    with atomic_write(out / "zoomout_floor.json", "w") as fh:
        json.dump(table, fh, indent=1)


if __name__ == "__main__":
    main()
