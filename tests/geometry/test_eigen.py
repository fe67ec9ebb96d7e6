"""torch_awft.geometry.eigen: agreement of the methods, checks, errors, parity with the authors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from torch_awft.errors import SolverError
from torch_awft.geometry import eigen
from torch_awft.geometry.eigen import eigenpairs, eigenpairs_many

REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "reference"
OPERATORS = ["iso"] + [f"a{a}_t{t}" for a in (100, 300) for t in (45, 90, 135, 180)]


def cotangent_operators(vertices, faces):
    """NSD cotangent stiffness W (csr) and lumped mass (area/3 per incident face)."""
    v = vertices[faces]  # (F, 3 corners, 3)
    n = len(vertices)
    rows, cols, vals = [], [], []
    for i in range(3):  # corner i, opposite edge (j, o)
        j, o = (i + 1) % 3, (i + 2) % 3
        e1, e2 = v[:, j] - v[:, i], v[:, o] - v[:, i]
        cot = np.einsum("fd,fd->f", e1, e2) / np.linalg.norm(np.cross(e1, e2), axis=1)
        rows += [faces[:, j], faces[:, o]]
        cols += [faces[:, o], faces[:, j]]
        vals += [0.5 * cot, 0.5 * cot]
    off = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(n, n))
    W = (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    mass = np.bincount(faces.ravel(), np.repeat(area / 3, 3), minlength=n)
    return W, mass


def reweighted(W, seed):
    """A synthetic "anisotropic" W: off-diagonal weights scaled symmetrically, W·1 = 0 kept."""
    off = sp.triu(W, 1).tocoo()
    scale = np.random.default_rng(seed).uniform(0.3, 1.7, off.nnz)
    up = sp.csr_matrix((off.data * scale, (off.row, off.col)), shape=W.shape)
    off = up + up.T
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()


@pytest.fixture(scope="module")
def sphere():
    """Jittered icosphere (642 vertices): generic spectrum, plus the exact symmetric one."""
    s = trimesh.creation.icosphere(subdivisions=3)
    f = np.asarray(s.faces, np.int64)
    v = np.asarray(s.vertices, np.float64)
    jit = v * (1 + 0.05 * np.random.default_rng(1).standard_normal((len(v), 1)))
    return cotangent_operators(jit, f), cotangent_operators(v, f)


def at_gap(evals, k_max, rel=1e-3):
    """Largest k ≤ k_max with a relative gap > rel between λ_k and λ_{k+1}."""
    gaps = np.diff(evals[: k_max + 1]) / evals[1 : k_max + 1]
    return int(np.flatnonzero(gaps > rel)[-1]) + 1


def assert_same_pairs(lam, phi, lam_ref, phi_ref, mass, rel=1e-9, cos=1e-8):
    """Eigenvalues (k ≥ 2) relative to `rel`; eigenspaces of every cluster equal."""
    assert np.allclose(lam[1:], lam_ref[1:], rtol=rel, atol=0)
    G = phi.T @ (mass[:, None] * phi_ref)
    breaks = np.flatnonzero(np.diff(lam_ref) > 1e-6 * lam_ref[1:]) + 1
    for idx in np.split(np.arange(len(lam_ref)), breaks):
        s = np.linalg.svd(G[np.ix_(idx, idx)], compute_uv=False)
        assert s.min() >= 1 - cos, (idx, s.min())


@pytest.mark.parametrize("which", [0, 1], ids=["jittered", "symmetric"])
@pytest.mark.parametrize("method", ["eigsh", "fast", "fast-v1"])
def test_methods_agree_with_dense(sphere, which, method):
    W, mass = sphere[which]
    lam_d, phi_d = eigenpairs(W, mass, 80, method="dense")
    k = at_gap(lam_d, 60)
    lam, phi = eigenpairs(W, mass, k, method=method)
    assert lam.shape == (k,) and phi.shape == (len(mass), k)
    assert lam.dtype == phi.dtype == np.float64
    assert_same_pairs(lam, phi, lam_d[:k], phi_d[:, :k], mass)


@pytest.mark.parametrize("method", ["fast", "fast-v1"])
@pytest.mark.parametrize("k", [3, 11, 27])
def test_fast_with_k_inside_a_cluster(sphere, k, method):
    # the symmetric icosphere has eigenvalue clusters of multiplicity 3-5 that these k cut:
    # the k smallest eigenvalues are still returned, complete clusters span the same space
    W, mass = sphere[1]
    lam_d, phi_d = eigenpairs(W, mass, 40, method="dense")
    assert lam_d[k] - lam_d[k - 1] < 1e-8 * lam_d[k]
    lam, phi = eigenpairs(W, mass, k, method=method)
    kk = at_gap(lam_d, k - 1)
    np.testing.assert_allclose(lam[1:], lam_d[1:k], rtol=1e-9)
    assert_same_pairs(lam[:kk], phi[:, :kk], lam_d[:kk], phi_d[:, :kk], mass)


@pytest.mark.parametrize("method", ["dense", "eigsh", "fast", "fast-v1"])
def test_properties_and_null_mode(sphere, method):
    W, mass = sphere[0]
    lam, phi = eigenpairs(W, mass, 40, method=method)
    assert np.all(np.diff(lam) >= 0) and np.all(lam >= 0)
    assert np.abs(phi.T @ (mass[:, None] * phi) - np.eye(40)).max() < 1e-10
    assert lam[0] < 1e-10 * lam[1]  # the constant null mode, found once
    const = phi[:, 0] * np.sign(phi[0, 0]) * np.sqrt(mass.sum())
    assert np.allclose(const, 1.0, atol=1e-8)
    assert np.abs(mass @ phi[:, 1:]).max() < 1e-8  # the others are A-orthogonal to it


@pytest.mark.parametrize("hint", [1e-6, 1e6], ids=["far-below", "far-above"])
def test_fast_recovers_from_a_bad_shift_hint(sphere, hint):
    # a hint 1e6 times off λ_{0.6k}: the Sturm counts still walk the shift into the range
    W, mass = sphere[0]
    lam_d, phi_d = eigenpairs(W, mass, 80, method="dense")
    k = at_gap(lam_d, 60)
    lam, phi = eigenpairs(W, mass, k, method="fast", shift_hint=hint * lam_d[k // 2])
    assert_same_pairs(lam, phi, lam_d[:k], phi_d[:, :k], mass, rel=1e-10)


@pytest.mark.parametrize("method", ["fast", "fast-v1"])
@pytest.mark.parametrize(("planted", "match"), [(1, "did not converge"),
                                                (-1, "duplicated eigenpair")],
                         ids=["missed", "duplicated"])
def test_sturm_count_catches_a_planted_miss(sphere, monkeypatch, method, planted, match):
    # the inertia at the Sturm cut (counts ≥ k) reports one eigenvalue more (a pair the Ritz
    # values missed) or one less (a duplicated pair): never returned as a result
    W, mass = sphere[0]
    k, real = 40, eigen._factor

    def planted_factor(K, a, x, perm=None):
        lu, count = real(K, a, x, perm)
        return lu, count + planted if count is not None and count >= k else count

    monkeypatch.setattr(eigen, "_factor", planted_factor)
    with pytest.raises(SolverError, match=match):
        eigenpairs(W, mass, k, method=method)


def test_preordered_factor_solves_and_counts_as_the_plain_one(sphere):
    # the RCM renumbering is undone by the solve: same solution, same inertia
    W, mass = sphere[0]
    K = (-W).tocsr()
    x = 0.5 * (eigenpairs(W, mass, 40, method="dense")[0][[29, 30]]).sum()
    plain, count = eigen._factor(K, mass, x)
    perm = eigen._preorder(K)
    assert not np.array_equal(perm, np.arange(len(mass)))  # a real renumbering
    pre, count_pre = eigen._factor(K, mass, x, perm)
    assert count == count_pre == 30
    rhs = np.random.default_rng(0).standard_normal((len(mass), 3))
    M = K - x * sp.diags(mass)
    np.testing.assert_allclose(M @ pre.solve(rhs), rhs, atol=1e-9)
    np.testing.assert_allclose(pre.solve(rhs), plain.solve(rhs), rtol=1e-6)


def test_auto_picks_dense_or_fast(sphere, monkeypatch):
    W, mass = sphere[0]
    lam, _ = eigenpairs(W, mass, len(mass))  # k == N works (dense)
    assert lam.shape == (len(mass),) and lam[0] < 1e-10 * lam[1]
    used, real = [], eigen._solve_fast

    def spy(*args, **kwargs):
        used.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(eigen, "_solve_fast", spy)
    eigenpairs(W, mass, 30)  # N = 642 <= DENSE_MAX_N: dense
    assert not used
    monkeypatch.setattr(eigen, "DENSE_MAX_N", 100)
    eigenpairs(W, mass, 30)
    assert used == [1]


def test_many_is_independent_of_jobs(sphere):
    W, mass = sphere[0]
    ops = [W, reweighted(W, 0), reweighted(W, 1)]
    one = eigenpairs_many(ops, mass, 30, method="fast", jobs=1)
    two = eigenpairs_many(ops, mass, 30, method="fast", jobs=2)
    for (l1, p1), (l2, p2), op in zip(one, two, ops, strict=True):
        lam_d, phi_d = eigenpairs(op, mass, 30, method="dense")
        np.testing.assert_allclose(l1, l2, rtol=1e-12, atol=1e-12)
        assert_same_pairs(l1, p1, l2, p2, mass, rel=1e-12, cos=1e-10)
        assert_same_pairs(l1, p1, lam_d, phi_d, mass)


def test_bad_inputs_raise_solver_error(sphere):
    W, mass = sphere[0]
    n = len(mass)
    bad = mass.copy()
    bad[3] = 0.0
    with pytest.raises(SolverError, match=r"^mesh\.ply: .*mass"):
        eigenpairs(W, bad, 10, source="mesh.ply")
    bad[3] = -1.0
    with pytest.raises(SolverError, match="mass"):
        eigenpairs(W, bad, 10, method="fast")
    Wn = W.copy()
    Wn.data[5] = np.nan
    with pytest.raises(SolverError, match="non-finite"):
        eigenpairs(Wn, mass, 10)
    with pytest.raises(SolverError, match=r"k=643 .*N=642"):
        eigenpairs(W, mass, n + 1)
    with pytest.raises(SolverError, match="negative semidefinite"):
        eigenpairs(-W, mass, 10)
    with pytest.raises(SolverError, match="symmetric"):
        eigenpairs(W + sp.csr_matrix(([1.0], ([0], [1])), shape=(n, n)), mass, 10)
    with pytest.raises(SolverError, match="shape"):
        eigenpairs(W, mass[:-1], 10)
    with pytest.raises(SolverError, match="k < N-1"):
        eigenpairs(W, mass, n - 1, method="eigsh")


def test_solver_failures_raise_solver_error(sphere, monkeypatch):
    W, mass = sphere[0]
    zero = sp.csr_matrix(W.shape)  # W − σA singular for σ = 0
    with pytest.raises(SolverError, match=r"^sph: eigen-solve failed: eigsh: .*singular"):
        eigenpairs(zero, mass, 10, method="eigsh", sigma=0.0, source="sph")
    good = eigen._solve_dense(W, mass, 10)
    monkeypatch.setattr(eigen, "_solve_dense", lambda *a: (good[0] * 1.01, good[1]))
    with pytest.raises(SolverError, match="residual"):
        eigenpairs(W, mass, 10, method="dense")
    monkeypatch.setattr(eigen, "_solve_dense", lambda *a: (good[0], good[1] * 1.01))
    with pytest.raises(SolverError, match="orthonormal"):
        eigenpairs(W, mass, 10, method="dense")


@pytest.fixture(scope="module")
def faust():
    case = REFERENCE / "faust_tr_reg_090"
    if not (case / "operators.npz").is_file():
        pytest.skip(f"reference operators not found under {case}")
    z, e = np.load(case / "operators.npz"), np.load(case / "eigen.npz")
    n = z["mass"].size

    def op(name):
        return sp.csr_matrix((z[f"W_{name}_vals"], (z[f"W_{name}_rows"], z[f"W_{name}_cols"])),
                             shape=(n, n))

    return z["mass"], {o: op(o) for o in OPERATORS}, e


def assert_parity(lam, phi, mass, e, name):
    ref, ref_vecs = e[f"evals_{name}"], e[f"evecs_{name}"].astype(np.float64)
    np.testing.assert_allclose(lam[1:], ref[1:], rtol=1e-9, atol=0)
    assert lam[0] < 1e-10
    G = phi.T @ (mass[:, None] * ref_vecs)  # (200, 30)
    breaks = np.flatnonzero(np.diff(ref) > 1e-4 * ref[1:]) + 1
    for idx in np.split(np.arange(len(ref)), breaks):
        cols = idx[idx < ref_vecs.shape[1]]
        if cols.size:
            s = np.linalg.svd(G[np.ix_(idx, cols)], compute_uv=False)
            assert s.min() >= 1 - 1e-6, (name, idx, s.min())


@pytest.mark.parity
@pytest.mark.parametrize("method", ["fast", "fast-v1"])
def test_faust_parity_fast_all_operators(faust, method):
    mass, ops, e = faust
    results = eigenpairs_many([ops[o] for o in OPERATORS], mass, 200, method=method,
                              sources=OPERATORS)
    for name, (lam, phi) in zip(OPERATORS, results, strict=True):
        assert_parity(lam, phi, mass, e, name)


@pytest.mark.parity
def test_faust_parity_eigsh_isotropic(faust):
    mass, ops, e = faust
    assert_parity(*eigenpairs(ops["iso"], mass, 200, method="eigsh"), mass, e, "iso")


def largest_sine(phi, phi_ref, mass):
    """Largest principal-angle sine between the A-orthonormal column spaces of phi, phi_ref."""
    R = phi - phi_ref @ (phi_ref.T @ (mass[:, None] * phi))
    gram = R.T @ (mass[:, None] * R)
    return float(np.sqrt(max(0.0, np.linalg.eigvalsh(gram)[-1])))


@pytest.mark.parity
@pytest.mark.parametrize("name", ["iso", "a100_t45", "a300_t90"])
def test_faust_fast_matches_eigsh(faust, name):
    # the default solver against ARPACK on the authors' operators: eigenvalues to 1e-10,
    # the 200-dimensional eigenspaces to a principal-angle sine of 1e-8
    mass, ops, _ = faust
    lam0, phi0 = eigenpairs(ops[name], mass, 200, method="eigsh")
    lam, phi = eigenpairs(ops[name], mass, 200, method="fast")
    np.testing.assert_allclose(lam[1:], lam0[1:], rtol=1e-10, atol=0)
    assert lam[0] < 1e-10
    assert largest_sine(phi, phi0, mass) <= 1e-8
