"""``torch-awft train`` for the deep functional-map task: the argparse body over
:func:`torch_awft.training.fmap.train` and :func:`~torch_awft.training.fmap.export_model`
(also ``python training/train_fmap.py``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torch_awft.cli._common import _add_trainer_args, _one_line_errors, _run_trainer
from torch_awft.training.common import console_logging
from torch_awft.training.fmap import export_model, log, train
from torch_awft.training.fmap_config import _LOSSES

__all__ = ["build_parser", "main"]


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    from torch_awft.nn.fmap_net import INPUTS

    p = argparse.ArgumentParser(prog=prog, description="Train a deep functional-map network "
                                "(DiffusionNet features) on AWFT or other inputs.")
    p.add_argument("--config", help="training YAML (e.g. configs/train_fmap.yaml)")
    p.add_argument("--data-root", help="folder holding FAUST_r/ (default $AWFT_DATA_ROOT)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="bases cache folder (overrides 'cache')")
    p.add_argument("--input", choices=sorted(INPUTS), help="overrides 'input'")
    p.add_argument("--max-minutes", type=float, help="overrides train.max_minutes")
    p.add_argument("--loss", choices=_LOSSES, help="overrides train.loss")
    p.add_argument("--device", help="torch device (overrides 'device')")
    p.add_argument("--augment-remeshed", metavar="FOLDER",
                   help="remeshed copies of the shapes (overrides train.augment_remeshed)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--export", metavar="CKPT", help="write the shipped form of CKPT to --to")
    p.add_argument("--to", metavar="PATH", help="destination of --export")
    p.add_argument("--command", action="append", metavar="CMD",
                   help="--export: a command that produced the checkpoint (repeatable)")
    _add_trainer_args(p)
    return p


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(prog).parse_args(argv)
    console_logging(log, args.quiet)
    if args.export:
        if not args.to:
            print("error: --export needs --to PATH", file=sys.stderr)
            return 2
        written, status = _one_line_errors(
            lambda: export_model(args.export, args.to, commands=args.command or ()))
        if written is not None:
            print(written)
        return status
    overrides = {"data_root": args.data_root, "train.epochs": args.epochs,
                 "train.loss": args.loss, "train.max_minutes": args.max_minutes,
                 "input": args.input, "device": args.device,
                 "train.augment_remeshed": args.augment_remeshed,
                 "seed": args.seed, "cache": args.cache, "threads": args.threads}
    command = " ".join([prog or "python training/train_fmap.py", *argv])
    res, status = _run_trainer(args, train, overrides=overrides,
                               progress=not args.no_progress, stop_after=args.stop_after,
                               command=command)
    if res is None:
        return status
    if not args.quiet:
        print(f"best val err {(res.best or {}).get('val_err', float('nan')):.4f} "
              f"(epoch {(res.best or {}).get('epoch')}); {res.seconds:.1f} s; "
              f"checkpoints in {res.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
