"""``torch-awft train``: the descriptor-head trainer, its options handed on untouched.

The trainer is :mod:`torch_awft.training.triplet`.
"""

from __future__ import annotations

import argparse


def _run_training(argv: list[str], prog: str = "torch-awft train") -> int:
    from torch_awft.training.triplet import main as train_main

    return int(train_main(argv, prog=prog) or 0)


def cmd_train(args: argparse.Namespace) -> int:
    return _run_training(args.rest)
