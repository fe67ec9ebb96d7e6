"""Meshes as they come: duplicate faces, non-manifold edges (fins) and vertices, components.

Every stage must give one value per *original* vertex, equal to the clean mesh's away from the
defect, and clean meshes must go through unchanged (:func:`manifold_cut` is the identity).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from torch_awft.data import SyntheticHumans
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.mesh import MeshWarning, load_mesh, manifold_cut, orient_faces


def _fin(v, f, height):
    """The mesh plus a duplicate of face 5 and a fin: a third face on edge (f[0,0], f[0,1])
    through a new vertex ``height`` edge lengths above the edge's midpoint."""
    a, b = f[0, 0], f[0, 1]
    x = 0.5 * (v[a] + v[b]) + height * np.linalg.norm(v[a] - v[b]) * np.array([0.0, 0.0, 1.0])
    v2 = np.vstack([v, x])
    f2 = np.vstack([f, f[[5]][:, [1, 2, 0]], [[a, b, len(v)]]])
    return v2, f2, a, b


@pytest.fixture(scope="module")
def human():
    s = SyntheticHumans(n_subjects=1, n_poses=1, resolution=1)[0]
    return s.mesh


def test_fin_is_accepted_with_warnings(tetrahedron):
    v, f = tetrahedron
    v = np.concatenate([v, [[0.5, -1.0, 0.3]]])
    f = np.concatenate([f, [[0, 1, 4]]])
    with pytest.warns(MeshWarning, match=r"1 non-manifold edge \(shared by more than 2 faces; "
                                         r"first: edge \(0, 1\) in 3 faces\)"):
        m = load_mesh(v, f)
    assert m.report.n_nonmanifold_edges == 1 and m.n_vertices == 5
    faces, _ = orient_faces(v, f)  # no longer refused
    assert faces.shape == f.shape


def test_duplicate_face_needs_repair_and_keeps_vertex_ids(human):
    v, f, _, _ = _fin(np.asarray(human.vertices), np.asarray(human.faces), 0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        with pytest.raises(Exception, match="duplicate face .*repair=True"):
            load_mesh(v, f)
        m = load_mesh(v, f, repair=True)
    assert m.report.removed_duplicate_faces == 1
    np.testing.assert_array_equal(m.vertex_map, np.arange(len(v)))  # no renumbering
    np.testing.assert_array_equal(m.vertices, v)


def test_manifold_cut(human):
    v, f = np.asarray(human.vertices), np.asarray(human.faces)
    ident = manifold_cut(v, f)
    assert ident.identity and ident.faces is not None
    np.testing.assert_array_equal(ident.faces, f)
    v2, f2, a, b = _fin(v, f, 0.05)
    f2 = f2[np.r_[: len(f), len(f) + 1]]  # drop the duplicate
    cut = manifold_cut(v2, f2)
    assert not cut.identity and cut.n_nonmanifold_edges == 1
    np.testing.assert_array_equal(cut.parent[cut.faces], f2)  # same faces, split vertices
    assert cut.parent.size == len(v2) + 2  # a and b each get a second copy (the fin's)
    # the cut is edge-manifold
    e = np.sort(np.concatenate([cut.faces[:, [0, 1]], cut.faces[:, [1, 2]],
                                cut.faces[:, [2, 0]]]), axis=1)
    assert np.unique(e, axis=0, return_counts=True)[1].max() == 2
    # the representative of a and b is on the body, not on the fin
    fin_face = cut.faces[-1]
    assert cut.representative[a] not in fin_face and cut.representative[b] not in fin_face
    np.testing.assert_array_equal(cut.parent[cut.representative], np.arange(len(v2)))


def test_bowtie_vertex_curvature_per_fan(tetrahedron):
    v, f = tetrahedron
    v2 = np.concatenate([v, -v[1:]])
    f2 = np.concatenate([f, np.where(f == 0, 0, f + 3)[:, ::-1]])
    with pytest.warns(MeshWarning, match="non-manifold vertex"):
        m = load_mesh(v2, f2)
    c = principal_curvature(m.vertices, m.faces_oriented, 2, "robust")
    assert c.kmin.shape == (7,) and np.isfinite(c.kmin).all()


@pytest.mark.parametrize("mode", ["robust", "reference"])
def test_curvature_on_fin_equals_clean_away_from_it(human, mode):
    v, f = np.asarray(human.vertices), np.asarray(human.faces)
    v2, f2, a, _ = _fin(v, f, 0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        m2 = load_mesh(v2, f2, repair=True)
    c1 = principal_curvature(v, f, 10, mode)
    c2 = principal_curvature(m2.vertices, m2.faces, 10, mode)
    assert c2.kmin.shape == (len(v2),) and np.isfinite(c2.kmax).all()
    far = np.linalg.norm(v - v[a], axis=1) > 0.2 * np.ptp(v, axis=0).max()
    assert far.sum() > 0.5 * len(v)
    # mean edge length (the curvature unit) moves a little with the fin's two edges
    np.testing.assert_allclose(c2.kmin[:-1][far], c1.kmin[far], rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(c2.kmax[:-1][far], c1.kmax[far], rtol=2e-3, atol=1e-6)
    assert np.abs(np.abs(np.sum(c2.umin[:-1][far] * c1.umin[far], axis=1)) - 1).max() < 1e-6


@pytest.mark.parametrize("preset", ["paper-awft80", "wks"])
def test_descriptors_with_duplicate_face_and_fin(human, preset):
    from torch_awft.nn.descriptors import compute_descriptor

    v, f = np.asarray(human.vertices), np.asarray(human.faces)
    v2, f2, a, _ = _fin(v, f, 0.01)  # a small fin: the spectrum moves by less than its gaps
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m2 = load_mesh(v2, f2, repair=True)
        d1, _ = compute_descriptor(human, preset)
        d2, _ = compute_descriptor(m2, preset)
    assert d2.shape == (len(v2), d1.shape[1]) and np.isfinite(d2).all()
    far = np.linalg.norm(v - v[a], axis=1) > 0.2 * np.ptp(v, axis=0).max()
    # channels are normalised over all vertices (the fin's vertex too): compare directions
    u1 = d1 / np.linalg.norm(d1, axis=0)
    u2 = d2[:-1] / np.linalg.norm(d2[:-1], axis=0)
    err = np.abs(u2 - u1)[far].max() / np.abs(u1).max()
    assert err < 2e-3, err


def test_geodesics_and_match_on_a_fin(human):
    """The evaluation's geodesics and torch_awft.match run on the defective mesh too."""
    from torch_awft.apps.match import match
    from torch_awft.eval.geodesics import GeodesicSolver

    v, f = np.asarray(human.vertices), np.asarray(human.faces)
    v2, f2, a, _ = _fin(v, f, 0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m2 = load_mesh(v2, f2, repair=True)
        src, dst = np.zeros(5, dtype=np.int64), np.arange(100, 105)
        for method in ("heat", "dijkstra"):
            g1 = GeodesicSolver(v, f, method=method).pairwise(src, dst)
            g2 = GeodesicSolver(m2.vertices, m2.faces, method=method).pairwise(src, dst)
            np.testing.assert_allclose(g2, g1, rtol=1e-3)
        c = match(m2, human, "awft", "nn")
    assert c.map.shape == (len(v2),)
    assert np.mean(c.map[:-1] == np.arange(len(v))) > 0.99
