"""Left-right (bilateral) symmetry maps from reflection plus nearest neighbour.

numpy / scipy only (no torch), float64.  A symmetry map ``sym`` is an ``(N,) int64`` array:
``sym[i]`` is the vertex that is the mirror image of vertex ``i`` (``-1`` = unknown).  A perfect
left-right map is an involution (``sym[sym] == arange(N)``); :func:`involution_fraction`
measures how close a map is.

Method (:func:`reflection_symmetry_map`)
----------------------------------------
1. A symmetry plane ``n · x = d`` is fitted by an ICP-like iteration: reflect, take nearest
   neighbours, set ``n`` to the dominant direction of the displacements ``v - v[s]`` and ``d``
   to the mean of ``n · (v + v[s]) / 2`` (:func:`fit_symmetry_plane`).  Without a hint the
   three principal axes are tried and the one with the lowest median residual is kept.
2. The reflected vertices are matched to the original ones by nearest neighbour.
3. Optional (``faces`` given, ``nonrigid=True``): before the last matching, the reflected
   copy is deformed onto the shape by a coarse-to-fine non-rigid ICP, a displacement field
   smoothed with ``m`` passes of 1-ring averaging for ``m`` in ``schedule``.  This absorbs pose
   asymmetry (one arm a little higher than the other) that a rigid reflection cannot.

:func:`consensus_symmetry_map` combines the maps of several shapes with the same connectivity
(e.g. the FAUST registrations) by a vote in which a map ``s`` votes both for ``i -> s[i]`` and
for ``s[i] -> i``; each vertex takes its most voted mirror.  Asymmetries of one pose or one body
are outvoted, and the symmetric vote favours involutions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from torch_awft.geometry.mesh.topology import vertex_adjacency
from torch_awft.spectral.neighbours import nearest_rows

__all__ = [
    "DEFAULT_SCHEDULE",
    "SymmetryPlane",
    "consensus_symmetry_map",
    "fit_symmetry_plane",
    "involution_fraction",
    "reflect",
    "reflection_symmetry_map",
]

#: Smoothing passes of the coarse-to-fine non-rigid alignment (coarse first).
DEFAULT_SCHEDULE: tuple[int, ...] = (200, 100, 50, 20, 10, 5)


class SymmetryPlane(NamedTuple):
    """The plane ``normal · x = offset`` (``normal`` unit length, (3,) float64).

    ``residual`` is the median nearest-neighbour distance between the reflected and the
    original vertices (mesh units), NaN when not measured.
    """

    normal: NDArray[np.float64]
    offset: float
    residual: float = float("nan")


def reflect(points: ArrayLike, plane: SymmetryPlane | tuple[ArrayLike, float]) -> NDArray:
    """Mirror ``points (N, 3)`` about ``plane``; returns ``(N, 3) float64``."""
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(plane[0], dtype=np.float64)
    n = n / np.linalg.norm(n)
    return p - 2.0 * (p @ n - float(plane[1]))[:, None] * n


def fit_symmetry_plane(
    vertices: ArrayLike,
    normal: ArrayLike | None = None,
    iters: int = 10,
    max_points: int | None = 2000,
) -> SymmetryPlane:
    """Fit the reflection plane of a point set (see the module docstring).

    Parameters
    ----------
    vertices : (N, 3) float
    normal : (3,) float, optional
        Initial normal (e.g. the known lateral axis); the three principal axes are tried
        when omitted.
    iters : int
        Reflect / match / refit rounds.
    max_points : int or None
        Reflect only every k-th vertex so that at most this many are queried per round
        (deterministic stride; all vertices are still matched against).  None: all.

    Returns
    -------
    SymmetryPlane
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
    tree = cKDTree(v)
    centre = v.mean(axis=0)
    stride = 1 if not max_points else max(1, -(-v.shape[0] // int(max_points)))
    vq = v[::stride]
    if normal is None:
        _, axes = np.linalg.eigh((v - centre).T @ (v - centre))
        starts = [axes[:, k] for k in range(3)]
    else:
        starts = [np.asarray(normal, dtype=np.float64)]
    best: SymmetryPlane | None = None
    for n0 in starts:
        n = n0 / np.linalg.norm(n0)
        d = float(centre @ n)
        for _ in range(iters):
            s = nearest_rows(reflect(vq, (n, d)), tree)
            diff = vq - v[s]
            _, u = np.linalg.eigh(diff.T @ diff)
            n = u[:, -1] if u[:, -1] @ n >= 0 else -u[:, -1]
            d = float(np.mean((0.5 * (vq + v[s])) @ n))
        _, dist = nearest_rows(reflect(vq, (n, d)), tree, return_distance=True)
        plane = SymmetryPlane(n, d, float(np.median(dist)))
        if best is None or plane.residual < best.residual:
            best = plane
    assert best is not None
    return best


def _averaging_operator(faces: NDArray[np.int64], n: int) -> sp.csr_matrix:
    """Row-stochastic 1-ring averaging ``(N, N)`` csr (uniform neighbour weights)."""
    a = vertex_adjacency(faces, n)
    deg = np.asarray(a.sum(axis=1)).ravel()
    deg[deg == 0] = 1.0
    return sp.diags(1.0 / deg) @ a


def reflection_symmetry_map(
    vertices: ArrayLike,
    plane: SymmetryPlane | tuple[ArrayLike, float] | None = None,
    *,
    faces: ArrayLike | None = None,
    nonrigid: bool = True,
    schedule: Sequence[int] = DEFAULT_SCHEDULE,
    normal_hint: ArrayLike | None = None,
) -> NDArray[np.int64]:
    """Left-right map of one shape: reflection about ``plane`` plus nearest neighbour.

    Parameters
    ----------
    vertices : (N, 3) float
    plane : SymmetryPlane or (normal (3,), offset), optional
        Fitted with :func:`fit_symmetry_plane` (from ``normal_hint``) when omitted.
    faces : (F, 3) int, optional
        Needed for the non-rigid refinement; without faces the map is purely rigid.
    nonrigid : bool
        Refine with the coarse-to-fine non-rigid ICP of the module docstring (needs faces).
    schedule : sequence of int
        Smoothing passes per refinement round, coarse first.
    normal_hint : (3,) float, optional
        Initial plane normal for the fit.

    Returns
    -------
    (N,) int64
        ``sym[i]`` = vertex nearest to the (aligned) mirror image of vertex ``i``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if plane is None:
        plane = fit_symmetry_plane(v, normal_hint)
    tree = cKDTree(v)
    q = reflect(v, plane)
    if faces is not None and nonrigid:
        f = np.asarray(faces, dtype=np.int64)
        avg = _averaging_operator(f, v.shape[0])
        for passes in schedule:
            s = nearest_rows(q, tree)
            disp = v[s] - q
            for _ in range(int(passes)):
                disp = avg @ disp
            q = q + disp
    return nearest_rows(q, tree)


def consensus_symmetry_map(
    vertex_sets: Sequence[ArrayLike],
    faces: ArrayLike | None = None,
    *,
    normal_hint: ArrayLike | None = None,
    nonrigid: bool = True,
    schedule: Sequence[int] = DEFAULT_SCHEDULE,
    symmetric_vote: bool = True,
    planes: Sequence[SymmetryPlane | tuple[ArrayLike, float]] | None = None,
) -> NDArray[np.int64]:
    """One symmetry map for several shapes with the same vertex order (e.g. registrations).

    Parameters
    ----------
    vertex_sets : sequence of (N, 3) float
        The shapes, all with the same N and vertex meaning.
    faces : (F, 3) int, optional
        Shared connectivity (for the non-rigid refinement).
    normal_hint, nonrigid, schedule
        As in :func:`reflection_symmetry_map` (the plane is fitted per shape).
    symmetric_vote : bool
        A map ``s`` votes for ``i -> s[i]`` and for ``s[i] -> i`` (favours involutions).
    planes : sequence of planes, optional
        One per shape (already fitted); fitted from ``normal_hint`` when omitted.

    Returns
    -------
    (N,) int64
        For each vertex its most voted mirror (ties: the lowest vertex id).
    """
    maps = []
    n = None
    if planes is not None and len(planes) != len(vertex_sets):
        raise ValueError(f"{len(planes)} planes given for {len(vertex_sets)} shapes")
    for k, v in enumerate(vertex_sets):
        v = np.asarray(v, dtype=np.float64)
        if n is None:
            n = v.shape[0]
        elif v.shape[0] != n:
            raise ValueError(f"all shapes must have {n} vertices, got {v.shape[0]}")
        plane = planes[k] if planes is not None else fit_symmetry_plane(v, normal_hint)
        maps.append(
            reflection_symmetry_map(v, plane, faces=faces, nonrigid=nonrigid, schedule=schedule)
        )
    if not maps:
        raise ValueError("consensus_symmetry_map needs at least one shape")
    m = np.stack(maps)  # (S, N)
    rows = np.tile(np.arange(n), m.shape[0])
    cols = m.reshape(-1)
    votes = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n)).tocsr()
    if symmetric_vote:
        votes = (votes + votes.T).tocsr()
    return np.asarray(votes.argmax(axis=1)).ravel().astype(np.int64)


def involution_fraction(sym: ArrayLike) -> float:
    """Fraction of vertices ``i`` with ``sym[sym[i]] == i`` (entries ``-1`` count as misses).

    Parameters
    ----------
    sym : (N,) int
    """
    s = np.asarray(sym, dtype=np.int64)
    if s.size == 0:
        return 1.0
    ok = s >= 0
    back = np.full_like(s, -1)
    back[ok] = s[s[ok]]
    return float(np.mean(ok & (back == np.arange(s.size))))
