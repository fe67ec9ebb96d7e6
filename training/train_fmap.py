"""Train the deep functional-map network; see :mod:`torch_awft.training.fmap`.

    python training/train_fmap.py --config configs/train_fmap.yaml --data-root DATA \\
        --cache /work/cache --out OUT [--input wks] [--resume]
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft.cli.train_fmap import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(prog="train_fmap.py"))
