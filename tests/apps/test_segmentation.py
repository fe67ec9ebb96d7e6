"""Consensus segmentation (torch_awft.apps.segmentation) and its metrics (eval.segmentation).

Synthetic inputs only: no descriptors, no research data. Known answers are computed by hand in
the comments next to them.
"""

from __future__ import annotations

import subprocess
import sys
import types

import numpy as np
import pytest

from torch_awft.apps.segmentation import (
    CoAssociation,
    KMeansEnsemble,
    consensus_objective,
    consensus_segmentation,
    ensemble_atoms,
    kmeans,
    label_components,
    prepare_features,
    render_segmentation,
    segment_mesh,
    solve_consensus,
    vertex_to_face_labels,
)
from torch_awft.eval.segmentation import (
    aggregate,
    average_radius,
    consistency_errors,
    cut_discrepancy,
    cut_vertices,
    evaluate_segmentation,
    face_to_vertex_labels,
    fidelity_goodness,
    hamming_distance,
    human_baseline,
    rand_index_error,
    read_seg,
    split_face_components,
    target_n_segments,
)

# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def noisy_ensemble(truth, n_runs=40, flip=0.15, split_prob=0.5, seed=0):
    """Base clusterings of a planted partition: each run splits some groups in two and gives
    ``flip`` of the points a random label."""
    rng = np.random.default_rng(seed)
    truth = np.asarray(truth)
    n, k = truth.size, truth.max() + 1
    out = np.empty((n_runs, n), dtype=np.int64)
    for t in range(n_runs):
        lab = truth.copy()
        nxt = k
        for c in range(k):
            if rng.random() < split_prob:
                idx = np.flatnonzero(truth == c)
                lab[idx[rng.random(idx.size) < 0.5]] = nxt
                nxt += 1
        noise = rng.random(n) < flip
        lab[noise] = rng.integers(0, nxt, noise.sum())
        out[t] = lab
    return out


def fixed_ensemble(labels):
    """An EnsembleGenerator that returns fixed base labels (the plug-in interface)."""

    def gen(features, n_segments, seed):
        assert isinstance(seed, np.random.SeedSequence)
        return labels

    return gen


def grid(n=7, size=1.0):
    """Flat n×n vertex grid, 2(n-1)² faces; returns vertices, faces, face centroids."""
    t = np.linspace(0.0, size, n)
    x, y = np.meshgrid(t, t, indexing="xy")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="xy")
    a = (j * n + i).ravel()
    f = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    return v, f, v[f].mean(axis=1)


def capsule():
    import trimesh

    m = trimesh.creation.capsule(height=2.0, radius=0.5, count=[16, 16])
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def rand_index(a, b):
    return 1.0 - rand_index_error(a, b)


# --------------------------------------------------------------------------------------------
# features, k-means, atoms
# --------------------------------------------------------------------------------------------


def test_prepare_features_scalings():
    rng = np.random.default_rng(0)
    x = np.c_[rng.random((50, 3)) * [1.0, 1e3, 1e-4], np.zeros(50)]
    l2 = prepare_features(x)
    assert l2.shape == (50, 3)  # zero column dropped
    np.testing.assert_allclose(np.linalg.norm(l2, axis=0), 1.0)
    z = prepare_features(x, scaling="zscore")
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.std(axis=0), 1.0)
    assert prepare_features(x, scaling="none", drop_constant=False).shape == (50, 4)
    assert prepare_features(x, max_columns=2).shape == (50, 2)
    with pytest.raises(ValueError, match="non-finite"):
        prepare_features(np.array([[1.0, np.nan], [2.0, 3.0]]))
    with pytest.raises(ValueError, match="scaling"):
        prepare_features(x, scaling="minmax")


def test_kmeans_deterministic_and_separates_blobs():
    rng = np.random.default_rng(1)
    truth = np.repeat(np.arange(3), 40)
    x = np.array([[0, 0], [10, 0], [0, 10]])[truth] + rng.normal(size=(120, 2))
    a, ca, _ = kmeans(x, 3, rng=5)
    b, cb, _ = kmeans(x, 3, rng=5)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ca, cb)
    assert rand_index(a, truth) == 1.0


def test_ensemble_is_seeded_and_in_range():
    rng = np.random.default_rng(2)
    x = rng.random((80, 6))
    ens = KMeansEnsemble(n_runs=12)
    a = ens(x, 3, np.random.SeedSequence(7))
    b = ens(x, 3, np.random.SeedSequence(7))
    c = ens(x, 3, np.random.SeedSequence(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (12, 80)
    ks = np.array([np.unique(r).size for r in a])
    assert ks.min() >= 3 and ks.max() <= 6  # k_t ∈ {K..2K}


def test_atoms_and_coassociation():
    ens = np.array([[0, 0, 1, 1, 2], [5, 5, 5, 7, 7]])
    atom, lab, sizes = ensemble_atoms(ens)
    # label vectors (0,5) (0,5) (1,5) (1,7) (2,7): atoms {0,1}, {2}, {3}, {4}
    np.testing.assert_array_equal(atom, [0, 0, 1, 2, 3])
    np.testing.assert_array_equal(sizes, [2, 1, 1, 1])
    c = CoAssociation(lab).dense()
    expected = np.array(
        [[1.0, 0.5, 0.0, 0.0], [0.5, 1.0, 0.5, 0.0], [0.0, 0.5, 1.0, 0.5], [0.0, 0.0, 0.5, 1.0]]
    )
    np.testing.assert_allclose(c, expected)


# --------------------------------------------------------------------------------------------
# solver
# --------------------------------------------------------------------------------------------


def test_consensus_recovers_planted_partition():
    truth = np.repeat(np.arange(4), [60, 45, 30, 25])
    ens = noisy_ensemble(truth, n_runs=40, flip=0.15, seed=3)
    res = consensus_segmentation(np.zeros((truth.size, 1)), 4, ensemble=fixed_ensemble(ens),
                                 seed=0, max_iter=20_000)
    assert rand_index(res.labels, truth) > 0.97
    assert res.n_segments == 4
    assert res.confidence.min() >= 0 and res.confidence.max() <= 1


def test_consensus_on_blobs_with_default_ensemble():
    rng = np.random.default_rng(4)
    truth = np.repeat(np.arange(3), 50)
    x = rng.normal(size=(3, 8))[truth] * 4 + rng.normal(size=(150, 8))
    res = consensus_segmentation(prepare_features(x), 3, seed=1, max_iter=20_000)
    assert rand_index(res.labels, truth) > 0.97
    assert res.params["n_runs"] == 100 and res.params["ensemble"]["subspace"] == 0.5


@pytest.mark.parametrize("mode", ["sequential", "batched"])
def test_solver_stays_on_simplex_and_never_increases(mode):
    truth = np.repeat(np.arange(3), 30)
    atom, lab, sizes = ensemble_atoms(noisy_ensemble(truth, n_runs=20, flip=0.3, seed=5))
    coassoc = CoAssociation(lab)
    w = sizes.astype(float)
    # refresh_every=1 re-anchors the recorded objective to the exact J after every iteration
    sol = solve_consensus(coassoc, w, 4, seed=2, max_iter=600, refresh_every=1, mode=mode,
                          batch_size=8)
    y = sol.y
    assert y.min() >= 0.0
    np.testing.assert_allclose(y.sum(axis=0), 1.0, atol=1e-12)
    scale = abs(sol.objective[0]) + 1.0
    assert np.all(np.diff(sol.objective) <= 1e-10 * scale)
    assert sol.objective[-1] < sol.objective[0]
    assert np.all(sol.gamma > 0)
    assert sol.objective_exact == pytest.approx(sol.objective[-1], rel=1e-9, abs=1e-9)


def test_solver_step_is_the_exact_line_minimiser():
    truth = np.repeat(np.arange(2), 20)
    atom, lab, sizes = ensemble_atoms(noisy_ensemble(truth, n_runs=10, flip=0.2, seed=6))
    coassoc, w = CoAssociation(lab), sizes.astype(float)
    y0 = solve_consensus(coassoc, w, 3, seed=0, max_iter=0).y
    one = solve_consensus(coassoc, w, 3, y0=y0, max_iter=1, refresh_every=0)
    # the incremental J − 4γα + 2hα² equals the exact objective after the step
    assert one.objective[1] == pytest.approx(one.objective_exact, rel=1e-12)
    # and no other point on the same segment is lower
    i = int(np.flatnonzero(np.abs(one.y - y0).sum(axis=0) > 0)[0])
    u = int(np.argmax(one.y[:, i] - y0[:, i]))
    v = int(np.argmin(one.y[:, i] - y0[:, i]))
    alpha = one.y[u, i] - y0[u, i]
    for a in np.linspace(0.0, y0[v, i], 11):
        y = y0.copy()
        y[u, i] += a
        y[v, i] -= a
        assert consensus_objective(y, coassoc, w) >= one.objective_exact - 1e-9
    assert 0 < alpha <= y0[v, i] + 1e-15


def test_solver_converges_to_kkt_on_easy_problem():
    # two well-separated atoms groups: the solver reaches γ ≤ tol
    ens = np.array([[0] * 5 + [1] * 5] * 10)
    res = consensus_segmentation(np.zeros((10, 1)), 2, ensemble=fixed_ensemble(ens), seed=0)
    assert res.converged and res.n_atoms == 2
    np.testing.assert_array_equal(res.labels, [0] * 5 + [1] * 5)
    np.testing.assert_allclose(res.confidence, 1.0)
    assert res.soft.shape == (10, 2)


def test_seeding_is_reproducible_and_options_run():
    rng = np.random.default_rng(7)
    truth = np.repeat(np.arange(2), 30)
    x = prepare_features(rng.normal(size=(2, 4))[truth] * 3 + rng.normal(size=(60, 4)))
    ss = np.random.SeedSequence(11)
    a = consensus_segmentation(x, 2, seed=ss, max_iter=3000)
    b = consensus_segmentation(x, 2, seed=ss, max_iter=3000)  # same object: not mutated
    c = consensus_segmentation(x, 2, seed=11, max_iter=3000)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.soft_atoms, c.soft_atoms)
    ent = consensus_segmentation(x, 2, seed=11, max_iter=3000, confidence="entropy",
                                 atom_weights="area", mass=np.full(60, 0.5))
    assert ent.confidence.min() >= 0 and ent.confidence.max() <= 1
    assert ent.atom_weights.sum() == pytest.approx(60)  # area weights rescaled to sum to N
    assert rand_index(ent.labels, truth) > 0.95
    assert 0 <= a.params["unvisited_vertex_fraction"] <= 1


def test_options_are_validated():
    x = np.zeros((10, 1))
    with pytest.raises(ValueError, match="atom_weights"):
        consensus_segmentation(x, 2, atom_weights="volume")
    with pytest.raises(ValueError, match="needs mass"):
        consensus_segmentation(x, 2, atom_weights="area")
    with pytest.raises(ValueError, match="needs faces"):
        consensus_segmentation(x, 2, connectivity="split")
    with pytest.raises(ValueError, match="n_segments"):
        consensus_segmentation(x, 0)
    ens = np.arange(10)[None].repeat(3, axis=0)
    with pytest.raises(ValueError, match="max_atoms"):
        consensus_segmentation(x, 2, ensemble=fixed_ensemble(ens), max_atoms=5)


# --------------------------------------------------------------------------------------------
# label transfer and components
# --------------------------------------------------------------------------------------------


def test_vertex_face_label_rules():
    faces = np.array([[0, 1, 2], [0, 1, 3], [1, 2, 3]])
    vl = np.array([5, 5, 7, 9])
    # face 0: 5,5,7 -> 5; face 1: 5,5,9 -> 5; face 2: 5,7,9 all differ -> largest mass
    mass = np.array([1.0, 1.0, 3.0, 2.0])
    np.testing.assert_array_equal(vertex_to_face_labels(vl, faces, mass), [5, 5, 7])
    np.testing.assert_array_equal(vertex_to_face_labels(vl, faces), [5, 5, 5])  # first corner
    fl = np.array([2, 4, 4])
    areas = np.array([3.0, 1.0, 1.0])
    # vertex 0: faces 0 (3.0, label 2), 1 (1.0, label 4) -> 2; vertex 1: 2 -> 3.0, 4 -> 2.0 -> 2
    # vertex 2: faces 0, 2 -> 2; vertex 3: faces 1, 2 -> 4
    np.testing.assert_array_equal(face_to_vertex_labels(fl, faces, areas, 4), [2, 2, 2, 4])
    # tie -> lowest label
    np.testing.assert_array_equal(
        face_to_vertex_labels([2, 4, 4], faces, [2.0, 1.0, 1.0], 4), [2, 2, 2, 4]
    )


def test_label_components_and_split():
    v, f, cen = grid(7)
    x = v[:, 0]
    lab = np.where((x < 0.3) | (x > 0.7), 0, 1)  # label 0 covers two separate strips
    n_comp, comp = label_components(lab, f)
    assert n_comp == 3
    feats = np.where(lab == 0, 0.0, 1.0)[:, None]
    ens = np.repeat(lab[None], 5, axis=0)
    res = consensus_segmentation(feats, 2, faces=f, ensemble=fixed_ensemble(ens),
                                 connectivity="split")
    assert res.n_segments == 3 and res.n_components == 3
    keep = consensus_segmentation(feats, 2, faces=f, ensemble=fixed_ensemble(ens))
    assert keep.n_segments == 2 and keep.n_components == 3


def test_split_face_components():
    v, f, cen = grid(7)
    lab = np.where((cen[:, 0] < 0.3) | (cen[:, 0] > 0.7), 4, 9)  # label 4: two strips
    split = split_face_components(lab, f)
    assert np.unique(split).size == 3
    np.testing.assert_array_equal(split[cen[:, 0] < 0.3], 0)  # label 4, first patch
    np.testing.assert_array_equal(split[cen[:, 0] > 0.7], 1)
    np.testing.assert_array_equal(split[lab == 9], 2)
    ev = evaluate_segmentation(v, f, lab, [split], split_components=True)
    assert ev["ri"] == 0.0 and ev["n_segments_split"] == 3 and ev["fidelity_face"] == 1.0
    assert evaluate_segmentation(v, f, lab, [split])["ri"] > 0


# --------------------------------------------------------------------------------------------
# metrics: known answers
# --------------------------------------------------------------------------------------------

S = np.array([0, 0, 0, 1, 1, 1])
H = np.array([0, 0, 1, 1, 2, 2])


def test_identical_segmentations_score_perfectly():
    v, f, cen = grid(6)
    a = (cen[:, 0] > 0.5).astype(int) + 2 * (cen[:, 1] > 0.3)
    b = 10 - 3 * a  # a renaming of the same segmentation
    assert rand_index_error(a, b) == 0.0
    assert hamming_distance(a, b, np.ones(a.size)) == (0.0, 0.0, 0.0)
    assert consistency_errors(a, b) == (0.0, 0.0)
    assert fidelity_goodness(a, b) == (1.0, 1.0)
    assert cut_discrepancy(v, f, a, b) == 0.0
    ev = evaluate_segmentation(v, f, a, [b, a])
    for key in ("ri", "hd", "rm", "rf", "gce", "lce", "gcef", "lcef", "cd", "cd_paper"):
        assert ev[key] == pytest.approx(0.0, abs=1e-15), key
    for key in ("fidelity", "goodness", "fidelity_face", "goodness_face", "fidelity_area"):
        assert ev[key] == pytest.approx(1.0), key


def test_fidelity_goodness_hand_example():
    # overlaps M = S × H: S0 = {H0: 2, H1: 1}, S1 = {H1: 1, H2: 2}
    # Fid = (2/2 + 1/2 + 2/2) / 3 = 5/6;  Good = (2/3 + 2/3) / 2 = 2/3
    fid, good = fidelity_goodness(S, H)
    assert fid == pytest.approx(5 / 6)
    assert good == pytest.approx(2 / 3)
    # size-weighted: Σ_j max_i M_ij / 6 = 5/6, Σ_i max_j M_ij / 6 = 4/6
    assert fidelity_goodness(S, H, segment_weighting="size") == pytest.approx((5 / 6, 4 / 6))
    # over-segmentation: Goodness 1, Fidelity < 1
    fid, good = fidelity_goodness(np.arange(6), S)
    assert good == 1.0 and fid == pytest.approx(1 / 3)


def test_rand_hamming_consistency_hand_example():
    # 15 pairs; Σ C(n_i,2) = 3 + 3, Σ C(m_j,2) = 1 + 1 + 1, Σ C(n_ij,2) = 1 + 1 -> (6+3-4)/15
    assert rand_index_error(S, H) == pytest.approx(1 / 3)
    assert rand_index_error(S, H, psb_exact=True) == pytest.approx(5 / 12)  # 6·⌊5/2⌋ = 12
    # unit areas: Rm = (6 - (2+1+2))/6, Rf = (6 - (2+2))/6
    hd = hamming_distance(S, H, np.ones(6))
    assert hd.rm == pytest.approx(1 / 6) and hd.rf == pytest.approx(1 / 3)
    assert hd.hd == pytest.approx(0.25)
    # E12 per face: 1/3,1/3,2/3,2/3,1/3,1/3 (Σ 8/3); E21: 0,0,1/2,1/2,0,0 (Σ 1)
    gce, lce = consistency_errors(S, H)
    assert gce == pytest.approx(1 / 6) and lce == pytest.approx(1 / 6)
    # area version: face 5 gets area 4; E12 over S1 (area 6): faces 3: 1-1/6, 4,5: 1-5/6
    # E21: face 2: 1-1/2 (H1 area 2), face 3 likewise; H2 area 5 = S1∩H2 -> 0
    ar = np.array([1.0, 1, 1, 1, 1, 4])
    gce_a, lce_a = consistency_errors(S, H, ar)
    e12 = np.array([1 / 3, 1 / 3, 2 / 3, 5 / 6, 1 / 6, 1 / 6])
    e21 = np.array([0, 0, 0.5, 0.5, 0, 0])
    assert gce_a == pytest.approx(min(e12.sum(), e21.sum()) / 6)
    assert lce_a == pytest.approx(np.minimum(e12, e21).sum() / 6)
    # trivial segmentations give 0 (PSB convention)
    assert consistency_errors(np.zeros(6, int), H) == (0.0, 0.0)
    # area-weighted fidelity/goodness equal 1 - Rm and 1 - Rf
    fa, ga = fidelity_goodness(S, H, ar, segment_weighting="size")
    hda = hamming_distance(S, H, ar)
    assert fa == pytest.approx(1 - hda.rm) and ga == pytest.approx(1 - hda.rf)


def test_cut_discrepancy_on_a_grid():
    n = 9
    v, f, cen = grid(n)
    h = 1.0 / (n - 1)
    s1 = (cen[:, 0] > 2 * h).astype(int)  # cut along the vertex column x = 2h
    s2 = (cen[:, 0] > 4 * h).astype(int)  # cut along x = 4h
    c1 = cut_vertices(f, s1, n * n)
    np.testing.assert_array_equal(np.sort(v[c1, 0]), np.full(n, 2 * h))
    r = average_radius(v, f)
    # every cut vertex is 2 edges (2h) from the other cut
    assert cut_discrepancy(v, f, s1, s2) == pytest.approx(2 * h / r)
    assert cut_discrepancy(v, f, s1, s2, variant="paper") == pytest.approx(4 * h / r)
    assert np.isnan(cut_discrepancy(v, f, s1, np.zeros_like(s1)))
    # unit square: r̄ = mean distance to the centre = (√2 + ln(1+√2))/6 for the continuum
    assert r == pytest.approx((np.sqrt(2) + np.log(1 + np.sqrt(2))) / 6, rel=0.02)


def test_human_baseline_and_aggregate():
    v, f, cen = grid(6)
    a = (cen[:, 0] > 0.5).astype(int)
    b = (cen[:, 0] > 0.7).astype(int)
    hb = human_baseline(v, f, [a, a, b])
    assert 0 < hb["ri"] < 0.5 and hb["n_humans"] == 3
    rows = [
        {"category": "x", "ri": 0.1, "cd": float("nan")},
        {"category": "x", "ri": 0.3, "cd": 0.2},
        {"category": "y", "ri": 0.5, "cd": 0.4},
    ]
    agg = aggregate(rows, ("ri", "cd"))
    assert agg["x"]["ri"] == pytest.approx(0.2) and agg["x"]["cd"] == pytest.approx(0.2)
    assert agg["mean"]["ri"] == pytest.approx(0.35)  # mean of category values
    assert agg["mean"]["n_models"] == 3


def test_target_n_segments_rules(tmp_path):
    segs = [np.arange(k) for k in (5, 5, 8, 3)]
    assert target_n_segments(segs) == 5
    tie = [np.arange(k) for k in (4, 4, 7, 7, 6)]  # modes 4, 7; median 6 -> 7
    assert target_n_segments(tie) == 7
    assert target_n_segments(segs, "by_category", "ant") == 11
    assert target_n_segments(segs, "by_dataset") == 7
    p = tmp_path / "1_0.seg"
    p.write_text("0\n1\n1\n")
    np.testing.assert_array_equal(read_seg(p, 3), [0, 1, 1])
    with pytest.raises(ValueError, match="4 faces"):
        read_seg(p, 4)


# --------------------------------------------------------------------------------------------
# full pipeline on a synthetic mesh, rendering, wiring
# --------------------------------------------------------------------------------------------


def test_pipeline_segments_a_capsule_into_its_halves(tmp_path):
    v, f = capsule()
    rng = np.random.default_rng(0)
    z = v[:, 2]
    feats = np.c_[np.tanh(z / 0.15), 0.3 * np.tanh(z / 0.3)] + 0.05 * rng.normal(size=(len(v), 2))
    from torch_awft.geometry.laplacian import lumped_mass

    mass = lumped_mass(v, f)
    res = consensus_segmentation(prepare_features(feats), 2, faces=f, mass=mass, seed=3,
                                 atom_weights="area", max_iter=20_000)
    truth_f = (v[f].mean(axis=1)[:, 2] > 0).astype(int)
    assert res.face_labels.shape == (len(f),)
    fid, good = fidelity_goodness(res.face_labels, truth_f)
    assert fid > 0.95 and good > 0.95
    assert res.n_components == 2
    ev = evaluate_segmentation(v, f, res.face_labels, [truth_f], pred_vertex_labels=res.labels)
    assert ev["ri"] < 0.05 and ev["cd"] < 0.1
    png = render_segmentation(v, f, res.face_labels, tmp_path / "out" / "capsule.png",
                              title="capsule")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 1000


def test_segment_mesh_uses_the_descriptor_contract(monkeypatch):
    v, f = capsule()
    calls = {}

    def compute_descriptor(mesh, preset, *, frames="aligned", cache=None, jobs=1):
        calls.update(preset=preset, frames=frames, cache=cache)
        z = mesh.vertices[:, 2]
        return np.c_[np.tanh(z / 0.15) + 1.0, np.zeros_like(z)], ["a", "b"]

    fake = types.ModuleType("torch_awft.nn.descriptors")
    fake.compute_descriptor = compute_descriptor
    fake.PRESETS = {"segmentation": None}  # run_segment checks the preset name first
    monkeypatch.setitem(sys.modules, "torch_awft.nn.descriptors", fake)
    from torch_awft.geometry.mesh import load_mesh

    res = segment_mesh(load_mesh(v, f), 2, "hks", cache="somewhere", seed=0, max_iter=5000)
    assert calls == {"preset": "hks", "frames": "aligned", "cache": "somewhere"}
    assert res.params["preset"] == "hks" and res.params["n_features"] == 1  # zero col dropped
    assert res.n_segments == 2 and "descriptor" in res.timings


def test_layer_boundary_no_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import torch_awft.apps.segmentation, torch_awft.eval.segmentation\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_run_segment_command(tmp_path, monkeypatch, capsys):
    import argparse
    import json

    import trimesh

    from torch_awft.cli.segment import add_segment_arguments, run_segment

    v, f = capsule()
    mesh_path = tmp_path / "caps.off"
    trimesh.Trimesh(v, f, process=False).export(mesh_path)
    seg_path = tmp_path / "caps_0.seg"
    np.savetxt(seg_path, (v[f].mean(axis=1)[:, 2] > 0).astype(int), fmt="%d")

    def compute_descriptor(mesh, preset, *, frames="aligned", cache=None, jobs=1):
        return np.tanh(mesh.vertices[:, 2:] / 0.15), ["z"]

    fake = types.ModuleType("torch_awft.nn.descriptors")
    fake.compute_descriptor = compute_descriptor
    fake.PRESETS = {"segmentation": None}  # run_segment checks the preset name first
    monkeypatch.setitem(sys.modules, "torch_awft.nn.descriptors", fake)
    p = argparse.ArgumentParser()
    add_segment_arguments(p)
    args = p.parse_args([str(mesh_path), "--out", str(tmp_path / "o"), "--png", "--runs", "10",
                         "--max-iter", "2000", "--eval", str(seg_path)])
    assert run_segment(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    metrics = json.loads(lines[-1])
    assert metrics["k"] == 2 and metrics["ri"] < 0.05
    assert (tmp_path / "o" / "caps.seg").is_file() and (tmp_path / "o" / "caps.png").is_file()
    assert read_seg(tmp_path / "o" / "caps.seg", len(f)).max() == 1
    with np.load(tmp_path / "o" / "caps.npz") as npz:
        timings = json.loads(str(npz["timings"]))
    assert {"descriptor", "ensemble", "coassociation", "solver"} <= set(timings)
    assert not list((tmp_path / "o").glob(".*.tmp"))  # atomic writes leave no temporaries
    # A render that fails mid-write leaves neither a partial PNG nor a temporary behind.
    from torch_awft.apps import segmentation as seg_app

    def broken_savefig(self, fh, **kw):
        fh.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr("matplotlib.figure.Figure.savefig", broken_savefig)
    with pytest.raises(KeyboardInterrupt):
        seg_app.render_segmentation(v, f, np.zeros(len(f), int), tmp_path / "r" / "x.png")
    assert list((tmp_path / "r").iterdir()) == []
    bad = p.parse_args([str(tmp_path / "missing.off"), "-k", "2", "--out", str(tmp_path)])
    assert run_segment(bad) == 1


@pytest.mark.data
def test_psb_human_segmentations_are_consistent(data_root):
    """On a real PSB model (plier 201): the human baseline scores like human agreement."""
    from torch_awft.geometry.mesh import load_mesh

    psb = data_root / "PSB"
    if not (psb / "meshes" / "201.ply").is_file():
        pytest.skip(f"{psb} has no model 201")
    mesh = load_mesh(psb / "meshes" / "201.ply")
    humans = [read_seg(p, mesh.n_faces) for p in sorted((psb / "seg" / "201").glob("*.seg"))]
    assert len(humans) >= 2
    assert target_n_segments(humans) == 5
    hb = human_baseline(mesh.vertices, mesh.faces, humans[:4])
    assert 0 < hb["ri"] < 0.2 and 0 < hb["hd"] < 0.25 and 0 < hb["cd"] < 0.5
    assert hb["fidelity"] > 0.8 and hb["goodness"] > 0.8


def _benchmark_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "segmentation_psb.py"
    spec = importlib.util.spec_from_file_location("segmentation_psb", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_tables(tmp_path):
    mod = _benchmark_module()
    rows = []
    for cat, model in (("ant", 81), ("ant", 82), ("hand", 181)):
        for feat, fid in (("gps", 0.5), ("awft", 0.7)):
            r = mod._blank(cat, model, feat)
            r.update({k: 0.1 for k in mod.METRIC_KEYS}, fidelity=fid, goodness=0.9, k=5,
                     converged=True, n_atoms=100)
            rows.append(r)
    text = mod.write_tables(rows, tmp_path / "table.md", {"seed": 0})
    assert "| ant | 0.50 / 0.90 | 0.70 / 0.90 |" in text
    assert "| **mean** | 0.50 / 0.90 | 0.70 / 0.90 |" in text
    assert (tmp_path / "table.md").read_text() == text


def test_benchmark_interleaves_categories():
    mod = _benchmark_module()
    tasks = [("ant", 1), ("ant", 2), ("ant", 3), ("fish", 9), ("hand", 4), ("hand", 5)]
    order = mod.interleave_categories(tasks)
    assert sorted(order) == sorted(tasks)
    # Any prefix of the order covers the categories as evenly as the counts allow.
    assert [c for c, _ in order[:3]] == ["ant", "fish", "hand"]
    assert order[3:] == [("ant", 2), ("hand", 5), ("ant", 3)]


def test_ensemble_runs_do_not_depend_on_jobs():
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(c, 0.3, size=(60, 4)) for c in (0.0, 2.0, 4.0)])
    seed = np.random.SeedSequence(11)
    with threadpool_limits(1):
        serial = KMeansEnsemble(n_runs=7)(x, 3, seed)
    parallel = KMeansEnsemble(n_runs=7, jobs=2)(x, 3, seed)
    assert serial.shape == (7, 180) and np.array_equal(serial, parallel)
    with pytest.raises(ValueError, match="jobs"):
        KMeansEnsemble(jobs=0)


def test_benchmark_paired_comparison():
    mod = _benchmark_module()
    rows = []
    for model, (fa, fg) in enumerate([(0.9, 0.5), (0.8, 0.6), (0.7, 0.7)]):
        for feat, fid in (("awft", fa), ("gps", fg)):
            r = mod._blank("ant", model, feat)
            r.update(fidelity=fid, goodness=0.5)
            rows.append(r)
    paired = mod.paired_comparison(rows)
    assert list(paired) == ["gps"] and paired["gps"]["n_models"] == 3
    fid = paired["gps"]["fidelity"]
    assert (fid["higher"], fid["lower"]) == (2, 0)
    assert fid["mean"] == pytest.approx(0.2) and fid["lo"] <= 0.2 <= fid["hi"]
    good = paired["gps"]["goodness"]
    assert (good["higher"], good["lower"], good["mean"]) == (0, 0, 0.0)
