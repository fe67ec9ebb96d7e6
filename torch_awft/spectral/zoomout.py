"""ZoomOut (Melzi et al. 2019): spectral upsampling of a functional map, and its objective.

Layer spectral (numpy / scipy).  :func:`zoomout` alternates point map ↔ functional map
(:mod:`torch_awft.spectral.pointmaps`) while growing ``k``; :func:`zoomout_energy` is the
paper's objective Σ_k (1/k) ‖C_kᵀ C_k − I_k‖², evaluated on the point map for every size ``k``
of a schedule.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import is_large, phase, steps
from torch_awft.spectral._arrays import f64
from torch_awft.spectral.pointmaps import (
    aligned_rows,
    fmap_from_point_map,
    nearest_rows,
)

__all__ = ["sample_vertices", "zoomout", "zoomout_energy"]


def sample_vertices(n_vertices: int, n_samples: int | None,
                    seed: int = 0) -> NDArray[np.int64] | None:
    """``n_samples`` distinct vertex indices, uniformly at random (seeded), ascending; None
    when ``n_samples`` is None or not smaller than ``n_vertices`` (use every vertex).

    The samples :func:`zoomout` iterates on for a large target (its ``samples``).
    """
    if n_samples is None or n_samples >= n_vertices:
        return None
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_vertices, size=int(n_samples), replace=False))


def zoomout(
    c: ArrayLike,
    evecs_src: ArrayLike,
    evecs_tgt: ArrayLike,
    mass_tgt: ArrayLike,
    *,
    k_final: int,
    step: int = 1,
    adjoint: bool = False,
    dtype: type = np.float32,
    return_history: bool = False,
    samples: ArrayLike | None = None,
    features_src: ArrayLike | None = None,
    features_tgt: ArrayLike | None = None,
    feature_weight: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.int64]] | tuple[
    NDArray[np.float64], NDArray[np.int64], list[NDArray[np.int64]]
]:
    """ZoomOut (Melzi et al. 2019): from ``C`` (k0, k0) up to (k_final, k_final) by ``step``.

    Each iteration converts the current ``C`` to a point map
    (:func:`~torch_awft.spectral.pointmaps.point_map`) and that map back to a functional map
    ``step`` larger (:func:`fmap_from_point_map`); the returned point map is the one of the
    final ``C`` (as pyFM's ``zoomout_refine(..., return_p2p=True)``).

    With ``samples`` (target vertex indices, e.g. :func:`sample_vertices`) the iterations
    compute the point map of those target vertices only and fit each ``C`` to it by
    mass-weighted least squares, ``argmin Σ_{y∈S} m_y ‖Φ_tgt[y] C − Φ_src[T(y)]‖²`` (with every
    vertex as samples this is the usual ``C = Φ_tgtᵀ M Π Φ_src``); the returned point map is
    still computed for every target vertex, from the final ``C``. Each iteration then costs
    O(S · N_src · k) instead of O(N_tgt · N_src · k): what makes ZoomOut usable on meshes of
    10⁵ vertices (``S`` must be well above ``k_final``).

    With ``feature_weight`` α > 0 every point-map step also matches per-vertex features (a
    learned network's, say): the nearest neighbours are taken on the rows
    ``[s Φ_tgt, α F_tgt]`` and ``[s Φ_src Cᵀ, α F_src]``, where ``s = √(area_tgt / k)`` scales
    the spectral rows to a mean squared norm of 1 whatever the size ``k`` (pass unit-norm
    feature rows so that α weighs like against like). Spectral alignment alone cannot tell
    apart points that the first ``k`` eigenfunctions do not resolve; the features can.

    Parameters
    ----------
    c : ndarray of shape (k0_tgt, k0_src), float; the initial map ``source -> target``
    evecs_src : ndarray of shape (N_src, K ≥ k_final), float
    evecs_tgt : ndarray of shape (N_tgt, K ≥ k_final), float
    mass_tgt : ndarray of shape (N_tgt,), float
    k_final : final size (``k_final − k0`` a multiple of ``step``)
    step : size increase per iteration
    adjoint, dtype : point-map variant and nearest-neighbour precision
        (:func:`~torch_awft.spectral.pointmaps.point_map`)
    return_history : also return the point map of every iteration (the initial map first;
        with ``samples``, the maps of the sampled vertices except the last)
    samples : ndarray of shape (S,), int, optional; target vertices the iterations use
    features_src : ndarray of shape (N_src, D), float, optional (with ``feature_weight``)
    features_tgt : ndarray of shape (N_tgt, D), float, optional (with ``feature_weight``)
    feature_weight : α ≥ 0, the weight of the features in each point-map step (0: ZoomOut)

    Returns
    -------
    C : ndarray of shape (k_final, k_final), float64
    p2p_ts : ndarray of shape (N_tgt,), int64
    history : list of ndarrays of shape (N_tgt,), int64 (only with ``return_history``)
    """
    cm = f64(c, "C", 2)
    ps = f64(evecs_src, "evecs_src", 2)
    pt = f64(evecs_tgt, "evecs_tgt", 2)
    k2, k1 = cm.shape
    if step < 1 or (k_final - k1) % step or (k_final - k2) % step or k_final < max(k1, k2):
        raise ValueError(f"cannot grow C {cm.shape} to {k_final} in steps of {step}")
    if min(ps.shape[1], pt.shape[1]) < k_final:
        raise ValueError(f"k_final={k_final} exceeds the eigenfunctions given "
                         f"({ps.shape[1]} source, {pt.shape[1]} target)")
    mass = f64(mass_tgt, "mass_tgt", 1)
    if samples is None:
        pts, weights = pt, None
    else:
        idx = np.asarray(samples, dtype=np.int64).reshape(-1)
        if idx.size < k_final or idx.min() < 0 or idx.max() >= pt.shape[0]:
            raise ValueError(f"samples must be at least k_final = {k_final} target vertices "
                             f"in [0, {pt.shape[0]}), got {idx.size}")
        pts, weights = pt[idx], mass[idx]
    fs, ft = _weighted_features(features_src, features_tgt, feature_weight, ps.shape[0],
                                pt.shape[0])
    ft_iter = ft if ft is None or samples is None else ft[idx]  # the rows the iterations use
    match = _point_map_step(ps, fs, float(np.sum(mass)), adjoint=adjoint, dtype=dtype)
    history = []
    n_iter = (k_final - k1) // step
    large = is_large(max(ps.shape[0], pt.shape[0]))  # minutes on 1e5 vertices: say each step
    iterations = (steps(range(n_iter), desc=f"ZoomOut {k1} -> {k_final}", unit="iteration")
                  if large else range(n_iter))
    for _ in iterations:
        p2p = match(cm, pts, ft_iter)
        history.append(p2p)
        k1, k2 = k1 + step, k2 + step
        if weights is None:
            cm = fmap_from_point_map(p2p, ps[:, :k1], pt[:, :k2], mass)
        else:
            cm = _weighted_fit(pts[:, :k2], ps[p2p, :k1], weights)
    if large:
        phase("ZoomOut: the point map of all %d target vertices among %d", pt.shape[0],
              ps.shape[0])
    p2p = match(cm, pt, ft)
    history.append(p2p)
    if return_history:
        return cm, p2p, history
    return cm, p2p


def _weighted_features(feat_src: ArrayLike | None, feat_tgt: ArrayLike | None, weight: float,
                       n_src: int, n_tgt: int) -> tuple[NDArray | None, NDArray | None]:
    """``(α F_src, α F_tgt)`` float64, checked against the vertex counts; (None, None) for
    α = 0 (plain ZoomOut)."""
    if not weight >= 0:
        raise ValueError(f"feature_weight must be >= 0, got {weight}")
    if weight == 0:
        return None, None
    if feat_src is None or feat_tgt is None:
        raise ValueError("feature_weight > 0 needs features_src and features_tgt")
    fs = weight * f64(feat_src, "features_src", 2)
    ft = weight * f64(feat_tgt, "features_tgt", 2)
    if fs.shape[0] != n_src or ft.shape[0] != n_tgt or fs.shape[1] != ft.shape[1]:
        raise ValueError(f"features of shapes {fs.shape} (source), {ft.shape} (target) do not "
                         f"fit {n_src} source and {n_tgt} target vertices")
    return fs, ft


def _point_map_step(ps: NDArray, feat_src: NDArray | None, area_tgt: float, *, adjoint: bool,
                    dtype: type):
    """``match(C, Φ_tgt rows, their weighted feature rows) -> point map``: the nearest
    neighbours of :func:`~torch_awft.spectral.pointmaps.point_map`, with the features stacked
    beside the spectral rows (scaled as in :func:`zoomout`'s docstring) when there are any."""

    def match(c: NDArray, phi_t: NDArray, feat_t: NDArray | None) -> NDArray[np.int64]:
        query, ref = aligned_rows(c, ps, phi_t, adjoint=adjoint)
        if feat_src is None:
            return nearest_rows(query, ref, dtype=dtype)
        scale = np.sqrt(area_tgt / c.shape[0])
        return nearest_rows(np.hstack([scale * query, feat_t]),
                            np.hstack([scale * ref, feat_src]), dtype=dtype)

    return match


def _weighted_fit(phi_t: NDArray, rhs: NDArray, weights: NDArray) -> NDArray[np.float64]:
    """``argmin_C Σ_y w_y ‖φ_t(y) C − rhs(y)‖²`` (k_t, k_s), by a least-squares solve."""
    sw = np.sqrt(weights)[:, None]
    return np.linalg.lstsq(sw * phi_t, sw * rhs, rcond=None)[0]


def zoomout_energy(
    p2p_ts: ArrayLike,
    evecs_src: ArrayLike,
    evecs_tgt: ArrayLike,
    mass_tgt: ArrayLike,
    ks: Sequence[int],
) -> float:
    """ZoomOut's objective Σ_{k ∈ ks} (1/k) ‖C_kᵀ C_k − I_k‖²_F of a point map.

    ``C_k = Φ_tgt[:, :k]ᵀ M_tgt Π Φ_src[:, :k]``: the map's functional map at size ``k``,
    orthogonal for an area-preserving map (Melzi et al. 2019, §4).

    Parameters
    ----------
    p2p_ts : ndarray of shape (N_tgt,), int
    evecs_src, evecs_tgt : ndarrays of shape (N_src, K), (N_tgt, K), float; K ≥ max(ks)
    mass_tgt : ndarray of shape (N_tgt,), float
    ks : sizes to sum over

    Returns
    -------
    float
    """
    kmax = max(ks)
    c = fmap_from_point_map(p2p_ts, f64(evecs_src, "evecs_src", 2)[:, :kmax],
                            f64(evecs_tgt, "evecs_tgt", 2)[:, :kmax], mass_tgt)
    total = 0.0
    for k in ks:
        ck = c[:k, :k]
        total += float(np.sum(np.square(ck.T @ ck - np.eye(k)))) / k
    return total
