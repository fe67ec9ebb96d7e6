"""The subdivided, exactly symmetric T-pose template (Loop subdivision of the coarse body)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from torch_awft.data.synthetic.body import _coarse, _positions, _symmetrize
from torch_awft.data.synthetic.skeleton import SubjectParams
from torch_awft.geometry.subdivision import loop_subdivision

__all__ = ["synthetic_template"]


def _triangulate(quads: NDArray[np.int64], perm: NDArray[np.int64]) -> NDArray[np.int64]:
    """Split each quad along the diagonal through its corner of smallest ``min(v, perm[v])``.

    The rule is mirror invariant, so mirrored quads get mirrored diagonals.
    """
    canon = np.minimum(np.arange(perm.size), perm)[quads]  # (q, 4)
    if np.any(np.sort(canon, axis=1)[:, 1:] == np.sort(canon, axis=1)[:, :-1]):
        raise AssertionError("a quad straddles the symmetry plane")
    k = canon.argmin(axis=1) % 2  # 0: diagonal a-c, 1: diagonal b-d
    a, b, c, d = quads.T
    t0 = np.where(k[:, None] == 0, np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    t1 = np.where(k[:, None] == 0, np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    return np.concatenate([t0, t1]).astype(np.int64)


def _subdivided_perm(
    perm: NDArray[np.int64], edges: NDArray[np.int64], n: int
) -> NDArray[np.int64]:
    """Mirror permutation after one subdivision: edge (a, b) -> edge (perm a, perm b)."""
    keys = edges[:, 0] * n + edges[:, 1]
    pa, pb = perm[edges[:, 0]], perm[edges[:, 1]]
    mkeys = np.minimum(pa, pb) * n + np.maximum(pa, pb)
    pos = np.searchsorted(keys, mkeys)
    if np.any(pos >= keys.size) or np.any(keys[np.minimum(pos, keys.size - 1)] != mkeys):
        raise AssertionError("the mirror of an edge is not an edge")
    return np.concatenate([perm, n + pos]).astype(np.int64)


@dataclass(frozen=True, eq=False)
class _Template:
    """Subdivided combinatorics: faces, the coarse -> fine operator, weights, mirror map."""

    faces: NDArray[np.int64]
    subdivision: sp.csr_matrix  # (N, n)
    weights: NDArray[np.float64]  # (N, B)
    perm: NDArray[np.int64]  # (N,)


@lru_cache(maxsize=4)
def _template(resolution: int) -> _Template:
    c = _coarse()
    faces = _triangulate(c.quads, c.perm)
    s_total = sp.identity(c.n, format="csr")
    perm = c.perm
    n = c.n
    for _ in range(resolution):
        s, faces, edges = loop_subdivision(faces, n)
        perm = _subdivided_perm(perm, edges, n)
        s_total = (s @ s_total).tocsr()
        n = s.shape[0]
    w = np.asarray(s_total @ c.weights)
    for a in (faces, perm, w):
        a.setflags(write=False)
    return _Template(faces, s_total, w, perm)


def synthetic_template(
    params: SubjectParams | None = None, resolution: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """The T-pose body of a subject after ``resolution`` Loop subdivisions.

    Returns
    -------
    vertices : (N, 3) float64
        Exactly symmetric: ``vertices[sym] == vertices * (-1, 1, 1)``.
    faces : (F, 3) int64
        Outward oriented; the same for every subject at a given resolution.
    sym : (N,) int64
        The mirror permutation (an exact involution).
    """
    t = _template(_check_resolution(resolution))
    v, _ = _positions(_coarse(), params or SubjectParams())
    v = _symmetrize(np.asarray(t.subdivision @ v), t.perm)
    return v, t.faces.copy(), t.perm.copy()


def _check_resolution(resolution: int) -> int:
    if not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 4:
        raise ValueError(f"resolution must be an integer in [0, 4], got {resolution!r}")
    return int(resolution)
