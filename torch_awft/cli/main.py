"""Command-line interface ``torch-awft`` — a thin shell over the library.

Library errors (:class:`~torch_awft.errors.TorchAWFTError`) are printed as one line and give a
non-zero exit status; with many meshes, a bad one is reported and the others go on.

This module holds the parser (:func:`build_parser`), the logging and progress set-up and the
entry point :func:`main`; each command group has its module (:mod:`.precompute` with
describe, :mod:`.evaluate`, :mod:`.train`, :mod:`.demo`, :mod:`.match`, :mod:`.segment`,
:mod:`.saliency`), the shared helpers are in :mod:`._common`.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import re
import sys
from collections.abc import Sequence

from torch_awft.cli._common import (
    _add_fmap_args,
    _add_precompute_args,
    _add_repair_arg,
    _add_scheduler_args,
    check_args,
)
from torch_awft.cli.demo import cmd_demo
from torch_awft.cli.evaluate import cmd_evaluate
from torch_awft.cli.precompute import cmd_describe, cmd_precompute
from torch_awft.cli.train import _run_training, cmd_train
from torch_awft.errors import TorchAWFTError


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
    p.add_argument("--cache", help="precompute cache folder (also keeps the descriptors, in "
                                   "CACHE/descriptors, for later runs)")
    p.add_argument("--no-descriptor-cache", action="store_true",
                   help="describe every shape anew, neither reading nor writing CACHE/descriptors")
    p.add_argument("--geodesic", default="heat", choices=["heat", "exact", "dijkstra"],
                   help="geodesic distances of the error curves (default heat)")
    p.add_argument("--geodesic-cache", help="folder of cached geodesic rows (computed once "
                                           "per target shape, 190 MB for a FAUST shape)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes describing the shapes and evaluating the nn pipeline "
                        "(one target shape each; default 1)")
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
    _add_fmap_args(p)
    p.add_argument("--out", required=True, help="report folder")
    _add_repair_arg(p)
    _add_scheduler_args(p)
    p.set_defaults(func=cmd_evaluate)

    from torch_awft.cli.match import add_match_arguments, cmd_match

    p = sub.add_parser("match", help="the vertex map between two meshes (or --pairs FILE): "
                                     ".map.txt, .npy, --png picture")
    add_match_arguments(p)
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("train", help="train a descriptor head, or a deep functional-map "
                                     "network with an fmap config (torch-awft train --help)",
                       add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER,
                   help="the trainer's options (torch-awft train --help)")
    p.set_defaults(func=cmd_train)

    from torch_awft.cli.segment import add_segment_arguments, run_segment

    p = sub.add_parser("segment", help="consensus segmentation of meshes (AWFT or baselines)")
    add_segment_arguments(p)
    p.set_defaults(func=run_segment)

    from torch_awft.cli import saliency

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
    n_global = 0  # -q / -v before the subcommand
    while n_global < len(argv) and re.fullmatch(r"-v+|--verbose|-q|--quiet", argv[n_global]):
        n_global += 1
    if argv[n_global:n_global + 1] == ["train"]:  # hand every option to the trainer untouched
        rest = argv[n_global + 1:]
        quiet = bool({"-q", "--quiet"} & set(argv[:n_global] + rest))
        if quiet and not {"-q", "--quiet"} & set(rest):
            rest.append("--quiet")  # `torch-awft -q train ...`: the trainer's own --quiet
        # the trainers keep their loggers at INFO for OUT/train.log, so quiet is a handler level
        console = logging.StreamHandler(sys.stderr)
        console.setLevel(logging.WARNING if quiet else logging.INFO)
        logging.basicConfig(level=logging.INFO, format="%(message)s", handlers=[console])
        return _run_training(rest)
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the subcommand's usage, not the top level's
        parser.subcommands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
    level = logging.WARNING - 10 * min(args.verbose, 2)
    console = logging.StreamHandler(sys.stderr)
    if args.quiet:  # also for loggers set to INFO on purpose (the trainer's, for train.log)
        console.setLevel(logging.WARNING)
    logging.basicConfig(level=level, format="%(message)s", handlers=[console])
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
