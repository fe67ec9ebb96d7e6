"""Train a descriptor head: a thin wrapper over :mod:`torch_awft.training.triplet`.

    python training/train.py --config configs/train_synthetic.yaml --out out/train_syn

is the same as ``torch-awft train --config ... --out ...``.
"""

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script from a checkout: prefer the checkout's package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft.cli.train_triplet import main  # noqa: E402
from torch_awft.training.triplet import *  # noqa: E402,F401,F403

if __name__ == "__main__":
    sys.exit(main())
