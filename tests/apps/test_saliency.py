"""Salient points (torch_awft.apps.saliency) and their evaluation (torch_awft.eval.saliency).

Known answers on analytic meshes: planted points on a sphere for FNE/FPE/WME, a six-spike star
for the detector, a brute-force N×N check of the window neighbourhoods.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from torch_awft.apps.saliency import (
    SaliencyPipeline,
    detect_baseline,
    detect_salient_points,
    map_specs,
    non_maximum_suppression,
    normalize_map,
    render_saliency,
    saliency_function,
    saliency_maps,
    window_local_maxima,
    window_spectrum,
)
from torch_awft.eval.saliency import (
    DEFAULT_RADII,
    MeshGeodesics,
    auc,
    build_ground_truth,
    error_curves,
    geodesic_diameter,
    load_annotations,
    load_proxy_ground_truth,
    match_points,
    read_point_file,
    summarize,
)
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute

PSB = Path(__file__).resolve().parents[3] / "shared" / "data" / "PSB"
STAR_THETAS = [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4]


def _sphere(meshes, sub: int = 3):
    v, f = meshes.icosphere(subdivisions=sub)
    return v, f


def make_star(sub: int = 4, width: float = 0.15):
    """Icosphere with six Gaussian spikes along ±x, ±y, ±z (slightly unequal, to break the
    octahedral symmetry); returns ``(vertices, faces, tip vertex ids (6,))``."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=sub)
    u = np.asarray(tm.vertices)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    dirs = np.vstack([np.eye(3), -np.eye(3)])
    amps = np.array([1.0, 0.9, 0.95, 1.05, 0.85, 1.1])
    ang = np.arccos(np.clip(u @ dirs.T, -1.0, 1.0))
    r = 1.0 + (amps * np.exp(-((ang / width) ** 2))).sum(axis=1)
    return u * r[:, None], np.asarray(tm.faces, dtype=np.int64), np.argmin(ang, axis=0)


@pytest.fixture(scope="module")
def star():
    v, f, tips = make_star()
    mesh = load_mesh(v, f, source="<star>")
    bases = precompute(mesh, alphas=(300.0,), thetas=STAR_THETAS, k=120)
    geo = MeshGeodesics(v, f)
    return mesh, bases, tips, geo


# --------------------------------------------------------------------------------------------
# Evaluation: FNE / FPE / WME, AUC, matching
# --------------------------------------------------------------------------------------------


def test_planted_points_on_sphere(meshes):
    v, f = _sphere(meshes)
    geo = MeshGeodesics(v, f)
    d_m = geo.diameter()
    assert d_m == pytest.approx(math.pi, rel=0.08)  # edge-graph Dijkstra over-estimates a bit
    gt = np.array([0, 5, 11, 40, 100, 200, 300, 500])
    gd = geo.distances(gt)

    same = error_curves(gt, gt, gt_distances=gd, diameter=d_m)
    assert np.all(same.fne == 0) and np.all(same.fpe == 0) and np.all(same.wme == 0)
    assert same.auc() == {"FNE": 0.0, "FPE": 0.0, "WME": 0.0}

    empty = error_curves(gt, [], gt_distances=gd, diameter=d_m)
    assert np.all(empty.fne == 1) and np.all(empty.wme == 1) and np.all(empty.fpe == 1)
    assert error_curves(gt, [], solver=geo, zero_division=0.0).fpe.max() == 0.0

    # shift every point to a vertex 2–3 rings away; caught exactly from r ≥ max shift
    nb = [int(np.argmin(np.where((row > 0.12) & (row < 0.3), row, np.inf))) for row in gd]
    shift = gd[np.arange(gt.size), nb] / d_m
    c = error_curves(gt, nb, gt_distances=gd, diameter=d_m)
    assert np.all(c.fne[DEFAULT_RADII >= shift.max()] == 0)
    assert np.all(c.fpe[DEFAULT_RADII >= shift.max()] == 0)
    assert np.all(c.fne[DEFAULT_RADII < shift.min()] == 1)
    mid = (DEFAULT_RADII >= shift.min()) & (DEFAULT_RADII < shift.max())
    assert np.all((c.fne[mid] > 0) & (c.fne[mid] < 1))
    assert np.all(np.diff(c.fne) <= 0)  # monotone in r

    # extra detections far away only raise the FPE
    c2 = error_curves(gt, [*gt, 600, 601], gt_distances=gd, diameter=d_m)
    assert c2.fne[-1] == 0 and c2.fpe[-1] == pytest.approx(0.2)


def test_one_to_one_matching_and_votes():
    # two GT points near one detection: only one can be matched
    d = np.array([[0.1], [0.2]])
    assert match_points(d, 0.5).tolist() == [[0, 0]]
    # greedy vs maximum cardinality
    d = np.array([[1.0, 2.0], [1.5, np.inf]])
    assert len(match_points(d, 2.0, "greedy")) == 1
    assert sorted(match_points(d, 2.0, "bipartite").tolist()) == [[0, 1], [1, 0]]
    # WME weights the misses by votes; with all votes 1 it equals FNE
    gd = np.array([[0.0, 5.0, 5.0], [5.0, 5.0, 0.0]])
    c = error_curves([0, 2], [0], gt_distances=gd, diameter=10.0, votes=[3, 1])
    assert c.fne[-1] == pytest.approx(0.5) and c.wme[-1] == pytest.approx(0.25)
    c = error_curves([0, 2], [0], gt_distances=gd, diameter=10.0)
    np.testing.assert_array_equal(c.wme, c.fne)


def test_auc_normalisation():
    r = DEFAULT_RADII
    assert r[0] == 0 and r[-1] == pytest.approx(0.12) and r.size == 121
    assert auc(np.full(r.size, 0.4), r) == pytest.approx(0.4)
    assert auc(np.full(r.size, 0.4), r, normalize=False) == pytest.approx(0.4 * 0.12)
    assert auc(1 - r / 0.12, r) == pytest.approx(0.5)  # linear 1 → 0
    # the AUC of the mean curve equals the mean of the AUCs
    gd = np.array([[0.0, 0.05, 0.3]])
    cs = [error_curves([0], [k], gt_distances=gd, diameter=1.0) for k in (0, 1, 2)]
    s = summarize(cs)
    assert s["FNE"] == pytest.approx(np.mean([c.auc()["FNE"] for c in cs]))


def test_geodesic_diameter_heat(meshes):
    v, f = _sphere(meshes, 3)
    d = geodesic_diameter(v, f, method="heat")
    assert d == pytest.approx(math.pi, rel=0.05)


# --------------------------------------------------------------------------------------------
# Loaders and ground truth
# --------------------------------------------------------------------------------------------


def test_point_file_layouts(tmp_path, meshes):
    v, f = _sphere(meshes, 2)
    n = v.shape[0]
    ids = np.array([0, 7, 33, 161])
    (tmp_path / "zero.txt").write_text("\n".join(map(str, ids)) + "\n")
    assert read_point_file(tmp_path / "zero.txt", n_vertices=n).tolist() == ids.tolist()
    one = np.array([3, 8, 34, n])  # contains N → 1-based
    (tmp_path / "one.txt").write_text("\n".join(map(str, one)))
    assert read_point_file(tmp_path / "one.txt", n_vertices=n).tolist() == (one - 1).tolist()
    # BIM layout "id x y z", 1-based: decided by the coordinates
    rows = [f"{i + 1} {x:.8f} {y:.8f} {z:.8f}" for i, (x, y, z) in zip(ids, v[ids], strict=True)]
    (tmp_path / "bim.vts").write_text("# id x y z\n" + "\n".join(rows))
    assert read_point_file(tmp_path / "bim.vts", vertices=v).tolist() == ids.tolist()
    # xyz only: snapped to the nearest vertex
    xyz = v[ids] + 1e-4
    np.savetxt(tmp_path / "xyz.txt", xyz)
    assert read_point_file(tmp_path / "xyz.txt", vertices=v).tolist() == ids.tolist()
    with pytest.raises(ValueError, match="coordinates need the mesh vertices"):
        read_point_file(tmp_path / "xyz.txt")
    # .mat with the Dutagaci variable name, 1-based forced
    from scipy.io import savemat

    savemat(tmp_path / "gt.mat", {"GT_MODEL": (ids + 1)[:, None].astype(float)})
    assert read_point_file(tmp_path / "gt.mat", n_vertices=n, index_base=1).tolist() == ids.tolist()


def test_annotations_and_voting_ground_truth(tmp_path, meshes):
    v, f = _sphere(meshes, 3)
    geo = MeshGeodesics(v, f)
    gd = geo.distances([0, 300])
    near0 = int(np.argsort(gd[0])[1])  # a neighbour of vertex 0
    marks = {"s1": [0, 300], "s2": [near0], "s3": [0, 500]}
    for s, pts in marks.items():
        (tmp_path / s).mkdir()
        (tmp_path / s / "bunny.txt").write_text("\n".join(map(str, pts)))
    ann = load_annotations(tmp_path, "bunny", n_vertices=v.shape[0], index_base=0)
    assert sorted(ann) == ["s1", "s2", "s3"]
    gt = build_ground_truth(list(ann.values()), geo, sigma=0.05, min_votes=2)
    assert gt.points.tolist() == [0] and gt.votes.tolist() == [3]
    gt1 = build_ground_truth(list(ann.values()), geo, sigma=0.05, min_votes=1)
    assert sorted(gt1.points.tolist()) == [0, 300, 500]
    # the proxy layout: root/points/<id>.txt, one annotator
    (tmp_path / "points").mkdir()
    (tmp_path / "points" / "7.txt").write_text("1\n2\n")
    assert list(load_annotations(tmp_path, 7)) == ["0"]
    with pytest.raises(FileNotFoundError, match="no interest points"):
        load_annotations(tmp_path, "missing")


@pytest.mark.skipif(not (PSB / "points").is_dir(), reason=f"{PSB} not present")
def test_proxy_ground_truth_psb():
    gt = load_proxy_ground_truth(PSB.parent, 201)
    assert gt.points.size == 7 and np.all(gt.votes == 1) and gt.n_annotators == 1
    assert "proxy" in gt.meta


# --------------------------------------------------------------------------------------------
# Building blocks of the detector
# --------------------------------------------------------------------------------------------


def _brute_support(v, phi, gh, lo):
    g = np.abs((phi * gh) @ phi.T)
    w = g >= 0.5 * g.max(axis=1, keepdims=True)
    n = v.size
    idx = np.arange(n)
    beat = w & ((v[None] > v[:, None]) | ((v[None] == v[:, None]) & (idx[None] < idx[:, None])))
    return set(np.nonzero(~beat.any(axis=1) & (v > lo))[0].tolist()), w


def test_window_maxima_match_brute_force(star):
    mesh, bases, _, _ = star
    from torch_awft.geometry.mesh.topology import unique_edges as _edges

    edges = _edges(mesh.faces)
    rng = np.random.default_rng(0)
    for op, tau in ((0, 0.0002), (2, 0.0015), (4, 0.0055)):
        phi = bases.evecs[op]
        gh = window_spectrum(bases.evals[op], bases.area, tau)
        v = rng.random(mesh.n_vertices) + phi[:, 3] ** 2  # a bumpy map
        lo = np.quantile(v, 0.2)
        want, w = _brute_support(v, phi, gh, lo)
        got = window_local_maxima(v, phi, gh, edges, min_value=lo)
        assert set(got.tolist()) == want
        assert np.all(np.diff(v[got]) <= 0)  # sorted by value
        small = window_local_maxima(v, phi, gh, edges, min_value=lo, chunk_elements=5000)
        assert small.tolist() == got.tolist()
        # the alternative reading: arg-max of v over every W(ξ)
        best = np.where(w, v[None, :], -np.inf).argmax(axis=1)
        am = window_local_maxima(v, phi, gh, edges, min_value=lo, reading="argmax")
        assert set(am.tolist()) == {int(b) for b in best if v[b] > lo}
        assert want <= set(am.tolist())


def test_normalize_map_factors():
    s = np.array([0.0, 1.0, 0.0, 0.5, 0.0, 0.05])
    out, fac = normalize_map(s, [1, 3, 5])  # 5 is below the 10 % threshold
    assert fac == pytest.approx((1 - 0.5) ** 2)
    np.testing.assert_allclose(out, s * fac)
    assert normalize_map(s, [1])[1] == 1.0  # no other maximum: M0²
    assert normalize_map(s, [1, 3], include_global_max=True)[1] == pytest.approx(0.25**2)
    out10, fac10 = normalize_map(s, [1, 3], m0=10.0)
    assert fac10 == pytest.approx(25.0) and out10.max() == pytest.approx(250.0)
    assert normalize_map(np.ones(4), [0])[1] == 0.0


def test_nms_on_sphere(meshes):
    v, f = _sphere(meshes, 3)
    geo = MeshGeodesics(v, f)
    d0 = geo.distances([0])[0]
    close = int(np.argsort(d0)[1])
    scores = np.zeros(v.shape[0])
    scores[[0, close, 300]] = [1.0, 2.0, 0.5]
    assert non_maximum_suppression([0, close, 300], scores, geo, 0.5).tolist() == [close, 300]
    assert non_maximum_suppression([0, close, 300], scores, geo, 0.0).tolist() == [close, 0, 300]


def test_saliency_function_variants(star):
    mesh = star[0]
    fe = saliency_function(mesh)  # the default: log(1 + |H|/ε) (protocols §2.1)
    assert fe.shape == (mesh.n_vertices,) and np.all(np.isfinite(fe))
    assert fe.min() >= 0
    f = saliency_function(mesh, offset="none")  # the literal log(|H| + ε)
    assert f.max() < 0  # the caveat of the module docstring: log(|H| + ε) < 0
    np.testing.assert_allclose(fe, f - f.min() + fe.min(), atol=1e-9)  # a constant shift
    fc = saliency_function(mesh, negative="clip")
    assert np.all(fc <= fe + 1e-12)
    with pytest.raises(ValueError, match="negative"):
        saliency_function(mesh, negative="bogus")


def test_maps_shape_and_norm(star):
    mesh, bases, _, _ = star
    specs = map_specs(bases, thetas=STAR_THETAS)
    assert len(specs) == 5 * 4 and specs[0].tau == 0.0002 and specs[4].tau == 0.0007
    maps = saliency_maps(mesh, bases, thetas=STAR_THETAS)
    assert maps.shape == (mesh.n_vertices, 20)
    np.testing.assert_allclose(np.linalg.norm(maps, axis=0), 1.0, rtol=1e-5)
    assert len(map_specs(bases, method="wft")) == 5
    assert len(map_specs(bases, thetas=STAR_THETAS, include_isotropic_map=True)) == 25
    iso_maps = saliency_maps(mesh, bases, method="wft")
    with_iso = saliency_maps(mesh, bases, thetas=STAR_THETAS, include_isotropic_map=True)
    np.testing.assert_allclose(iso_maps, with_iso[:, ::5], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(maps, np.delete(with_iso, np.s_[::5], axis=1), rtol=1e-6, atol=1e-12)
    with pytest.raises(KeyError):
        map_specs(bases, thetas=[0.1])


# --------------------------------------------------------------------------------------------
# The detector on a star
# --------------------------------------------------------------------------------------------


def test_detector_finds_star_tips(star):
    mesh, bases, tips, geo = star
    d_m = geo.diameter()
    pipe = SaliencyPipeline(mesh, bases, thetas=STAR_THETAS, geodesics=geo)  # default f
    res = pipe.detect("awft")
    d = geo.distances(tips)[:, res.points] / d_m  # (6, P)
    assert np.all(d.min(axis=1) <= 0.02)  # every tip has a detection on it
    assert d[:, 0].min() <= 0.02  # the strongest detection is a tip
    assert res.saliency.shape == (mesh.n_vertices,) and len(res.map_maxima) == 20
    assert np.all(np.diff(res.scores) <= 0)
    # AWFT2 suppresses more: fewer points, pairwise farther apart than 0.06 D_M
    res2 = pipe.detect("awft2")
    assert res2.points.size <= res.points.size
    dd = geo.distances(res2.points)[:, res2.points] / d_m
    assert np.all(dd[~np.eye(res2.points.size, dtype=bool)] > 0.06)
    # the isotropic WFT variant also lands on the tips
    wft = detect_salient_points(mesh, bases, method="wft")
    assert len(wft.map_specs) == 5
    assert np.all(geo.distances(tips)[:, wft.points].min(axis=1) / d_m <= 0.02)


def test_literal_input_function_prefers_flat_regions(star):
    """Documents the caveat: with ``log(|H| + ε) < 0`` the strongest detection is off the tips."""
    mesh, bases, tips, geo = star
    res = detect_salient_points(mesh, bases, thetas=STAR_THETAS,
                                function_kw={"offset": "none"})
    d = geo.distances(tips)[:, res.points] / geo.diameter()
    assert d[:, 0].min() > 0.1


@pytest.mark.parametrize("baseline", ["mean_curvature", "hks", "mesh_saliency"])
def test_baselines_find_star_tips(star, baseline):
    mesh, bases, tips, geo = star
    res = detect_baseline(mesh, bases, baseline, geodesics=geo)
    d = geo.distances(tips)[:, res.points] / geo.diameter()
    assert np.all(d.min(axis=1) <= 0.02)


def test_render_writes_png(tmp_path, meshes):
    v, f = _sphere(meshes, 2)
    out = render_saliency(
        v, f, v[:, 2], [0, 5], tmp_path / "sub" / "s.png", gt_points=[1], title="sphere"
    )
    data = Path(out).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    with pytest.raises(ValueError, match="saliency has shape"):
        render_saliency(v, f, v[:5, 0], [0], tmp_path / "bad.png")


def test_option_validation(star):
    mesh, bases, _, geo = star
    with pytest.raises(ValueError, match="'reading' must be one of"):
        SaliencyPipeline(mesh, bases, thetas=STAR_THETAS, reading="bogus", geodesics=geo)
    with pytest.raises(ValueError, match="'level' must be a number in"):
        SaliencyPipeline(mesh, bases, thetas=STAR_THETAS, level=0.0, geodesics=geo)
    with pytest.raises(ValueError, match="'setting' must be one of"):
        detect_baseline(mesh, bases, "hks", setting="awft3", geodesics=geo)
    with pytest.raises(ValueError, match="'method' must be one of"):
        detect_baseline(mesh, bases, "sift", geodesics=geo)


def test_cli_body(tmp_path, meshes):
    import argparse

    from torch_awft.cli.saliency import add_cli_arguments, cli_command

    v, f, _ = make_star(sub=3, width=0.25)
    import trimesh

    path = tmp_path / "star.ply"
    trimesh.Trimesh(v, f, process=False).export(path)
    parser = argparse.ArgumentParser()
    add_cli_arguments(parser)
    args = parser.parse_args(
        [str(path), "--method", "mean_curvature", "--k", "40", "-o", str(tmp_path / "o")]
    )
    assert cli_command(args) == 0
    pts = np.loadtxt(tmp_path / "o" / "star_points.txt", dtype=int, ndmin=1)
    assert pts.size >= 6 and np.load(tmp_path / "o" / "star_saliency.npy").shape == (v.shape[0],)
