"""The manifold cut: split a mesh's vertices by manifold fans (non-manifold edges and
vertices), so that the stages that need a manifold neighbourhood can run (spec §2).

Layer 2 (numpy / scipy only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from torch_awft.geometry.mesh.topology import HalfEdges, face_areas, half_edges

__all__ = ["ManifoldCut", "manifold_cut"]


def _corner_fans(topo: HalfEdges, nf: int) -> NDArray[np.int64]:
    """``(3F,) int64``: a fan label per corner (corner c = k·F + f is vertex ``faces[f, k]``).

    Corners of one vertex are joined across every interior edge (shared by exactly two faces)
    containing it, so each label is one manifold fan: a manifold vertex has all its corners in
    one group, a bow-tie vertex or the endpoint of a non-manifold edge (more than two faces)
    has several.
    """
    h1, h2 = topo.pair_h1, topo.pair_h2
    head_corner1 = (h1 + nf) % (3 * nf)
    head_corner2 = (h2 + nf) % (3 * nf)
    same_dir = topo.tail[h1] == topo.tail[h2]
    # corner of the tail vertex of h1 in face 2, and of the head vertex of h1 in face 2
    a2 = np.where(same_dir, h2, head_corner2)
    b2 = np.where(same_dir, head_corner2, h2)
    rows = np.concatenate((h1, head_corner1))
    cols = np.concatenate((a2, b2))
    nc = 3 * nf
    g = sp.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(nc, nc))
    _, label = connected_components(g.tocsr(), directed=False)
    return label.astype(np.int64)


def _nonmanifold_vertices(topo: HalfEdges, n_vertices: int, nf: int) -> NDArray[np.int64]:
    """Vertices where two or more face fans meet (bow-ties, touching cones, the ends of a
    non-manifold edge), sorted."""
    label = _corner_fans(topo, nf)
    nc = np.int64(3 * nf)
    pairs = np.unique(topo.tail * nc + label)  # corner c is the tail of half-edge c
    fans = np.bincount(pairs // nc, minlength=n_vertices)
    return np.flatnonzero(fans > 1)


@dataclass(frozen=True)
class ManifoldCut:
    """A mesh cut along its non-manifold edges and vertices (:func:`manifold_cut`).

    Every vertex is split into one copy per manifold fan, so each non-manifold edge becomes
    separate sheets and each bow-tie vertex separate cones; faces keep their ids and order.
    Stages that need a manifold neighbourhood (the curvature tensor's dihedral angles, its
    1-ring smoothing) run on the cut and read their results back per **original** vertex
    through :attr:`representative`; per-face operators (Laplacians, mass) need no cut.

    Attributes
    ----------
    faces : (F, 3) int64
        The faces on the cut vertices (``faces`` itself when nothing is cut).
    parent : (N_cut,) int64
        Original vertex of each cut vertex (``arange(N)`` when nothing is cut).
    representative : (N,) int64
        For each original vertex the copy on its largest-area fan (lowest fan on ties): the
        copy whose values stand for the vertex.
    n_nonmanifold_edges, n_nonmanifold_vertices : int
        What was cut.
    """

    faces: NDArray[np.int64]
    parent: NDArray[np.int64]
    representative: NDArray[np.int64]
    n_nonmanifold_edges: int
    n_nonmanifold_vertices: int

    @property
    def identity(self) -> bool:
        """True when the mesh is manifold and nothing was cut."""
        return self.parent.size == self.representative.size


def manifold_cut(vertices: NDArray, faces: NDArray) -> ManifoldCut:
    """Split the vertices of a mesh by manifold fans (see :class:`ManifoldCut`), vectorised.

    Parameters
    ----------
    vertices : (N, 3) float64 (only the count and the fan areas are used)
    faces : (F, 3) int64, 0-based

    Returns
    -------
    ManifoldCut
        Identity (``faces`` unchanged, ``parent = representative = arange(N)``) for an edge-
        and vertex-manifold mesh, so clean meshes go through the stages bit for bit as before.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n, nf = vertices.shape[0], faces.shape[0]
    topo = half_edges(faces, n)
    label = _corner_fans(topo, nf)
    nc = np.int64(3 * nf)
    key = topo.tail * nc + label  # (vertex, fan) of every corner
    ukey, corner_new = np.unique(key, return_inverse=True)
    parent = ukey // nc
    n_bad_edges = int(np.count_nonzero(topo.edge_count > 2))
    n_fans = np.bincount(parent, minlength=n)
    if parent.size == n:
        ident = np.arange(n, dtype=np.int64)
        return ManifoldCut(faces, ident, ident, n_bad_edges, 0)
    cut_faces = corner_new.reshape(-1).reshape(3, nf).T.astype(np.int64)
    area = face_areas(vertices, faces)
    fan_area = np.bincount(cut_faces.reshape(-1), weights=np.repeat(area, 3),
                           minlength=parent.size)
    order = np.lexsort((np.arange(parent.size), -fan_area, parent))
    first = np.flatnonzero(np.r_[True, parent[order][1:] != parent[order][:-1]])
    representative = order[first].astype(np.int64)
    return ManifoldCut(cut_faces, parent.astype(np.int64), representative, n_bad_edges,
                       int(np.count_nonzero(n_fans > 1)))
