"""The edge lengths and length-weighted edge graph of torch_awft.geometry.mesh.topology."""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from torch_awft.geometry.mesh.topology import edge_length_graph, edge_lengths, unique_edges


def test_edge_lengths_of_the_corner_tetrahedron(tetrahedron):
    v, f = tetrahedron
    e = unique_edges(f)
    lengths = edge_lengths(v, e)
    # three unit edges from the corner, three diagonals of length √2
    np.testing.assert_allclose(np.sort(lengths), [1, 1, 1, np.sqrt(2), np.sqrt(2), np.sqrt(2)])


def test_edge_length_graph_is_symmetric_and_has_every_edge_twice(flat_grid):
    v, f = flat_grid
    g = edge_length_graph(v, f)
    e = unique_edges(f)
    assert g.shape == (len(v), len(v)) and g.nnz == 2 * len(e)
    assert abs(g - g.T).max() == 0
    np.testing.assert_array_equal(np.asarray(g[e[:, 0], e[:, 1]]).ravel(), edge_lengths(v, e))


def test_a_zero_length_edge_stays_in_the_graph(tetrahedron):
    v, f = tetrahedron
    v = np.concatenate([v, v[:1]])  # vertex 4 sits on vertex 0
    f = np.concatenate([f, [[0, 4, 1]]])
    g = edge_length_graph(v, f)
    g.eliminate_zeros()
    assert g[0, 4] > 0 and g[0, 4] < 1e-200
    d = dijkstra(g, directed=False, indices=4)
    np.testing.assert_allclose(d[:4], dijkstra(g, directed=False, indices=0)[:4], atol=1e-200)
