"""Mesh topology and per-face measures, vectorised: the one copy the library uses.

Layer 2 (numpy / scipy only).

* :func:`double_areas`, :func:`face_areas`: triangle areas ``(F,) float64``;
* :func:`directed_edges`: the 3F half-edges ``(tail, head, face)``;
* :func:`unique_edges`: the undirected edge list ``(E, 2) int64``;
* :func:`vertex_adjacency`: the symmetric 0/1 vertex adjacency ``(N, N)`` csr;
* :func:`edge_lengths`, :func:`edge_length_graph`: edge lengths ``(E,)`` and the symmetric
  length-weighted edge graph ``(N, N)`` csr that the geodesic solvers search;
* :func:`n_components`: connected components of the vertex graph;
* :func:`half_edges` → :class:`HalfEdges`: half-edges, their undirected edges, the edge-face
  incidence (faces per edge) and the face pairs of interior edges, as validation, the manifold
  cut and the orientation repair (spec §3) read them;
* :func:`edge_faces` → :class:`EdgeFaces`: the faces of every edge grouped by edge, as the
  segmentation metrics (cut vertices, face patches) read them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

__all__ = [
    "EdgeFaces",
    "HalfEdges",
    "directed_edges",
    "double_areas",
    "edge_faces",
    "edge_length_graph",
    "edge_lengths",
    "face_areas",
    "half_edges",
    "n_components",
    "unique_edges",
    "vertex_adjacency",
]


def double_areas(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Twice the triangle areas, ``(F,) float64``."""
    v = vertices[faces]
    return np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def face_areas(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Triangle areas ``½‖(v_b − v_a) × (v_c − v_a)‖``, ``(F,) float64``."""
    return 0.5 * double_areas(vertices, faces)


def unique_edges(faces: NDArray) -> NDArray[np.int64]:
    """The undirected edges of the faces, ``(E, 2) int64``: sorted pairs ``i < j``, sorted
    lexicographically, each once (edges of a face that repeats a vertex are left out)."""
    tail, head, _ = directed_edges(np.asarray(faces, dtype=np.int64))
    e = np.stack([tail, head], axis=1)
    e = np.unique(np.sort(e, axis=1), axis=0)
    return e[e[:, 0] != e[:, 1]]


def directed_edges(
    faces: NDArray[np.int64],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The 3F directed half-edges of the faces, corner-major: half-edge h = k·F + f leaves
    corner k of face f.

    Returns
    -------
    tail, head, face_of : (3F,) int64
        ``tail[h] = faces[f, k]``, ``head[h] = faces[f, (k+1) % 3]``, ``face_of[h] = f``.
    """
    nf = faces.shape[0]
    tail = faces.T.reshape(-1)
    head = faces[:, [1, 2, 0]].T.reshape(-1)
    face_of = np.tile(np.arange(nf, dtype=np.int64), 3)
    return tail, head, face_of


def vertex_adjacency(faces: NDArray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency of all face edges, (N, N) csr (orientation irrelevant)."""
    i, j, _ = directed_edges(faces)
    adj = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n_vertices, n_vertices)).tocsr()
    adj = adj + adj.T
    adj.data[:] = 1.0
    return adj


@dataclass(frozen=True)
class HalfEdges:
    """Half-edge / edge structure of a face list (:func:`half_edges`).

    Half-edge h = k·F + f is the edge leaving corner k of face f: ``tail[h] = faces[f, k]``,
    ``head[h] = faces[f, (k+1) % 3]``; its tail corner is h itself and its head corner is
    ``((k+1) % 3)·F + f`` (corner c = k·F + f is vertex ``faces[f, k]``).
    """

    tail: NDArray[np.int64]  # (3F,)
    head: NDArray[np.int64]  # (3F,)
    face_of: NDArray[np.int64]  # (3F,)
    edge_of: NDArray[np.int64]  # (3F,) undirected edge id of each half-edge
    edge_count: NDArray[np.int64]  # (E,) half-edges per undirected edge
    edge_lo: NDArray[np.int64]  # (E,)
    edge_hi: NDArray[np.int64]  # (E,)
    pair_h1: NDArray[np.int64]  # (P,) the two half-edges of each interior (2-face) edge
    pair_h2: NDArray[np.int64]  # (P,)
    n_duplicated_half_edges: int


def half_edges(faces: NDArray[np.int64], n_vertices: int) -> HalfEdges:
    """The :class:`HalfEdges` of ``faces (F, 3) int64`` on ``n_vertices`` vertices: half-edges,
    undirected edges with their face counts (edge-face incidence) and the face pairs of the
    interior edges."""
    tail, head, face_of = directed_edges(faces)
    lo = np.minimum(tail, head)
    hi = np.maximum(tail, head)
    n = np.int64(n_vertices)
    ukey, edge_of, edge_count = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    edge_of = edge_of.reshape(-1)
    # directed half-edges occurring twice or more (spec §3 detection); a non-manifold edge
    # carries no orientation constraint (its faces are not paired), so it is left out
    on_manifold_edge = edge_count[edge_of] <= 2
    _, dcount = np.unique((tail * n + head)[on_manifold_edge], return_counts=True)
    n_dup = int(np.count_nonzero(dcount > 1))
    # the two half-edges of every edge shared by exactly two faces
    order = np.argsort(edge_of, kind="stable")
    starts = np.concatenate(([0], np.cumsum(edge_count)[:-1]))
    interior = np.flatnonzero(edge_count == 2)
    h1 = order[starts[interior]]
    h2 = order[starts[interior] + 1]
    return HalfEdges(
        tail=tail,
        head=head,
        face_of=face_of,
        edge_of=edge_of,
        edge_count=edge_count,
        edge_lo=ukey // n,
        edge_hi=ukey % n,
        pair_h1=h1,
        pair_h2=h2,
        n_duplicated_half_edges=n_dup,
    )


def n_components(faces: NDArray[np.int64], n_vertices: int) -> int:
    """Connected components of the vertex graph of the faces."""
    i, j, _ = directed_edges(faces)
    adj = sp.coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n_vertices,) * 2)
    n_comp, _ = connected_components(adj.tocsr(), directed=False)
    return int(n_comp)



# --------------------------------------------------------------------------------------------
# Edge lengths and the weighted edge graph (the geodesic solvers' graph; added for the
# geodesics unification, issue #13)
# --------------------------------------------------------------------------------------------


def edge_lengths(vertices: NDArray, edges: NDArray[np.int64]) -> NDArray[np.float64]:
    """Euclidean lengths ``‖v_i − v_j‖`` of the edges ``(E, 2) int64``, ``(E,) float64``."""
    return np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)


def edge_length_graph(vertices: NDArray, faces: NDArray) -> sp.csr_matrix:
    """The symmetric edge graph of the faces weighted by edge length, ``(N, N)`` csr float64.

    ``G[i, j] = G[j, i] = ‖v_i − v_j‖`` for every edge of :func:`unique_edges`; a zero-length
    edge is stored as 1e-300, not 0, because sparse arithmetic (``G + G.T``,
    ``eliminate_zeros``) drops stored zeros and the edge would vanish from the graph.
    """
    e = unique_edges(faces)
    w = np.maximum(edge_lengths(vertices, e), 1e-300)
    n = len(vertices)
    g = sp.coo_matrix(
        (
            np.concatenate([w, w]),
            (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])),
        ),
        shape=(n, n),
    )
    return g.tocsr()


# --------------------------------------------------------------------------------------------
# Edge-face incidence grouped by edge (appended by helper "matching": the segmentation
# metrics' cut vertices and face patches, formerly eval/segmentation._edge_faces)
# --------------------------------------------------------------------------------------------


class EdgeFaces(NamedTuple):
    """The faces of every undirected edge, grouped by edge (:func:`edge_faces`).

    Edges are sorted by ``(lo, hi)``; the faces of edge e are
    ``faces_by_edge[starts[e] : starts[e + 1]]``, in the order of their half-edges
    (:func:`directed_edges`; a face that repeats a vertex contributes its degenerate edge as
    well).
    """

    edges: NDArray[np.int64]  # (E, 2) vertex pairs of every edge (sorted pair)
    starts: NDArray[np.int64]  # (E,) offset of each edge's face group in `faces_by_edge`
    inner: NDArray[np.bool_]  # (E,) edge has at least two faces (not a boundary edge)
    faces_by_edge: NDArray[np.int64]  # (3F,) face ids grouped by edge


def edge_faces(faces: NDArray[np.int64], n_vertices: int) -> EdgeFaces:
    """The :class:`EdgeFaces` of ``faces (F, 3) int64`` on ``n_vertices`` vertices."""
    tail, head, face_of = directed_edges(faces)
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    key = lo * n_vertices + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    count = np.diff(np.r_[starts, ks.size])
    first = order[starts]
    return EdgeFaces(np.stack([lo[first], hi[first]], axis=1), starts, count >= 2,
                     face_of[order])
