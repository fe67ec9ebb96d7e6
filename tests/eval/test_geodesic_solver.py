"""The one geodesic solver serves the matching evaluation, the saliency scores and triplets.

``MeshGeodesics`` (torch_awft.eval.saliency) and ``EdgeGeodesics`` (torch_awft.data.triplets)
are ``GeodesicSolver`` (torch_awft.eval.geodesics) with their uses' defaults: these tests check
that each use reads the same distances from it.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from torch_awft.data.triplets import EdgeGeodesics, sample_triplets
from torch_awft.eval.geodesics import GeodesicSolver, edge_graph
from torch_awft.eval.saliency import MeshGeodesics, geodesic_diameter


@pytest.fixture
def sphere(meshes):
    return meshes.icosphere(subdivisions=2)


def test_the_three_uses_are_one_class(sphere):
    v, f = sphere
    mg, eg = MeshGeodesics(v, f), EdgeGeodesics(v, f)
    assert isinstance(mg, GeodesicSolver) and isinstance(eg, GeodesicSolver)
    assert mg.kind == eg.kind == "dijkstra"
    assert mg.method == "dijkstra" and eg.method == "dijkstra (edge graph)"
    assert (abs(eg.graph - edge_graph(v, f))).max() == 0


@pytest.mark.parametrize("method", ["dijkstra", "heat"])
def test_distances_are_the_rows_in_float64(sphere, method):
    v, f = sphere
    src = np.array([0, 7, 40, 7])
    rows = GeodesicSolver(v, f, method, dtype=np.float64).rows(src)
    d = MeshGeodesics(v, f, method).distances(src)
    assert d.dtype == np.float64 and d.shape == (4, len(v))
    np.testing.assert_array_equal(d, rows)
    np.testing.assert_array_equal(d[np.arange(4), src], 0.0)
    # the float32 rows of the evaluation are these, rounded
    np.testing.assert_array_equal(GeodesicSolver(v, f, method).rows(src), d.astype(np.float32))


@pytest.mark.parametrize("method", ["dijkstra", "heat"])
def test_a_limit_cuts_the_distances(sphere, method):
    v, f = sphere
    geo = GeodesicSolver(v, f, method)
    full = geo.distances([3, 50])
    lim = float(np.median(full))
    cut = geo.distances([3, 50], limit=lim)
    near = full <= lim
    assert near.any() and (~near).any()
    np.testing.assert_array_equal(cut[near], full[near])
    assert np.isinf(cut[~near]).all()
    np.testing.assert_array_equal(geo.within([3, 50], lim), near)


def test_sweep_diameter_passes_over_other_components(two_components):
    v, f = two_components
    geo = GeodesicSolver(v, f, "dijkstra", dtype=np.float64)
    assert np.isinf(geo.diameter("exhaustive"))
    d = geo.diameter("sweep", start=0)
    # the first tetrahedron's widest pair: two corners at √2 along an edge
    assert d == pytest.approx(np.sqrt(2.0))
    assert geodesic_diameter(solver=geo) == d == MeshGeodesics(v, f).diameter()


def test_diameter_is_computed_once(sphere, monkeypatch):
    v, f = sphere
    geo = MeshGeodesics(v, f)
    d = geo.diameter()

    def boom(*args, **kw):
        raise AssertionError("diameter recomputed")

    monkeypatch.setattr(GeodesicSolver, "_compute", boom)
    assert geo.diameter() == d


def test_triplets_take_any_solver(sphere):
    v, f = sphere
    heat = GeodesicSolver(v, f, "heat", dtype=np.float64)
    q = np.arange(0, len(v), 3)
    radius = 0.5
    tri = sample_triplets(q, q, len(v), 200, radius, heat, generator=0)
    d = heat.distances(tri.positive.numpy())
    assert (d[np.arange(200), tri.negative.numpy()] > radius).all()
    # the default geodesics, explicit or built from the mesh, sample the same triplets
    a = sample_triplets(q, q, len(v), 200, radius, EdgeGeodesics(v, f), generator=1)
    b = sample_triplets(q, q, len(v), 200, radius, target_vertices=v, target_faces=f,
                        generator=1)
    assert all((x == y).all() for x, y in zip(a, b, strict=True))


def test_a_pickled_solver_answers_the_same(sphere):
    v, f = sphere
    eg = EdgeGeodesics(v, f)
    d = eg([1, 2], limit=0.7)
    again = pickle.loads(pickle.dumps(eg))
    np.testing.assert_array_equal(again([1, 2], limit=0.7), d)
