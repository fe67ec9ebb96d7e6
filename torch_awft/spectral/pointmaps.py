"""Point maps ↔ functional maps, by the package's one nearest-neighbour kernel
(:func:`~torch_awft.spectral.neighbours.nearest_rows`, re-exported here).

Layer spectral (numpy / scipy).  The functions here are phrased from the functional map's
point of view (``C`` of shape (k_tgt, k_src) carries functions from the source to the target;
its point map runs target → source); :mod:`torch_awft.spectral.maps` restates them in the
package's one direction convention.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.spectral._arrays import f64
from torch_awft.spectral.neighbours import nearest_rows
from torch_awft.spectral.operators import project

__all__ = ["aligned_rows", "fmap_from_point_map", "nearest_rows", "point_map"]


def point_map(
    c: ArrayLike, evecs_src: ArrayLike, evecs_tgt: ArrayLike, *, adjoint: bool = False,
    method: str = "auto", dtype: type = np.float32,
) -> NDArray[np.int64]:
    """Vertex map ``target -> source`` from a functional map ``C`` (k_tgt, k_src).

    Nearest neighbours between the rows of ``Φ_tgt`` and of ``Φ_src Cᵀ`` (pyFM's default:
    both spectral embeddings aligned by ``C``, exact for an orthogonal ``C``), or with
    ``adjoint=True`` between ``Φ_tgt C`` and ``Φ_src`` (the pull-back ``Φ_tgt C ≈ Π Φ_src``).

    Parameters
    ----------
    c : ndarray of shape (k_tgt, k_src), float
    evecs_src : ndarray of shape (N_src, K_src ≥ k_src), float
    evecs_tgt : ndarray of shape (N_tgt, K_tgt ≥ k_tgt), float
    adjoint : see above
    method, dtype : nearest-neighbour backend and precision (:func:`nearest_rows`)

    Returns
    -------
    ndarray of shape (N_tgt,), int64: for every target vertex its source vertex
    """
    cm = f64(c, "C", 2)
    k2, k1 = cm.shape
    ps = f64(evecs_src, "evecs_src", 2)
    pt = f64(evecs_tgt, "evecs_tgt", 2)
    if ps.shape[1] < k1 or pt.shape[1] < k2:
        raise ValueError(f"C {cm.shape} needs at least ({k2}, {k1}) eigenfunctions, "
                         f"got {pt.shape[1]} (target) and {ps.shape[1]} (source)")
    return nearest_rows(*aligned_rows(cm, ps, pt, adjoint=adjoint), method=method, dtype=dtype)


def aligned_rows(c: NDArray, evecs_src: NDArray, evecs_tgt: NDArray, *,
                 adjoint: bool = False) -> tuple[NDArray, NDArray]:
    """The rows :func:`point_map` matches: (``Φ_tgt``, ``Φ_src Cᵀ``), or with ``adjoint``
    (``Φ_tgt C``, ``Φ_src``); float64 arrays of ``C`` (k_tgt, k_src) and eigenvectors with at
    least that many columns.

    Returns
    -------
    query : ndarray of shape (N_tgt, k_src or k_tgt)
    reference : ndarray of shape (N_src, same)
    """
    k2, k1 = c.shape
    if adjoint:
        return evecs_tgt[:, :k2] @ c, evecs_src[:, :k1]
    return evecs_tgt[:, :k2], evecs_src[:, :k1] @ c.T


def fmap_from_point_map(
    p2p_ts: ArrayLike, evecs_src: ArrayLike, evecs_tgt: ArrayLike, mass_tgt: ArrayLike
) -> NDArray[np.float64]:
    """``C = Φ_tgtᵀ M_tgt Π Φ_src`` (k_tgt, k_src) of a vertex map ``target -> source``.

    Parameters
    ----------
    p2p_ts : ndarray of shape (N_tgt,), int; source vertex of every target vertex
    evecs_src : ndarray of shape (N_src, k_src), float
    evecs_tgt : ndarray of shape (N_tgt, k_tgt), float; M_tgt-orthonormal
    mass_tgt : ndarray of shape (N_tgt,), float

    Returns
    -------
    ndarray of shape (k_tgt, k_src), float64
    """
    p = np.asarray(p2p_ts, dtype=np.int64)
    ps = f64(evecs_src, "evecs_src", 2)
    pt = f64(evecs_tgt, "evecs_tgt", 2)
    if p.shape != (pt.shape[0],):
        raise ValueError(f"p2p_ts must have shape ({pt.shape[0]},), got {p.shape}")
    return project(ps[p], pt, mass_tgt)

