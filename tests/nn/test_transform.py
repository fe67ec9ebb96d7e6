"""Tests of torch_awft.nn.transform against a literal N×N numpy implementation of spec §10."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import torch

from torch_awft.nn._chunks import _chunk_plan, _flush_subnormal
from torch_awft.nn.transform import (
    DEFAULT_CHUNK_ELEMENTS,
    awft_coefficients,
    channel_labels,
    heat_window,
    modulation_matrices,
    normalize_channels,
    rbf_log_modulation,
    total_weighted_power,
    translated_windows,
    twp_weights,
)

torch.set_num_threads(1)


# ---------------------------------------------------------------------------------------------
# A small random "shape" and the literal reference (test-only code)
# ---------------------------------------------------------------------------------------------


def random_laplacian(rng: np.random.Generator, n: int) -> np.ndarray:
    """Graph Laplacian (PSD, L·1 = 0) of a connected random graph: ring + random chords."""
    w = np.zeros((n, n))
    idx = np.arange(n)
    w[idx, (idx + 1) % n] = rng.uniform(0.5, 2.0, n)
    for _ in range(2 * n):
        i, j = rng.integers(0, n, 2)
        if i != j:
            w[i, j] = rng.uniform(0.1, 1.0)
    w = w + w.T
    return np.diag(w.sum(1)) - w


def random_shape(seed: int = 0, n: int = 60, k: int = 20, n_ops: int = 2):
    """``(evecs (O,N,K), evals (O,K), mass (N,))``: A-orthonormal generalised eigenpairs."""
    rng = np.random.default_rng(seed)
    mass = rng.uniform(0.5, 1.5, n) * (2.0 / n)
    evecs, evals = [], []
    for _ in range(n_ops):
        lam, phi = scipy.linalg.eigh(random_laplacian(rng, n), np.diag(mass))
        evals.append(np.abs(lam[:k]))
        evecs.append(phi[:, :k])
    return np.array(evecs), np.array(evals), mass


def window_scales(evals: np.ndarray, mass: np.ndarray) -> tuple[float, float]:
    """Two window scales for which τ·S·λ_K is about 0.5 and 5 (a window that varies)."""
    top = mass.sum() * evals[..., -1].max()
    return 0.5 / top, 5.0 / top


def reference_descriptor(phi, lam, a, f, tau, f0=0, normalize=True):
    """Spec §10 steps 1-6, literally, with N×N matrices (float64).

    Returns ``(channel (N,), S_f (N, K))``.
    """
    s_area = a.sum()
    g = np.exp(-s_area * tau * np.abs(lam[f0] - lam))
    t_hat = np.diag(g) @ phi.T  # K×N
    c = np.sqrt(np.diag(t_hat.T @ t_hat))  # N×N product, diagonal only
    t_hat = t_hat / c[None, :]
    gamma = phi @ t_hat  # N×N
    amat = np.diag(a)  # dense mass
    rho = math.sqrt(s_area)
    m = ((rho * (phi * f[:, None]).T) @ amat) @ gamma  # K×N
    s_f = m.T
    w = lam**2 / np.sum(lam**2)
    p = (s_f**2) @ w
    if normalize:
        p = p / np.linalg.norm(p)
    return p, s_f


def reference_all(evecs, evals, mass, f, taus, f0=0, normalize=True):
    """(N, T·O·F) in the order τ → operator → function."""
    cols = []
    for tau in taus:
        for o in range(evecs.shape[0]):
            for q in range(f.shape[1]):
                cols.append(
                    reference_descriptor(evecs[o], evals[o], mass, f[:, q], tau, f0, normalize)[0]
                )
    return np.stack(cols, 1)


@pytest.fixture(scope="module")
def shape():
    evecs, evals, mass = random_shape(0)
    rng = np.random.default_rng(1)
    f = rng.standard_normal((mass.size, 3))
    f[:, 2] = 1.0  # the constant function, as in the demo
    return evecs, evals, mass, f, window_scales(evals, mass)


def _t(x, dtype=torch.float64):
    return torch.as_tensor(x, dtype=dtype)


# ---------------------------------------------------------------------------------------------
# Known answers
# ---------------------------------------------------------------------------------------------


def test_random_shape_is_a_valid_basis(shape):
    evecs, evals, mass, _, _ = shape
    for o in range(evecs.shape[0]):
        g = evecs[o].T @ (mass[:, None] * evecs[o])
        assert np.abs(g - np.eye(g.shape[0])).max() < 1e-10
        assert evals[o, 0] < 1e-10 and np.all(np.diff(evals[o]) >= 0)


def test_twp_matches_literal_reference_float64(shape):
    evecs, evals, mass, f, taus = shape
    ref = reference_all(evecs, evals, mass, f, taus)
    out = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    assert out.shape == (mass.size, len(taus) * evecs.shape[0] * f.shape[1])
    assert out.dtype == torch.float64
    np.testing.assert_allclose(out.numpy(), ref, rtol=0, atol=1e-10)


def test_twp_matches_literal_reference_float32(shape):
    evecs, evals, mass, f, taus = shape
    ref = reference_all(evecs, evals, mass, f, taus)
    out = total_weighted_power(
        _t(evecs, torch.float32),
        _t(evals, torch.float32),
        _t(mass, torch.float32),
        _t(f, torch.float32),
        taus,
    )
    assert out.dtype == torch.float32
    np.testing.assert_allclose(out.double().numpy(), ref, rtol=0, atol=1e-5)


def test_unnormalised_twp_and_coefficients_match_reference(shape):
    evecs, evals, mass, f, taus = shape
    s = awft_coefficients(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    assert s.shape == (evecs.shape[0], len(taus), f.shape[1], mass.size, evecs.shape[2])
    p = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus, normalize=False)
    for t, tau in enumerate(taus):
        for o in range(evecs.shape[0]):
            for q in range(f.shape[1]):
                p_ref, s_ref = reference_descriptor(
                    evecs[o], evals[o], mass, f[:, q], tau, normalize=False
                )
                scale = np.abs(s_ref).max()
                np.testing.assert_allclose(s[o, t, q].numpy(), s_ref, rtol=0, atol=1e-11 * scale)
                c = (t * evecs.shape[0] + o) * f.shape[1] + q
                np.testing.assert_allclose(
                    p[:, c].numpy(), p_ref, rtol=1e-10, atol=1e-12 * p_ref.max()
                )


def test_freq0_and_explicit_area(shape):
    evecs, evals, mass, f, taus = shape
    ref = reference_all(evecs, evals, mass, f[:, :1], taus, f0=1)
    out = total_weighted_power(
        _t(evecs), _t(evals), _t(mass), _t(f[:, :1]), taus, area=float(mass.sum()), freq0=1
    )
    np.testing.assert_allclose(out.numpy(), ref, atol=1e-10)


def test_heat_window_formula():
    lam = torch.tensor([[[0.0, 1.0, 3.0]]], dtype=torch.float64)  # (1, 1, 3)
    area = torch.tensor([2.0], dtype=torch.float64)
    g = heat_window(lam, area, torch.tensor([0.5, 1.0]))
    assert g.shape == (1, 1, 2, 3) and g.dtype == torch.float64
    np.testing.assert_allclose(g[0, 0, 0].numpy(), np.exp([-0.0, -1.0, -3.0]))
    np.testing.assert_allclose(g[0, 0, 1].numpy(), np.exp([-0.0, -2.0, -6.0]))
    g1 = heat_window(lam, area, torch.tensor([0.5]), freq0=1)
    np.testing.assert_allclose(g1[0, 0, 0].numpy(), np.exp([-1.0, 0.0, -2.0]))
    with pytest.raises(ValueError, match="freq0"):
        heat_window(lam, area, torch.tensor([0.5]), freq0=3)


def test_twp_weights_and_modulation_matrices(shape):
    evecs, evals, mass, f, _ = shape
    w = twp_weights(_t(evals))
    np.testing.assert_allclose(w.sum(-1).numpy(), 1.0)
    m = modulation_matrices(_t(evecs)[None], _t(mass)[None], _t(f)[None])
    assert m.shape == (1, evecs.shape[0], f.shape[1], evecs.shape[2], evecs.shape[2])
    ref = evecs[1].T @ ((mass * f[:, 0])[:, None] * evecs[1])
    np.testing.assert_allclose(m[0, 1, 0].numpy(), ref, atol=1e-12)
    # the constant function gives the identity (A-orthonormality)
    np.testing.assert_allclose(m[0, 0, 2].numpy(), np.eye(evecs.shape[2]), atol=1e-10)


@pytest.mark.parametrize("k", [1, 3, 7, 20])
@pytest.mark.parametrize("chunk_size", [None, 7])
def test_modulation_matrices_equal_the_direct_einsum(k, chunk_size):
    """The upper-triangle row blocks, mirrored and accumulated over vertex chunks, give the
    direct float64 product Φᵀ diag(a∘f) Φ (K not a multiple of the block count, K below it,
    several chunks, two shapes), exactly symmetric."""
    shapes = [random_shape(s, n=45, k=k, n_ops=3) for s in (3, 4)]
    evecs = torch.stack([_t(e) for e, _, _ in shapes])  # (2, 3, 45, K)
    mass = torch.stack([_t(m) for _, _, m in shapes])
    f = torch.as_tensor(np.random.default_rng(5).standard_normal((2, 45, 4)))
    c = modulation_matrices(evecs, mass, f, chunk_size=chunk_size)
    ref = torch.einsum("bonk,bnf,bonl->bofkl", evecs, mass[..., None] * f, evecs)
    assert c.shape == ref.shape == (2, 3, 4, k, k)
    assert torch.equal(c, c.transpose(-1, -2))
    scale = ref.abs().amax(dim=(-1, -2), keepdim=True)
    assert ((c - ref).abs() / scale).max() < 1e-13
    flat = modulation_matrices(evecs, mass, f, chunk_size=chunk_size, flat=True)
    assert torch.equal(flat, c.permute(0, 1, 3, 2, 4).reshape(2, 3, k, 4 * k))


def test_transform_without_autograd_equals_with_autograd(shape):
    """Without autograd the chunks share reused product buffers: the result must be the one
    autograd's fresh tensors give, bit for bit (several chunks, coefficients and TWP)."""
    evecs, evals, mass, f, taus = shape
    args = (_t(evecs), _t(evals), _t(mass))
    kw = dict(taus=taus, chunk_size=9)
    with torch.no_grad():
        p0 = total_weighted_power(*args, _t(f), **kw)
        s0 = awft_coefficients(*args, _t(f), **kw)
    fg = _t(f).requires_grad_(True)
    p1 = total_weighted_power(*args, fg, **kw)
    s1 = awft_coefficients(*args, fg, **kw)
    assert p1.requires_grad and torch.equal(p0, p1.detach())
    assert torch.equal(s0, s1.detach())
    # and the descriptor is the direct einsum formula of spec §10 (float64)
    phi, lam, a, ff = (_t(x) for x in (evecs, evals, mass, f))
    g = heat_window(lam[None], a.sum()[None], torch.as_tensor(taus, dtype=torch.float64))[0]
    c = torch.einsum("onk,nf,onl->ofkl", phi, a[:, None] * ff, phi)
    norm = torch.einsum("onk,otk->ont", phi**2, g**2).sqrt()  # c_j per operator and τ
    s = torch.einsum("onk,otk,ofkl->otfnl", phi, g, c) * a.sum().sqrt() / norm.permute(
        0, 2, 1)[:, :, None, :, None]
    w = lam**2 / (lam**2).sum(-1, keepdim=True)
    p = torch.einsum("otfnl,ol->ntof", s**2, w).reshape(mass.size, -1)
    p = p / p.norm(dim=0)
    assert ((p0 - p).abs().max() / p.abs().max()) < 1e-12


def test_translated_windows_have_unit_rows_and_zero_padding():
    phi = torch.randn(1, 1, 5, 4, dtype=torch.float64)
    phi[0, 0, 3] = 0.0
    win = heat_window(
        torch.tensor([[[0.0, 1.0, 2.0, 3.0]]]), torch.tensor([1.0]), torch.tensor([0.3])
    )
    rows = translated_windows(phi, win)
    nrm = rows.norm(dim=-1)[0, 0, 0]
    np.testing.assert_allclose(nrm.numpy(), [1, 1, 1, 0, 1], atol=1e-14)


# ---------------------------------------------------------------------------------------------
# Invariances and equivariance
# ---------------------------------------------------------------------------------------------


def test_invariant_to_eigenvector_sign_flips(shape):
    evecs, evals, mass, f, taus = shape
    signs = np.random.default_rng(3).choice([-1.0, 1.0], size=(evecs.shape[0], 1, evecs.shape[2]))
    a = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    b = total_weighted_power(_t(evecs * signs), _t(evals), _t(mass), _t(f), taus)
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-13)


def test_invariant_to_rotations_inside_repeated_eigenspaces():
    # cycle graph, uniform mass: eigenvalues 2(1 - cos 2πm/n)/a come in exact pairs
    n, k = 24, 9  # one simple eigenvalue, then four pairs
    lap = 2 * np.eye(n) - np.roll(np.eye(n), 1, 0) - np.roll(np.eye(n), -1, 0)
    mass = np.full(n, 0.25)
    lam, phi = scipy.linalg.eigh(lap, np.diag(mass))
    lam, phi = np.abs(lam[:k]), phi[:, :k]
    assert np.allclose(lam[1::2], lam[2::2], rtol=1e-10)  # pairs (1,2), (3,4), ...
    rng = np.random.default_rng(4)
    rot = np.eye(k)
    for i in range(1, k, 2):
        th = rng.uniform(0, 2 * np.pi)
        rot[i : i + 2, i : i + 2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    phi_r = phi @ rot
    assert np.abs(phi_r.T @ (mass[:, None] * phi_r) - np.eye(k)).max() < 1e-10
    assert np.abs(phi_r - phi).max() > 0.1  # a genuinely different basis
    f = rng.standard_normal((n, 2))
    taus = (0.5 / (mass.sum() * lam[-1]), 3.0 / (mass.sum() * lam[-1]))
    a = total_weighted_power(_t(phi[None]), _t(lam[None]), _t(mass), _t(f), taus)
    b = total_weighted_power(_t(phi_r[None]), _t(lam[None]), _t(mass), _t(f), taus)
    np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-12)
    np.testing.assert_allclose(
        a.numpy(), reference_all(phi[None], lam[None], mass, f, taus), atol=1e-10
    )


def test_equivariant_under_vertex_permutation(shape):
    evecs, evals, mass, f, taus = shape
    perm = np.random.default_rng(5).permutation(mass.size)
    a = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    b = total_weighted_power(_t(evecs[:, perm]), _t(evals), _t(mass[perm]), _t(f[perm]), taus)
    np.testing.assert_allclose(b.numpy(), a.numpy()[perm], atol=1e-13)


# ---------------------------------------------------------------------------------------------
# Batching, masking, chunking
# ---------------------------------------------------------------------------------------------


def test_batched_equals_unbatched_and_padding_is_zero(shape):
    evecs, evals, mass, f, taus = shape
    e2, l2, m2 = random_shape(7, n=45, k=evecs.shape[2])
    f2 = np.random.default_rng(8).standard_normal((45, f.shape[1]))
    n = mass.size
    evecs_b = np.zeros((2, evecs.shape[0], n, evecs.shape[2]))
    evecs_b[0], evecs_b[1, :, :45] = evecs, e2
    mass_b = np.zeros((2, n))
    mass_b[0], mass_b[1, :45] = mass, m2
    f_b = np.full((2, n, f.shape[1]), 7.0)  # garbage on the padding must not matter
    f_b[0], f_b[1, :45] = f, f2
    mask = torch.zeros(2, n, dtype=torch.bool)
    mask[0], mask[1, :45] = True, True
    out = total_weighted_power(
        _t(evecs_b), _t(np.stack([evals, l2])), _t(mass_b), _t(f_b), taus, mask=mask
    )
    one = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    two = total_weighted_power(_t(e2), _t(l2), _t(m2), _t(f2), taus)
    np.testing.assert_allclose(out[0].numpy(), one.numpy(), atol=1e-13)
    np.testing.assert_allclose(out[1, :45].numpy(), two.numpy(), atol=1e-13)
    assert torch.all(out[1, 45:] == 0)
    # without a mask, zero mass and zero eigenvector rows already give zeros on the padding
    nomask = total_weighted_power(_t(evecs_b), _t(np.stack([evals, l2])), _t(mass_b), _t(f_b), taus)
    np.testing.assert_allclose(nomask.numpy(), out.numpy(), atol=1e-13)
    s = awft_coefficients(
        _t(evecs_b), _t(np.stack([evals, l2])), _t(mass_b), _t(f_b), taus, mask=mask
    )
    assert torch.all(s[1, :, :, :, 45:] == 0)
    # a tight memory bound splits the batch into one-shape groups with 30-vertex chunks, and
    # the second shape's all-padding tail is filled in without being computed
    per_vertex = evecs.shape[0] * len(taus) * f.shape[1] * evecs.shape[2]
    args = (_t(evecs_b), _t(np.stack([evals, l2])), _t(mass_b), _t(f_b), taus)
    split = total_weighted_power(*args, mask=mask, max_chunk_elements=30 * per_vertex)
    np.testing.assert_allclose(split.numpy(), out.numpy(), atol=1e-13)
    s_split = awft_coefficients(*args, mask=mask, max_chunk_elements=30 * per_vertex)
    np.testing.assert_allclose(s_split.numpy(), s.numpy(), atol=1e-13)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_chunked_equals_unchunked(shape, dtype):
    evecs, evals, mass, f, taus = shape
    args = (_t(evecs, dtype), _t(evals), _t(mass, dtype), _t(f, dtype), taus)
    full = total_weighted_power(*args, chunk_size=10**6)
    tol = 1e-13 if dtype == torch.float64 else 1e-6
    for cs in (1, 7, 59):
        np.testing.assert_allclose(
            total_weighted_power(*args, chunk_size=cs).numpy(), full.numpy(), atol=tol
        )
    tiny = total_weighted_power(*args, max_chunk_elements=1000)  # automatic small chunks
    np.testing.assert_allclose(tiny.numpy(), full.numpy(), atol=tol)
    s_full = awft_coefficients(*args, chunk_size=10**6)
    s_chunk = awft_coefficients(*args, chunk_size=7)
    np.testing.assert_allclose(
        s_chunk.numpy(), s_full.numpy(), atol=tol * s_full.abs().max().item()
    )


def test_chunk_plan_gives_each_shape_of_a_batch_its_own_chunk():
    pv = 9 * 2 * 5 * 200  # the paper descriptor's (O, T, F, K) temporary per vertex
    bound = DEFAULT_CHUNK_ELEMENTS
    group, rows = _chunk_plan(1, 6890, pv, bound, None, 4)
    assert group == 1 and rows == bound * 2 // pv  # float32: twice the float64 rows
    assert _chunk_plan(1, 6890, pv, bound, None, 8) == (1, bound // pv)
    assert _chunk_plan(8, 6890, pv, bound, None, 4) == (1, rows)  # one shape at a time
    assert _chunk_plan(8, 20, pv, bound, None, 8) == (8, 20)  # small shapes go whole, together
    assert _chunk_plan(8, 50, pv, bound, None, 8) == (4, 50)
    assert _chunk_plan(8, 6890, pv, bound, 77, 4) == (8, 77)  # explicit chunk: whole batch


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_flush_subnormal_zeroes_exactly_the_subnormals(dtype):
    info = torch.finfo(dtype)
    sub = info.tiny * (1 - info.eps)  # the largest subnormal
    x = torch.tensor([info.tiny, -info.tiny, sub, -sub, info.tiny * info.eps, 1.0, -0.5, 0.0,
                      float("nan")], dtype=torch.float64)
    y = _flush_subnormal(x, dtype)
    assert y.dtype == dtype
    np.testing.assert_array_equal(
        y.double().numpy(), [info.tiny, -info.tiny, 0, 0, 0, 1.0, -0.5, 0.0, np.nan]
    )


def test_operator_order_equals_reordered_evecs(shape):
    evecs, evals, mass, f, taus = shape
    e, lam = _t(evecs)[None], _t(evals)[None]
    args = (_t(mass)[None], _t(f)[None], taus)
    picked = [2, 0, 2] if e.shape[1] > 2 else [1, 0, 1]
    got = total_weighted_power(e, lam, *args, operator_order=picked)
    want = total_weighted_power(e[:, picked], lam[:, picked], *args)
    assert torch.equal(got, want)
    with pytest.raises(ValueError, match="operator_order"):
        total_weighted_power(e, lam, *args, operator_order=[e.shape[1]])


def test_checkpointed_gradients_equal_plain():
    evecs, evals, mass = random_shape(11, n=20, k=6)
    f = torch.randn(20, 2, dtype=torch.float64)
    grads = []
    for ckpt in (False, True):
        x = f.clone().requires_grad_(True)
        out = total_weighted_power(
            _t(evecs), _t(evals), _t(mass), x, (0.05, 0.2), chunk_size=6, checkpoint=ckpt
        )
        (out * torch.arange(out.numel(), dtype=out.dtype).reshape(out.shape)).sum().backward()
        grads.append(x.grad)
    np.testing.assert_allclose(grads[0].numpy(), grads[1].numpy(), atol=1e-13)


# ---------------------------------------------------------------------------------------------
# Precision (spec §14.2), degenerate channels
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1e-30, 1e-12, 1e25])
def test_float32_extreme_magnitudes_do_not_underflow(shape, scale):
    evecs, evals, mass, f, taus = shape
    ref = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), taus)
    # P ~ scale²: for scale = 1e-30 the squares of S (and a plain float32 norm of P) underflow
    # float32; the rescaled products and the float64 reductions do not (spec §14.2)
    out = total_weighted_power(
        _t(evecs, torch.float32),
        _t(evals),
        _t(mass, torch.float32),
        _t(f * scale, torch.float32),
        taus,
    )
    assert torch.isfinite(out).all()
    np.testing.assert_allclose(out.double().numpy(), ref.numpy(), atol=1e-5)
    s = awft_coefficients(
        _t(evecs, torch.float32),
        _t(evals),
        _t(mass, torch.float32),
        _t(f * scale, torch.float32),
        taus,
    )
    s_ref = awft_coefficients(_t(evecs), _t(evals), _t(mass), _t(f), taus) * scale
    np.testing.assert_allclose(
        s.double().numpy() / scale,
        s_ref.numpy() / scale,
        atol=1e-5 * s_ref.abs().max().item() / scale,
    )


def test_window_underflow_is_harmless_in_float32(shape):
    evecs, evals, mass, f, _ = shape
    big = (2000.0 / (mass.sum() * evals[:, 1].min()),)  # ĝ_k ≈ e^-2000 for k ≥ 2
    out32 = total_weighted_power(
        _t(evecs, torch.float32), _t(evals), _t(mass, torch.float32), _t(f, torch.float32), big
    )
    out64 = total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f), big)
    assert torch.isfinite(out32).all()
    np.testing.assert_allclose(out32.double().numpy(), out64.numpy(), atol=1e-5)


def test_zero_channel_stays_zero_with_finite_gradient(shape):
    evecs, evals, mass, f, taus = shape
    x = _t(f).clone()
    x[:, 0] = 0.0
    x.requires_grad_(True)
    out = total_weighted_power(_t(evecs), _t(evals), _t(mass), x, taus)
    assert torch.all(out[:, 0 :: f.shape[1]] == 0)
    out.sum().backward()
    assert torch.isfinite(x.grad).all()


def test_normalize_channels():
    x = torch.tensor([[[3.0, 0.0], [4.0, 0.0], [100.0, 5.0]]], dtype=torch.float32)
    mask = torch.tensor([[True, True, False]])
    y = normalize_channels(x, mask, dim=1)
    assert y.dtype == torch.float32
    np.testing.assert_allclose(y[0].numpy(), [[0.6, 0.0], [0.8, 0.0], [0.0, 0.0]], atol=1e-7)
    # squares of 1e-25 underflow float32; the float64 accumulation does not
    tiny = normalize_channels(x * 1e-25, mask, dim=1)
    np.testing.assert_allclose(tiny.numpy(), y.numpy(), atol=1e-7)


# ---------------------------------------------------------------------------------------------
# Gradients
# ---------------------------------------------------------------------------------------------


def test_gradcheck_wrt_functions():
    evecs, evals, mass = random_shape(12, n=10, k=5)
    f = torch.randn(10, 2, dtype=torch.float64, requires_grad=True)
    taus = window_scales(evals, mass)

    def fn(x):
        return total_weighted_power(_t(evecs), _t(evals), _t(mass), x, taus, chunk_size=4)

    assert torch.autograd.gradcheck(fn, (f,))

    def coeffs(x):
        return awft_coefficients(_t(evecs), _t(evals), _t(mass), x, taus, chunk_size=3)

    assert torch.autograd.gradcheck(coeffs, (f,))


def test_gradcheck_wrt_window():
    evecs, evals, mass = random_shape(13, n=10, k=5)
    f = torch.randn(10, 2, dtype=torch.float64)
    ev, lam, a = _t(evecs)[None], _t(evals)[None], _t(mass)[None]
    top = mass.sum() * evals[..., -1].max()
    log_tau = torch.log(torch.tensor([0.5 / top, 3.0 / top], dtype=torch.float64))
    log_tau.requires_grad_(True)
    beta = torch.zeros(2, 3, dtype=torch.float64, requires_grad=True)

    def fn(lt, b):
        area = a.sum(-1)
        win = heat_window(lam, area, lt.exp(), log_modulation=rbf_log_modulation(lam, area, b))
        return total_weighted_power(ev, lam, a, f[None], window=win)

    assert torch.autograd.gradcheck(fn, (log_tau, beta))


# ---------------------------------------------------------------------------------------------
# Labels and argument checks
# ---------------------------------------------------------------------------------------------


def test_channel_labels_order():
    labs = channel_labels([0.1, 0.2], [(0.0, 0.0), (100.0, math.pi / 4)], ["a", "b", "c"])
    assert len(labs) == 12
    assert [d["index"] for d in labs] == list(range(12))
    assert [d["tau"] for d in labs[:6]] == [0.1] * 6
    assert labs[3]["alpha"] == 100.0 and labs[3]["theta_deg"] == pytest.approx(45.0)
    assert labs[3]["theta"] == pytest.approx(math.pi / 4) and not labs[3]["isotropic"]
    assert labs[0]["isotropic"] and [d["function"] for d in labs[:3]] == ["a", "b", "c"]
    assert labs[4]["name"] == "tau0.1/a100_t45/b"
    labk = channel_labels([0.1], [(0.0, 0.0)], 2, n_freq=3)
    assert [(d["function"], d["k"]) for d in labk] == [
        ("f0", 0),
        ("f0", 1),
        ("f0", 2),
        ("f1", 0),
        ("f1", 1),
        ("f1", 2),
    ]


def test_shape_errors(shape):
    evecs, evals, mass, f, taus = shape
    with pytest.raises(ValueError, match="evals has shape"):
        total_weighted_power(_t(evecs), _t(evals[:, :5]), _t(mass), _t(f), taus)
    with pytest.raises(ValueError, match="f has shape"):
        total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f[:5]), taus)
    with pytest.raises(ValueError, match="taus or a precomputed window"):
        total_weighted_power(_t(evecs), _t(evals), _t(mass), _t(f))
