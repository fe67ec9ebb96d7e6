"""The one nearest-neighbour kernel of the package: blocked squared Euclidean distances and
the search built on them (:func:`nearest_rows`).

Layer spectral (numpy / scipy), the lowest layer that searches nearest neighbours: the point
maps of functional maps here, the descriptor matching of :mod:`torch_awft.eval.matching`, the
k-means of :mod:`torch_awft.apps.segmentation` and the colour transfer of
:mod:`torch_awft.apps.match` all call it.

Distances are ``‖x‖² + ‖y‖² − 2 x·y`` from one matrix product per block of query rows
(no (q, n) array beyond one block): exact nearest neighbours in the 20–500 dimensions of
spectral embeddings and descriptors, where a k-d tree visits most of its leaves; the scipy
k-d tree serves low dimensions (``method="kdtree"``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from torch_awft.spectral._arrays import f64

__all__ = ["k_smallest", "nearest_rows", "paired_squared_distances", "squared_distances"]

# Rows of the query block in the brute-force search (about 10 MB of float32 distances per
# block against 5k reference rows; larger blocks were slower, out of cache).
_NN_BLOCK = 512


def squared_distances(
    x: NDArray, y: NDArray, y_sq: NDArray, *, x_sq: NDArray | None = None,
    row_constant: bool = True,
) -> NDArray:
    """Squared Euclidean distances of one block, ``‖x_i‖² + ‖y_j‖² − 2 x_i·y_j``.

    Parameters
    ----------
    x : ndarray of shape (b, d), float32 or float64
    y : ndarray of shape (m, d), same dtype
    y_sq : ndarray of shape (m,), ``‖y_j‖²`` (computed once for all blocks)
    x_sq : ndarray of shape (b,), optional; ``‖x_i‖²`` where the caller has it already
    row_constant : bool
        True (default): the distances themselves, clamped at 0 (rounding can make a distance
        of near-identical rows slightly negative). False: ``‖x_i‖²`` is left out and nothing
        is clamped; it orders nothing within a row, so an argmin needs no more.

    Returns
    -------
    ndarray of shape (b, m), the dtype of ``x`` and ``y``
    """
    d = x @ y.T
    d *= -2.0
    if row_constant:
        if x_sq is None:
            x_sq = np.einsum("ij,ij->i", x, x)
        d += x_sq[:, None] + y_sq[None, :]
        np.maximum(d, 0.0, out=d)
    else:
        d += y_sq[None, :]
    return d


def paired_squared_distances(
    x: NDArray, y: NDArray, x_sq: NDArray, y_sq: NDArray, i: NDArray[np.int64],
    j: NDArray[np.int64],
) -> NDArray[np.float64]:
    """Squared distances of the queries ``x[i]`` to their own targets ``y[j]``, by the formula
    of :func:`squared_distances` (clamped at 0).

    Every entry goes through the same einsum reduction whatever its position, so one
    (query, target) pair gets the same bits wherever it occurs (as the positive of one query
    and a sampled negative of another). Sub-blocks of about 3200 pairs keep the gathered
    targets in cache.

    Parameters
    ----------
    x : ndarray of shape (n, d), float64; y : ndarray of shape (m, d), float64
    x_sq, y_sq : ndarray of shape (n,) and (m,), the squared row norms
    i : ndarray of shape (b,), int; query rows
    j : ndarray of shape (b, k), int; the targets of each query

    Returns
    -------
    ndarray of shape (b, k), float64
    """
    out = np.empty(j.shape, dtype=np.float64)
    step = max(1, 3200 // max(j.shape[1], 1))
    for lo in range(0, len(i), step):
        qs, js = i[lo : lo + step], j[lo : lo + step]
        g = np.einsum("ikc,ic->ik", y[js], x[qs])
        out[lo : lo + step] = (x_sq[qs, None] + y_sq[js]) - 2.0 * g
    return np.maximum(out, 0.0, out=out)


def k_smallest(d: NDArray, k: int) -> NDArray[np.int64]:
    """Columns of the ``k`` smallest entries of each row, sorted by value, ties by column.

    Parameters
    ----------
    d : ndarray of shape (b, m), float; k : int in [1, m]

    Returns
    -------
    ndarray of shape (b, k), int64
    """
    if k == 1:
        return np.argmin(d, axis=1)[:, None]  # first minimum = lowest index
    # exactly the k smallest, ties at the k-th value resolved by index
    kth = np.partition(d, k - 1, axis=1)[:, k - 1 : k]
    need = k - np.count_nonzero(d < kth, axis=1, keepdims=True)
    eq = d == kth
    sel = (d < kth) | (eq & (np.cumsum(eq, axis=1) <= need))
    j = np.nonzero(sel)[1].reshape(len(d), k)
    rows = np.arange(len(d))[:, None]
    order = np.lexsort((j, d[rows, j]), axis=1)
    return np.take_along_axis(j, order, axis=1)


def nearest_rows(
    query: ArrayLike,
    reference: ArrayLike,
    *,
    k: int = 1,
    method: str = "auto",
    dtype: type = np.float32,
    return_distance: bool = False,
    row_constant: bool | None = None,
    block_rows: int | None = None,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray]:
    """Index of the nearest ``reference`` row (Euclidean) for every ``query`` row.

    Parameters
    ----------
    query : ndarray of shape (q, d), float
    reference : ndarray of shape (n, d), float, or a ``scipy.spatial.cKDTree`` built on one
        (queried as it is: one tree for many calls, as an iterative fit does)
    k : int in [1, n]
        Neighbours per query row (1 by default).
    method : "kdtree" (scipy cKDTree), "brute" (blocked :func:`squared_distances`) or "auto"
        (the tree up to d = 8, where it is faster; brute force beyond, where a k-d tree
        visits most of its leaves)
    dtype : working precision of the brute-force distances (float32 by default: 3–5× faster
        than float64 on 5k × 5k points; only near-ties can resolve differently)
    return_distance : also return the Euclidean distances
    row_constant : brute force: whether the distances include ``‖x‖²`` (see
        :func:`squared_distances`); default: only with ``return_distance``
    block_rows : brute force: query rows per distance block (default 512)

    Returns
    -------
    ndarray of shape (q,) int64 for ``k=1``, else (q, k) sorted by distance (brute force:
    ties by index); with ``return_distance`` also the distances of the same shape (float64
    from the tree, ``dtype`` from brute force).
    """
    x = f64(query, "query", 2)
    tree = reference if isinstance(reference, cKDTree) else None
    y = tree.data if tree is not None else f64(reference, "reference", 2)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"query {x.shape} and reference {y.shape} differ in dimension")
    if not 1 <= k <= len(y):
        raise ValueError(f"k must lie in [1, {len(y)}], got {k}")
    if method == "auto":
        method = "kdtree" if x.shape[1] <= 8 or tree is not None else "brute"
    if method == "kdtree":
        dist, idx = (cKDTree(y) if tree is None else tree).query(x, k=k)
        idx = idx.astype(np.int64)
        return (idx, dist) if return_distance else idx
    if tree is not None:
        raise ValueError(f"a k-d tree reference is searched with method='kdtree', not {method!r}")
    if method != "brute":
        raise ValueError(f"method must be auto, kdtree or brute, got {method!r}")
    full = return_distance if row_constant is None else row_constant
    if return_distance and not full:
        raise ValueError("return_distance needs the distances with their row constant")
    b = _NN_BLOCK if block_rows is None else int(block_rows)
    if b < 1:
        raise ValueError(f"block_rows must be >= 1, got {b}")
    x, y = x.astype(dtype, copy=False), y.astype(dtype, copy=False)
    y_sq = np.einsum("ij,ij->i", y, y)
    idx = np.empty((len(x), k), dtype=np.int64)
    dist = np.empty((len(x), k), dtype=y.dtype) if return_distance else None
    for lo in range(0, len(x), b):
        d = squared_distances(x[lo : lo + b], y, y_sq, row_constant=full)
        j = k_smallest(d, k)
        idx[lo : lo + b] = j
        if dist is not None:
            dist[lo : lo + b] = np.sqrt(d[np.arange(len(d))[:, None], j])
    if k == 1:
        idx = idx[:, 0]
        dist = None if dist is None else dist[:, 0]
    return (idx, dist) if return_distance else idx
