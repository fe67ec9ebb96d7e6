"""Tests of torch_awft.geometry.functions: input functions of spec §9 and protocols §3.1, §3.4.

Data-free tests run on an icosphere with a cotangent Laplacian assembled here; parity tests
(marker ``parity``) compare with the authors' reference outputs in ``../shared/reference``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla
import trimesh

from torch_awft.errors import ConfigError
from torch_awft.geometry import functions as F

# ``../shared/reference`` beside the project, or $AWFT_REFERENCE_ROOT (e.g. from a worktree)
REF_ROOT = Path(os.environ.get("AWFT_REFERENCE_ROOT")
                or Path(__file__).resolve().parents[3] / "shared" / "reference")
CASES = ["faust_tr_reg_090", "horse"]
DEMO_WFT = [
    "geovec1",
    "geovec3",
    "geovec4",
    "geovec5",
    "geovec6",
    "Constant",
    "Fiedler",
    "ShapeIndex",
    "HKS",
    "WKS",
]


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


# --------------------------------------------------------------------------------------------
# a small mesh with a cotangent Laplacian (NSD convention, as the authors' W)
# --------------------------------------------------------------------------------------------


def cotan_operators(vertices: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """W (N,N) negative semidefinite cotangent stiffness and lumped mass (N,) = area/3 per face."""
    n = vertices.shape[0]
    rows, cols, vals = [], [], []
    area = 0.5 * np.linalg.norm(
        np.cross(
            vertices[faces[:, 1]] - vertices[faces[:, 0]],
            vertices[faces[:, 2]] - vertices[faces[:, 0]],
        ),
        axis=1,
    )
    for c in range(3):  # the corner c is opposite the edge (i, j)
        i, j, o = faces[:, (c + 1) % 3], faces[:, (c + 2) % 3], faces[:, c]
        u, v = vertices[i] - vertices[o], vertices[j] - vertices[o]
        cot = np.einsum("fd,fd->f", u, v) / np.linalg.norm(np.cross(u, v), axis=1)
        rows += [i, j]
        cols += [j, i]
        vals += [0.5 * cot, 0.5 * cot]
    w = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    w = w - sp.diags(np.asarray(w.sum(axis=1)).ravel())
    mass = np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    return w.tocsr(), mass


def dense_eigenpairs(w: sp.spmatrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    lam, phi = scipy.linalg.eigh(-w.toarray(), np.diag(mass), subset_by_index=[0, k - 1])
    return np.abs(lam), phi


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    w, mass = cotan_operators(v, f)
    lam, phi = dense_eigenpairs(w, mass, 60)
    return {"vertices": v, "faces": f, "evals": lam, "evecs": phi, "mass": mass}


@pytest.fixture(scope="module")
def ellipsoid():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    v = np.asarray(mesh.vertices, dtype=np.float64) * np.array([1.0, 1.3, 1.7])
    f = np.asarray(mesh.faces, dtype=np.int64)
    w, mass = cotan_operators(v, f)
    lam, phi = dense_eigenpairs(w, mass, 40)
    return {"vertices": v, "faces": f, "evals": lam, "evecs": phi, "mass": mass}


def scaled(d: dict, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenpairs of the same shape scaled by s: λ/s², φ/s, mass·s²."""
    return d["evals"] / s**2, d["evecs"] / s, d["mass"] * s**2


# --------------------------------------------------------------------------------------------
# data-free tests
# --------------------------------------------------------------------------------------------


def test_sphere_spectrum_sanity(sphere):
    lam = sphere["evals"]
    assert abs(lam[0]) < 1e-10
    np.testing.assert_allclose(lam[1:4], 2.0, rtol=2e-2)  # l(l+1) on the unit sphere
    np.testing.assert_allclose(lam[4:9], 6.0, rtol=3e-2)


def test_hks_constant_on_sphere(sphere):
    lam, phi, m = sphere["evals"], sphere["evecs"], sphere["mass"]
    for h in (F.hks(lam, phi, mass=m), F.hks_reference(lam, phi, m)):
        spread = h.std(axis=0) / h.mean(axis=0)
        assert h.shape == (phi.shape[0], 100)
        assert np.all(h > 0)
        assert spread.max() < 5e-2, spread.max()


def test_hks_heat_trace_normalised_integrates_to_one(sphere):
    lam, phi, m = sphere["evals"], sphere["evecs"], sphere["mass"]
    h = F.hks(lam, phi, mass=m)
    np.testing.assert_allclose((m / m.sum()) @ h, 1.0, rtol=1e-10)
    # without the unit-area conversion the columns integrate to 1 against the raw mass
    np.testing.assert_allclose(m @ F.hks(lam, phi), 1.0, rtol=1e-10)


def test_hks_default_times(sphere):
    lam, m = sphere["evals"], sphere["mass"]
    t = F.hks_default_times(lam, mass=m, n_times=7)
    s = m.sum()
    assert t.shape == (7,)
    np.testing.assert_allclose(t[0], 4 * math.log(10) / (s * lam[-1]), rtol=1e-12)
    np.testing.assert_allclose(t[-1], 4 * math.log(10) / (s * lam[1]), rtol=1e-12)
    np.testing.assert_allclose(np.diff(np.log(t)), np.log(t[1] / t[0]), rtol=1e-9)


def test_hks_explicit_times_match_formula(ellipsoid):
    lam, phi = ellipsoid["evals"], ellipsoid["evecs"]
    t = np.array([0.01, 0.1, 1.0])
    h = F.hks(lam, phi, t, normalize="none", drop_first=False)
    expect = phi**2 @ np.exp(-np.outer(lam, t))
    np.testing.assert_allclose(h, expect, rtol=1e-12)
    # heat-trace normalisation is stable for huge times (no 0/0)
    big = F.hks(lam, phi, [1e6])
    assert np.all(np.isfinite(big))


def test_scale_behaviour(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    s = 3.7
    lam2, phi2, m2 = scaled(ellipsoid, s)
    # general versions with mass: scale-invariant
    np.testing.assert_allclose(F.hks(lam2, phi2, mass=m2), F.hks(lam, phi, mass=m), rtol=1e-10)
    np.testing.assert_allclose(F.wks(lam2, phi2, mass=m2), F.wks(lam, phi, mass=m), rtol=1e-10)
    np.testing.assert_allclose(
        F.wks(lam2, phi2, mass=m2, mode="aubry_code"),
        F.wks(lam, phi, mass=m, mode="aubry_code"),
        rtol=1e-10,
    )
    for method in ("bspline", "gaussian"):
        np.testing.assert_allclose(
            F.geometry_vectors(lam2, phi2, m2, method=method),
            F.geometry_vectors(lam, phi, m, method=method),
            rtol=1e-9,
            atol=1e-12,
        )
    # without the unit-area conversion the (heat-trace normalised) HKS scales as 1/area
    np.testing.assert_allclose(F.hks(lam2, phi2), F.hks(lam, phi) / s**2, rtol=1e-10)
    # reference recipes (L1 scaling of spec §8): HKS and geovec scale as s**-4 ...
    np.testing.assert_allclose(
        F.hks_reference(lam2, phi2, m2), F.hks_reference(lam, phi, m) / s**4, rtol=1e-10
    )
    np.testing.assert_allclose(
        F.geometry_vectors_reference(lam2, phi2, m2),
        F.geometry_vectors_reference(lam, phi, m) / s**4,
        rtol=1e-9,
        atol=1e-14,
    )
    # ... and the reference WKS is not even covariant (1e-6 floor, log / 1.02)
    w1, w2 = F.wks_reference(lam, phi, m), F.wks_reference(lam2, phi2, m2) * s**4
    assert rel_l2(w2, w1) > 1e-3


def test_wks_columns_integrate_to_one(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    s = m.sum()
    for mode in ("paper", "aubry_code"):
        w = F.wks(lam, phi, mass=m, mode=mode)
        assert w.shape == (phi.shape[0], 100)
        assert np.all(w >= 0)
        np.testing.assert_allclose((m / s) @ w, 1.0, rtol=1e-10)
    # reference recipe: L1.evecs = Φ/√S, so every column integrates to 1/S
    np.testing.assert_allclose(m @ F.wks_reference(lam, phi, m), 1.0 / s, rtol=1e-10)


def test_wks_paper_grid_and_errors(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    s = m.sum()
    # the paper recipe written out: k >= 2, sigma = 7 delta, +-2 sigma margins, divided by C_e
    log_l = np.log(s * lam[1:])
    delta = (log_l[-1] - log_l[0]) / 100
    sig = 7 * delta
    e = np.linspace(log_l[0] + 2 * sig, log_l[-1] - 2 * sig, 100)
    g = np.exp(-((e[:, None] - log_l[None, :]) ** 2) / (2 * sig**2))
    expect = (s * phi[:, 1:] ** 2) @ g.T / g.sum(axis=1)
    w = F.wks(lam, phi, mass=m)
    np.testing.assert_allclose(w, expect, rtol=1e-10)
    # explicit energies only move the evaluation points, sigma stays that of the grid
    np.testing.assert_allclose(F.wks(lam, phi, e[[3, 50]], mass=m), w[:, [3, 50]], rtol=1e-10)
    wa = F.wks(lam, phi, mass=m, mode="aubry_code", n_energies=30)
    grid = F.wks_reference_grid(s * lam, 1.0, n_energies=30)  # same recipe on unit-area λ
    np.testing.assert_allclose(
        F.wks(lam, phi, grid.energies[[0, 29]], mass=m, mode="aubry_code", n_energies=30),
        wa[:, [0, 29]],
        rtol=1e-10,
    )
    w_wide = F.wks(lam, phi, e[[50]], mass=m, sigma=10 * sig)
    assert not np.allclose(w_wide[:, 0], w[:, 50])
    with pytest.raises(ValueError, match="4\\*variance"):
        F.wks(lam, phi, mass=m, n_energies=20)
    with pytest.raises(ValueError, match="mode"):
        F.wks(lam, phi, mass=m, mode="nope")


def test_wks_reference_grid_floor():
    lam = np.array([0.0, 1e-9, 2e-9, 3e-9])  # all below the 1e-6 floor, as on the horse
    g = F.wks_reference_grid(lam, 1.0, n_energies=5)
    np.testing.assert_array_equal(g.log_evals, np.log(1e-6))
    np.testing.assert_allclose(g.energies, np.linspace(np.log(1e-6), np.log(1e-6) / 1.02, 5))
    assert g.sigma == pytest.approx(6 * (g.energies[1] - g.energies[0]))


def test_cubic_bspline_values():
    np.testing.assert_allclose(
        F.cubic_bspline([0.0, 1.0, -1.0, 2.0, 2.5, 0.5]), [2 / 3, 1 / 6, 1 / 6, 0.0, 0.0, 23 / 48]
    )
    t = np.linspace(-5, 5, 101)
    np.testing.assert_allclose(sum(F.cubic_bspline(t - k) for k in range(-8, 9)), 1.0, atol=1e-14)


def test_bspline_partition_of_unity():
    lam = np.linspace(0.0, 50.0, 1001)
    b = F.bspline_basis(lam, 20)
    assert b.shape == (1001, 20)
    delta = 50.0 / 19
    inside = (lam >= delta) & (lam <= 50.0 - delta)
    np.testing.assert_allclose(b[inside].sum(axis=1), 1.0, atol=1e-13)
    np.testing.assert_allclose(b[[0, -1]].sum(axis=1), 5 / 6, atol=1e-13)  # β(0) + β(1)
    assert np.all(b >= 0)


def test_geometry_vectors_bspline(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    s = m.sum()
    p = F.geometry_vectors(lam, phi, m, n=15)
    assert p.shape == (phi.shape[0], 15)
    weights = F.bspline_basis(np.abs(lam) * s, 15).sum(axis=1)  # (K,)
    np.testing.assert_allclose(p.sum(axis=1), (s * phi**2) @ weights, rtol=1e-12)
    pn = F.geometry_vectors(lam, phi, m, n=15, normalize=True)
    np.testing.assert_allclose(np.linalg.norm(pn, axis=1), 1.0, rtol=1e-12)
    with pytest.raises(ValueError, match="method"):
        F.geometry_vectors(lam, phi, m, method="spline")


def test_geometry_vectors_gaussian_equals_reference_times_area_squared(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    g_ref = F.geometry_vectors_reference(lam, phi, m)
    assert g_ref.shape == (phi.shape[0], 150)
    g = F.geometry_vectors(lam, phi, m, method="gaussian")
    np.testing.assert_allclose(g, m.sum() ** 2 * g_ref, rtol=1e-9, atol=1e-12 * g.max())


def test_fiedler_sign_and_degeneracy(sphere, ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    f = F.fiedler(lam, phi, m)
    np.testing.assert_allclose(np.abs(f), np.abs(phi[:, 1]) / math.sqrt(m.sum()), rtol=1e-14)
    assert f[np.argmax(np.abs(f))] > 0
    flipped = phi.copy()
    flipped[:, 1] *= -1
    np.testing.assert_array_equal(F.fiedler(lam, flipped, m), f)
    with pytest.warns(UserWarning, match="repeated"):
        F.fiedler(sphere["evals"], sphere["evecs"], sphere["mass"])


def test_reference_times_count_and_range(ellipsoid):
    lam, m = ellipsoid["evals"], ellipsoid["mass"]
    t = F.hks_reference_times(lam, m)
    s = m.sum()
    assert t.shape == (100,)
    np.testing.assert_allclose(
        t[[0, -1]], [4 * math.log(10) * s / lam[-1], 4 * math.log(10) * s / lam[1]], rtol=1e-12
    )
    col = F.hks_input_function(lam, ellipsoid["evecs"], m, column=80)
    np.testing.assert_allclose(col, F.hks_reference(lam, ellipsoid["evecs"], m)[:, 79], rtol=1e-13)
    with pytest.raises(ValueError, match="column"):
        F.hks_input_function(lam, ellipsoid["evecs"], m, column=101)


def test_shape_index_sign_and_range():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=1000), rng.normal(size=1000)
    si = F.shape_index(a, b)
    assert np.all((si >= -1) & (si <= 1))
    np.testing.assert_array_equal(F.shape_index(b, a), si)  # argument order irrelevant
    kmin = np.array([1.0, 2.0, -3.0, -1.0, 0.0, 0.5, -0.5])
    kmax = np.array([2.0, 2.0, -1.0, 1.0, 1.0, 0.5, -0.5])
    si = F.shape_index(kmin, kmax)
    assert si[0] < -0.5 and si[1] == -1.0  # convex cap / convex umbilic: −1
    assert si[2] > 0.5  # concave cup
    assert si[3] == 0.0  # symmetric saddle
    assert si[4] == pytest.approx(-0.5)  # convex cylinder
    assert si[5] == -1.0 and si[6] == 1.0  # umbilics ±1
    ok = [0, 2, 3, 4]  # non-umbilic: the authors' formula literally
    expect = -(2 / np.pi) * np.arctan((kmax[ok] + kmin[ok]) / (kmax[ok] - kmin[ok]))
    np.testing.assert_allclose(si[ok], expect, rtol=1e-15)


def test_shape_index_flat_points():
    kmin = np.array([0.0, -1.0, 0.0])
    kmax = np.array([0.0, 1.0, 0.0])
    with pytest.warns(UserWarning, match="2 flat point"):
        si = F.shape_index(kmin, kmax)
    np.testing.assert_array_equal(si, [0.0, 0.0, 0.0])
    si_parity = F.shape_index(kmin, kmax, parity=True)
    assert np.isnan(si_parity[[0, 2]]).all() and si_parity[1] == 0.0


def test_curvature_functions():
    kmin, kmax = np.array([-1.0, 0.5]), np.array([2.0, 3.0])
    np.testing.assert_array_equal(F.mean_curvature(kmin, kmax), [0.5, 1.75])
    np.testing.assert_array_equal(F.gaussian_curvature(kmin, kmax), [-2.0, 1.5])
    with pytest.raises(ValueError, match="shape"):
        F.mean_curvature(kmin, kmax[:1])


def test_trivial_functions(sphere):
    v = sphere["vertices"]
    np.testing.assert_array_equal(F.constant(4), np.ones(4))
    np.testing.assert_array_equal(F.coordinates(v), v)
    nrm = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_array_equal(F.normal_components(nrm.T), nrm)  # authors' (3, N) layout
    np.testing.assert_array_equal(F.normal_components(nrm, v.shape[0]), nrm)
    with pytest.raises(ValueError, match="normals"):
        F.normal_components(nrm[:, :2])
    with pytest.raises(ValueError, match="vertices"):
        F.coordinates(v[:, :2])


def test_registry_matches_functions(sphere, ellipsoid):
    lam, phi, m, v = (ellipsoid[k] for k in ("evals", "evecs", "mass", "vertices"))
    n = v.shape[0]
    rng = np.random.default_rng(1)
    kmin, kmax = np.sort(rng.normal(size=(2, n)), axis=0)
    nrm = rng.normal(size=(n, 3))
    names = DEMO_WFT + [
        "Cmean",
        "Cgauss",
        "normal1",
        "normal2",
        "normal3",
        "x",
        "y",
        "z",
        "hks:80",
        "wks:80",
        "hks:1",
        "geovec150",
        "cmean",
        "shape_index",
        "CONSTANT",
    ]
    f = F.input_functions(
        names, evals=lam, evecs=phi, mass=m, kmin=kmin, kmax=kmax, normals=nrm.T, vertices=v
    )
    assert f.shape == (n, len(names)) and f.dtype == np.float64
    g = F.geometry_vectors_reference(lam, phi, m)
    h = F.hks_reference(lam, phi, m)
    w = F.wks_reference(lam, phi, m)
    si = F.shape_index(kmin, kmax)
    expect = np.column_stack(
        [
            g[:, 0],
            g[:, 2],
            g[:, 3],
            g[:, 4],
            g[:, 5],
            np.ones(n),
            F.fiedler(lam, phi, m),
            si,
            h[:, 79],
            w[:, 79],
            (kmin + kmax) / 2,
            kmin * kmax,
            nrm[:, 0],
            nrm[:, 1],
            nrm[:, 2],
            v[:, 0],
            v[:, 1],
            v[:, 2],
            h[:, 79],
            w[:, 79],
            h[:, 0],
            g[:, 149],
            (kmin + kmax) / 2,
            si,
            np.ones(n),
        ]
    )
    np.testing.assert_allclose(f, expect, rtol=1e-13, atol=0)
    # only what is needed: coordinates alone need no spectrum
    np.testing.assert_array_equal(F.input_functions(["z", "x"], vertices=v), v[:, [2, 0]])


def test_registry_errors(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    kw = {"evals": lam, "evecs": phi, "mass": m}
    for bad in ["geovec0", "geovec151", "HKSS", "foo", "hks:101", "geo"]:
        with pytest.raises(ConfigError, match="valid names: geovec1..geovec150") as info:
            F.input_functions([bad], **kw)
        assert isinstance(info.value, ValueError) and bad in str(info.value)
    with pytest.raises(ConfigError, match="no input functions"):
        F.input_functions([], **kw)
    with pytest.raises(ConfigError, match="strings"):
        F.input_functions([3], **kw)
    with pytest.raises(ValueError, match="'ShapeIndex' needs kmin and kmax"):
        F.input_functions(["HKS", "ShapeIndex"], **kw)
    with pytest.raises(ValueError, match="'Fiedler' needs evals, evecs and mass"):
        F.input_functions(["Fiedler"], evals=lam, evecs=phi)
    with pytest.raises(ValueError, match="'x' needs vertices"):
        F.input_functions(["x"], **kw)
    with pytest.raises(ValueError, match="'normal2' needs normals"):
        F.input_functions(["normal2"], **kw)
    with pytest.raises(ValueError, match="inconsistent"):
        F.input_functions(["Cmean"], **kw, kmin=np.zeros(3), kmax=np.ones(3))


def test_spectrum_validation(ellipsoid):
    lam, phi, m = ellipsoid["evals"], ellipsoid["evecs"], ellipsoid["mass"]
    with pytest.raises(ValueError, match="evecs must have shape"):
        F.hks(lam, phi[:, :-1])
    with pytest.raises(ValueError, match="ascending"):
        F.hks(lam[::-1], phi)
    with pytest.raises(ValueError, match="mass"):
        F.hks_reference(lam, phi, m[:-1])
    with pytest.raises(ValueError, match="mass"):
        F.fiedler(lam, phi, -m)
    with pytest.raises(ValueError, match="at least 2"):
        F.fiedler(lam[:1], phi[:, :1], m)
    # float32 eigenvectors are accepted and promoted
    assert F.hks(lam, phi.astype(np.float32), mass=m).dtype == np.float64


def test_no_torch_import():
    code = (
        "import sys; sys.modules['torch'] = None; import torch_awft.geometry.functions as f; "
        "import numpy as np; print(f.constant(2).sum())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "2.0"


# --------------------------------------------------------------------------------------------
# parity with the authors' reference outputs
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module", params=CASES)
def ref(request):
    folder = REF_ROOT / request.param
    if not (folder / "functions.npz").exists():
        pytest.skip(f"reference data not found at {folder} (see shared/reference/README.md)")
    ops = np.load(folder / "operators.npz")
    mass = ops["mass"]
    n = mass.shape[0]
    w = sp.csc_matrix((ops["W_iso_vals"], (ops["W_iso_rows"], ops["W_iso_cols"])), shape=(n, n))
    v0 = np.random.default_rng(0).standard_normal(n)
    mu, phi = sla.eigsh(w, k=200, M=sp.diags(mass), sigma=-1e-5, which="LM", v0=v0)
    lam = np.abs(mu)
    order = np.argsort(lam)
    return {
        "case": request.param,
        "evals": lam[order],
        "evecs": phi[:, order],
        "mass": mass,
        "fn": dict(np.load(folder / "functions.npz")),
        "curv": dict(np.load(folder / "curvature.npz")),
    }


@pytest.mark.parity
def test_parity_l1_evals(ref):
    fn, s = ref["fn"], ref["mass"].sum()
    l1 = ref["evals"] / s
    assert 1.0 / s == pytest.approx(float(fn["totA"]), rel=1e-14)
    assert np.max(np.abs(l1[1:] / fn["L1_evals"][1:] - 1)) < 1e-9
    assert abs(l1[0] - fn["L1_evals"][0]) < 1e-12 * l1[-1]


@pytest.mark.parity
def test_parity_geovec(ref):
    g = F.geometry_vectors_reference(ref["evals"], ref["evecs"], ref["mass"])
    assert g.shape[1] == int(ref["fn"]["geovec_total_columns"]) == 150
    for j in range(6):
        assert rel_l2(g[:, j], ref["fn"]["geovec"][:, j]) < 1e-9, j


@pytest.mark.parity
def test_parity_hks(ref):
    lam, phi, m, fn = ref["evals"], ref["evecs"], ref["mass"], ref["fn"]
    assert rel_l2(F.hks_reference_times(lam, m), fn["hks_t"]) < 1e-9
    h = F.hks_reference(lam, phi, m)
    assert rel_l2(h, fn["HKS"].astype(np.float64)) < 1e-6  # stored as float32
    assert rel_l2(h[:, 79], fn["HKS80"]) < 1e-9
    assert rel_l2(F.hks_input_function(lam, phi, m), fn["HKS80"]) < 1e-9


@pytest.mark.parity
def test_parity_wks(ref):
    lam, phi, m, fn = ref["evals"], ref["evecs"], ref["mass"], ref["fn"]
    grid = F.wks_reference_grid(lam, m)
    assert rel_l2(grid.energies, fn["wks_e"]) < 1e-9
    assert rel_l2(grid.log_evals, fn["wks_logE"]) < 1e-9
    w = F.wks_reference(lam, phi, m)
    assert rel_l2(w, fn["WKS"].astype(np.float64)) < 1e-6  # stored as float32
    assert rel_l2(w[:, 79], fn["WKS80"]) < 1e-9
    assert rel_l2(F.wks_input_function(lam, phi, m), fn["WKS80"]) < 1e-9


@pytest.mark.parity
def test_parity_fiedler(ref):
    f = F.fiedler(ref["evals"], ref["evecs"], ref["mass"])
    f_ref = ref["fn"]["Fiedler"]
    assert rel_l2(np.sign(f @ f_ref) * f, f_ref) < 1e-9


@pytest.mark.parity
def test_parity_curvature_functions(ref):
    c, fn = ref["curv"], ref["fn"]
    assert rel_l2(F.shape_index(c["Cmin"], c["Cmax"]), fn["ShapeIndex"]) < 1e-9
    assert rel_l2(F.mean_curvature(c["Cmin"], c["Cmax"]), fn["Cmean"]) < 1e-9
    assert rel_l2(F.gaussian_curvature(c["Cmin"], c["Cmax"]), fn["Cgauss"]) < 1e-9
    np.testing.assert_array_equal(fn["Constant"], F.constant(fn["Constant"].shape[0]))


@pytest.mark.parity
def test_parity_demo_registry(ref):
    lam, phi, m, fn, c = ref["evals"], ref["evecs"], ref["mass"], ref["fn"], ref["curv"]
    f = F.input_functions(
        DEMO_WFT + ["Cmean", "Cgauss", "normal3"],
        evals=lam,
        evecs=phi,
        mass=m,
        kmin=c["Cmin"],
        kmax=c["Cmax"],
        normals=c["Normal"],
    )
    expect = [fn["geovec"][:, j] for j in (0, 2, 3, 4, 5)] + [
        fn["Constant"],
        fn["Fiedler"],
        fn["ShapeIndex"],
        fn["HKS80"],
        fn["WKS80"],
        fn["Cmean"],
        fn["Cgauss"],
        c["Normal"][2],
    ]
    for q, e in enumerate(expect):
        got = f[:, q] * (np.sign(f[:, q] @ e) if DEMO_WFT[q : q + 1] == ["Fiedler"] else 1.0)
        assert rel_l2(got, e) < 1e-9, q


@pytest.mark.parity
def test_parity_gaussian_geometry_vectors(ref):
    lam, phi, m = ref["evals"], ref["evecs"], ref["mass"]
    g = F.geometry_vectors(lam, phi, m, n=150, method="gaussian")
    assert rel_l2(g[:, :6] / m.sum() ** 2, ref["fn"]["geovec"]) < 1e-9
