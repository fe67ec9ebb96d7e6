"""Command-line interface ``torch-awft`` — a thin shell over the library.

Library errors (:class:`~torch_awft.errors.TorchAWFTError`) are printed as one line and give a
non-zero exit status; with many meshes, a bad one is reported and the others go on.
"""

from __future__ import annotations

import argparse
import contextlib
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
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes per shape with --scheduler none (default 1)")
    p.add_argument("--k", type=int, help="eigenpairs per operator (overrides the config)")
    p.add_argument("--frames", choices=["aligned", "reference"], help="frame mode override")
    p.add_argument("--eigen-method", choices=["auto", "eigsh", "dense", "fast"])
    _add_scheduler_args(p)


SCHEDULER_HELP = (
    "where the per-(shape, operator) work runs: 'local' = a Dask LocalCluster in this machine "
    "(--workers processes, one thread and one BLAS thread each); 'tcp://HOST:PORT' = an "
    "existing Dask scheduler (its workers must see the mesh paths and --cache under the same "
    "names); 'none' = in this process, one shape after another; 'auto' (default) = 'local' "
    "when there are several shapes and a --cache, else 'none'"
)


def _add_scheduler_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", default="auto", metavar="{auto,none,local,tcp://HOST:PORT}",
                   help=SCHEDULER_HELP)
    p.add_argument("--workers", type=int,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--manifest", help="collection manifest JSON (default "
                                      "CACHE/manifest-<settings hash>.json)")


def _scheduler(args: argparse.Namespace, n_shapes: int, have_cache: bool) -> str:
    """'none', 'local' or a scheduler address, from ``--scheduler`` (see SCHEDULER_HELP)."""
    from torch_awft.errors import ConfigError

    choice = args.scheduler.strip()
    if choice == "auto":
        return "local" if n_shapes > 1 and have_cache else "none"
    if choice in ("none", "local") or "://" in choice:
        return choice
    raise ConfigError(f"--scheduler must be auto, none, local or tcp://HOST:PORT, got {choice!r}")


def _collection(args, items, cfg, cache, client, given: dict[str, str] | None = None,
                label: str = "precompute"):
    """precompute_collection with one output line per shape, as the in-process path prints."""
    from torch_awft.collection import precompute_collection

    shown = not args.quiet

    def line(rec) -> None:
        name = (given or {}).get(rec.name, rec.name)
        if rec.status == "failed":
            print(f"error: {rec.error}", file=sys.stderr)
        elif shown and label == "precompute":
            status = "computed" if rec.status == "done" else "cached"
            print(f"{name}: {status}, {rec.n_operators} operators x K={rec.k}, "
                  f"N={rec.n_vertices}, {rec.seconds.get('wall', 0.0):.2f} s")

    return precompute_collection(items, cache, cfg, client=client, manifest=args.manifest,
                                 progress=shown and len(items) > 1, on_result=line)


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


def _read_mesh_list(args: argparse.Namespace) -> None:
    """Append ``--mesh-list`` paths (one per line, ``#`` comments) to ``args.meshes``."""
    from torch_awft.errors import ConfigError

    if getattr(args, "mesh_list", None):
        try:
            lines = Path(args.mesh_list).read_text().splitlines()
        except OSError as exc:
            raise ConfigError(f"{args.mesh_list}: cannot read mesh list ({exc.strerror})") \
                from None
        args.meshes += [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]
    if not args.meshes:
        raise ConfigError("no meshes given (paths or --mesh-list FILE)")


def cmd_precompute(args: argparse.Namespace) -> int:
    from torch_awft.cache import BasesCache
    from torch_awft.precompute import precompute

    _read_mesh_list(args)
    cfg = _config(args)
    cache = BasesCache(args.cache, dtype=cfg.cache_dtype) if args.cache else None
    if cache is None:
        log.warning("no --cache given: results are computed and discarded")

    mode = _scheduler(args, len(args.meshes), cache is not None)
    if mode != "none":
        from torch_awft.errors import ConfigError

        if cache is None:
            raise ConfigError(f"--scheduler {mode} needs --cache (workers write the entries)")
        from torch_awft.collection import connect

        with connect(mode, args.workers) as client:
            given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
            report = _collection(args, args.meshes, cfg, cache, client, given)
        if not args.quiet:
            print(f"{report.summary()}; manifest {report.manifest}")
        if report.failed:
            print(f"{len(report.failed)} of {len(report.records)} meshes failed",
                  file=sys.stderr)
        return 1 if report.failed else 0

    def work(path: str) -> str:
        bases = precompute(path, config=cfg, cache=cache, jobs=args.jobs)
        status = "cached" if "cache_path" in bases.meta else "computed"
        return (f"{status}, {bases.n_operators} operators x K={bases.k}, "
                f"N={bases.n_vertices}")

    return _each_mesh(args, "precompute", work)


def describe_one(path: str, preset: str, frames: str, cache, out: str, jobs: int = 1,
                 single_thread: bool = False) -> str:
    """Descriptor of one mesh written as ``OUT/<stem>.npy`` ``(N, C)`` and ``.json`` (atomic).

    A Dask task when ``describe`` runs with a scheduler (then on one torch thread).
    """
    import json

    import numpy as np

    from torch_awft._atomic import atomic_write
    from torch_awft.descriptors import PRESETS, compute_descriptor, preset_config
    from torch_awft.mesh import load_mesh

    if single_thread:
        import torch

        torch.set_num_threads(1)
    desc, names = compute_descriptor(load_mesh(path), preset, frames=frames, cache=cache,
                                     jobs=jobs)
    stem = Path(out) / Path(path).stem
    with atomic_write(f"{stem}.npy") as fh:
        np.save(fh, desc)
    meta = {
        "mesh": str(path), "preset": preset, "frames": frames, "shape": list(desc.shape),
        "channels": names, "precompute": preset_config(PRESETS[preset], frames).to_dict(),
    }
    with atomic_write(f"{stem}.json", "w") as fh:
        fh.write(json.dumps(meta, indent=1))
    return f"{desc.shape[0]} x {desc.shape[1]} -> {stem}.npy"


def cmd_describe(args: argparse.Namespace) -> int:
    _read_mesh_list(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mode = _scheduler(args, len(args.meshes), args.cache is not None)
    if mode != "none":
        return _describe_distributed(args, mode)

    def work(path: str) -> str:
        return describe_one(path, args.preset, args.frames, args.cache, str(out), args.jobs)

    return _each_mesh(args, "describe", work)


def _describe_distributed(args: argparse.Namespace, mode: str) -> int:
    """Precompute the bases over Dask (manifest, retries), then one describe task per mesh."""
    import tempfile
    import uuid

    from torch_awft.cache import BasesCache
    from torch_awft.descriptors import PRESETS, preset_config
    from torch_awft.errors import ConfigError

    cfg = preset_config(PRESETS[args.preset], args.frames)
    tmp = None
    if args.cache is None:
        if mode != "local":
            raise ConfigError(f"--scheduler {mode} needs --cache on a folder the workers share")
        tmp = tempfile.TemporaryDirectory(prefix="awft-bases-")
    cache = BasesCache(args.cache or tmp.name, dtype=cfg.cache_dtype)
    from torch_awft.collection import connect

    stack = contextlib.ExitStack()
    client = stack.enter_context(connect(mode, args.workers))
    failed = 0
    try:
        given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
        report = _collection(args, args.meshes, cfg, cache, client, given, label="describe")
        failed = len(report.failed)
        # absolute paths: the workers need not share this process's working directory
        ok = [r.name for r in report.records if r.status != "failed"]
        out = str(Path(args.out).absolute())
        root = str(cache.root.absolute())
        run = uuid.uuid4().hex[:8]  # a rerun after Ctrl-C must not meet cancelled keys
        futures = {client.submit(describe_one, m, args.preset, args.frames, root, out, 1, True,
                                 key=f"awft-describe-{run}-{i}-{Path(m).name}", retries=2):
                   given.get(m, m) for i, m in enumerate(ok)}
        from distributed import as_completed

        for fut in as_completed(futures):
            path = futures[fut]
            try:
                line = fut.result()
            except TorchAWFTError as exc:
                failed += 1
                print(f"error: {exc}", file=sys.stderr)
                continue
            except Exception as exc:  # a worker lost too often, an I/O error: go on
                failed += 1
                print(f"error: {path}: {type(exc).__name__}: {exc}", file=sys.stderr)
                continue
            if not args.quiet:
                print(f"{path}: {line}")
    finally:
        stack.close()
        if tmp is not None:
            tmp.cleanup()
    if failed:
        print(f"{failed} of {len(args.meshes)} meshes failed", file=sys.stderr)
    return 1 if failed else 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from torch_awft.correspondence import make_dataset, run_evaluation

    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache)
    pairs = ds.pairs(args.protocol)
    if args.limit_pairs:
        pairs = pairs[: args.limit_pairs]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    frames = [f.strip() for f in args.frames.split(",")]
    t = time.perf_counter()
    used = sorted({i for p in pairs for i in p})
    mode = _scheduler(args, len(used), args.cache is not None)
    if mode != "none":
        _evaluate_bases(args, mode, ds, used, methods, frames)
    from torch_awft.fmaps import FmapSettings

    settings = FmapSettings(k=args.fmap_k, zoomout_to=args.zoomout_to,
                            zoomout_step=args.zoomout_step)
    results = run_evaluation(ds, pairs, methods, args.out, frames=frames, cache=args.cache,
                             geodesic_method=args.geodesic, progress=not args.quiet,
                             pipeline=args.pipeline, fmap_settings=settings,
                             geodesic_cache=args.geodesic_cache, jobs=args.jobs)
    print(results.markdown())
    print(f"{len(pairs)} pairs, {len(methods)} methods, {time.perf_counter() - t:.1f} s; "
          f"report in {args.out}")
    return 0


def _evaluate_bases(args, mode: str, ds, used: list[int], methods: list[str],
                    frames: list[str]) -> None:
    """Precompute the bases the evaluation will read, over Dask, into ``--cache``.

    The evaluation itself (descriptors, geodesics, matching) then runs as before and finds
    every shape's bases in the cache.
    """
    from torch_awft.cache import BasesCache
    from torch_awft.descriptors import preset_config
    from torch_awft.errors import ConfigError

    if args.cache is None:
        raise ConfigError(f"--scheduler {mode} needs --cache (the evaluation reads the bases "
                          "the workers write)")
    meshes = [ds[i].mesh for i in used]
    modes = frames if any(m.startswith("awft") for m in methods) else frames[:1]
    from torch_awft.collection import connect

    with connect(mode, args.workers) as client:
        for fr in modes:
            cfg = preset_config("paper-awft", fr)
            report = _collection(args, meshes, cfg, BasesCache(args.cache, cfg.cache_dtype),
                                 client, label="evaluate")
            if not args.quiet:
                print(f"bases ({fr} frames): {report.summary()}", file=sys.stderr)
            if report.failed:
                raise ConfigError(f"{len(report.failed)} shapes failed to precompute: "
                                  f"{report.errors}")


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
    p.add_argument("meshes", nargs="*", help="mesh files (any format trimesh reads, .mat)")
    p.add_argument("--mesh-list", help="text file with one mesh path per line (for "
                                       "collections too large for a command line)")
    _add_precompute_args(p)
    p.set_defaults(func=cmd_precompute)

    p = sub.add_parser("describe", help="write (N, C) descriptors of meshes as .npy + .json")
    p.add_argument("meshes", nargs="*")
    p.add_argument("--mesh-list", help="text file with one mesh path per line")
    p.add_argument("--preset", required=True,
                   choices=["paper-awft", "paper-awft80", "paper-wft", "wft", "bmm",
                            "segmentation", "saliency", "hks", "wks", "gps"])
    p.add_argument("--frames", choices=["aligned", "reference"], default="aligned")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes per shape with --scheduler none (default 1)")
    p.add_argument("--out", required=True, help="output folder")
    _add_scheduler_args(p)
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
    p.add_argument("--geodesic-cache", help="folder of cached geodesic rows (computed once "
                                           "per target shape, 190 MB for a FAUST shape)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes describing the shapes and evaluating the nn pipeline "
                        "(one target shape each; default 1)")
    p.add_argument("--limit-pairs", type=int, help="evaluate only the first N pairs")
    p.add_argument("--pipeline", default="nn",
                   help="comma list of nn (default), fmap, fmap+zoomout, fmap+orient, "
                        "fmap+orient+zoomout, learned-fmap:CKPT; non-nn rows are "
                        "<method>+<pipeline> with geodesic metrics only")
    p.add_argument("--fmap-k", type=int, default=30, help="functional map size (default 30)")
    p.add_argument("--zoomout-to", type=int, default=100, help="ZoomOut target size")
    p.add_argument("--zoomout-step", type=int, default=5, help="ZoomOut step")
    p.add_argument("--out", required=True, help="report folder")
    _add_scheduler_args(p)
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
    if args.verbose < 2:  # Dask's cluster chatter (worker start/stop) only with -vv
        logging.getLogger("distributed").setLevel(max(level, logging.WARNING))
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
