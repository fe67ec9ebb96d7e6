"""``torch-awft train``: one command for both trainers, its options handed on untouched.

The config picks the trainer: a functional-map config (one with a key only
:mod:`torch_awft.training.fmap` knows, such as ``input`` or ``shapes``, or a ``model``
mapping) goes to the deep functional-map trainer, every other one to the descriptor-head
trainer :mod:`torch_awft.training.triplet`.  So ``torch-awft train --config train_synthetic``
and ``torch-awft train --config train_fmap_synthetic`` both work, in a checkout or after
``pip install .``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: The functional-map trainer's own options: one of them given means that trainer.
_FMAP_ONLY_OPTIONS = ("--export", "--to", "--input", "--max-minutes", "--loss", "--device",
                      "--command")


def _option_value(argv: Sequence[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` in ``argv`` (the last one), else None."""
    value = None
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(name + "="):
            value = arg[len(name) + 1:]
    return value


def _is_fmap_config(cfg: Any) -> bool:
    """Whether a config mapping belongs to the functional-map trainer: it has a top-level key
    that only that trainer's defaults have, or a ``model`` mapping (the head trainer's
    ``model`` is a name)."""
    from torch_awft.training import fmap, triplet_config

    if not isinstance(cfg, dict):
        return False
    fmap_only = set(fmap.DEFAULTS) - set(triplet_config.DEFAULTS)
    return bool(fmap_only & set(cfg)) or isinstance(cfg.get("model"), dict)


def trainer_for(argv: Sequence[str]) -> str:
    """``"fmap"`` or ``"triplet"``: the trainer that ``torch-awft train ARGV`` runs.

    Decided by ``--config`` (a file or a shipped config name), else, for ``--resume --out
    OUT``, by ``OUT/config.yaml`` (both trainers write it), else by an option only the
    functional-map trainer has (``--export``, ``--input``, ...).  An unreadable config goes to
    the head trainer, whose error names the file.
    """
    from torch_awft.errors import ConfigError
    from torch_awft.geometry.config import read_yaml_mapping

    if any(arg.split("=", 1)[0] in _FMAP_ONLY_OPTIONS for arg in argv):
        return "fmap"
    config = _option_value(argv, "--config")
    if config is None:
        out = _option_value(argv, "--out")
        if out is None or not (Path(out).expanduser() / "config.yaml").is_file():
            return "triplet"
        config = str(Path(out).expanduser() / "config.yaml")
    try:
        cfg = read_yaml_mapping(config)
    except ConfigError:
        return "triplet"
    return "fmap" if _is_fmap_config(cfg) else "triplet"


def _run_training(argv: list[str], prog: str = "torch-awft train") -> int:
    argv = list(argv)
    if argv[:1] == ["--"]:  # `torch-awft train -- --config ...` passes the separator along
        argv = argv[1:]
    if not sys.stderr.isatty() and "--no-progress" not in argv:
        argv.append("--no-progress")  # bars only on a terminal, as every other command
    if trainer_for(argv) == "fmap":
        from torch_awft.cli.train_fmap import main as train_main
    else:
        from torch_awft.cli.train_triplet import main as train_main
        if "-h" in argv or "--help" in argv:
            from torch_awft.cli.train_triplet import build_parser

            build_parser(prog).print_help()
            print("\nA deep functional-map config (e.g. --config train_fmap_synthetic) runs the "
                  "functional-map trainer instead: torch-awft train --config "
                  "train_fmap_synthetic --help lists its options.")
            return 0
    return int(train_main(argv, prog=prog) or 0)


def cmd_train(args: argparse.Namespace) -> int:
    return _run_training(args.rest)
