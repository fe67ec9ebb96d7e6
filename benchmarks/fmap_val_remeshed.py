"""Validation of deep functional-map models on the validation shapes and on their remeshed
copies (issue #17): the mesh-augmentation recipe is chosen here, never on the test pairs.

For each model (a checkpoint file or a shipped name) and the FAUST_r validation shapes
(default 70–79): the mean Euclidean error of the nearest-feature map on the ``.vts`` rows,
divided by √area of the target (the training's validation proxy), over three sets of ordered
pairs of different shapes:

* ``original``: FAUST_r shape → FAUST_r shape (90 pairs for 10 shapes);
* ``copies``: remeshed copy → remeshed copy (the copies in ``--remeshed``, same file stems:
  ``benchmarks/remesh_faust_r.py --shapes 0-79 --seed 20261225 --stretch 2``);
* ``mixed``: FAUST_r shape → remeshed copy of another shape.

The remeshed copies' rows are quantised to their nearest vertex (the remesh script's
manifest gives the floor this puts under every error).

    python benchmarks/fmap_val_remeshed.py --ckpt awft=faust_r --ckpt aug=runs/aug_awft/best.pt \\
        --remeshed /work/scratch/faust_r_remeshed_train --cache /work/cache
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def main() -> None:
    from torch_awft.data import MeshFolder
    from torch_awft.data.faust_r import FaustR
    from torch_awft.nn.fmap_net import feature_point_map, load_fmap_checkpoint, shape_for_mesh
    from torch_awft.training.fmap_model import rows_error  # the training's validation error

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", action="append", required=True, metavar="NAME=PATH",
                    help="a model: label=checkpoint file or shipped name (repeatable)")
    ap.add_argument("--remeshed", required=True, help="folder of the remeshed copies")
    ap.add_argument("--data-root")
    ap.add_argument("--cache", help="bases cache folder")
    ap.add_argument("--shapes", default="70-79", help="validation id range (default 70-79)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    lo, hi = (int(x) for x in args.shapes.split("-"))
    originals = FaustR(args.data_root, split="all")
    copies = MeshFolder(args.remeshed)
    at = {n: i for i, n in enumerate(copies.names)}
    orig = [originals[i] for i in range(len(originals))
            if lo <= int(originals.names[i][-3:]) <= hi]
    rem = [copies[at[s.name]] for s in orig]
    n = len(orig)
    sets = {"original": [(orig[i], orig[j]) for i in range(n) for j in range(n) if i != j],
            "copies": [(rem[i], rem[j]) for i in range(n) for j in range(n) if i != j],
            "mixed": [(orig[i], rem[j]) for i in range(n) for j in range(n) if i != j]}
    print(f"{n} validation shapes; pairs per set: {len(sets['original'])}", flush=True)
    print("| model | original | copies | mixed | s |")
    print("|---|---:|---:|---:|---:|")
    for spec in args.ckpt:
        label, _, path = spec.partition("=")
        t0 = time.perf_counter()
        model = load_fmap_checkpoint(path)
        feats = {}
        with torch.no_grad():
            for s in orig + rem:
                key = (s.name, s.n_vertices)
                shape = shape_for_mesh(model, s.mesh, cache=args.cache, name=s.name)
                feats[key] = model.features(shape)
        errs = {}
        for name, pairs in sets.items():
            e = []
            for x, y in pairs:
                p2p = feature_point_map(feats[(x.name, x.n_vertices)],
                                        feats[(y.name, y.n_vertices)])
                e.append(rows_error(np.asarray(y.mesh.vertices), y.mesh.area,
                                     np.asarray(p2p), x.vts, y.vts))
            errs[name] = 100 * float(np.mean(e))
        print(f"| {label} | {errs['original']:.2f} | {errs['copies']:.2f} | {errs['mixed']:.2f} "
              f"| {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
