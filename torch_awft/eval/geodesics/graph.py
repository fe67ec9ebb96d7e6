"""Graph distances: the length-weighted edge graph of a mesh and Dijkstra on it.

Layer 3 (numpy / scipy). The graph itself is
:func:`torch_awft.geometry.mesh.topology.edge_length_graph`; these wrappers check their inputs
the way every geodesic entry point does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra

from torch_awft.eval.geodesics._inputs import _indices, _mesh_arrays
from torch_awft.geometry.mesh.topology import edge_length_graph

__all__ = ["dijkstra_distances", "edge_graph", "graph_rows"]


def edge_graph(vertices: ArrayLike, faces: ArrayLike) -> sp.csr_matrix:
    """The symmetric edge graph weighted by Euclidean edge length.

    Returns
    -------
    scipy.sparse.csr_matrix of shape (n, n), float64
        ``G[i, j] = |v_i - v_j|`` for every mesh edge (i, j), both directions (see
        :func:`~torch_awft.geometry.mesh.topology.edge_length_graph`).
    """
    v, f = _mesh_arrays(vertices, faces)
    return edge_length_graph(v, f)


def dijkstra_distances(
    vertices: ArrayLike,
    faces: ArrayLike,
    sources: ArrayLike | None = None,
    *,
    dtype: Any = np.float32,
    chunk_size: int = 256,
) -> NDArray:
    """Shortest-path distances on the edge graph (Dijkstra, ``scipy.sparse.csgraph``).

    An upper bound of the surface geodesic distance (paths are restricted to edges).
    Unreachable vertices (another connected component) get ``inf``.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int
    sources : ndarray of shape (s,), int, optional
        Source vertices; all ``n`` when omitted.
    dtype : output dtype (float32 by default)
    chunk_size : sources solved per call, bounding the float64 temporary to
        ``chunk_size × n``.

    Returns
    -------
    ndarray of shape (s, n), ``dtype``
    """
    v, f = _mesh_arrays(vertices, faces)
    n = len(v)
    src = np.arange(n) if sources is None else _indices(sources, n, "sources").ravel()
    return graph_rows(edge_graph(v, f), src, dtype=dtype, chunk_size=chunk_size)


def graph_rows(
    graph: sp.csr_matrix,
    sources: NDArray[np.int64],
    *,
    dtype: Any = np.float64,
    chunk_size: int = 256,
    limit: float = np.inf,
) -> NDArray:
    """Dijkstra rows on a weighted graph, ``chunk_size`` sources per ``csgraph`` call.

    Parameters
    ----------
    graph : scipy.sparse.csr_matrix of shape (n, n), float64 (e.g. :func:`edge_graph`)
    sources : ndarray of shape (s,), int64, checked by the caller
    dtype : output dtype
    chunk_size : bounds the float64 temporary to ``chunk_size × n``
    limit : the search stops there; farther vertices get ``inf``

    Returns
    -------
    ndarray of shape (s, n), ``dtype``
    """
    out = np.empty((len(sources), graph.shape[0]), dtype=dtype)
    for lo in range(0, len(sources), chunk_size):
        out[lo : lo + chunk_size] = dijkstra(
            graph, directed=False, indices=sources[lo : lo + chunk_size], limit=limit
        )
    return out
