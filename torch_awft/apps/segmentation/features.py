"""Per-vertex descriptor columns scaled for k-means (protocols §1.1)."""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import (
    register,
    validate,
)
from torch_awft.apps.segmentation._options import FEATURE_CONSTRAINTS

__all__ = ["prepare_features"]

log = logging.getLogger(__name__)


def prepare_features(
    desc: ArrayLike,
    *,
    scaling: str = "l2",
    max_columns: int | None = None,
    drop_constant: bool = True,
    source: str = "<array>",
) -> NDArray[np.float64]:
    """Scale the columns of a raw per-vertex descriptor for k-means (protocols §1.1).

    Parameters
    ----------
    desc : (N, C) array_like of float
        Raw descriptor, one row per vertex (e.g. from ``compute_descriptor``).
    scaling : ``"l2"`` (default), ``"zscore"`` or ``"none"``
        ``"l2"`` divides each column by its Euclidean norm over the vertices (the per-column
        normalisation of the authors' code); ``"zscore"`` subtracts the column mean and divides
        by the standard deviation; ``"none"`` leaves the values.
    max_columns : int, optional
        Keep only the first ``max_columns`` columns before scaling (e.g. the GPS dimension
        ``d``, whose columns are ordered by eigenvalue).
    drop_constant : bool
        Drop columns that carry no information: all-zero columns for ``"l2"``/``"none"``,
        constant columns for ``"zscore"``. Logged at INFO.
    source : str
        Name used in error messages.

    Returns
    -------
    (N, D) float64, a new array, ``D ≤ C``.

    Raises
    ------
    ValueError
        Not a 2-D array, non-finite values, or no informative column left.
    """
    validate({"scaling": scaling, "max_columns": max_columns, "drop_constant": drop_constant},
             FEATURE_CONSTRAINTS, "prepare_features")
    x = np.array(desc, dtype=np.float64, copy=True)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"{source}: features must be a non-empty (N, C) array, got {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(
            f"{source}: {int(bad.sum())} non-finite feature values (first: vertex {r}, column {c})"
        )
    if max_columns is not None:
        if max_columns > x.shape[1]:
            log.warning("%s: max_columns=%d but only %d columns", source, max_columns, x.shape[1])
        x = x[:, :max_columns]
    if scaling == "zscore":
        x -= x.mean(axis=0)
        scale = x.std(axis=0)
    elif scaling == "l2":
        scale = np.linalg.norm(x, axis=0)
    else:
        scale = np.abs(x).max(axis=0)  # only to find empty columns
    keep = scale > 0
    if not drop_constant:
        keep[:] = True
    if not keep.any():
        raise ValueError(f"{source}: every feature column is constant")
    if (~keep).any():
        log.info("%s: dropped %d constant feature columns of %d", source, int((~keep).sum()),
                 keep.size)
    x = x[:, keep]
    if scaling != "none":
        s = scale[keep]
        x /= np.where(s > 0, s, 1.0)
    return x


register("prepare_features", FEATURE_CONSTRAINTS,
         lambda name, value: prepare_features(np.ones((3, 2)), **{name: value}))
