"""``torch-awft saliency``: salient points of meshes (:mod:`torch_awft.apps.saliency`) as files."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from torch_awft.apps.saliency._options import BASELINES, METHODS, SETTINGS
from torch_awft.apps.saliency.baselines import detect_baseline
from torch_awft.apps.saliency.pipeline import detect_salient_points
from torch_awft.apps.saliency.render import render_saliency
from torch_awft.geometry.functions import LOG_OFFSETS
from torch_awft.geometry.mesh import REPAIR_HELP, load_mesh


def add_cli_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``torch-awft saliency`` (add to a subparser)."""
    p.add_argument("meshes", nargs="+", help="mesh files")
    p.add_argument("--method", default="awft", choices=[*METHODS, *BASELINES],
                   help="awft (default), wft (isotropic) or a classical baseline")
    p.add_argument("--setting", default="awft", choices=sorted(SETTINGS),
                   help="NMS radius: awft = 0.03, awft2 = 0.06 of the geodesic diameter")
    p.add_argument("--nms-radius", type=float, help="NMS radius / geodesic diameter (override)")
    p.add_argument("--k", type=int, default=200, help="eigenpairs per operator (default 200)")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--jobs", type=int, default=1, help="worker processes for the eigensolves")
    p.add_argument("--geodesic", default="dijkstra", choices=["dijkstra", "heat"],
                   help="geodesic distances for the NMS (default dijkstra)")
    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)
    p.add_argument("--reading", default="support", choices=["support", "argmax"],
                   help="local-maximum rule over the point's window (default support)")
    p.add_argument("--final-threshold", type=float, default=0.1,
                   help="keep local maxima above this fraction of the saliency range "
                        "(default 0.1)")
    p.add_argument("--offset", default="eps", choices=list(LOG_OFFSETS),
                   help="input function: eps = log(1 + |H|/eps) (default, finds tips), "
                        "none = the literal log(|H| + eps) of protocols 2.1")
    p.add_argument("--out", "--output", "-o", dest="output", default=".",
                   help="output folder (default: .)")
    p.add_argument("--render", action="store_true", help="also write <stem>_saliency.png")


def cli_command(args: argparse.Namespace) -> int:
    """Body of ``torch-awft saliency``: per mesh, write ``<stem>_points.txt`` (0-based ids,
    strongest first) and ``<stem>_saliency.npy`` (N,), optionally a PNG; print one line each.
    ``--out``/``--cache`` are checked and output names planned before anything is computed
    (:mod:`torch_awft._outputs`); a mesh that fails (bad file, unwritable output) is one line
    on stderr and the others go on (exit 1).
    """
    from torch_awft._outputs import failure_line, plan_outputs
    from torch_awft.errors import TorchAWFTError

    stems = plan_outputs(args.meshes, args.output, args.cache)  # before computing anything
    failed = 0
    for path, stem in stems.items():
        try:
            line = _saliency_one(args, path, stem)
        except (TorchAWFTError, OSError) as exc:  # a bad mesh, an unwritable output: go on
            failed += 1
            print(failure_line(exc, stem), file=sys.stderr)
            continue
        print(line, file=sys.stdout)
    if failed:
        print(f"{failed} of {len(stems)} meshes failed", file=sys.stderr)
    return 1 if failed else 0


def _saliency_one(args: argparse.Namespace, path: str, stem: Path) -> str:
    """One mesh of ``torch-awft saliency``: detect, write ``<stem>_*`` files, summary line."""
    from torch_awft._outputs import output_file

    t = time.perf_counter()
    m = load_mesh(path, repair=getattr(args, "repair", False))
    if args.method in METHODS:
        res = detect_salient_points(
            m,
            setting=args.setting,
            method=args.method,
            cache=args.cache,
            k=args.k,
            jobs=args.jobs,
            nms_radius=args.nms_radius,
            geodesic=args.geodesic,
            reading=args.reading,
            final_threshold=args.final_threshold,
            function_kw={"offset": args.offset},
        )
    else:
        res = detect_baseline(
            m,
            method=args.method,
            setting=args.setting,
            nms_radius=args.nms_radius,
            cache=args.cache,
            k=args.k,
            geodesic=args.geodesic,
            reading=args.reading,
            final_threshold=args.final_threshold,
        )
    with output_file(f"{stem}_points.txt") as fh:
        np.savetxt(fh, res.points, fmt="%d")
    with output_file(f"{stem}_saliency.npy") as fh:
        np.save(fh, res.saliency)
    if args.render:
        render_saliency(m.vertices, m.faces, res.saliency, res.points,
                        f"{stem}_saliency.png", title=f"{stem.name} {args.method}")
    stages = ", ".join(f"{name} {sec:.1f}" for name, sec in res.timings.items())
    return (f"{path}: {res.points.size} points ({args.method}, {args.setting}), "
            f"N={m.n_vertices}, {time.perf_counter() - t:.2f} s ({stages})")
