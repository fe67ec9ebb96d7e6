"""``torch-awft segment``: consensus segmentation of meshes as files.

The algorithm is :mod:`torch_awft.apps.segmentation`; this is its command line.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from torch_awft.apps.segmentation._options import (
    CONFIDENCES,
    CONNECTIVITIES,
    SCALINGS,
    SOLVER_MODES,
    WEIGHTINGS,
)
from torch_awft.apps.segmentation.ensemble import KMeansEnsemble
from torch_awft.apps.segmentation.pipeline import segment_mesh
from torch_awft.apps.segmentation.render import render_segmentation


def add_segment_arguments(p: Any) -> None:
    """Add the ``segment`` subcommand's arguments to an ``argparse`` parser."""
    p.add_argument("meshes", nargs="+", help="mesh files (any format load_mesh reads)")
    p.add_argument("-k", "--k", "--segments", dest="segments", type=int,
                   help="number of segments K (default with --eval: the PSB ByModel rule)")
    p.add_argument("--preset", default="segmentation",
                   help="descriptor preset: segmentation (AWFT, default), hks, wks, gps, wft")
    p.add_argument("--cache", help="precompute cache folder for the spectral bases")
    p.add_argument("--frames", default="aligned", choices=["aligned", "reference"],
                   help="frames of the anisotropic operators (default aligned)")
    p.add_argument("--scaling", default="l2", choices=list(SCALINGS),
                   help="feature column scaling before k-means (default l2)")
    p.add_argument("--max-columns", type=int, help="keep the first columns only (GPS: 20)")
    p.add_argument("--runs", type=int, default=100, help="base clusterings T (default 100)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for the precompute and the base clusterings "
                        "(default 1; results do not depend on it)")
    p.add_argument("--max-iter", type=int, default=100_000, help="solver iterations cap")
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--atom-weights", default="count", choices=list(WEIGHTINGS),
                   help="atom weights of the consensus (default count)")
    p.add_argument("--mode", default="sequential", choices=list(SOLVER_MODES),
                   help="solver mode (default sequential, the reference's)")
    p.add_argument("--confidence", default="max", choices=list(CONFIDENCES),
                   help="per-vertex confidence: max soft assignment or 1 - entropy")
    p.add_argument("--connectivity", default="keep", choices=list(CONNECTIVITIES),
                   help="keep segments as they are, or split disconnected ones")
    p.add_argument("--out", default=".", help="output folder (default: current folder)")
    p.add_argument("--png", action="store_true", help="also write <stem>.png")
    from torch_awft.geometry.mesh import REPAIR_HELP

    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)
    p.add_argument("--eval", nargs="+", metavar="SEG",
                   help="human .seg files to score against (one mesh only)")


def run_segment(args: Any) -> int:
    """Body of ``torch-awft segment``: segment meshes, write labels, optionally score them.

    Writes per mesh, each file atomically, ``<out>/<stem>.seg`` (face labels, one per line,
    PSB format) and ``<out>/<stem>.npz`` (``labels``, ``face_labels``, ``confidence``,
    ``soft``, ``objective``, and as JSON ``params`` and ``timings``, seconds per stage); with
    ``--png`` a render; with ``--eval`` prints the metrics of
    :func:`torch_awft.eval.segmentation.evaluate_segmentation` as one JSON line. Returns 0, or
    1 when some mesh failed (each failure is printed as one line).
    """
    import json
    import sys

    from torch_awft.errors import TorchAWFTError
    from torch_awft.eval.segmentation import evaluate_segmentation, read_seg, target_n_segments
    from torch_awft.geometry.mesh import load_mesh

    if args.eval and len(args.meshes) != 1:
        print("error: --eval needs exactly one mesh", file=sys.stderr)
        return 2
    if args.segments is None and not args.eval:
        print("error: give --segments K (or --eval SEG... for the PSB ByModel rule)",
              file=sys.stderr)
        return 2
    from torch_awft._outputs import failure_line, output_file, plan_outputs
    from torch_awft.nn.descriptors import PRESETS

    if args.preset not in PRESETS:  # before any mesh is read
        print(f"error: unknown preset {args.preset!r}; choose from {sorted(PRESETS)}",
              file=sys.stderr)
        return 2
    stems = plan_outputs(args.meshes, args.out, args.cache)  # before computing anything
    failed = 0
    for path, stem in stems.items():
        try:
            mesh = load_mesh(path, repair=getattr(args, "repair", False))
            humans = [read_seg(s, mesh.n_faces) for s in (args.eval or [])]
            k = args.segments if args.segments is not None else target_n_segments(humans)
            res = segment_mesh(
                mesh, k, args.preset, frames=args.frames, cache=args.cache,
                scaling=args.scaling, max_columns=args.max_columns,
                ensemble=KMeansEnsemble(n_runs=args.runs, jobs=args.jobs), seed=args.seed,
                jobs=args.jobs,
                max_iter=args.max_iter, atom_weights=args.atom_weights, mode=args.mode,
                confidence=args.confidence, connectivity=args.connectivity,
            )
        except (TorchAWFTError, ValueError, OSError) as exc:
            failed += 1
            print(f"error: {path}: {exc}", file=sys.stderr)
            continue
        try:
            with output_file(f"{stem}.seg") as fh:
                np.savetxt(fh, res.face_labels, fmt="%d")
            with output_file(f"{stem}.npz") as fh:
                np.savez_compressed(
                    fh, labels=res.labels, face_labels=res.face_labels,
                    confidence=res.confidence, soft=res.soft.astype(np.float32),
                    objective=res.objective, params=json.dumps(res.params, default=str),
                    timings=json.dumps(res.timings),
                )
            if args.png:
                render_segmentation(mesh.vertices, mesh.faces, res.face_labels,
                                    f"{stem}.png", title=f"{stem.name}: {args.preset}, K={k}")
        except (TorchAWFTError, OSError) as exc:  # this output is unwritable: others go on
            failed += 1
            print(failure_line(exc, stem), file=sys.stderr)
            continue
        t = sum(res.timings.values())
        stages = ", ".join(f"{name} {sec:.1f}" for name, sec in res.timings.items())
        if not getattr(args, "quiet", False):
            print(f"{path}: {res.n_segments} segments (K={k}), {res.n_atoms} atoms, "
                  f"{res.n_iter} iterations{' (converged)' if res.converged else ''}, "
                  f"{t:.1f} s ({stages}) -> {stem}.seg")
        if humans:
            ev = evaluate_segmentation(mesh.vertices, mesh.faces, res.face_labels, humans,
                                       pred_vertex_labels=res.labels)
            print(json.dumps({"mesh": str(path), "k": k, **ev}))
    if failed:
        print(f"{failed} of {len(args.meshes)} meshes failed", file=sys.stderr)
    return 1 if failed else 0
