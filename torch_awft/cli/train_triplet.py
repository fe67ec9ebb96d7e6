"""``torch-awft train`` for the descriptor-head task: the argparse body over
:func:`torch_awft.training.triplet.train` (also ``python training/train.py``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torch_awft.cli._common import _add_trainer_args, _run_trainer
from torch_awft.training.common import console_logging
from torch_awft.training.triplet import dist_from_env, log, train
from torch_awft.training.triplet_config import _MODELS

__all__ = ["build_parser", "main"]


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog,
        description="Train a descriptor head on AWFT channels with triplet losses (CPU).",
    )
    p.add_argument("--config", help="training YAML (e.g. configs/train_synthetic.yaml); "
                                    "optional with --resume (the checkpoint's is used)")
    p.add_argument("--data-root", help="folder holding MPI-FAUST/ or FAUST_r/ "
                                       "(default $AWFT_DATA_ROOT)")
    p.add_argument("--out", help="output folder (default: the config's 'out', else "
                                 "out/train/<config name>)")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.pt (starts afresh if there is none)")
    p.add_argument("--cache", help="bases cache folder (overrides 'cache'; 'none' disables)")
    p.add_argument("--model", choices=_MODELS, help="overrides 'model'")
    _add_trainer_args(p)
    return p


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `torch-awft train -- --config ...` passes the separator along
        argv = argv[1:]
    args = build_parser(prog).parse_args(argv)
    console_logging(log, args.quiet)
    overrides = {"data_root": args.data_root, "train.epochs": args.epochs, "seed": args.seed,
                 "cache": args.cache, "model": args.model, "threads": args.threads}
    res, status = _run_trainer(args, train, overrides=overrides,
                               progress=not args.no_progress, stop_after=args.stop_after)
    if res is None:
        return status
    if not args.quiet and dist_from_env().is_main:
        b = res.best or {}
        print(f"val CMC@1: untrained {res.baseline.get('cmc1', float('nan')):.4f} -> "
              f"trained {b.get('val_cmc1', float('nan')):.4f} (epoch {b.get('epoch')}); "
              f"{res.seconds:.1f} s; checkpoints in {res.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
