"""Cuts of a face segmentation: cut vertices, edge-connected patches and the Cut Discrepancy
(protocols §1.4).

Layer eval (numpy / scipy).  The edge-face incidence comes from the one mesh-topology module,
:func:`torch_awft.geometry.mesh.topology.edge_faces`; distances along mesh edges from
:func:`torch_awft.eval.geodesics.edge_graph` (multi-source Dijkstra, as the PSB code).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components, dijkstra

from torch_awft.eval.geodesics import edge_graph
from torch_awft.eval.segmentation.metrics import _labels, _pair
from torch_awft.geometry.mesh.topology import EdgeFaces, edge_faces, face_areas

__all__ = ["average_radius", "cut_discrepancy", "cut_vertices", "split_face_components"]


def cut_vertices(
    faces: ArrayLike, face_labels: ArrayLike, n_vertices: int, _edges: EdgeFaces | None = None
) -> NDArray[np.int64]:
    """Sorted ids of the cut vertices: endpoints of interior edges whose faces' labels differ.

    Boundary edges (one face) are never cuts; a non-manifold edge is a cut when its faces do not
    all share one label.
    """
    f = np.asarray(faces, dtype=np.int64)
    lab = _labels(face_labels, "face_labels")
    ef = edge_faces(f, n_vertices) if _edges is None else _edges
    fl = lab[ef.faces_by_edge]
    lo = np.minimum.reduceat(fl, ef.starts)
    hi = np.maximum.reduceat(fl, ef.starts)
    return np.unique(ef.edges[ef.inner & (lo != hi)].ravel())


def split_face_components(face_labels: ArrayLike, faces: ArrayLike) -> NDArray[np.int64]:
    """Give every edge-connected patch of equally labelled faces its own label.

    The PSB's ``segPreprocess`` does this to an algorithm's segmentation before evaluation
    (faces are connected through shared edges); every human segmentation of the eight AWFT
    categories already has one patch per label. New labels ``0..m-1`` are ordered by the
    original label, then by the first face of the patch.

    Returns
    -------
    (F,) int64
    """
    f = np.asarray(faces, dtype=np.int64)
    lab = _labels(face_labels, "face_labels")
    nf = f.shape[0]
    ef = edge_faces(f, int(f.max()) + 1)
    st = ef.starts[ef.inner]
    a, b = ef.faces_by_edge[st], ef.faces_by_edge[st + 1]  # first two faces of each edge
    keep = lab[a] == lab[b]
    adj = sp.coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(nf, nf))
    n_comp, comp = connected_components(adj.tocsr(), directed=False)
    first = np.full(n_comp, nf, dtype=np.int64)
    np.minimum.at(first, comp, np.arange(nf))
    order = np.lexsort((first, lab[first]))
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    return rank[comp]


def average_radius(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Area-weighted mean distance of face centroids to the area-weighted surface centroid."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    ar = face_areas(v, f)
    cen = v[f].mean(axis=1)
    c0 = (ar[:, None] * cen).sum(axis=0) / ar.sum()
    return float((ar * np.linalg.norm(cen - c0, axis=1)).sum() / ar.sum())


def cut_discrepancy(
    vertices: ArrayLike,
    faces: ArrayLike,
    s1: ArrayLike,
    s2: ArrayLike,
    *,
    variant: str = "psb",
    graph: sp.csr_matrix | None = None,
    radius: float | None = None,
) -> float:
    """Cut Discrepancy between two face segmentations (protocols §1.4).

    ``d_G(p, C)`` is the shortest-path distance along mesh edges (Euclidean edge lengths) from
    vertex ``p`` to the nearest cut vertex of ``C`` — an approximation of the geodesic distance,
    the same the PSB code uses; one multi-source Dijkstra per direction.

    * ``variant="psb"`` (default): ``[Σ_{p∈C1} d_G(p,C2) + Σ_{p∈C2} d_G(p,C1)] /
      ((|C1|+|C2|) r̄)``, the pooled mean of the PSB code;
    * ``variant="paper"``: ``[mean_{p∈C1} d_G(p,C2) + mean_{p∈C2} d_G(p,C1)] / r̄`` (Chen et al.).

    ``r̄`` is :func:`average_radius`. Returns ``nan`` when either segmentation has no cut. Cut
    vertices that cannot reach the other cut (another connected component) are left out of the
    means; ``nan`` if none can.

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    s1, s2 : (F,) int, face labels
    variant : ``"psb"`` or ``"paper"``
    graph : optional precomputed :func:`edge_graph`
    radius : optional precomputed :func:`average_radius`
    """
    if variant not in ("psb", "paper"):
        raise ValueError(f"variant must be 'psb' or 'paper', got {variant!r}")
    a, b = _pair(s1, s2)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = v.shape[0]
    ef = edge_faces(f, n)
    c1, c2 = cut_vertices(f, a, n, ef), cut_vertices(f, b, n, ef)
    if c1.size == 0 or c2.size == 0:
        return float("nan")
    g = edge_graph(v, f) if graph is None else graph
    r = average_radius(v, f) if radius is None else radius
    d_to_c2 = dijkstra(g, directed=False, indices=c2, min_only=True)[c1]
    d_to_c1 = dijkstra(g, directed=False, indices=c1, min_only=True)[c2]
    d_to_c2 = d_to_c2[np.isfinite(d_to_c2)]
    d_to_c1 = d_to_c1[np.isfinite(d_to_c1)]
    if d_to_c1.size == 0 or d_to_c2.size == 0:
        return float("nan")
    if variant == "psb":
        return float((d_to_c2.sum() + d_to_c1.sum()) / ((d_to_c2.size + d_to_c1.size) * r))
    return float((d_to_c2.mean() + d_to_c1.mean()) / r)
