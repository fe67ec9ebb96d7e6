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

from torch_awft.geometry.config import SHIPPED_CONFIGS as CONFIGS  # noqa: E402


def _add_precompute_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML precompute config (e.g. configs/paper_matching.yaml)")
    p.add_argument("--cache", help="cache folder (content-addressed .npz files)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes per shape with --scheduler none (default 1)")
    p.add_argument("--k", type=int, help="eigenpairs per operator (overrides the config)")
    p.add_argument("--frames", choices=["aligned", "reference"], help="frame mode override")
    p.add_argument("--eigen-method", choices=["auto", "eigsh", "dense", "fast"],
                   help="eigen-solver override (auto: dense for small meshes, else fast; "
                        "eigsh: ARPACK, the parity baseline)")
    _add_repair_arg(p)
    _add_scheduler_args(p)


def _add_repair_arg(p: argparse.ArgumentParser) -> None:
    from torch_awft.geometry.mesh import REPAIR_HELP

    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)


def _meshes_for(args: argparse.Namespace, paths: list[str]) -> list:
    """The paths, or with ``--repair`` the repaired meshes (workers cannot repair a path)."""
    if not getattr(args, "repair", False):
        return paths
    from torch_awft.geometry.mesh import load_mesh

    return [load_mesh(p, repair=True) for p in paths]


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


def _check_cache_option(args: argparse.Namespace) -> None:
    """Before any work: ``--cache`` a writable folder; ``--manifest`` only with a cache."""
    from torch_awft._outputs import check_writable_folder
    from torch_awft.errors import ConfigError

    if args.cache:
        check_writable_folder(args.cache, "--cache")
    elif getattr(args, "manifest", None):
        raise ConfigError("--manifest needs --cache (it records the cache's entries)")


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
                label: str = "precompute", jobs: int = 1):
    """precompute_collection with one output line per shape, as the in-process path prints."""
    from torch_awft.parallel.collection import precompute_collection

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
                                 progress=shown and len(items) > 1, on_result=line, jobs=jobs)


def _config(args: argparse.Namespace):
    from torch_awft.geometry.config import PrecomputeConfig, load_config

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
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.geometry.precompute import precompute

    _read_mesh_list(args)
    cfg = _config(args)
    _check_cache_option(args)
    cache = BasesCache(args.cache, dtype=cfg.cache_dtype) if args.cache else None
    if cache is None:
        log.warning("no --cache given: results are computed and discarded")

    mode = _scheduler(args, len(args.meshes), cache is not None)
    if mode != "none" or cache is not None:  # a cache: the manifest, whatever the scheduler
        from torch_awft.errors import ConfigError

        if cache is None:
            raise ConfigError(f"--scheduler {mode} needs --cache (workers write the entries)")
        from torch_awft.parallel.collection import connect

        with connect("serial" if mode == "none" else mode, args.workers) as client:
            given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
            report = _collection(args, _meshes_for(args, args.meshes), cfg, cache,
                                 client or "serial", given, jobs=args.jobs)
        if not args.quiet:
            print(f"{report.summary()}; manifest {report.manifest}")
        if report.failed:
            print(f"{len(report.failed)} of {len(report.records)} meshes failed",
                  file=sys.stderr)
        return 1 if report.failed else 0

    def work(path: str) -> str:
        from torch_awft.geometry.mesh import load_mesh

        bases = precompute(load_mesh(path, repair=args.repair), config=cfg, cache=cache,
                           jobs=args.jobs)
        status = "cached" if "cache_path" in bases.meta else "computed"
        return (f"{status}, {bases.n_operators} operators x K={bases.k}, "
                f"N={bases.n_vertices}")

    return _each_mesh(args, "precompute", work)


def describe_one(path: str, preset: str, frames: str, cache, out: str, jobs: int = 1,
                 single_thread: bool = False, stem: str | None = None,
                 repair: bool = False) -> str:
    """Descriptor of one mesh written as ``<stem>.npy`` ``(N, C)`` and ``.json`` (atomic);
    ``stem`` from :func:`torch_awft._outputs.output_names` (default ``OUT/<mesh stem>``).

    A Dask task when ``describe`` runs with a scheduler (then on one torch thread).
    """
    import json

    import numpy as np

    from torch_awft._outputs import output_file
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.descriptors import PRESETS, compute_descriptor, preset_config

    if single_thread:
        import torch

        torch.set_num_threads(1)
    desc, names = compute_descriptor(load_mesh(path, repair=repair), preset, frames=frames,
                                     cache=cache, jobs=jobs)
    stem = Path(stem) if stem else Path(out) / Path(path).stem
    with output_file(f"{stem}.npy") as fh:
        np.save(fh, desc)
    meta = {
        "mesh": str(path), "preset": preset, "frames": frames, "shape": list(desc.shape),
        "channels": names, "precompute": preset_config(PRESETS[preset], frames).to_dict(),
    }
    with output_file(f"{stem}.json", "w") as fh:
        fh.write(json.dumps(meta, indent=1))
    return f"{desc.shape[0]} x {desc.shape[1]} -> {stem}.npy"


def cmd_describe(args: argparse.Namespace) -> int:
    from torch_awft._outputs import plan_outputs

    _read_mesh_list(args)
    _check_cache_option(args)
    stems = plan_outputs(args.meshes, args.out)  # before computing anything
    out = Path(args.out).expanduser().absolute()
    args.meshes = list(stems)
    mode = _scheduler(args, len(args.meshes), args.cache is not None)
    if mode != "none" or args.cache:  # a cache: the manifest, whatever the scheduler
        return _describe_distributed(args, mode, stems)

    def work(path: str) -> str:
        return describe_one(path, args.preset, args.frames, args.cache, str(out), args.jobs,
                            stem=str(stems[path]), repair=args.repair)

    return _each_mesh(args, "describe", work)


def _describe_distributed(args: argparse.Namespace, mode: str, stems: dict) -> int:
    """Precompute the bases as a collection (manifest; over Dask with retries, or in this
    process with ``--scheduler none``), then describe each mesh (a Dask task, or in-process).
    """
    import tempfile
    import uuid

    from torch_awft.errors import ConfigError
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import PRESETS, preset_config

    cfg = preset_config(PRESETS[args.preset], args.frames)
    tmp = None
    if args.cache is None:
        if mode != "local":
            raise ConfigError(f"--scheduler {mode} needs --cache on a folder the workers share")
        tmp = tempfile.TemporaryDirectory(prefix="awft-bases-")
    cache = BasesCache(args.cache or tmp.name, dtype=cfg.cache_dtype)
    from torch_awft._outputs import failure_line
    from torch_awft.parallel.collection import connect

    serial = mode == "none"
    stack = contextlib.ExitStack()
    client = stack.enter_context(connect("serial" if serial else mode, args.workers))
    failed = 0
    try:
        given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
        report = _collection(args, _meshes_for(args, args.meshes), cfg, cache,
                             client or "serial", given, label="describe",
                             jobs=args.jobs if serial else 1)
        failed = len(report.failed)
        # absolute paths: the workers need not share this process's working directory
        ok = [r.name for r in report.records if r.status != "failed"]
        out = str(Path(args.out).absolute())
        root = str(cache.root.absolute())
        if serial:
            results = ((given.get(m, m), _call(describe_one, m, args.preset, args.frames, root,
                                               out, args.jobs, False,
                                               str(stems[given.get(m, m)]), args.repair))
                       for m in ok)
        else:
            run = uuid.uuid4().hex[:8]  # a rerun after Ctrl-C must not meet cancelled keys
            futures = {client.submit(describe_one, m, args.preset, args.frames, root, out, 1,
                                     True, str(stems[given.get(m, m)]), args.repair,
                                     key=f"awft-describe-{run}-{i}-{Path(m).name}", retries=2):
                       given.get(m, m) for i, m in enumerate(ok)}
            from distributed import as_completed

            results = ((futures[fut], fut) for fut in as_completed(futures))
        for path, fut in results:
            try:
                line = fut.result()
            except Exception as exc:  # a library error, a worker lost too often: go on
                failed += 1
                print(failure_line(exc, path), file=sys.stderr)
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


class _call:
    """``fn(*args)`` run now, its outcome read as a Dask future's: ``result()`` re-raises."""

    def __init__(self, fn, *args) -> None:
        try:
            self._value, self._error = fn(*args), None
        except Exception as exc:  # re-raised by result(), as a future does
            self._value, self._error = None, exc

    def result(self):
        if self._error is not None:
            raise self._error
        return self._value


def cmd_evaluate(args: argparse.Namespace) -> int:
    from torch_awft._outputs import check_writable_folder
    from torch_awft.apps.correspondence import check_evaluation, make_dataset, run_evaluation

    check_writable_folder(args.out, "--out")  # every check before anything is computed
    _check_cache_option(args)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    check_evaluation(methods, args.pipeline)
    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache,
                      repair=args.repair, gt=args.gt, gt_sym=args.gt_sym)
    if args.pairs:
        if not hasattr(ds, "read_pairs"):
            from torch_awft.errors import ConfigError

            raise ConfigError(f"--pairs needs --dataset FOLDER, not {args.dataset!r}")
        pairs = ds.read_pairs(args.pairs)
    else:
        pairs = ds.pairs(args.protocol)
    if args.limit_pairs:
        pairs = pairs[: args.limit_pairs]
    frames = [f.strip() for f in args.frames.split(",")]
    t = time.perf_counter()
    if not pairs:
        from torch_awft.errors import ConfigError

        raise ConfigError(f"{args.dataset}: protocol {args.protocol!r} gives no pairs "
                          f"({len(ds)} shapes)")
    used = sorted({i for p in pairs for i in p})
    if hasattr(ds, "has_ground_truth"):  # a MeshFolder: .vts rows or per-pair maps
        from torch_awft.errors import ConfigError

        lacking = [f"{ds.names[a]}-{ds.names[b]}" for a, b in pairs
                   if not ds.has_ground_truth(a, b)]
        shown = ", ".join(lacking[:3]) + (", ..." if len(lacking) > 3 else "")
        if lacking:
            raise ConfigError(f"{args.dataset}: no ground truth (.vts rows or a gt/ map) for "
                              f"{len(lacking)} pair(s) ({shown})")
    mode = _scheduler(args, len(used), args.cache is not None)
    if mode != "none" or args.cache:  # a cache: the manifest, whatever the scheduler
        _evaluate_bases(args, mode, ds, used, methods, frames)
    from torch_awft.spectral.fmaps import FmapSettings

    settings = FmapSettings(k=args.fmap_k, zoomout_to=args.zoomout_to,
                            zoomout_step=args.zoomout_step)
    results = run_evaluation(ds, pairs, methods, args.out, frames=frames, cache=args.cache,
                             geodesic_method=args.geodesic, progress=not args.quiet,
                             pipeline=args.pipeline, fmap_settings=settings)
    print(results.markdown())
    print(f"{len(pairs)} pairs, {len(methods)} methods, {time.perf_counter() - t:.1f} s; "
          f"report in {args.out}")
    return 0


def _evaluate_bases(args, mode: str, ds, used: list[int], methods: list[str],
                    frames: list[str]) -> None:
    """Precompute the bases the evaluation will read into ``--cache``, as a collection (its
    manifest; over Dask, or in this process with ``--scheduler none``).

    The evaluation itself (descriptors, geodesics, matching) then runs as before and finds
    every shape's bases in the cache.
    """
    from torch_awft.errors import ConfigError
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import preset_config

    if args.cache is None:
        raise ConfigError(f"--scheduler {mode} needs --cache (the evaluation reads the bases "
                          "the workers write)")
    meshes = [ds[i].mesh for i in used]
    modes = frames if any(m.startswith("awft") for m in methods) else frames[:1]
    from torch_awft.parallel.collection import connect

    with connect("serial" if mode == "none" else mode, args.workers) as client:
        for fr in modes:
            cfg = preset_config("paper-awft", fr)
            report = _collection(args, meshes, cfg, BasesCache(args.cache, cfg.cache_dtype),
                                 client or "serial", label="evaluate")
            if not args.quiet:
                print(f"bases ({fr} frames): {report.summary()}", file=sys.stderr)
            if report.failed:
                raise ConfigError(f"{len(report.failed)} shapes failed to precompute: "
                                  f"{report.errors}")


def _run_training(argv: list[str], prog: str = "torch-awft train") -> int:
    from torch_awft.training.triplet import main as train_main

    return int(train_main(argv, prog=prog) or 0)


def cmd_train(args: argparse.Namespace) -> int:
    return _run_training(args.rest)


def cmd_demo(args: argparse.Namespace) -> int:
    """Synthetic humans (or FAUST with --data-root): precompute, describe with every baseline
    and untrained AWFT, train a head for a short while, evaluate, write plots and tables."""
    from torch_awft.apps.correspondence import run_evaluation
    from torch_awft.training.common import resolve_cache

    out = Path(args.out)
    # the user's bases cache by default: ~350 MB of bases that later runs (and demos) reuse,
    # instead of a fresh copy inside OUT
    cache = str(resolve_cache(args.cache))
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
    n_vertices = 6890 if args.data_root else 2402
    n_shapes = len(ds) + (0 if args.data_root else 12)  # + the training shapes
    cache_mb = n_shapes * 9 * n_vertices * 200 * 4 / 1e6  # 9 operators x K=200, float32
    print(f"[demo] writes ~{cache_mb:.0f} MB of bases to {cache} (skipped where cached; "
          f"--cache DIR puts them elsewhere) and ~{50 if not args.data_root else 400} MB of "
          f"results to {out}", flush=True)
    t = time.perf_counter()
    print(f"[1/2] training a head ({config.name}) -> {out / 'train'}", flush=True)
    rc = _run_training(["--config", str(config), "--out", str(out / "train"),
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
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
    print(f"demo finished in {time.perf_counter() - t:.0f} s; tables, curves and plots in "
          f"{out / 'eval'} ({size:.0f} MB in {out}; bases in {cache})")
    return 0


def cli_constraints() -> dict[str, list]:
    """Constraints of the numeric options, by flag: the library's own, so that the CLI, the
    API and the YAML accept and reject the same values (argparse only converts the type)."""
    from torch_awft._validation import Interval
    from torch_awft.apps.saliency import DETECT_CONSTRAINTS, PIPELINE_CONSTRAINTS
    from torch_awft.apps.segmentation import (
        ENSEMBLE_CONSTRAINTS,
        FEATURE_CONSTRAINTS,
        SEGMENT_CONSTRAINTS,
    )
    from torch_awft.geometry.precompute import CONSTRAINTS as PRECOMPUTE
    from torch_awft.spectral.fmaps import SETTINGS_CONSTRAINTS as FMAP

    positive = [Interval(int, 1, None), None]
    return {
        "--jobs": PRECOMPUTE["jobs"], "--k": [*PRECOMPUTE["k"], None], "--workers": positive,
        "--limit-pairs": positive, "--fmap-k": FMAP["k"], "--zoomout-to": FMAP["zoomout_to"],
        "--zoomout-step": FMAP["zoomout_step"], "--segments": positive,
        "--max-columns": FEATURE_CONSTRAINTS["max_columns"],
        "--runs": ENSEMBLE_CONSTRAINTS["n_runs"], "--max-iter": SEGMENT_CONSTRAINTS["max_iter"],
        "--seed": [Interval(int, 0, None)], "--nms-radius": DETECT_CONSTRAINTS["nms_radius"],
        "--final-threshold": PIPELINE_CONSTRAINTS["final_threshold"],
    }


def check_args(args: argparse.Namespace) -> None:
    """Validate the parsed options before any work starts (one-line ConfigError)."""
    from torch_awft._validation import validate

    given = {flag: getattr(args, flag[2:].replace("-", "_"))
             for flag in cli_constraints() if hasattr(args, flag[2:].replace("-", "_"))}
    validate(given, cli_constraints(), f"torch-awft {args.command}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torch-awft",
        description="Anisotropic Windowed Fourier Transform for deformable 3D shapes.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="-v: library INFO lines (progress of long work); -vv: DEBUG, "
                             "and Dask's own INFO lines")
    from torch_awft._version import __version__

    parser.add_argument("--version", action="version", version=f"torch-awft {__version__}")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("precompute", help="compute and cache spectral bases of meshes")
    p.add_argument("meshes", nargs="*", help="mesh files (any format trimesh reads, .mat)")
    p.add_argument("--mesh-list", help="text file with one mesh path per line (for "
                                       "collections too large for a command line)")
    _add_precompute_args(p)
    p.set_defaults(func=cmd_precompute)

    p = sub.add_parser("describe", help="write (N, C) descriptors of meshes as .npy + .json")
    p.add_argument("meshes", nargs="*", help="mesh files (any format trimesh reads, .mat)")
    p.add_argument("--mesh-list", help="text file with one mesh path per line")
    p.add_argument("--preset", required=True,
                   choices=["paper-awft", "paper-awft80", "paper-wft", "wft", "bmm",
                            "segmentation", "saliency", "hks", "wks", "gps"],
                   help="descriptor preset (README 'Presets')")
    p.add_argument("--frames", choices=["aligned", "reference"], default="aligned",
                   help="aligned (sign-robust, default) or reference (the authors' frames)")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes per shape with --scheduler none (default 1)")
    p.add_argument("--out", required=True, help="output folder")
    _add_repair_arg(p)
    _add_scheduler_args(p)
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("evaluate", help="correspondence metrics (CMC/ROC/CQC) of methods")
    p.add_argument("--dataset", default="synthetic",
                   help="faust, faust_r, synthetic (default) or a folder of meshes")
    p.add_argument("--split", default="test", help="dataset split (default test)")
    p.add_argument("--protocol", default="all_ordered",
                   help="pair protocol (faust: all_ordered, 80_to_rest; faust_r: 80-99, dataset)")
    p.add_argument("--methods", default="hks,wks,gps,wft,bmm,awft",
                   help="comma list of hks,wks,gps,wft,bmm,awft,awft100,awft+head:CKPT")
    p.add_argument("--frames", default="aligned", help="aligned, reference or both (comma)")
    p.add_argument("--data-root", help="data root (default $AWFT_DATA_ROOT)")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--geodesic", default="heat", choices=["heat", "exact", "dijkstra"],
                   help="geodesic distances of the error curves (default heat)")
    p.add_argument("--limit-pairs", type=int, help="evaluate only the first N pairs")
    p.add_argument("--pairs", help="with --dataset FOLDER: text file of pairs 'A B' per line "
                                   "(shape names) instead of --protocol")
    p.add_argument("--gt", help="with --dataset FOLDER: folder of per-pair ground truth "
                                "A_B.txt (1-based; default FOLDER/gt)")
    p.add_argument("--gt-sym", help="folder of the mirrored per-pair ground truth A_B.txt")
    p.add_argument("--pipeline", default="nn",
                   help="comma list of nn (default), fmap, fmap+zoomout, fmap+orient, "
                        "fmap+orient+zoomout, learned-fmap[+zoomout]:CKPT (a file or a shipped "
                        "model name, e.g. faust_r); non-nn rows are "
                        "<method>+<pipeline> with geodesic metrics only")
    p.add_argument("--fmap-k", type=int, default=30, help="functional map size (default 30)")
    p.add_argument("--zoomout-to", type=int, default=100, help="ZoomOut target size")
    p.add_argument("--zoomout-step", type=int, default=5, help="ZoomOut step")
    p.add_argument("--out", required=True, help="report folder")
    _add_repair_arg(p)
    _add_scheduler_args(p)
    p.set_defaults(func=cmd_evaluate)

    from torch_awft.cli.match import add_match_arguments, cmd_match

    p = sub.add_parser("match", help="the vertex map between two meshes (or --pairs FILE): "
                                     ".map.txt, .npy, --png picture")
    add_match_arguments(p)
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("train", help="train a descriptor head (see torch-awft train --help)",
                       add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER,
                   help="the trainer's options (torch-awft train --help)")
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
    p.add_argument("--cache", help="bases cache (default $AWFT_CACHE_DIR or "
                                   "~/.cache/torch_awft/bases, ~350 MB for the synthetic demo)")
    p.set_defaults(func=cmd_demo)
    parser.subcommands = sub.choices  # name -> subparser, for errors in the subcommand's words
    return parser


@contextlib.contextmanager
def _progress_output(quiet: bool, verbose: int):
    """Feedback on long work (the library's ``torch_awft.progress`` logger): phase lines
    ("cache miss: computing 9 operators ...") unless ``-q``; on a terminal also tqdm bars per
    operator / ensemble run / window-maxima pass; one line per step instead with ``-v`` off a
    terminal.  The logger's level and filters are restored afterwards."""
    import functools

    from torch_awft._progress import log as progress_log
    from torch_awft._progress import progress_bars

    level = progress_log.level
    tty = sys.stderr.isatty()
    progress_log.setLevel(logging.WARNING if quiet else
                          min(progress_log.getEffectiveLevel(), logging.INFO))
    hide_steps = not quiet and (tty or not verbose)
    if hide_steps:
        progress_log.addFilter(_no_steps)
    try:
        if quiet or not tty:
            yield
            return
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        with logging_redirect_tqdm(), progress_bars(functools.partial(
                tqdm, file=sys.stderr, leave=False, dynamic_ncols=True)):
            yield
    finally:
        progress_log.setLevel(level)
        if hide_steps:
            progress_log.removeFilter(_no_steps)


def _no_steps(record: logging.LogRecord) -> bool:
    return not getattr(record, "step", False)


def _quiet_dask(level: int) -> None:
    """Keep ``distributed``'s INFO lines (scheduler, nanny and worker start/stop, ~35 per run)
    out of the output: its loggers get their levels from Dask's config when ``distributed`` is
    imported, in this process (the scheduler) and in every worker process, so set the config
    through the environment the workers inherit, and the loggers that already exist."""
    import os

    name = logging.getLevelName(level).lower()
    os.environ["DASK_LOGGING__DISTRIBUTED"] = name
    if "dask" in sys.modules:
        import dask

        dask.config.set({"logging.distributed": name})
    for logger_name in list(logging.root.manager.loggerDict):
        if logger_name == "distributed" or logger_name.startswith("distributed."):
            logging.getLogger(logger_name).setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:  # hand every option to the trainer untouched
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
        return _run_training(argv[1:])
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the subcommand's usage, not the top level's
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr)
    if args.verbose < 2:  # Dask's cluster chatter (worker start/stop) only with -vv
        _quiet_dask(max(level, logging.WARNING))
    try:
        check_args(args)
        with _progress_output(args.quiet, args.verbose):
            return int(args.func(args) or 0)
    except TorchAWFTError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
