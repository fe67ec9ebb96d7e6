"""Known-answer and property tests of torch_awft.eval (protocols §3.2–§3.5)."""

from __future__ import annotations

import csv
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from torch_awft.eval import (
    CQC_THRESHOLDS,
    EvaluationResults,
    GeodesicCache,
    GeodesicRows,
    GeodesicSolver,
    Pair,
    cmc,
    cmc_from_ranks,
    cqc,
    cqc_auc,
    dijkstra_distances,
    equal_error_rate,
    evaluate_methods,
    evaluate_pair,
    geodesic_errors,
    geodesic_matrix,
    match_ranks,
    match_statistics,
    mean_geodesic_error,
    nearest_neighbours,
    normaliser,
    normalize_descriptors,
    random_queries,
    read_curves_csv,
    roc,
    roc_from_distances,
    surface_area,
    symmetric_flip_rate,
    tpr_at_fpr,
)
from torch_awft.eval.matching import neighbours as neighbours_mod
from torch_awft.eval.matching import statistics as statistics_mod

try:
    import gdist  # noqa: F401

    HAVE_GDIST = True
except ImportError:  # pragma: no cover
    HAVE_GDIST = False


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sphere4():
    """Unit icosphere, 4 subdivisions (2562 vertices)."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=4)
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)


@pytest.fixture(scope="module")
def ellipsoid():
    """A left-right symmetric ellipsoid (642 vertices) with its mirror map x -> -x."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(tm.vertices, np.float64) * [2.0, 1.0, 0.7]
    f = np.asarray(tm.faces, np.int64)
    dist, sym = cKDTree(v).query(v * [-1.0, 1.0, 1.0])
    assert dist.max() < 1e-9
    return v, f, sym.astype(np.int64)


@pytest.fixture(scope="module")
def ellipsoid_geo(ellipsoid):
    v, f, _ = ellipsoid
    return GeodesicSolver(v, f, "heat")


def _analytic(v, a, b):
    return np.arccos(np.clip(np.einsum("ij,ij->i", v[a], v[b]), -1.0, 1.0))


# --------------------------------------------------------------------------------------------
# Layering
# --------------------------------------------------------------------------------------------


def test_eval_imports_without_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import torch_awft.eval, torch_awft.eval.plots, torch_awft.eval.report\n"
        "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------------------------
# Descriptor normalisation, nearest neighbours, ranks
# --------------------------------------------------------------------------------------------


def test_normalize_descriptors():
    rng = np.random.default_rng(0)
    d = rng.standard_normal((50, 4)) * [1, 10, 100, 0]
    n = normalize_descriptors(d)
    np.testing.assert_allclose(np.linalg.norm(n[:, :3], axis=0), 1.0)
    assert np.all(n[:, 3] == 0)  # zero column left unscaled
    z = normalize_descriptors(d, "zscore")
    np.testing.assert_allclose(z[:, :3].mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(z[:, :3].std(0), 1)
    np.testing.assert_array_equal(normalize_descriptors(d, "none"), d)
    with pytest.raises(ValueError, match="non-finite"):
        normalize_descriptors(np.array([[1.0, np.nan]]))
    with pytest.raises(ValueError, match="normalize"):
        normalize_descriptors(d, "l1")


def test_ranks_brute_force_and_ties():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 4, (37, 2)).astype(float)  # many exact ties
    y = rng.integers(0, 4, (23, 2)).astype(float)
    gt = rng.integers(0, 23, 37)
    ranks = match_ranks(x, y, gt, normalize="none", chunk_size=5)
    d = ((x[:, None] - y[None]) ** 2).sum(-1)
    order = np.lexsort((np.broadcast_to(np.arange(23), d.shape), d), axis=1)
    expect = np.argmax(order == gt[:, None], axis=1) + 1
    np.testing.assert_array_equal(ranks, expect)
    nn = nearest_neighbours(x, y, normalize="none", chunk_size=4)
    np.testing.assert_array_equal(nn, order[:, 0])
    nn3, d3 = nearest_neighbours(x, y, k=3, normalize="none", return_distance=True)
    np.testing.assert_array_equal(nn3, order[:, :3])
    np.testing.assert_allclose(d3, np.sqrt(np.take_along_axis(d, order[:, :3], 1)))


def test_cmc_hand_example():
    # 1-D descriptors: y at 0, 1, 2, 3; queries at 0.1 (gt 0: rank 1), 2.9 (gt 1: rank 3)
    x = np.array([[0.1], [2.9]])
    y = np.array([[0.0], [1.0], [2.0], [3.0]])
    c = cmc(x, y, np.array([0, 1]), max_rank=4, normalize="none")
    np.testing.assert_allclose(c, [0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(cmc_from_ranks([1, 3, 7], 3), [1 / 3, 1 / 3, 2 / 3])


def test_perfect_descriptors(sphere4):
    v, f = sphere4
    geo = GeodesicSolver(v, f, "heat")
    rng = np.random.default_rng(2)
    desc = rng.standard_normal((len(v), 16))
    gt = np.arange(len(v))
    assert cmc(desc, desc, gt)[0] == 1.0
    nn = nearest_neighbours(desc, desc)
    np.testing.assert_array_equal(nn, gt)
    z = normaliser(v, f)
    curve = cqc(nn, gt, geo, z)
    assert curve[0] == 1.0 and np.all(curve == 1.0)
    assert mean_geodesic_error(nn, gt, geo, z) == 0.0
    r = roc(desc, desc, gt)
    assert r.auc == pytest.approx(1.0) and r.eer == pytest.approx(0.0)


def test_queries_subset_with_repeats():
    rng = np.random.default_rng(3)
    y = rng.standard_normal((40, 5))
    perm = rng.permutation(40)
    x = y[perm]  # x_i looks like y_perm[i]
    q = np.array([3, 3, 7, 0])  # a vertex may be queried twice (FAUST_r samples)
    assert cmc(x, y, perm[q], queries=q)[0] == 1.0
    with pytest.raises(ValueError, match="one per query"):
        cmc(x, y, perm, queries=q)
    with pytest.raises(ValueError, match="channels"):
        cmc(x, y[:, :4], perm)
    with pytest.raises(ValueError, match=r"gt must lie in \[0, 40\)"):
        cmc(x, y, perm + 1)
    qs = random_queries(1000, 100, seed=5)
    assert len(qs) == 100 and len(np.unique(qs)) == 100
    np.testing.assert_array_equal(qs, random_queries(1000, 100, seed=5))


def test_cmc_6890_blocked_and_fast(monkeypatch):
    """CMC over N = M = 6890 in blocks: never an N × M float64 array, a few seconds."""
    n = 6890
    rng = np.random.default_rng(4)
    x, y = rng.standard_normal((n, 16)), rng.standard_normal((n, 16))
    shapes = []
    real = neighbours_mod._Screen.block

    def spy(self, qb):
        e = real(self, qb)
        shapes.append(e.size)
        return e

    monkeypatch.setattr(neighbours_mod._Screen, "block", spy)
    t0 = time.perf_counter()
    c = cmc(x, y, np.arange(n))
    elapsed = time.perf_counter() - t0
    assert max(shapes) <= statistics_mod._SCREEN_ELEMENTS < n * n
    assert sum(shapes) == n * n
    assert elapsed < 15.0, f"CMC on 6890² took {elapsed:.1f} s"
    # random descriptors: hit rate at rank k about k / M
    assert c[99] == pytest.approx(100 / n, abs=0.006)


# --------------------------------------------------------------------------------------------
# ROC
# --------------------------------------------------------------------------------------------


def test_roc_auc_matches_mann_whitney():
    rng = np.random.default_rng(5)
    pos = rng.integers(0, 20, 300).astype(float)
    neg = rng.integers(5, 30, 500).astype(float)
    r = roc_from_distances(pos, neg)
    p, ng = pos[:, None], neg[None, :]
    mw = np.mean(p < ng) + 0.5 * np.mean(p == ng)  # positives have smaller distances
    assert r.auc == pytest.approx(mw, abs=1e-12)
    assert r.fpr[0] == 0 and r.tpr[0] == 0 and r.fpr[-1] == 1 and r.tpr[-1] == 1
    assert np.all(np.diff(r.fpr) >= 0) and np.all(np.diff(r.tpr) >= 0)


def test_eer_and_tpr_at_fpr_known_answer():
    # pos ~ U(0, 1), neg ~ U(0.5, 1.5): TPR = t, FPR = t - 0.5 -> EER at t = 0.75, i.e. 0.25
    pos = np.linspace(0, 1, 20001)
    neg = np.linspace(0.5, 1.5, 20001)
    r = roc_from_distances(pos, neg)
    assert r.eer == pytest.approx(0.25, abs=1e-3)
    assert r.tpr_at(0.1) == pytest.approx(0.6, abs=1e-3)
    assert r.auc == pytest.approx(1 - 0.125, abs=1e-3)
    # hand-made curve: vertical step at FPR 0.5, interpolation elsewhere
    f, t = np.array([0, 0.5, 0.5, 1]), np.array([0, 0.2, 0.8, 1])
    assert tpr_at_fpr(f, t, 0.5) == pytest.approx(0.8)
    assert tpr_at_fpr(f, t, 0.25) == pytest.approx(0.1)
    np.testing.assert_allclose(tpr_at_fpr(f, t, np.array([0.0, 0.75, 1.0])), [0, 0.9, 1])
    assert equal_error_rate(f, t) == pytest.approx(0.5)


def test_roc_random_and_perfect_descriptors():
    rng = np.random.default_rng(6)
    n = 800
    x, y = rng.standard_normal((n, 8)), rng.standard_normal((n, 8))
    gt = np.arange(n)
    r = roc(x, y, gt, seed=1)
    assert r.n_pos == n and r.n_neg == 100 * n and r.negatives == "sampled"
    assert r.auc == pytest.approx(0.5, abs=0.03)
    assert r.eer == pytest.approx(0.5, abs=0.03)
    ra = roc(x, y, gt, negatives="all")
    assert ra.n_neg == n * (n - 1)
    assert ra.auc == pytest.approx(0.5, abs=0.03)
    near = roc(x, x + 0.05 * rng.standard_normal(x.shape), gt)
    assert near.auc > 0.99 and near.eer < 0.02
    assert roc(x, x, gt).auc == pytest.approx(1.0)


def test_roc_all_pairs_histogram_matches_exact():
    rng = np.random.default_rng(7)
    n, m = 60, 50
    x, y = rng.standard_normal((n, 3)), rng.standard_normal((m, 3))
    gt = rng.integers(0, m, n)
    st = match_statistics(x, y, gt, negatives="all", normalize="none", n_bins=1 << 15, chunk_size=7)
    d = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    mask = np.ones_like(d, bool)
    mask[np.arange(n), gt] = False
    exact = roc_from_distances(d[~mask], d[mask])
    approx = st.roc()
    assert approx.n_neg == n * (m - 1) and approx.n_pos == n
    assert approx.auc == pytest.approx(exact.auc, abs=2e-3)
    assert approx.eer == pytest.approx(exact.eer, abs=5e-3)


def test_negative_sampling_excludes_truth_and_mirror():
    rng = np.random.default_rng(8)
    m = 30
    gt = rng.integers(0, m, 500)
    gs = rng.integers(0, m, 500)
    gs[:50] = gt[:50]  # points on the symmetry plane
    neg = statistics_mod._sample_negatives(rng, m, gt, gs, 200)
    assert not np.any(neg == gt[:, None]) and not np.any(neg == gs[:, None])
    assert neg.min() >= 0 and neg.max() < m
    assert len(np.unique(neg)) == m  # every other vertex can be drawn
    neg1 = statistics_mod._sample_negatives(rng, m, gt, None, 200)
    assert not np.any(neg1 == gt[:, None]) and np.any(neg1 == gs[:, None])


def test_roc_near_miss_exclusion(ellipsoid, ellipsoid_geo):
    v, f, sym = ellipsoid
    rng = np.random.default_rng(9)
    desc = rng.standard_normal((len(v), 8))
    gt = np.arange(len(v))
    z = normaliser(v, f)
    st = match_statistics(desc, desc, gt, exclude_radius=0.1, geodesic=ellipsoid_geo, normaliser=z)
    tgt = st.neg_targets
    assert tgt.shape == (len(v), 100)
    dn = ellipsoid_geo.pairwise(np.repeat(gt, 100), tgt.ravel())
    assert dn.min() >= 0.1 * z
    plain = match_statistics(desc, desc, gt).neg_targets
    assert ellipsoid_geo.pairwise(np.repeat(gt, 100), plain.ravel()).min() < 0.1 * z
    assert st.roc().exclude_radius == 0.1
    with pytest.raises(ValueError, match="geodesic"):
        match_statistics(desc, desc, gt, exclude_radius=0.1)


# --------------------------------------------------------------------------------------------
# Symmetry: CQC, flips
# --------------------------------------------------------------------------------------------


def test_left_right_swap(ellipsoid, ellipsoid_geo):
    v, f, sym = ellipsoid
    rng = np.random.default_rng(10)
    desc_y = rng.standard_normal((len(v), 12))
    desc_x = desc_y[sym]  # x_i looks like the mirror image of y_i
    gt = np.arange(len(v))
    on_plane = np.mean(sym == gt)
    z = normaliser(v, f)
    assert cmc(desc_x, desc_y, gt)[0] == pytest.approx(on_plane)
    assert on_plane < 0.1
    assert cmc(desc_x, desc_y, gt, gt_sym=sym)[0] == 1.0
    nn = nearest_neighbours(desc_x, desc_y)
    np.testing.assert_array_equal(nn, sym)
    assert symmetric_flip_rate(nn, gt, sym, ellipsoid_geo, z) == 1.0
    assert mean_geodesic_error(nn, gt, ellipsoid_geo, z) > 0.3
    assert mean_geodesic_error(nn, gt, ellipsoid_geo, z, gt_sym=sym) == 0.0
    assert cqc(nn, gt, ellipsoid_geo, z, gt_sym=sym)[0] == 1.0
    assert cqc(nn, gt, ellipsoid_geo, z, gt_sym=sym, symmetric="pointwise")[0] == 1.0
    assert cqc(nn, gt, ellipsoid_geo, z)[0] == pytest.approx(on_plane)
    # the correct map: no flips, not flipped as a whole
    res = evaluate_pair(desc_y, desc_y, gt, sym, ellipsoid_geo, z)
    assert res["metrics"]["flip_rate"] == 0.0 and res["metrics"]["map_flipped"] == 0.0
    res = evaluate_pair(desc_x, desc_y, gt, sym, ellipsoid_geo, z)
    m = res["metrics"]
    assert m["map_flipped"] == 1.0 and m["flip_rate"] == 1.0
    assert m["cmc@1"] == pytest.approx(on_plane) and m["cmc_sym@1"] == 1.0
    assert m["mean_error_sym"] == 0.0 and m["cqc_sym@0"] == 1.0
    # symmetric ROC: (x, π(x)) stays a positive, so a flipped map scores about 0.75, not 1
    assert m["roc_sym_auc"] == pytest.approx(0.75, abs=0.05) and m["roc_auc"] < 0.6


def test_per_map_vs_pointwise_and_flip_exclusion():
    # 1-D "shape": vertices 0..9 on a line, mirror i -> 9 - i, geodesic |i - j|
    geo = GeodesicRows(np.abs(np.arange(10)[:, None] - np.arange(10)[None]).astype(float))
    gt = np.arange(10)
    sym = 9 - gt
    matches = gt.copy()
    matches[:3] = sym[:3]  # three flipped points
    e = geodesic_errors(matches, gt, geo, 1.0)
    np.testing.assert_allclose(e, [9, 7, 5, 0, 0, 0, 0, 0, 0, 0])
    assert mean_geodesic_error(matches, gt, geo, gt_sym=sym) == pytest.approx(2.1)  # per map: π
    assert mean_geodesic_error(matches, gt, geo, gt_sym=sym, symmetric="pointwise") == 0.0
    # mirror gaps |2i - 9| = 9, 7, 5, 3, 1, 1, 3, 5, 7, 9; exclusion 4 keeps i in {0,1,2,7,8,9}
    assert symmetric_flip_rate(matches, gt, sym, geo, 1.0, exclusion=4.0) == pytest.approx(0.5)
    assert symmetric_flip_rate(matches, gt, sym, geo, 10.0, exclusion=0.1) == pytest.approx(0.3)
    assert symmetric_flip_rate(matches, gt, sym, geo, 10.0, exclusion=0.2) == pytest.approx(3 / 8)
    assert np.isnan(symmetric_flip_rate(matches, gt, sym, geo, 1.0, exclusion=100.0))


def test_cqc_curve_and_auc():
    geo = GeodesicRows(np.abs(np.arange(100)[:, None] - np.arange(100)[None]).astype(float))
    gt = np.arange(50)
    matches = gt + np.arange(50) % 5  # errors 0..4, ten each
    curve = cqc(matches, gt, geo, 20.0, thresholds=CQC_THRESHOLDS)
    assert CQC_THRESHOLDS[50] == 0.05 and CQC_THRESHOLDS[-1] == 0.3
    assert curve[0] == pytest.approx(0.2) and curve[50] == pytest.approx(0.4)
    assert curve[200] == pytest.approx(1.0)
    ones = np.ones_like(CQC_THRESHOLDS)
    assert cqc_auc(CQC_THRESHOLDS, ones) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="normaliser"):
        cqc(matches, gt, geo, 0.0)


# --------------------------------------------------------------------------------------------
# Geodesics
# --------------------------------------------------------------------------------------------

_SOURCES = np.array([0, 17, 500, 1234, 2000])


def _rel_errors(d, v):
    ana = np.arccos(np.clip(v[_SOURCES] @ v.T, -1, 1))
    far = ana > 0.3
    return np.abs(d - ana)[far] / ana[far], d, ana


def test_sphere_heat(sphere4):
    v, f = sphere4
    rel, d, _ = _rel_errors(geodesic_matrix(v, f, _SOURCES, "heat"), v)
    assert d.shape == (5, len(v)) and d.dtype == np.float32
    assert rel.mean() < 0.02 and rel.max() < 0.05
    np.testing.assert_array_equal(d[np.arange(5), _SOURCES], 0)


def test_sphere_dijkstra(sphere4):
    v, f = sphere4
    d = dijkstra_distances(v, f, _SOURCES, dtype=np.float64)
    rel, _, ana = _rel_errors(d, v)
    # edge paths over-estimate: about 7 % on average on an icosphere, up to about 22 %
    assert rel.mean() < 0.10 and rel.max() < 0.25
    assert np.all(d >= ana - 0.01)
    np.testing.assert_allclose(geodesic_matrix(v, f, _SOURCES, "dijkstra", dtype=np.float64), d)


@pytest.mark.skipif(not HAVE_GDIST, reason="tvb-gdist (exact geodesics) not installed")
def test_sphere_exact(sphere4):
    v, f = sphere4
    rel, _, _ = _rel_errors(geodesic_matrix(v, f, _SOURCES, "exact"), v)
    assert rel.max() < 0.002


def test_sphere_edgeflip_pairwise(sphere4):
    v, f = sphere4
    rng = np.random.default_rng(11)
    a = rng.integers(0, len(v), 60)
    b = rng.integers(0, len(v), 60)
    b[0] = a[0]
    d = GeodesicSolver(v, f, "edgeflip").pairwise(a, b)
    ana = _analytic(v, a, b)
    far = ana > 0.3
    assert d[0] == 0.0
    assert np.max(np.abs(d - ana)[far] / ana[far]) < 0.002


def test_sphere_area_and_diameter():
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    assert surface_area(v, f) == pytest.approx(4 * np.pi, rel=0.03)
    assert normaliser(v, f) == pytest.approx(np.sqrt(surface_area(v, f)))
    assert normaliser(v, f, "none") == 1.0
    geo = GeodesicSolver(v, f, "heat")
    assert geo.diameter() == pytest.approx(np.pi, rel=0.05)
    assert geo.diameter("sweep") == pytest.approx(np.pi, rel=0.05)
    assert normaliser(v, f, "diameter", geodesic=geo) == pytest.approx(geo.diameter())
    with pytest.raises(ValueError, match="kind"):
        normaliser(v, f, "height")
    with pytest.raises(ValueError, match="method"):
        GeodesicSolver(v, f, "fmm")


def test_geodesic_cache_roundtrip(tmp_path, sphere4, monkeypatch):
    v, f = sphere4
    src = np.array([5, 3, 999, 3])
    cache = GeodesicCache(tmp_path / "geo")
    first = GeodesicSolver(v, f, "heat", cache=cache).rows(src)
    files = sorted(p.name for p in (tmp_path / "geo").iterdir())
    assert len(files) == 2 and not any(n.endswith(".tmp") for n in files)  # rows + sources

    def boom(self, s):
        raise AssertionError("cache miss: rows were recomputed")

    monkeypatch.setattr(GeodesicSolver, "_compute", boom)
    again = GeodesicSolver(v, f, "heat", cache=tmp_path / "geo").rows(src)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first[1], first[3])
    # another mesh or method has another key
    assert GeodesicSolver(v, f, "dijkstra").key != GeodesicSolver(v, f, "heat").key
    assert GeodesicSolver(v * 2, f).key != GeodesicSolver(v, f).key
    monkeypatch.undo()
    # a corrupt entry is a warned miss, then rewritten
    for p in (tmp_path / "geo").iterdir():
        if not p.name.endswith(".src.npy"):
            p.write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="bad geodesic cache entry"):
        redo = GeodesicSolver(v, f, "heat", cache=cache).rows(src)
    np.testing.assert_array_equal(redo, first)


def test_full_cache_entry_serves_subsets(tmp_path):
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    full = geodesic_matrix(v, f, None, "dijkstra", cache=tmp_path)
    assert full.shape == (len(v), len(v))
    assert any(p.name.endswith(".full.npy") for p in tmp_path.iterdir())
    sub = GeodesicSolver(v, f, "dijkstra", cache=tmp_path).rows(np.array([4, 1]))
    np.testing.assert_array_equal(sub, full[[4, 1]])


def test_lookups_agree(ellipsoid, ellipsoid_geo):
    v, f, sym = ellipsoid
    rng = np.random.default_rng(12)
    a, b = rng.integers(0, len(v), 300), rng.integers(0, len(v), 300)
    d_keep = ellipsoid_geo.pairwise(a, b)
    d_stream = GeodesicSolver(v, f, "heat", keep_rows=False, chunk_size=17).pairwise(a, b)
    np.testing.assert_allclose(d_keep, d_stream)
    rows = GeodesicRows(ellipsoid_geo.rows(np.unique(a)), np.unique(a))
    np.testing.assert_allclose(rows.pairwise(a, b), d_keep)
    only_a = ~np.isin(b, a)  # b is no source: the lookup uses the row of a (symmetry)
    np.testing.assert_allclose(rows.pairwise(b, a)[only_a], d_keep[only_a])
    outside = np.setdiff1d(np.arange(len(v)), a)[:2]
    with pytest.raises(KeyError, match="no geodesic row"):
        rows.pairwise(outside[:1], outside[1:])
    dense = ellipsoid_geo.rows()
    assert dense.shape == (len(v), len(v))
    np.testing.assert_allclose(geodesic_errors(b, a, dense), d_keep, rtol=1e-6)
    fn = lambda p, q: dense[p, q]  # noqa: E731 - a callable lookup
    np.testing.assert_allclose(geodesic_errors(b, a, fn), dense[a, b])


# --------------------------------------------------------------------------------------------
# Report and plots
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_results(ellipsoid, ellipsoid_geo):
    v, f, sym = ellipsoid
    rng = np.random.default_rng(13)
    base = rng.standard_normal((len(v), 10))
    shapes = ["a", "b", "c"]
    descs = {
        "perfect": {s: base for s in shapes},
        "noisy": lambda s: base + 0.3 * np.random.default_rng(ord(s)).standard_normal(base.shape),
        "mirrored": {"a": base[sym], "b": base, "c": base},
    }
    z = normaliser(v, f)
    gt = np.arange(len(v))
    pairs = [
        Pair(x, y, gt, sym, ellipsoid_geo, z, groups=("intra" if x != "a" else "inter",))
        for x, y in [("a", "b"), ("b", "c"), ("c", "b")]
    ]
    return evaluate_methods(descs, pairs, progress=False, n_negatives=20)


def test_evaluate_methods_summary(small_results):
    res: EvaluationResults = small_results
    assert res.methods == ["perfect", "noisy", "mirrored"]
    assert res.groups == ["inter", "intra"]
    s = res.summary()
    assert s["perfect"]["pairs"] == 3
    assert s["perfect"]["cmc@1"] == 1.0 and s["perfect"]["mean_error"] == 0.0
    assert s["perfect"]["cqc@0"] == 1.0 and s["perfect"]["roc_auc"] == pytest.approx(1.0)
    assert 0 < s["noisy"]["cmc@1"] < 1
    assert s["mirrored"]["map_flipped"] == pytest.approx(1 / 3)  # only the pair from "a"
    assert res.summary("inter")["mirrored"]["flip_rate"] == 1.0
    curves = res.mean_curves("noisy")
    assert curves["cmc"][1].shape == (100,) and curves["cqc"][1].shape == CQC_THRESHOLDS.shape
    assert np.all(np.diff(curves["cmc"][1]) >= 0)
    assert res.records[0].settings["geodesic"].startswith("heat")
    assert res.records[0].settings["negatives"] == "sampled"


def test_report_files(small_results, tmp_path):
    paths = small_results.write(tmp_path)
    with open(paths["curves"], newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["method", "pair", "curve", "x", "y"]
    names = {r[2] for r in rows[1:]}
    assert {"cmc", "cmc_sym", "roc", "roc_sym", "cqc", "cqc_sym", "cqc_sym_pointwise"} <= names
    back = read_curves_csv(paths["curves"])
    for method in small_results.methods:
        mine = small_results.mean_curves(method)
        for name, (x, y) in mine.items():
            np.testing.assert_allclose(back[method][name][0], x, rtol=1e-9)
            np.testing.assert_allclose(back[method][name][1], y, rtol=1e-8, atol=1e-12)
    md = paths["summary_md"].read_text()
    for token in (
        "| method |",
        "CMC@1",
        "CMC@10",
        "ROC AUC",
        "EER",
        "CQC@0.05",
        "CQC@0.10",
        "100·ē",
        "flip rate",
        "| perfect | 3 | 1.000 |",
        "## intra",
        "geodesic: heat",
    ):
        assert token in md, token
    with open(paths["summary_csv"], newline="") as fh:
        summary = list(csv.DictReader(fh))
    assert {r["group"] for r in summary} == {"all", "inter", "intra"}
    assert len(list(csv.reader(open(paths["pairs"])))) == 1 + 9


def test_plots_smoke(small_results, tmp_path):
    pytest.importorskip("matplotlib")
    from torch_awft.eval.plots import plot_matching, save_report_figures

    paths = save_report_figures(small_results, tmp_path, prefix="t_", title="ellipsoid")
    assert len(paths) == 6  # {all, inter, intra} × {exact, symmetric}
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    small_results.write_curves_csv(tmp_path / "c.csv")
    fig = plot_matching(read_curves_csv(tmp_path / "c.csv"), tmp_path / "from_csv.png", title="x")
    assert (tmp_path / "from_csv.png").stat().st_size > 1000
    assert fig.axes[1].get_xscale() == "log"
