"""Reading torch checkpoints safely, every failure one line (layer nn).

``torch.load(..., weights_only=True)``: plain tensors and containers only, so a crafted file
cannot run code; a missing, truncated or foreign file is a
:class:`~torch_awft.errors.ConfigError` naming the file and the cause, not a traceback.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import torch

from torch_awft.errors import ConfigError

__all__ = ["load_weights"]


def load_weights(path: str | os.PathLike, what: str = "checkpoint") -> Any:
    """The object stored in ``path`` (``weights_only=True``, on the CPU)."""
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except OSError as exc:
        cause = exc.strerror or type(exc).__name__
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        cause = ("not a weights-only torch checkpoint" if "Weights only load failed" in first
                 else first)
    raise ConfigError(f"{path}: cannot read {what} ({cause})")
