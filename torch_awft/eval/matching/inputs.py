"""Descriptor normalisation and the checks of query / ground-truth indices (protocols §3.2, §3.4).

Layer eval (numpy).  Every metric of :mod:`torch_awft.eval.matching` takes its descriptors
through :func:`normalize_descriptors` (per-column L2 by default, the same rule for every method)
and its index arrays through the checks here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Options, validate
from torch_awft.eval.geodesics._inputs import _indices

__all__ = ["NORMALIZATIONS", "normalize_descriptors", "random_queries"]

#: Descriptor normalisations (§3.2 / §3.4): per-column L2 norm (default), z-score, none.
NORMALIZATIONS = ("column_l2", "zscore", "none")

_BLOCK_ELEMENTS = 1 << 21  # float64 elements per distance block (16 MB)


def normalize_descriptors(desc: ArrayLike, mode: str = "column_l2") -> NDArray[np.float64]:
    """Normalise descriptor columns before distances are taken (protocols §3.2, §3.4).

    Parameters
    ----------
    desc : ndarray of shape (n, c), float
        One descriptor row per vertex of one shape.
    mode : {"column_l2", "zscore", "none"}
        ``"column_l2"`` (default, as the AWFT code does): each column divided by its Euclidean
        norm over the n vertices. ``"zscore"``: each column centred and divided by its standard
        deviation. ``"none"``: unchanged. Constant (zero-norm / zero-variance) columns are left
        unscaled.

    Returns
    -------
    ndarray of shape (n, c), float64 (a new array)
    """
    validate({"normalize": mode}, {"normalize": [Options(NORMALIZATIONS)]},
             "normalize_descriptors")
    d = np.array(desc, dtype=np.float64)  # copy
    if d.ndim == 1:
        d = d[:, None]
    if d.ndim != 2:
        raise ValueError(f"descriptors must be an ndarray of shape (n, c), got {d.shape}")
    bad = ~np.isfinite(d)
    if bad.any():
        r = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(f"descriptors hold {int(bad.sum())} non-finite values (first in row {r})")
    if mode == "column_l2":
        s = np.linalg.norm(d, axis=0)
        d /= np.where(s > 0, s, 1.0)
    elif mode == "zscore":
        d -= d.mean(axis=0)
        s = d.std(axis=0)
        d /= np.where(s > 0, s, 1.0)
    return d


def _pair(desc_x: ArrayLike, desc_y: ArrayLike, normalize: str) -> tuple[NDArray, NDArray]:
    x = normalize_descriptors(desc_x, normalize)
    y = normalize_descriptors(desc_y, normalize)
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"desc_x has {x.shape[1]} channels but desc_y has {y.shape[1]}; they must match"
        )
    return x, y


def _idx(a: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    """``(q,) int64`` vertex ids in [0, n): the geodesics' index check plus the 1-D shape."""
    v = np.asarray(a)
    if v.ndim != 1:
        raise ValueError(f"{name} must be an ndarray of shape (q,), got {v.shape}")
    return _indices(v, n, name)


def _queries(
    n: int, m: int, gt: ArrayLike, queries: ArrayLike | None, gt_sym: ArrayLike | None
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64] | None]:
    q = np.arange(n, dtype=np.int64) if queries is None else _idx(queries, n, "queries")
    g = _idx(gt, m, "gt")
    if len(g) != len(q):
        what = "N (all vertices of X)" if queries is None else "len(queries)"
        raise ValueError(f"gt has {len(g)} entries, expected one per query: {what} = {len(q)}")
    if len(q) == 0:
        raise ValueError("no queries")
    s = None
    if gt_sym is not None:
        s = _idx(gt_sym, m, "gt_sym")
        if len(s) != len(q):
            raise ValueError(f"gt_sym has {len(s)} entries, expected {len(q)} (one per query)")
    return q, g, s


def _block_rows(m: int, chunk_size: int | None, elements: int = _BLOCK_ELEMENTS) -> int:
    if chunk_size is not None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        return int(chunk_size)
    return max(1, elements // max(m, 1))


def random_queries(
    n: int, size: int = 1000, seed: int | np.random.Generator = 0
) -> NDArray[np.int64]:
    """A seeded random subset of ``min(size, n)`` vertex ids (sorted), the §3.2 query set for
    large meshes.

    Returns
    -------
    ndarray of shape (min(size, n),), int64
    """
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=min(size, n), replace=False)).astype(np.int64)
