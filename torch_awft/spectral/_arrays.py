"""The array check shared by the spectral modules (layer spectral, numpy only)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def f64(a: ArrayLike, name: str, ndim: int) -> NDArray[np.float64]:
    """``a`` as a float64 array of ``ndim`` dimensions; ValueError naming ``name`` otherwise."""
    x = np.asarray(a, dtype=np.float64)
    if x.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {x.shape}")
    return x

