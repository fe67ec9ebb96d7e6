"""Command-line interface ``torch-awft`` — a thin shell over the library.

Library errors (:class:`~torch_awft.errors.TorchAWFTError`) are printed as one line and give a
non-zero exit status; with many meshes, a bad one is reported and the others go on.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from torch_awft.errors import TorchAWFTError

log = logging.getLogger("torch_awft")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _add_precompute_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML precompute config (e.g. configs/paper_matching.yaml)")
    p.add_argument("--cache", help="cache folder (content-addressed .npz files)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes per shape (default 1)")
    p.add_argument("--k", type=int, help="eigenpairs per operator (overrides the config)")
    p.add_argument("--frames", choices=["aligned", "reference"], help="frame mode override")
    p.add_argument("--eigen-method", choices=["auto", "eigsh", "dense", "fast"])


def _config(args: argparse.Namespace):
    from torch_awft.config import PrecomputeConfig, load_config

    cfg = load_config(args.config) if args.config else PrecomputeConfig()
    return cfg.replace(k=args.k, frames=args.frames, eigen_method=args.eigen_method)


def _progress(iterable, total: int, desc: str, enabled: bool):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="shape", file=sys.stderr)


def _each_mesh(args: argparse.Namespace, label: str, work) -> int:
    """Run ``work(path) -> summary line`` per mesh; a bad mesh is reported, the rest go on."""
    failed = 0
    shown = len(args.meshes) > 1 and not args.quiet
    for path in _progress(args.meshes, len(args.meshes), label, shown):
        t = time.perf_counter()
        try:
            line = work(path)
        except TorchAWFTError as exc:
            failed += 1
            print(f"error: {exc}", file=sys.stderr)
            continue
        if not args.quiet:
            print(f"{path}: {line}, {time.perf_counter() - t:.2f} s")
    if failed:
        print(f"{failed} of {len(args.meshes)} meshes failed", file=sys.stderr)
    return 1 if failed else 0


def cmd_precompute(args: argparse.Namespace) -> int:
    from torch_awft.cache import BasesCache
    from torch_awft.precompute import precompute

    cfg = _config(args)
    cache = BasesCache(args.cache, dtype=cfg.cache_dtype) if args.cache else None
    if cache is None:
        log.warning("no --cache given: results are computed and discarded")

    def work(path: str) -> str:
        bases = precompute(path, config=cfg, cache=cache, jobs=args.jobs)
        status = "cached" if "cache_path" in bases.meta else "computed"
        return (f"{status}, {bases.n_operators} operators x K={bases.k}, "
                f"N={bases.n_vertices}")

    return _each_mesh(args, "precompute", work)


def cmd_describe(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from torch_awft.descriptors import PRESETS, compute_descriptor, preset_config
    from torch_awft.mesh import load_mesh

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    precompute_cfg = preset_config(PRESETS[args.preset], args.frames).to_dict()

    def work(path: str) -> str:
        desc, names = compute_descriptor(load_mesh(path), args.preset, frames=args.frames,
                                         cache=args.cache, jobs=args.jobs)
        stem = out / Path(path).stem
        np.save(f"{stem}.npy", desc)
        meta = {
            "mesh": str(path), "preset": args.preset, "frames": args.frames,
            "shape": list(desc.shape), "channels": names, "precompute": precompute_cfg,
        }
        Path(f"{stem}.json").write_text(json.dumps(meta, indent=1))
        return f"{desc.shape[0]} x {desc.shape[1]} -> {stem}.npy"

    return _each_mesh(args, "describe", work)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from torch_awft.correspondence import make_dataset, run_evaluation

    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache)
    pairs = ds.pairs(args.protocol)
    if args.limit_pairs:
        pairs = pairs[: args.limit_pairs]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    frames = [f.strip() for f in args.frames.split(",")]
    t = time.perf_counter()
    results = run_evaluation(ds, pairs, methods, args.out, frames=frames, cache=args.cache,
                             geodesic_method=args.geodesic, progress=not args.quiet)
    print(results.markdown())
    print(f"{len(pairs)} pairs, {len(methods)} methods, {time.perf_counter() - t:.1f} s; "
          f"report in {args.out}")
    return 0


def _run_script(name: str, argv: list[str]) -> int:
    import runpy

    script = CONFIGS.parent / "training" / name
    if not script.exists():
        print(f"error: {script} not found (training scripts live in a source checkout)",
              file=sys.stderr)
        return 2
    old = sys.argv
    sys.argv = [str(script), *argv]
    try:
        ns = runpy.run_path(str(script), run_name="torch_awft_script")
        return int(ns["main"](argv) or 0)
    finally:
        sys.argv = old


def cmd_train(args: argparse.Namespace) -> int:
    return _run_script("train.py", args.rest)


def cmd_demo(args: argparse.Namespace) -> int:
    """Synthetic humans (or FAUST with --data-root): precompute, describe with every baseline
    and untrained AWFT, train a head for a short while, evaluate, write plots and tables."""
    from torch_awft.correspondence import run_evaluation

    out = Path(args.out)
    cache = args.cache or str(out / "cache")
    methods = ["hks", "wks", "gps", "wft", "bmm", "awft"]
    quiet = ["--no-progress"] if args.quiet else []
    if args.data_root:
        from torch_awft.data import FaustRegistrations

        config = CONFIGS / "train_faust.yaml"
        ds = FaustRegistrations(args.data_root, split="test", cache=cache)
        pairs = ds.pairs("80_to_rest")
        extra = ["--data-root", args.data_root]
    else:
        from torch_awft.data import SyntheticHumans

        config = CONFIGS / "train_synthetic.yaml"
        # held-out subjects 3 and 4 (the head trains on subjects 0-2 of the same generator)
        ds = SyntheticHumans(n_subjects=5, n_poses=4, seed=0, cache=cache)
        held = [i for i in range(len(ds)) if ds[i].subject >= 3]
        pairs = [(i, j) for i in held for j in held if i != j]
        extra = []
    t = time.perf_counter()
    print(f"[1/2] training a head ({config.name}) -> {out / 'train'}", flush=True)
    rc = _run_script("train.py", ["--config", str(config), "--out", str(out / "train"),
                                  "--cache", cache, *extra, *quiet])
    if rc:
        return rc
    best = out / "train" / "best.pt"
    methods.append(f"awft+head:{best}")
    print(f"[2/2] evaluating {len(methods)} methods on {len(pairs)} pairs -> {out / 'eval'}",
          flush=True)
    results = run_evaluation(ds, pairs, methods, out / "eval", cache=cache,
                             progress=not args.quiet)
    print(results.markdown())
    print(f"demo finished in {time.perf_counter() - t:.0f} s; tables, curves and plots in "
          f"{out / 'eval'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torch-awft",
        description="Anisotropic Windowed Fourier Transform for deformable 3D shapes.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0)
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("precompute", help="compute and cache spectral bases of meshes")
    p.add_argument("meshes", nargs="+", help="mesh files (any format trimesh reads, .mat)")
    _add_precompute_args(p)
    p.set_defaults(func=cmd_precompute)

    p = sub.add_parser("describe", help="write (N, C) descriptors of meshes as .npy + .json")
    p.add_argument("meshes", nargs="+")
    p.add_argument("--preset", required=True,
                   choices=["paper-awft", "paper-awft80", "paper-wft", "wft", "bmm",
                            "segmentation", "saliency", "hks", "wks", "gps"])
    p.add_argument("--frames", choices=["aligned", "reference"], default="aligned")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("evaluate", help="correspondence metrics (CMC/ROC/CQC) of methods")
    p.add_argument("--dataset", default="synthetic",
                   help="faust, faust_r, synthetic (default) or a folder of meshes")
    p.add_argument("--split", default="test")
    p.add_argument("--protocol", default="all_ordered",
                   help="pair protocol (faust: all_ordered, 80_to_rest; faust_r: 80-99, dataset)")
    p.add_argument("--methods", default="hks,wks,gps,wft,bmm,awft",
                   help="comma list of hks,wks,gps,wft,bmm,awft,awft100,awft+head:CKPT")
    p.add_argument("--frames", default="aligned", help="aligned, reference or both (comma)")
    p.add_argument("--data-root", help="data root (default $AWFT_DATA_ROOT)")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--geodesic", default="heat", choices=["heat", "exact", "dijkstra"])
    p.add_argument("--limit-pairs", type=int, help="evaluate only the first N pairs")
    p.add_argument("--out", required=True, help="report folder")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("train", help="train a head (runs training/train.py; see its --help)",
                       add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_train)

    from torch_awft.apps.segmentation import add_segment_arguments, run_segment

    p = sub.add_parser("segment", help="consensus segmentation of meshes (AWFT or baselines)")
    add_segment_arguments(p)
    p.set_defaults(func=run_segment)

    from torch_awft.apps import saliency

    p = sub.add_parser("saliency", help="salient points (AWFT, WFT or a baseline)")
    saliency.add_cli_arguments(p)
    p.set_defaults(func=saliency.cli_command)

    p = sub.add_parser("demo", help="end-to-end correspondence demo on synthetic humans")
    p.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--data-root", help="run on FAUST registrations instead (slow: ~30 min)")
    p.add_argument("--cache", help="bases cache (default OUT/cache)")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:  # hand every option to training/train.py untouched
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
        return _run_script("train.py", argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except TorchAWFTError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
