"""The fast evaluation paths give the numbers of the plain float64 computation.

* the float32-screened distances of ``match_statistics`` against a brute-force float64
  reference (the formula of the previous implementation) on descriptors with ties, duplicates
  and near-identical rows;
* whole reports (``pairs.csv``, ``summary.md``, ``curves.csv``) of synthetic humans from the
  screened path and from the float64 block path, byte for byte;
* ``evaluate_methods(jobs=2)`` against ``jobs=1``; the ROC against the np.unique formula;
  geodesic solvers that cross processes without their rows.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from torch_awft.eval import GeodesicSolver, evaluate_methods, match_statistics
from torch_awft.eval.matching import (
    normalize_descriptors,
    roc_from_distances,
    roc_from_positive_counts,
)
from torch_awft.eval.matching import statistics as statistics_mod


def _reference(x, y, gt, gs, q):
    """matches, ranks and distances from the full float64 matrix (the old formula)."""
    x, y = normalize_descriptors(x), normalize_descriptors(y)
    xb = x[q]
    d = (np.einsum("ij,ij->i", xb, xb)[:, None] + np.einsum("ij,ij->i", y, y)[None, :])
    d -= 2.0 * (xb @ y.T)
    np.maximum(d, 0.0, out=d)
    rows = np.arange(len(q))
    cols = np.arange(d.shape[1])

    def rank(t):
        dt = d[rows, t][:, None]
        return (np.sum(d < dt, axis=1) + np.sum((d == dt) & (cols < t[:, None]), axis=1) + 1)

    return np.argmin(d, axis=1), rank(gt), rank(gs), d


def _cases():
    rng = np.random.default_rng(3)
    n = 700
    base = rng.standard_normal((n, 12))
    yield "noisy", base, base + 0.2 * rng.standard_normal(base.shape), None
    # quantised values: many exact ties in distance, broken by index
    yield "ties", np.round(rng.standard_normal((n, 4))), np.round(rng.standard_normal((n, 4))), None
    dup = base + 0.1 * rng.standard_normal(base.shape)
    dup[100:160] = dup[40]  # duplicated target rows (identical distances)
    yield "duplicates", base, dup, rng.integers(0, n, 900)
    # two tight clusters far apart (like HKS, whose neighbours differ by 1e-5 of the
    # norms): float32 cannot separate the rows of a cluster
    centre = np.where(np.arange(n)[:, None] < n // 2, 1.0, -1.0) * rng.standard_normal(30)
    near = centre + 1e-5 * rng.standard_normal((n, 30))
    yield "near-identical", near, near[::-1] + 1e-6 * rng.standard_normal(near.shape), None


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[0])
def test_screen_matches_float64_reference(case):
    _, x, y, q = case
    n = len(x)
    q = np.arange(n) if q is None else q
    rng = np.random.default_rng(0)
    gt, gs = rng.permutation(n)[q], rng.permutation(n)[q]
    st = match_statistics(x, y, gt, gt_sym=gs, queries=q, n_negatives=30)
    m, r, rs, d = _reference(x, y, gt, gs, q)
    np.testing.assert_array_equal(st.matches, m)
    np.testing.assert_array_equal(st.ranks, r)
    np.testing.assert_array_equal(st.ranks_mirror, rs)
    rows = np.arange(len(q))
    np.testing.assert_allclose(st.d_pos, np.sqrt(d[rows, gt]), rtol=1e-9, atol=1e-12)
    ref_neg = np.sqrt(d[rows[:, None], st.neg_targets])
    np.testing.assert_allclose(st.d_neg, ref_neg, rtol=1e-9, atol=1e-12)
    _assert_same_polyline(st.roc(), roc_from_distances(st.d_pos, ref_neg.ravel()))
    distinct = gs != gt
    _assert_same_polyline(st.roc(symmetric=True), roc_from_distances(
        np.concatenate([st.d_pos, st.d_pos_mirror[distinct]]),
        np.sqrt(d[rows[:, None], st.neg_targets_sym]).ravel()))


def test_repeated_queries_keep_positive_negative_ties():
    """FAUST_r repeats query vertices: a pair (x_i, y_j) can be the positive of one query and
    a sampled negative of another; both must get the same bits, as in one float64 block."""
    rng = np.random.default_rng(8)
    n, m = 300, 60
    x = rng.standard_normal((n, 7))
    y = x[:m] + 0.5 * rng.standard_normal((m, 7))
    q = rng.integers(0, n, 2000)  # many queries per vertex
    gt = rng.integers(0, m, len(q))  # one vertex, several queries, several ground truths
    gs = rng.integers(0, m, len(q))
    st = match_statistics(x, y, gt, gt_sym=gs, queries=q, n_negatives=40)
    _, _, _, d = _reference(x, y, gt, gs, q)
    rows = np.arange(len(q))
    ref_pos, ref_neg = np.sqrt(d[rows, gt]), np.sqrt(d[rows[:, None], st.neg_targets])
    # the reference ties, and the screened path reproduces them
    assert np.isin(ref_pos, ref_neg).sum() > 100
    np.testing.assert_array_equal(np.isin(st.d_pos, st.d_neg), np.isin(ref_pos, ref_neg))
    for a, b in ((st.roc(), roc_from_distances(ref_pos, ref_neg.ravel())),
                 (st.roc(symmetric=True), roc_from_distances(
                     np.concatenate([ref_pos, np.sqrt(d[rows, gs])[gs != gt]]),
                     np.sqrt(d[rows[:, None], st.neg_targets_sym]).ravel()))):
        _assert_same_polyline(a, b)


def _corners(r):
    """The points of an ROC curve without the interior points of its horizontal runs."""
    t = r.tpr
    interior = np.r_[False, (t[1:-1] == t[:-2]) & (t[1:-1] == t[2:]), False]
    return r.fpr[~interior], r.tpr[~interior]


def _assert_same_polyline(a, b):
    """``a`` (corners) traces the curve ``b`` of roc_from_distances exactly."""
    fa, ta = _corners(a)
    fb, tb = _corners(b)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(ta, tb)
    assert (a.n_pos, a.n_neg) == (b.n_pos, b.n_neg)
    assert a.auc == pytest.approx(b.auc, rel=1e-13, abs=1e-15)
    assert a.eer == pytest.approx(b.eer, rel=1e-13, abs=1e-15)
    grid = np.concatenate([[0.0], np.logspace(-5, 0, 251), b.fpr])
    np.testing.assert_array_equal(a.tpr_at(grid), b.tpr_at(grid))


@pytest.mark.parametrize("bins", [1, 4, 1 << 22])
def test_screened_roc_grid_changes_only_the_work(bins, monkeypatch):
    """The grid that places the screened negatives among the positives decides nothing: a
    single bin (every negative searched) or a very fine one give the float64 curve."""
    rng = np.random.default_rng(4)
    n = 600
    x = rng.standard_normal((n, 9))
    y = x + 0.3 * rng.standard_normal(x.shape)
    gt, gs = np.arange(n), rng.permutation(n)
    monkeypatch.setattr(statistics_mod._Grid, "BINS", bins)
    st = match_statistics(x, y, gt, gt_sym=gs, n_negatives=50)
    assert "roc" in st.extra  # the screened path
    _, _, _, d = _reference(x, y, gt, gs, np.arange(n))
    rows = np.arange(n)
    _assert_same_polyline(st.roc(), roc_from_distances(
        np.sqrt(d[rows, gt]), np.sqrt(d[rows[:, None], st.neg_targets]).ravel()))


def test_roc_from_positive_counts_traces_the_full_curve():
    """Corners from where each negative lies among the positives: the curve of
    roc_from_distances, ties between positives and negatives included."""
    rng = np.random.default_rng(11)
    for pos, neg in [(rng.random(300), rng.random(5000) + 0.2),
                     (np.round(rng.random(200) * 10), np.round(rng.random(900) * 15)),
                     (np.zeros(4), np.zeros(7)),
                     (np.array([1.0, 2.0]), np.array([0.5, 3.0, 3.0])),
                     (rng.random(50) + 2, rng.random(80))]:
        p = np.sort(pos)
        r = roc_from_positive_counts(p, np.searchsorted(p, neg, side="left"),
                                     np.searchsorted(p, neg, side="right"))
        full = roc_from_distances(pos, neg)
        _assert_same_polyline(r, full)
        # each kept threshold gives its point
        for f, t, h in zip(r.fpr, r.tpr, r.thresholds, strict=True):
            assert np.mean(neg <= h) == f and np.mean(pos <= h) == t


def test_screen_is_used_and_falls_back(monkeypatch):
    """Well-separated descriptors never form a float64 block; near-identical ones do."""
    calls = []
    real = statistics_mod.squared_distances
    monkeypatch.setattr(statistics_mod, "squared_distances",
                        lambda *a, **kw: calls.append(1) or real(*a, **kw))
    cases = {c[0]: c for c in _cases()}
    _, x, y, _ = cases["noisy"]
    match_statistics(x, y, np.arange(len(x)))
    assert not calls
    _, x, y, _ = cases["near-identical"]
    match_statistics(x, y, np.arange(len(x)))
    assert calls


def test_roc_matches_unique_formula():
    rng = np.random.default_rng(5)
    for pos, neg in [(rng.random(300), rng.random(5000) + 0.2),
                     (np.round(rng.random(200) * 10), np.round(rng.random(900) * 15)),
                     (np.zeros(4), np.zeros(7))]:
        r = roc_from_distances(pos, neg)
        p, ng = np.sort(pos), np.sort(neg)
        thr = np.unique(np.concatenate([p, ng]))
        np.testing.assert_array_equal(r.thresholds[1:], thr)
        np.testing.assert_array_equal(r.tpr[1:], np.searchsorted(p, thr, side="right") / p.size)
        np.testing.assert_array_equal(r.fpr[1:], np.searchsorted(ng, thr, side="right") / ng.size)


@pytest.fixture(scope="module")
def humans(tmp_path_factory):
    """Synthetic humans (602 vertices): AWFT and HKS descriptors, pairs with heat geodesics."""
    from torch_awft.apps.correspondence import describe_samples, evaluation_pairs
    from torch_awft.data import SyntheticHumans

    ds = SyntheticHumans(n_subjects=2, n_poses=2, resolution=1, seed=0)
    samples = [ds[i] for i in range(len(ds))]
    desc = describe_samples(samples, ["awft", "hks"], cache=tmp_path_factory.mktemp("b"),
                            progress=False)
    idx = [(0, 1), (2, 1), (3, 1), (1, 2), (0, 3)]
    pairs = evaluation_pairs(samples, idx, geodesic_cache=tmp_path_factory.mktemp("g"))
    return desc, pairs, samples


@pytest.fixture
def one_thread(one_torch_thread):
    """One BLAS and one torch thread here, as in the worker processes: the same arithmetic,
    so that "the same arrays" can be checked bit for bit on a machine with several cores."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield


def test_describe_jobs_give_the_serial_descriptors(humans, tmp_path, one_thread):
    from torch_awft.apps.correspondence import describe_samples

    _, _, samples = humans
    desc = describe_samples(samples, ["awft", "hks"], cache=tmp_path / "serial", progress=False)
    par = describe_samples(samples, ["awft", "hks"], cache=tmp_path / "jobs", progress=False,
                           jobs=2)
    for m in ("awft", "hks"):
        assert par[m].keys() == desc[m].keys()
        for k in desc[m]:
            np.testing.assert_array_equal(par[m][k], desc[m][k])


def test_report_same_as_float64_path(humans, tmp_path, monkeypatch):
    desc, pairs, _ = humans
    new = evaluate_methods(desc, pairs, progress=False)
    new.write(tmp_path / "new")
    monkeypatch.setattr(statistics_mod, "_SCREEN_MAX_OPEN", -1)  # every pair in float64 blocks
    old = evaluate_methods(desc, pairs, progress=False)
    old.write(tmp_path / "old")
    for f in ("pairs.csv", "summary.csv", "summary.md", "curves.csv"):
        assert (tmp_path / "new" / f).read_bytes() == (tmp_path / "old" / f).read_bytes(), f
    s = new.summary()["awft"]
    assert 0 < s["cmc@1"] <= 1 and 0.5 < s["roc_auc"] <= 1 and s["mean_error"] > 0


def test_jobs_give_the_serial_records(humans, one_thread):
    desc, pairs, _ = humans
    serial = evaluate_methods(desc, pairs, progress=False)
    par = evaluate_methods(desc, pairs, progress=False, jobs=2)
    assert [(r.method, r.pair) for r in par.records] == [(r.method, r.pair)
                                                         for r in serial.records]
    for a, b in zip(serial.records, par.records, strict=True):
        assert a.metrics.keys() == b.metrics.keys()
        np.testing.assert_array_equal(list(a.metrics.values()), list(b.metrics.values()))
        for k in a.curves:
            np.testing.assert_array_equal(a.curves[k][1], b.curves[k][1])
    with pytest.raises(ValueError, match="mapping"):
        evaluate_methods({"f": lambda s: desc["awft"][s]}, pairs, progress=False, jobs=2)


def test_solver_pickles_without_rows_and_serves_full_rows():
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    s = GeodesicSolver(v, f, "heat")
    full = s.rows()
    back = pickle.loads(pickle.dumps(s))
    assert len(back._src) == 0 and back.key == s.key
    rng = np.random.default_rng(1)
    a, b = rng.integers(0, len(v), 50), rng.integers(0, len(v), 50)
    expect = full[a, b].astype(np.float64)
    expect[a == b] = 0.0
    np.testing.assert_array_equal(s.pairwise(a, b), expect)  # all rows held
    np.testing.assert_allclose(back.pairwise(a, b), expect)  # recomputed after unpickling


def test_negatives_memo_gives_the_fresh_draw():
    rng = np.random.default_rng(2)
    x, y = rng.standard_normal((200, 5)), rng.standard_normal((150, 5))
    gt, gs = rng.integers(0, 150, 200), rng.integers(0, 150, 200)
    statistics_mod._NEGATIVES_MEMO.clear()
    fresh = match_statistics(x, y, gt, gt_sym=gs, n_negatives=20, seed=3)
    again = match_statistics(x * 2, y, gt, gt_sym=gs, n_negatives=20, seed=3)  # from the memo
    np.testing.assert_array_equal(fresh.neg_targets, again.neg_targets)
    np.testing.assert_array_equal(fresh.neg_targets_sym, again.neg_targets_sym)
    other = match_statistics(x, y, gt, gt_sym=gs, n_negatives=20, seed=4)
    assert not np.array_equal(other.neg_targets, fresh.neg_targets)
    shifted = match_statistics(x, y, (gt + 1) % 150, gt_sym=gs, n_negatives=20, seed=3)
    assert not np.array_equal(shifted.neg_targets, fresh.neg_targets)
    statistics_mod._NEGATIVES_MEMO.clear()
    np.testing.assert_array_equal(
        match_statistics(x * 2, y, gt, gt_sym=gs, n_negatives=20, seed=3).neg_targets,
        fresh.neg_targets)
