"""Known-answer tests of torch_awft.spectral.fmaps (functional maps, ZoomOut) and map metrics.

Synthetic meshes only (no data files).  The pyFM comparisons skip when pyFM (``pip install
torch_awft[fmaps]``) is absent.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from torch_awft.eval.matching import pair_errors
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.spectral import fmaps

# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------


def _hks(evals: np.ndarray, evecs: np.ndarray, n: int = 16) -> np.ndarray:
    """Heat kernel signature (N, n) on log-spaced times (Sun et al. 2009)."""
    lam = np.asarray(evals, dtype=np.float64)
    phi = np.asarray(evecs, dtype=np.float64)
    ts = np.geomspace(4 * np.log(10) / lam[-1], 4 * np.log(10) / lam[1], n)
    return np.square(phi) @ np.exp(-np.outer(lam, ts))


def _iso(mesh, k):
    b = precompute(mesh, alphas=(), thetas=(), k=k)
    return b.evecs[0].astype(np.float64), b.evals[0], b.mass


@pytest.fixture(scope="module")
def bumpy_pair(meshes):
    """An asymmetric bumpy sphere X and a copy Y with shuffled vertices, each with its own
    isotropic bases; ``inv[i]`` is the vertex of Y that is vertex i of X."""
    v, f = meshes.icosphere(subdivisions=3)
    rng = np.random.default_rng(7)
    dirs = rng.standard_normal((6, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radial = 1 + 0.5 * v[:, 0] + (np.exp(4 * (v @ dirs.T - 1)) * rng.uniform(0.2, 0.5, 6)).sum(1)
    v = v * radial[:, None] * np.array([1.0, 1.3, 0.8])
    perm = rng.permutation(len(v))  # Y vertex j is X vertex perm[j]
    inv = np.argsort(perm)
    vy, fy = v[perm], inv[f]
    k = 40
    x, y = load_mesh(v, f), load_mesh(vy, fy)
    return SimpleNamespace(x=x, y=y, bx=_iso(x, k), by=_iso(y, k), perm=perm, inv=inv)


@pytest.fixture(scope="module")
def mirrored_human():
    """The symmetric T-pose of the synthetic human (602 vertices) and its left-right mirror
    image (x -> -x, faces re-oriented, vertices shuffled), with the paper's bases."""
    from torch_awft.data.synthetic import synthetic_template
    from torch_awft.nn.descriptors import compute_descriptor, preset_config

    v, f, sym = synthetic_template(resolution=1)
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(v))  # Y vertex j is the mirror image of X vertex perm[j]
    inv = np.argsort(perm)
    vy = (v * np.array([-1.0, 1.0, 1.0]))[perm]
    fy = inv[f[:, ::-1]]
    mx, my = load_mesh(v, f), load_mesh(vy, fy)
    cfg = preset_config("paper-awft", "aligned")
    bx, by = precompute(mx, config=cfg), precompute(my, config=cfg)
    desc = {}
    for name, preset in (("hks", "hks"), ("wks", "wks"), ("awft", "paper-awft80")):
        desc[name] = (compute_descriptor(mx, preset, bases=bx)[0],
                      compute_descriptor(my, preset, bases=by)[0])
    # X vertex i sits where Y's mirror of X vertex sym[i] sits: the orientation-preserving
    # truth is i -> inv[sym[i]]; the label map i -> inv[i] is its mirror image.
    return SimpleNamespace(mx=mx, my=my, bx=bx, by=by, desc=desc, gt=inv[sym], gt_sym=inv)


def _shape(desc, b, mesh=None, k=30, **kw):
    evecs, evals, mass = b if isinstance(b, tuple) else (b.evecs[0], b.evals[0], b.mass)
    extra = {} if mesh is None else {"vertices": mesh.vertices, "faces": mesh.faces_oriented}
    return fmaps.spectral_shape(desc, evecs, evals, mass, k=k, **extra, **kw)


# --------------------------------------------------------------------------------------------
# Known answers
# --------------------------------------------------------------------------------------------


def test_two_copies_give_identity_map_and_exact_point_map(bumpy_pair):
    p = bumpy_pair
    (ex, lx, _), (ey, ly, my) = p.bx, p.by
    np.testing.assert_allclose(lx[1:], ly[1:], rtol=1e-8)  # the same shape, simple spectrum
    assert np.min(np.diff(lx[:21])) > 1e-3 * lx[20]
    sx = _shape(_hks(lx, ex), p.bx, k=20)
    sy = _shape(_hks(ly, ey), p.by, k=20)
    c = fmaps.fmap_problem(sy, sx).solve()  # Y -> X
    # eigenfunctions agree up to sign: φ_Y[j] = s φ_X[perm[j]]
    signs = np.sign(np.sum(my[:, None] * ey[:, :20] * ex[p.perm, :20], axis=0))
    np.testing.assert_allclose(c, np.diag(signs), atol=1e-6)
    p2p = fmaps.point_map(c, sy.evecs, sx.evecs)  # for every vertex of X, its vertex on Y
    np.testing.assert_array_equal(p2p, p.inv)
    np.testing.assert_array_equal(fmaps.match_shapes(sx, sy, zoomout_to=40, zoomout_step=5),
                                  p.inv)


def test_solvers_agree_and_gradient_is_exact(bumpy_pair):
    p = bumpy_pair
    (ex, lx, _), (ey, ly, _) = p.bx, p.by
    rng = np.random.default_rng(0)
    noise = 0.05 * rng.standard_normal((len(ex), 16))
    sx = _shape(_hks(lx, ex) + noise, p.bx, mesh=p.x, k=12, orientation=True)
    sy = _shape(_hks(ly, ey), p.by, mesh=p.y, k=10, orientation=True)
    plain = fmaps.fmap_problem(sy, sx, fmaps.FmapWeights(commutativity=0.0))
    rows, exact = plain.solve("rows"), plain.solve("exact")
    np.testing.assert_allclose(rows, exact, atol=1e-10)
    full = fmaps.fmap_problem(sy, sx, fmaps.FmapWeights(orientation=1.0))
    assert full.shape == (12, 10) and full.mu[3] > 0
    c_exact, c_lbfgs = full.solve("exact"), full.solve("lbfgs", maxiter=2000)
    assert full.energy(c_lbfgs) == pytest.approx(full.energy(c_exact), rel=1e-6)
    np.testing.assert_allclose(c_exact[:, 0], full.first_column)
    # the minimiser is stationary in the free entries and no perturbation lowers E
    _, g = full.energy_and_gradient(c_exact)
    assert np.abs(g[:, 1:]).max() < 1e-9 * max(1.0, np.abs(full.hessian()[0]).max())
    pert = c_exact + 1e-3 * rng.standard_normal(c_exact.shape) * np.r_[0, np.ones(9)]
    assert full.energy(pert) > full.energy(c_exact)
    # gradient against central differences
    c = rng.standard_normal((12, 10))
    e0, g0 = full.energy_and_gradient(c)
    d = rng.standard_normal(c.shape)
    h = 1e-6
    fd = (full.energy(c + h * d) - full.energy(c - h * d)) / (2 * h)
    assert fd == pytest.approx(np.sum(g0 * d), rel=1e-6)
    hmat, gvec = full.hessian()
    quad = 0.5 * c.ravel() @ hmat @ c.ravel() - gvec @ c.ravel()
    assert e0 - quad == pytest.approx(full.energy(np.zeros_like(c)), rel=1e-9, abs=1e-12)


@pytest.fixture(scope="module")
def human_poses():
    """Two poses of one synthetic human (the truth is the identity): the shapes, their HKS
    spectral shapes (k = 10) and the functional map solved from them."""
    from torch_awft.data.synthetic import SyntheticHumans

    ds = SyntheticHumans(n_subjects=1, n_poses=2, resolution=1, seed=0)
    x, y = ds[0], ds[1]
    bx, by = _iso(x.mesh, 60), _iso(y.mesh, 60)
    sx, sy = _shape(_hks(bx[1], bx[0]), bx, k=10), _shape(_hks(by[1], by[0]), by, k=10)
    return y, sx, sy, fmaps.fmap_problem(sy, sx).solve()


def test_zoomout_refines_a_near_isometric_pair(human_poses):
    y, sx, sy, c = human_poses
    # (1) at a fixed size ZoomOut's two steps (pull-back nearest neighbours, projection)
    # alternately minimise F(T, C) = ‖Φ_X C − Π_T Φ_Y‖²_M, so F never increases
    cm, res = c, []
    for _ in range(6):
        p2p = fmaps.point_map(cm, sy.evecs, sx.evecs, adjoint=True, dtype=np.float64)
        res.append(np.sum(sx.mass[:, None] * np.square(sx.evecs[:, :10] @ cm - sy.evecs[p2p, :10])))
        cm = fmaps.fmap_from_point_map(p2p, sy.evecs[:, :10], sx.evecs[:, :10], sx.mass)
        res.append(np.sum(sx.mass[:, None] * np.square(sx.evecs[:, :10] @ cm - sy.evecs[p2p, :10])))
    assert np.all(np.diff(res) <= 1e-12 * res[0])
    # (2) growing k: the paper's objective Σ_k ‖C_kᵀC_k − I‖²/k falls several-fold and the
    # map gets closer to the truth (identity); per step the sum may rise slightly, so only the
    # end points are asserted
    cz, p2p, hist = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=50, step=2,
                                  return_history=True)
    assert cz.shape == (50, 50) and len(hist) == 21
    ks = range(10, 51, 2)
    e0 = fmaps.zoomout_energy(hist[0], sy.evecs, sx.evecs, sx.mass, ks)
    e1 = fmaps.zoomout_energy(p2p, sy.evecs, sx.evecs, sx.mass, ks)
    assert e1 < 0.1 * e0
    truth = np.arange(len(p2p))
    vy = y.mesh.vertices
    err0 = np.linalg.norm(vy[hist[0]] - vy[truth], axis=1).mean()
    err1 = np.linalg.norm(vy[p2p] - vy[truth], axis=1).mean()
    assert err1 < 0.5 * err0


def test_sampled_zoomout_matches_the_full_one(human_poses):
    y, sx, sy, c = human_poses
    full = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=50, step=2)
    # every vertex as a sample: the weighted least squares is the usual projection
    every = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=50, step=2,
                          samples=np.arange(len(sx.mass)))
    np.testing.assert_allclose(every[0], full[0], atol=1e-8)
    np.testing.assert_array_equal(every[1], full[1])
    # a quarter of the vertices: a map as good as the full one (identity is the truth)
    n = len(sx.mass)
    idx = fmaps.sample_vertices(n, n // 4)
    assert idx.size == n // 4 and np.all(np.diff(idx) > 0)
    cs, ps = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=50, step=2, samples=idx)
    assert cs.shape == (50, 50) and ps.shape == (n,)
    vy = y.mesh.vertices
    err_full = np.linalg.norm(vy[full[1]] - vy, axis=1).mean()
    err_sampled = np.linalg.norm(vy[ps] - vy, axis=1).mean()
    err_start = np.linalg.norm(vy[fmaps.point_map(c, sy.evecs, sx.evecs)] - vy, axis=1).mean()
    assert err_sampled < 0.5 * err_start and err_sampled < 1.5 * err_full
    # the settings carry it to match_shapes; too few samples for k_final is refused
    p = fmaps.match_shapes(sx, sy, zoomout_to=50, zoomout_step=2, zoomout_samples=n // 4)
    assert p.shape == (n,)
    assert fmaps.sample_vertices(n, None) is None and fmaps.sample_vertices(n, n) is None
    with pytest.raises(ValueError, match="at least k_final"):
        fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=50, step=2, samples=idx[:40])
    with pytest.raises(Exception, match="zoomout_samples"):
        fmaps.FmapSettings(zoomout_samples=0)
    with pytest.raises(Exception, match="zoomout_start"):
        fmaps.FmapSettings(zoomout_start=0)


def test_zoomout_with_features(human_poses):
    """feature_weight 0 is ZoomOut itself; a weight that dwarfs the spectral rows (scaled to
    unit mean square) gives the features' own nearest neighbours; in between, features that
    know the truth make the map better than spectral alignment alone."""
    y, sx, sy, c = human_poses
    n = len(sx.mass)
    rng = np.random.default_rng(0)
    feat_y = rng.normal(size=(n, 8))
    feat_x = feat_y + 0.3 * rng.normal(size=(n, 8))  # the truth is the identity
    kw = {"k_final": 30, "step": 5, "features_src": feat_y, "features_tgt": feat_x}
    plain = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=30, step=5)
    zero = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, feature_weight=0.0, **kw)
    np.testing.assert_array_equal(zero[1], plain[1])
    np.testing.assert_allclose(zero[0], plain[0])
    huge = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, feature_weight=1e4, **kw)[1]
    nearest = np.square(feat_x[:, None] - feat_y[None]).sum(-1).argmin(axis=1)
    np.testing.assert_array_equal(huge, nearest)
    vy = y.mesh.vertices
    err = lambda p: np.linalg.norm(vy[p] - vy, axis=1).mean()  # noqa: E731
    some = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, feature_weight=0.5, **kw)[1]
    assert err(some) < 0.8 * err(plain[1]) and err(some) < 0.8 * err(nearest)
    # samples and the adjoint variant take the features too
    idx = fmaps.sample_vertices(n, n // 2)
    ps = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, samples=idx, feature_weight=1e4, **kw)
    np.testing.assert_array_equal(ps[1], nearest)
    pa = fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, adjoint=True, feature_weight=1e4, **kw)
    np.testing.assert_array_equal(pa[1], nearest)
    with pytest.raises(ValueError, match="needs features_src and features_tgt"):
        fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=30, step=5, feature_weight=1.0)
    with pytest.raises(ValueError, match="do not fit"):
        fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=30, step=5, feature_weight=1.0,
                      features_src=feat_y[:-1], features_tgt=feat_x)
    with pytest.raises(ValueError, match="feature_weight must be >= 0"):
        fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, feature_weight=-1.0, **kw)
    with pytest.raises(Exception, match="zoomout_feature_weight"):
        fmaps.FmapSettings(zoomout_feature_weight=-0.1)


def test_zoomout_on_a_large_mesh_reports_each_iteration(human_poses, monkeypatch, caplog):
    """On 1e5 vertices ZoomOut runs for minutes: one step line per iteration and a line
    before the final all-vertex map; silent below the large-mesh size."""
    import logging

    from torch_awft import _progress

    y, sx, sy, c = human_poses
    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=c.shape[0] + 4, step=2)
    assert not caplog.records
    monkeypatch.setattr(_progress, "LARGE_MESH", len(sx.mass))
    k0 = c.shape[0]
    fmaps.zoomout(c, sy.evecs, sx.evecs, sx.mass, k_final=k0 + 4, step=2)
    lines = [r.getMessage() for r in caplog.records]
    assert [m.split(",")[0] for m in lines[:2]] == [
        f"ZoomOut {k0} -> {k0 + 4}: {i} of 2 iterations" for i in (1, 2)]
    assert lines[2] == f"ZoomOut: the point map of all {len(sx.mass)} target vertices among " \
        f"{len(sy.mass)}" and len(lines) == 3


def test_mirror_image_awft_orients_where_hks_wks_cannot(mirrored_human):
    from torch_awft.eval.geodesics import GeodesicSolver

    h = mirrored_human
    geo = GeodesicSolver(h.my.vertices, h.my.faces, method="heat")
    flip, gap = {}, {}
    for name, (dx, dy) in h.desc.items():
        sx, sy = _shape(dx, h.bx), _shape(dy, h.by)
        p2p = fmaps.match_shapes(sx, sy)
        flip[name] = pair_errors(p2p, h.gt, geo, 1.0, h.gt_sym).flip_rate(0.1)
        problem = fmaps.fmap_problem(sy, sx)  # Y -> X; its point map runs X -> Y
        e_true = problem.energy(fmaps.fmap_from_point_map(h.gt, sy.evecs[:, :30],
                                                          sx.evecs[:, :30], sx.mass))
        e_mirror = problem.energy(fmaps.fmap_from_point_map(h.gt_sym, sy.evecs[:, :30],
                                                            sx.evecs[:, :30], sx.mass))
        gap[name] = (e_mirror - e_true) / max(e_true, e_mirror)
    # isotropic descriptors cannot tell the map from its mirror image: same energy, and the
    # solved map is as often flipped as not; AWFT's oriented windows can
    for name in ("hks", "wks"):
        assert abs(gap[name]) < 0.02, gap
        assert flip[name] > 0.25, flip
    assert gap["awft"] > 0.5, gap
    assert flip["awft"] < 0.05, flip


def test_orientation_term_orients_isotropic_descriptors(mirrored_human):
    from torch_awft.eval.geodesics import GeodesicSolver

    h = mirrored_human
    geo = GeodesicSolver(h.my.vertices, h.my.faces, method="heat")
    dx, dy = h.desc["hks"]
    sx = _shape(dx, h.bx, mesh=h.mx, orientation=True)
    sy = _shape(dy, h.by, mesh=h.my, orientation=True)
    p2p = fmaps.match_shapes(sx, sy, weights=fmaps.FmapWeights(orientation=1.0))
    assert pair_errors(p2p, h.gt, geo, 1.0, h.gt_sym).flip_rate(0.1) < 0.05
    # the operators of a mirror image are the negated ones (orientation reversed)
    g = fmaps.orientation_operators(dx[:, :3], h.bx.evecs[0][:, :8], h.mx.vertices,
                                    h.mx.faces_oriented)
    np.testing.assert_allclose(g, -np.transpose(g, (0, 2, 1)), atol=1e-8 * np.abs(g).max())


def test_nearest_rows_backends_agree():
    rng = np.random.default_rng(1)
    x, y = rng.standard_normal((300, 6)), rng.standard_normal((400, 6))
    brute = np.argmin(((x[:, None] - y[None]) ** 2).sum(-1), axis=1)
    for method in ("kdtree", "brute"):
        np.testing.assert_array_equal(fmaps.nearest_rows(x, y, method=method, dtype=np.float64),
                                      brute)
    assert np.mean(fmaps.nearest_rows(x, y, method="brute") == brute) > 0.99


# --------------------------------------------------------------------------------------------
# Map metrics in the report
# --------------------------------------------------------------------------------------------


def test_evaluate_maps_reports_geodesic_metrics_only(meshes):
    from torch_awft.eval import GeodesicSolver, Pair, normaliser
    from torch_awft.eval.report import evaluate_maps

    v, f = meshes.icosphere(subdivisions=2)
    v = v * np.array([2.0, 1.0, 0.6])
    sym = np.asarray([np.argmin(np.linalg.norm(v - v[i] * [-1, 1, 1], axis=1))
                      for i in range(len(v))])
    assert np.all(sym[sym] == np.arange(len(v)))
    geo = GeodesicSolver(v, f, method="heat")
    z = normaliser(v, f)
    gt = np.arange(len(v))
    pairs = [Pair("a", "b", gt, sym, geo, z), Pair("b", "a", gt[::2], sym[::2], geo, z,
                                                   queries=np.arange(0, len(v), 2))]
    res = evaluate_maps({"exact": lambda p: gt, "mirror": {"a-b": sym, "b-a": sym}}, pairs,
                        progress=False)
    s = res.summary()
    assert s["exact"]["mean_error"] == 0.0 and s["exact"]["cqc@0"] == 1.0
    assert s["exact"]["flip_rate"] == 0.0 and s["mirror"]["flip_rate"] == 1.0
    assert s["mirror"]["map_flipped"] == 1.0 and s["mirror"]["mean_error_sym"] == 0.0
    assert np.isnan(s["exact"]["cmc@1"]) and np.isnan(s["exact"]["roc_auc"])
    md = res.markdown()
    assert "| exact | 2 | – | – |" in md and "not defined for the method" in md
    with pytest.raises(KeyError, match="no map for pair"):
        evaluate_maps({"m": {"a-b": gt}}, pairs, progress=False)


def test_parse_pipelines():
    from torch_awft.apps.correspondence import parse_pipelines

    assert parse_pipelines("nn, fmap,fmap+zoomout,nn") == ["nn", "fmap", "fmap+zoomout"]
    assert parse_pipelines(["learned-fmap:ck.pt"]) == ["learned-fmap:ck.pt"]
    with pytest.raises(ValueError, match="unknown pipeline"):
        parse_pipelines("icp")
    with pytest.raises(ValueError, match="needs a checkpoint"):
        parse_pipelines("learned-fmap")


# --------------------------------------------------------------------------------------------
# Against pyFM (same inputs, same outputs)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pyfm_inputs(bumpy_pair):
    pytest.importorskip("pyFM")
    p = bumpy_pair
    (ex, lx, mx), (ey, ly, my) = p.bx, p.by
    rng = np.random.default_rng(5)
    noise = 0.02 * rng.standard_normal((len(ex), 8))
    dx = fmaps.mass_normalize_descriptors(_hks(lx, ex, 8) + noise, mx)
    dy = fmaps.mass_normalize_descriptors(_hks(ly, ey, 8), my)
    return SimpleNamespace(p=p, dx=dx, dy=dy, k1=12, k2=10)


def test_pyfm_operators_and_energy(pyfm_inputs):
    import scipy.sparse as sp
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import geometry as geom
    from pyFM.optimize import base_functions as bf
    from pyFM.optimize.weights import legacy_taus, resolvent_mask

    t = pyfm_inputs
    (ex, lx, mx), (ey, ly, my) = t.p.bx, t.p.by
    k1, k2 = t.k1, t.k2
    # descriptor multiplication operators (pyFM's _compute_descr_op on the same arrays)
    fake = SimpleNamespace(
        mesh1=SimpleNamespace(eigenvectors=ex, A=sp.diags(mx)),
        mesh2=SimpleNamespace(eigenvectors=ey, A=sp.diags(my)),
        descr1=t.dx, descr2=t.dy, _k1=k1, _k2=k2)
    ops1, ops2 = FunctionalMapping._compute_descr_op(fake)
    np.testing.assert_allclose(fmaps.descriptor_operators(t.dx, ex[:, :k1], mx), ops1,
                               atol=1e-12)
    # orientation operators (pyFM's gradient and orientation_op, projected as in pyFM)
    v, f = t.p.x.vertices, t.p.x.faces_oriented
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ref = np.stack([
        ex[:, :k1].T @ sp.diags(mx) @ geom.get_orientation_op(
            geom.grad_f(t.dx[:, i], v, f, n), v, f, n, mx) @ ex[:, :k1]
        for i in range(t.dx.shape[1])])
    mine = fmaps.orientation_operators(t.dx, ex[:, :k1], v, f)
    np.testing.assert_allclose(mine, ref, atol=1e-10 * np.abs(ref).max())
    # the energy, its gradient and the weight scaling
    sx = fmaps.spectral_shape(t.dx, ex, lx, mx, k=k1, orientation=True, vertices=v, faces=f,
                              normalize=False)
    sy = fmaps.spectral_shape(t.dy, ey, ly, my, k=k2, orientation=True,
                              vertices=t.p.y.vertices, faces=t.p.y.faces_oriented,
                              normalize=False)
    w = fmaps.FmapWeights(descriptor=1.0, laplacian=1e-1, commutativity=1.0, orientation=0.5)
    problem = fmaps.fmap_problem(sx, sy, w)  # X -> Y, C (k2, k1) as pyFM's FM_12
    mask = resolvent_mask(lx[:k1], ly[:k2])
    np.testing.assert_allclose(problem.mask, mask, rtol=1e-12)
    ws = np.array([1.0, 1e-1, 1.0, 0.5])
    ws /= ws.sum()  # pyFM's fit() normalises the weights first
    taus = legacy_taus((k1, k2), *ws, sx.coeffs, sy.coeffs, (sx.operators, sy.operators),
                       (sx.orientation, sy.orientation), mask)
    np.testing.assert_allclose(problem.mu, ws / np.array(taus), rtol=1e-10)
    args = (*problem.mu, sx.coeffs, sy.coeffs, (sx.operators, sy.operators),
            (sx.orientation, sy.orientation), mask)
    c = np.random.default_rng(2).standard_normal((k2, k1))
    e_ref, g_ref = bf.energy_and_grad_std(c, *args)
    e, g = problem.energy_and_gradient(c)
    assert e == pytest.approx(e_ref, rel=1e-12)
    g_ref = g_ref.reshape(k2, k1)
    np.testing.assert_allclose(g[:, 1:], g_ref[:, 1:], rtol=1e-10, atol=1e-12)  # pyFM zeroes col 0


def test_pyfm_solution_and_zoomout(pyfm_inputs):
    from pyFM.optimize import base_functions as bf
    from pyFM.refine.zoomout import zoomout_refine
    from scipy.optimize import fmin_l_bfgs_b

    t = pyfm_inputs
    (ex, lx, mx), (ey, ly, my) = t.p.bx, t.p.by
    sx = fmaps.spectral_shape(t.dx, ex, lx, mx, k=t.k1, normalize=False)
    sy = fmaps.spectral_shape(t.dy, ey, ly, my, k=t.k2, normalize=False)
    problem = fmaps.fmap_problem(sx, sy)
    args = (*problem.mu, sx.coeffs, sy.coeffs, (sx.operators, sy.operators), [], problem.mask)
    x0 = np.zeros((t.k2, t.k1))
    x0[0, 0] = np.sign(ex[0, 0] * ey[0, 0]) * np.sqrt(my.sum() / mx.sum())  # pyFM's _get_x0
    ref = fmin_l_bfgs_b(bf.energy_and_grad_std, x0.ravel(), args=args, factr=10, pgtol=1e-12,
                        maxiter=20000)[0].reshape(t.k2, t.k1)
    mine = problem.solve()
    np.testing.assert_allclose(mine, ref, atol=1e-6 * np.abs(ref).max())
    # ZoomOut from the same square map, same nearest neighbours (pyFM's convention: FM_12
    # from X to Y, its point map from Y to X)
    c0 = fmaps.fmap_problem(sx, fmaps.spectral_shape(t.dy, ey, ly, my, k=t.k1,
                                                     normalize=False)).solve()
    c_ref, p_ref = zoomout_refine(c0, ex, ey, nit=5, step=3, A2=my, return_p2p=True)
    c_mine, p_mine = fmaps.zoomout(c0, ex, ey, my, k_final=t.k1 + 15, step=3,
                                   dtype=np.float64)
    np.testing.assert_array_equal(p_mine, p_ref)
    np.testing.assert_allclose(c_mine, c_ref, atol=1e-10)


# --------------------------------------------------------------------------------------------
# run_evaluation with map pipelines
# --------------------------------------------------------------------------------------------


def test_learned_pipeline_without_checkpoint_fails_clearly(tmp_path):
    from torch_awft.apps.correspondence import run_evaluation

    with pytest.raises(ValueError, match="learned-fmap"):
        run_evaluation([], [(0, 1)], ["awft"], tmp_path,
                       pipeline=f"learned-fmap:{tmp_path / 'missing.pt'}")


@pytest.mark.slow
def test_run_evaluation_map_pipelines(tmp_path):
    import json

    from torch_awft.apps.correspondence import run_evaluation
    from torch_awft.data.synthetic import SyntheticHumans
    from torch_awft.spectral.fmaps import FmapSettings

    ds = SyntheticHumans(n_subjects=1, n_poses=2, resolution=1, seed=0)
    res = run_evaluation(ds, [(0, 1), (1, 0)], ["hks"], tmp_path / "rep", cache=tmp_path / "c",
                         progress=False, plots=False, pipeline="nn,fmap,fmap+zoomout",
                         fmap_settings=FmapSettings(k=20, zoomout_to=60, zoomout_step=10))
    assert res.methods == ["hks", "hks+fmap", "hks+fmap+zoomout"]
    s = res.summary()
    assert np.isfinite(s["hks"]["cmc@1"]) and np.isnan(s["hks+fmap"]["cmc@1"])
    for m in res.methods:
        assert 0 <= s[m]["mean_error"] < 1 and 0 <= s[m]["flip_rate"] <= 1
    timing = json.loads((tmp_path / "rep" / "timing.json").read_text())
    assert set(timing["map_s_per_pair"]) == {"hks+fmap", "hks+fmap+zoomout"}
    assert timing["fmap_settings"]["zoomout_to"] == 60
    assert "hks+fmap+zoomout" in (tmp_path / "rep" / "summary.md").read_text()
    # With an orientation pipeline beside it, the plain fmap shares the shapes' operators
    # (orientation ones included) and must give the same maps.
    both = run_evaluation(ds, [(0, 1), (1, 0)], ["hks"], tmp_path / "rep2",
                          cache=tmp_path / "c", progress=False, plots=False,
                          pipeline="fmap,fmap+orient",
                          fmap_settings=FmapSettings(k=20, zoomout_to=60, zoomout_step=10))
    assert both.methods == ["hks+fmap", "hks+fmap+orient"]
    s2 = both.summary()
    for key in ("mean_error", "flip_rate"):
        assert s2["hks+fmap"][key] == s["hks+fmap"][key]
    assert 0 <= s2["hks+fmap+orient"]["mean_error"] < 1


def test_old_normalize_descriptors_name_warns_and_is_the_mass_normalisation():
    """The L²(M) normalisation was renamed (one name, one meaning); its old path still works."""
    from torch_awft.eval.matching import normalize_descriptors as column_l2

    rng = np.random.default_rng(0)
    d, m = rng.random((20, 3)), rng.random(20) + 0.5
    with pytest.warns(DeprecationWarning, match="mass_normalize_descriptors"):
        from torch_awft.spectral.fmaps import normalize_descriptors
    np.testing.assert_array_equal(normalize_descriptors(d, m),
                                  fmaps.mass_normalize_descriptors(d, m))
    # the two normalisations differ: weighted by the mass or not
    assert not np.allclose(fmaps.mass_normalize_descriptors(d, m), column_l2(d))
    with pytest.raises(AttributeError):
        fmaps.no_such_name  # noqa: B018
