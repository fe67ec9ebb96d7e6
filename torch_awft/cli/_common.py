"""Helpers shared by the ``torch-awft`` commands: common arguments, the mesh list, the scheduler,
the progress of a loop over meshes, and the validation of the numeric options.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from torch_awft.errors import TorchAWFTError


def _add_precompute_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML precompute config (e.g. configs/paper_matching.yaml)")
    p.add_argument("--cache", help="cache folder (content-addressed .npz files)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes per shape with --scheduler none (default 1)")
    p.add_argument("--k", type=int, help="eigenpairs per operator (overrides the config)")
    p.add_argument("--frames", choices=["aligned", "reference"], help="frame mode override")
    p.add_argument("--eigen-method", choices=["auto", "eigsh", "dense", "fast", "fast-v1"],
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


def _add_fmap_args(p: argparse.ArgumentParser) -> None:
    """The functional-map options of ``match`` and ``evaluate`` (:class:`FmapSettings`)."""
    p.add_argument("--fmap-k", type=int, default=30, help="functional map size (default 30)")
    p.add_argument("--zoomout-to", type=int, default=100, help="ZoomOut target size")
    p.add_argument("--zoomout-step", type=int, default=5, help="ZoomOut step")
    p.add_argument("--zoomout-samples", type=int, default=None, metavar="S",
                   help="ZoomOut iterates on S random vertices of each source mesh that has "
                        "more, the final map covers all (default: every vertex; for meshes of "
                        "1e5 vertices, e.g. 10000)")
    p.add_argument("--zoomout-start", type=int, default=None, metavar="K0",
                   help="learned-fmap / learned:NAME: ZoomOut starts from the K0-square map "
                        "fitted to the network's point map (default: the network's k, 30)")
    p.add_argument("--zoomout-feature-weight", type=float, default=0.0, metavar="ALPHA",
                   help="learned-fmap / learned:NAME: weight of the network's features in "
                        "ZoomOut's point-map steps (default 0: spectral alignment only; "
                        "0.75 chosen on the FAUST_r validation shapes)")


def _fmap_settings(args: argparse.Namespace):
    """:class:`FmapSettings` from the options of :func:`_add_fmap_args`."""
    from torch_awft.spectral.fmaps import FmapSettings

    return FmapSettings(k=args.fmap_k, zoomout_to=args.zoomout_to,
                        zoomout_step=args.zoomout_step, zoomout_samples=args.zoomout_samples,
                        zoomout_start=args.zoomout_start,
                        zoomout_feature_weight=args.zoomout_feature_weight)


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


def cli_constraints() -> dict[str, list]:
    """Constraints of the numeric options, by flag: the library's own, so that the CLI, the
    API and the YAML accept and reject the same values (argparse only converts the type)."""
    from torch_awft._validation import Interval
    from torch_awft.apps.saliency._options import DETECT_CONSTRAINTS, PIPELINE_CONSTRAINTS
    from torch_awft.apps.segmentation._options import (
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
        "--zoomout-step": FMAP["zoomout_step"], "--zoomout-samples": FMAP["zoomout_samples"],
        "--zoomout-start": FMAP["zoomout_start"],
        "--zoomout-feature-weight": FMAP["zoomout_feature_weight"],
        "--segments": positive,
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


def _add_trainer_args(p: argparse.ArgumentParser) -> None:
    """The options both ``train`` commands read the same way (epochs, seed, threads, stop,
    progress, quiet); each command adds its own config, data and model options."""
    p.add_argument("--epochs", type=int, help="total epochs (overrides train.epochs)")
    p.add_argument("--seed", type=int, help="training seed (overrides 'seed')")
    p.add_argument("--threads", type=int, help="torch threads (overrides 'threads')")
    p.add_argument("--stop-after", type=int, metavar="N",
                   help="stop after epoch N (as if interrupted; continue with --resume)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings")


def _run_trainer(args: argparse.Namespace, train, **kwargs):
    """The shared shell of the two ``train`` commands: check ``--config`` / ``--resume`` /
    ``--out``, call ``train(args.config, out=args.out, resume=args.resume, **kwargs)`` and turn
    a torch_awft error into one line on stderr.

    Returns
    -------
    (result, status) : the training result and 0, or None and the exit status (2: usage or
    configuration, 1: any other torch_awft error, as every ``torch-awft`` command)
    """
    if args.config is None and not args.resume:
        print("error: --config is required (or --resume with --out)", file=sys.stderr)
        return None, 2
    if args.config is None and args.out is None:
        print("error: --resume without --config needs --out", file=sys.stderr)
        return None, 2
    return _one_line_errors(lambda: train(args.config, out=args.out, resume=args.resume,
                                          **kwargs))


def _one_line_errors(call):
    """``(call(), 0)``, or ``(None, status)`` with a torch_awft error (or a missing file) as one
    line on stderr; status 2 for usage or configuration errors, else 1."""
    from torch_awft.errors import ConfigError

    try:
        return call(), 0
    except (TorchAWFTError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None, 2 if isinstance(exc, ConfigError) else 1
