"""Tests of torch_awft.geometry.mesh.topology, the library's one mesh-topology module."""

from __future__ import annotations

import numpy as np

from torch_awft.geometry.mesh.topology import (
    directed_edges,
    double_areas,
    edge_faces,
    face_areas,
    half_edges,
    n_components,
    unique_edges,
    vertex_adjacency,
)

# a regular tetrahedron's combinatorics on the unit corner simplex, outward oriented
V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)


def test_areas():
    a = face_areas(V, F)
    np.testing.assert_allclose(a, [0.5, 0.5, 0.5, np.sqrt(3.0) / 2.0], rtol=1e-15)
    np.testing.assert_array_equal(double_areas(V, F), 2.0 * a)
    # orientation does not change an area, bit for bit
    np.testing.assert_array_equal(face_areas(V, F[:, [0, 2, 1]]), a)


def test_directed_edges_layout():
    tail, head, face_of = directed_edges(F)
    nf = F.shape[0]
    assert tail.shape == head.shape == face_of.shape == (3 * nf,)
    for k in range(3):
        np.testing.assert_array_equal(tail[k * nf:(k + 1) * nf], F[:, k])
        np.testing.assert_array_equal(head[k * nf:(k + 1) * nf], F[:, (k + 1) % 3])
        np.testing.assert_array_equal(face_of[k * nf:(k + 1) * nf], np.arange(nf))


def test_unique_edges_and_adjacency():
    e = unique_edges(F)
    assert e.dtype == np.int64 and e.shape == (6, 2)
    assert np.all(e[:, 0] < e[:, 1])
    # a face repeating a vertex contributes no self-loop
    e2 = unique_edges(np.vstack([F, [[1, 1, 2]]]))
    np.testing.assert_array_equal(e2, e)
    a = vertex_adjacency(F, 4)
    assert (a != a.T).nnz == 0
    np.testing.assert_array_equal(a.toarray(), 1.0 - np.eye(4))


def test_half_edges_closed_and_components():
    t = half_edges(F, 4)
    assert t.edge_count.size == 6 and np.all(t.edge_count == 2)
    assert t.pair_h1.size == 6 and t.n_duplicated_half_edges == 0
    # the two half-edges of each interior edge join the same two vertices
    np.testing.assert_array_equal(np.sort(np.c_[t.tail[t.pair_h1], t.head[t.pair_h1]], 1),
                                  np.sort(np.c_[t.tail[t.pair_h2], t.head[t.pair_h2]], 1))
    flipped = F.copy()
    flipped[0] = flipped[0, [1, 0, 2]]
    assert half_edges(flipped, 4).n_duplicated_half_edges == 3
    assert n_components(F, 4) == 1
    assert n_components(np.vstack([F, F + 4]), 8) == 2


def test_edge_faces_groups_faces_by_edge():
    # the tetrahedron: 6 edges, two faces each
    ef = edge_faces(F, 4)
    np.testing.assert_array_equal(ef.edges, unique_edges(F))
    assert ef.inner.all()
    np.testing.assert_array_equal(ef.starts, np.arange(0, 12, 2))
    for e, (a, b) in enumerate(ef.edges):
        have = ef.faces_by_edge[ef.starts[e] : ef.starts[e] + 2]
        want = [f for f in range(4) if a in F[f] and b in F[f]]
        np.testing.assert_array_equal(np.sort(have), want)
    # an open strip of two triangles: one inner edge, four boundary edges
    strip = np.array([[0, 1, 2], [2, 1, 3]], dtype=np.int64)
    ef = edge_faces(strip, 4)
    np.testing.assert_array_equal(ef.edges[ef.inner], [[1, 2]])
    assert (~ef.inner).sum() == 4
