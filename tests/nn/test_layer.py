"""Tests of AWFTLayer, BatchedBases/collate_bases and the PyG adapter."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
import torch

from torch_awft.errors import ConfigError, MeshError
from torch_awft.geometry.bases import OperatorConfig, SpectralBases
from torch_awft.nn.batching import bases_tensors
from torch_awft.nn.layer import (
    AWFTLayer,
    BatchedBases,
    collate_bases,
    collate_functions,
    split_batch,
)
from torch_awft.nn.pyg import from_pyg
from torch_awft.nn.transform import awft_coefficients

torch.set_num_threads(1)

CONFIGS = [
    OperatorConfig(0.0, 0.0),
    OperatorConfig(100.0, math.pi / 4),
    OperatorConfig(300.0, math.pi / 4),
]


# ---------------------------------------------------------------------------------------------
# Test shapes and the literal spec §10 reference (kept in the tests, not in the library)
# ---------------------------------------------------------------------------------------------


def _laplacian(rng, n):
    w = np.zeros((n, n))
    idx = np.arange(n)
    w[idx, (idx + 1) % n] = rng.uniform(0.5, 2.0, n)
    for _ in range(2 * n):
        i, j = rng.integers(0, n, 2)
        if i != j:
            w[i, j] = rng.uniform(0.1, 1.0)
    w = w + w.T
    return np.diag(w.sum(1)) - w


def make_bases(seed=0, n=60, k=20, configs=CONFIGS) -> SpectralBases:
    """Random A-orthonormal eigenpairs of random Laplacian-like operators sharing one mass."""
    rng = np.random.default_rng(seed)
    mass = rng.uniform(0.5, 1.5, n) * (2.0 / n)
    evecs, evals = [], []
    for _ in configs:
        lam, phi = scipy.linalg.eigh(_laplacian(rng, n), np.diag(mass))
        evals.append(np.abs(lam[:k]))
        evecs.append(phi[:, :k])
    return SpectralBases(mass, float(mass.sum()), list(configs), np.array(evals), np.array(evecs))


def reference_channel(phi, lam, a, f, tau, f0=0):
    """Spec §10 steps 1-6 with the N×N matrices, float64."""
    s_area = a.sum()
    g = np.exp(-s_area * tau * np.abs(lam[f0] - lam))
    t_hat = np.diag(g) @ phi.T
    c = np.sqrt(np.diag(t_hat.T @ t_hat))
    gamma = phi @ (t_hat / c[None, :])
    m = ((math.sqrt(s_area) * (phi * f[:, None]).T) @ np.diag(a)) @ gamma
    p = (m.T**2) @ (lam**2 / np.sum(lam**2))
    return p / np.linalg.norm(p)


def reference(b: SpectralBases, f, taus, ops=None, k=None, f0=0):
    ops = range(b.n_operators) if ops is None else ops
    k = b.k if k is None else k
    return np.stack(
        [
            reference_channel(b.evecs[o][:, :k], b.evals[o][:k], b.mass, f[:, q], tau, f0)
            for tau in taus
            for o in ops
            for q in range(f.shape[1])
        ],
        1,
    )


def scales(b: SpectralBases):
    top = b.area * b.evals[:, -1].max()
    return (0.5 / top, 5.0 / top)


@pytest.fixture(scope="module")
def bases():
    return make_bases(0)


@pytest.fixture(scope="module")
def funcs(bases):
    f = np.random.default_rng(1).standard_normal((bases.n_vertices, 2))
    return np.concatenate([f, np.ones((bases.n_vertices, 1))], 1)


# ---------------------------------------------------------------------------------------------
# The untrained layer is the authors' descriptor
# ---------------------------------------------------------------------------------------------


def test_layer_matches_reference_float64(bases, funcs):
    taus = scales(bases)
    layer = AWFTLayer(taus)
    out = layer(torch.as_tensor(funcs, dtype=torch.float64), bases)
    assert out.shape == (bases.n_vertices, 2 * 3 * 3) and out.dtype == torch.float64
    np.testing.assert_allclose(out.numpy(), reference(bases, funcs, taus), rtol=0, atol=1e-10)


def test_layer_matches_reference_float32(bases, funcs):
    taus = scales(bases)
    out = AWFTLayer(taus)(torch.as_tensor(funcs, dtype=torch.float32), bases)
    assert out.dtype == torch.float32
    np.testing.assert_allclose(out.double().numpy(), reference(bases, funcs, taus), atol=1e-5)


def test_float32_and_float64_agree_on_a_batch(bases, funcs):
    bb = collate_bases([bases, make_bases(2, n=50)], dtype=torch.float64)
    f = collate_functions([funcs, funcs[:50]], dtype=torch.float64)
    layer = AWFTLayer(scales(bases))
    o64 = layer(f, bb)
    o32 = layer(f.float(), bb.to(dtype=torch.float32))
    assert o32.dtype == torch.float32
    np.testing.assert_allclose(o32.double().numpy(), o64.numpy(), atol=1e-5)


def test_authors_channel_order_with_repeated_isotropic_block(bases, funcs):
    # spec §11: c = 50·iτ + 10·iangle + 5·iα + ifunction → τ → operator (angle-major, then α)
    # → function; the isotropic operator is listed once per α.
    ops = [(0.0, 0.0), (0.0, 0.0), (100.0, math.pi / 4), (300.0, math.pi / 4 + math.pi)]
    names = ["g3", "g4", "Constant"]
    taus = scales(bases)
    layer = AWFTLayer(taus, operators=ops, function_names=names)
    out = layer(torch.as_tensor(funcs, dtype=torch.float64), bases).numpy()
    labs = layer.channel_names
    assert len(labs) == out.shape[1] == 2 * 4 * 3
    op_index = [0, 0, 1, 2]
    for c, lab in enumerate(labs):
        it, rest = divmod(c, 12)
        io, q = divmod(rest, 3)
        assert lab["index"] == c and lab["tau"] == pytest.approx(taus[it])
        assert lab["function"] == names[q]
        cfg = CONFIGS[op_index[io]]
        assert lab["alpha"] == cfg.alpha and lab["theta"] == pytest.approx(cfg.theta)
        assert lab["theta_deg"] == pytest.approx(math.degrees(cfg.theta))
        assert lab["isotropic"] == (io < 2)
        assert set(lab) >= {"tau", "alpha", "theta", "theta_deg", "isotropic", "function", "index"}
        ref = reference_channel(
            bases.evecs[op_index[io]], bases.evals[op_index[io]], bases.mass, funcs[:, q], taus[it]
        )
        np.testing.assert_allclose(out[:, c], ref, atol=1e-10)
    np.testing.assert_array_equal(out[:, 0:3], out[:, 3:6])  # the duplicated isotropic block


def test_n_eig_and_freq0(bases, funcs):
    taus = scales(bases)
    f = torch.as_tensor(funcs, dtype=torch.float64)
    out = AWFTLayer(taus, n_eig=12)(f, bases)
    np.testing.assert_allclose(out.numpy(), reference(bases, funcs, taus, k=12), atol=1e-10)
    out = AWFTLayer(taus, freq0=1)(f, bases)
    np.testing.assert_allclose(out.numpy(), reference(bases, funcs, taus, f0=1), atol=1e-10)


# ---------------------------------------------------------------------------------------------
# Batching
# ---------------------------------------------------------------------------------------------


def test_padded_batch_equals_unbatched(bases, funcs):
    other = make_bases(3, n=41)
    f2 = np.random.default_rng(4).standard_normal((41, 3))
    bb = collate_bases([other, bases], dtype=torch.float64)
    assert bb.evecs.shape == (2, 3, 60, 20) and bb.n_vertices == [41, 60] and len(bb) == 2
    assert bb.evals.dtype == torch.float64 and bb.mask.dtype == torch.bool
    assert bb.mask.sum().item() == 101
    f = collate_functions([f2, funcs], dtype=torch.float64)
    f[0, 41:] = 5.0  # garbage on the padding must not leak
    layer = AWFTLayer(scales(bases))
    out = layer(f, bb)
    assert out.shape == (2, 60, 18)
    a = layer(torch.as_tensor(f2), other)
    b = layer(torch.as_tensor(funcs), bases)
    np.testing.assert_allclose(out[0, :41].numpy(), a.numpy(), atol=1e-12)
    np.testing.assert_allclose(out[1].numpy(), b.numpy(), atol=1e-12)
    assert torch.all(out[0, 41:] == 0)
    parts = split_batch(out, bb.n_vertices)
    assert [p.shape[0] for p in parts] == [41, 60]
    # coefficient output: zeros on padding too, same values as unbatched
    lc = AWFTLayer(scales(bases), output="coeffs", normalize=False)
    oc = lc(f, bb)
    assert torch.all(oc[0, 41:] == 0)
    np.testing.assert_allclose(
        oc[0, :41].numpy(), lc(torch.as_tensor(f2), other).numpy(), atol=1e-12
    )


def test_gradients_on_padded_batch_are_finite_and_zero_on_padding(bases, funcs):
    bb = collate_bases([make_bases(3, n=41), bases], dtype=torch.float64)
    f = collate_functions([funcs[:41], funcs], dtype=torch.float64).requires_grad_(True)
    out = AWFTLayer(scales(bases), learn_tau=True, window="rbf")(f, bb)
    (out**2 * torch.linspace(0, 1, out.shape[-1], dtype=out.dtype)).sum().backward()
    assert torch.isfinite(f.grad).all() and torch.all(f.grad[0, 41:] == 0)
    assert f.grad[0, :41].abs().max() > 0


def test_function_batch_on_one_shape(bases, funcs):
    layer = AWFTLayer(scales(bases))
    f = torch.randn(3, bases.n_vertices, 2, dtype=torch.float64)
    out = layer(f, bases)
    assert out.shape == (3, bases.n_vertices, 12)
    for i in range(3):
        np.testing.assert_allclose(out[i].numpy(), layer(f[i], bases).numpy(), atol=1e-13)


def test_extra_mask_argument(bases, funcs):
    mask = torch.ones(bases.n_vertices, dtype=torch.bool)
    mask[50:] = False
    layer = AWFTLayer(scales(bases))
    out = layer(torch.as_tensor(funcs), bases, mask=mask)
    assert torch.all(out[50:] == 0)
    np.testing.assert_allclose(out.norm(dim=0).numpy(), 1.0, atol=1e-12)


def test_operators_in_any_order_match_the_bases_order(bases, funcs):
    # the distinct operators are computed in the bases' order (a view of the eigenvectors, no
    # copy) and their channels put in the requested order, repeats included
    taus = scales(bases)
    f = torch.as_tensor(np.stack([funcs, funcs]), dtype=torch.float64)
    bb = collate_bases([bases, make_bases(3)], dtype=torch.float64)
    whole = AWFTLayer(taus)(f, bb)
    t, o, nf = len(taus), len(CONFIGS), funcs.shape[1]
    for order in ([2, 1, 0], [2, 0, 2], [1, 2]):
        part = AWFTLayer(taus, operators=[CONFIGS[i] for i in order])(f, bb)
        expect = whole.reshape(2, -1, t, o, nf)[:, :, :, order].reshape(2, -1, t * len(order) * nf)
        np.testing.assert_allclose(part.numpy(), expect.numpy(), rtol=0, atol=1e-13)
        one = AWFTLayer(taus, operators=[CONFIGS[i] for i in order])(f[0], bases)
        np.testing.assert_allclose(one.numpy(), expect[0].numpy(), rtol=0, atol=1e-13)
    run = bb.select(CONFIGS[1:])
    assert run.evecs.data_ptr() == bb.evecs[:, 1].data_ptr() and run.configs == CONFIGS[1:]
    assert bb.select(CONFIGS).evecs.data_ptr() == bb.evecs.data_ptr()


def test_collate_select_truncate(bases):
    flipped = SpectralBases(
        bases.mass, bases.area, bases.configs[::-1], bases.evals[::-1], bases.evecs[::-1]
    )
    with pytest.raises(ValueError, match="operators"):
        collate_bases([bases, flipped])
    bb = collate_bases(
        [bases, flipped],
        operators=[(100.0, math.pi / 4), (0.0, 0.0)],
        n_eig=10,
        n_max=64,
        dtype=torch.float64,
    )
    assert bb.evecs.shape == (2, 2, 64, 10)
    np.testing.assert_array_equal(bb.evecs[0].numpy(), bb.evecs[1].numpy())
    sel = bb.select([(0.0, 0.0)]).truncate(4)
    assert sel.evecs.shape == (2, 1, 64, 4) and sel.configs == [OperatorConfig(0.0, 0.0)]
    with pytest.raises(ValueError, match="n_eig"):
        collate_bases([bases], n_eig=99)
    assert bb.to(dtype=torch.float64) is bb
    b32 = bb.to(dtype=torch.float32)
    assert b32.evecs.dtype == b32.mass.dtype == torch.float32
    assert b32.evals.dtype == b32.area.dtype == torch.float64
    assert isinstance(b32, BatchedBases)


def test_bases_tensors_is_the_one_conversion(bases):
    """Selected operators in order, the first K pairs, dtypes as asked; a run of ascending
    operators shares the read-only array (no copy), any other order is copied."""
    evecs, evals, mass, area = bases_tensors(bases, [2, 0], 5, dtype=torch.float32)
    assert evecs.shape == (2, bases.n_vertices, 5) and evecs.dtype == torch.float32
    np.testing.assert_array_equal(evecs[0].numpy(), bases.evecs[2, :, :5].astype(np.float32))
    np.testing.assert_array_equal(evals.numpy(), bases.evals[[2, 0], :5])
    assert evals.dtype == area.dtype == torch.float64 and area.ndim == 0
    assert float(area) == bases.area and mass.dtype == torch.float32
    _, ev32, _, _ = bases_tensors(bases, None, 3, evals_dtype=torch.float32)
    assert ev32.dtype == torch.float32 and ev32.shape == (bases.n_operators, 3)
    ro = SpectralBases(bases.mass, bases.area, bases.configs, bases.evals,
                       bases.evecs.astype(np.float64))
    ro.evecs.flags.writeable = False
    view, *_ = bases_tensors(ro, [0, 1], dtype=torch.float64)
    assert np.shares_memory(view.numpy(), ro.evecs)
    with pytest.raises(ValueError, match="eigenpairs"):
        bases_tensors(bases, n_eig=bases.k + 1)
    # the layer reads a SpectralBases through it: same descriptor as from the batch
    f = torch.ones(bases.n_vertices, 1, dtype=torch.float64)
    layer = AWFTLayer((0.1,), operators=[CONFIGS[1], CONFIGS[0]])
    single = layer(f, bases)
    batched = layer(f[None], collate_bases([bases], dtype=torch.float64))[0]
    torch.testing.assert_close(single, batched, rtol=0, atol=0)


# ---------------------------------------------------------------------------------------------
# Output modes and labels
# ---------------------------------------------------------------------------------------------


def test_coefficient_outputs(bases, funcs):
    taus = scales(bases)
    f = torch.as_tensor(funcs, dtype=torch.float64)
    layer = AWFTLayer(
        taus, n_eig=8, output="coeffs", normalize=False, function_names=["a", "b", "c"]
    )
    out = layer(f, bases)
    t, o, nf, k = 2, 3, 3, 8
    assert out.shape == (bases.n_vertices, t * o * nf * k)
    b8 = bases.truncate(8)
    s = awft_coefficients(
        torch.as_tensor(b8.evecs), torch.as_tensor(b8.evals), torch.as_tensor(b8.mass), f, taus
    )  # (O, T, F, N, K)
    labs = layer.channel_names
    assert len(labs) == out.shape[1]
    for c in (0, 7, 8, 29, 100, out.shape[1] - 1):
        lab = labs[c]
        it, io = taus.index(lab["tau"]), [cf.alpha for cf in CONFIGS].index(lab["alpha"])
        iq = ["a", "b", "c"].index(lab["function"])
        assert c == ((it * o + io) * nf + iq) * k + lab["k"]
        np.testing.assert_array_equal(out[:, c].numpy(), s[io, it, iq, :, lab["k"]].numpy())
    sq = AWFTLayer(taus, n_eig=8, output="squared", normalize=False)(f, bases)
    ab = AWFTLayer(taus, n_eig=8, output="abs", normalize=False)(f, bases)
    np.testing.assert_allclose(sq.numpy(), out.numpy() ** 2, rtol=1e-14)
    np.testing.assert_allclose(ab.numpy(), np.abs(out.numpy()), rtol=1e-14)
    nrm = AWFTLayer(taus, n_eig=8, output="abs")(f, bases).norm(dim=0)
    np.testing.assert_allclose(nrm.numpy(), 1.0, atol=1e-12)


def test_channel_names_before_and_after_forward(bases, funcs):
    layer = AWFTLayer((0.1, 0.2))
    with pytest.raises(RuntimeError, match="operators"):
        layer.channel_names  # noqa: B018
    layer(torch.as_tensor(funcs), bases)
    labs = layer.channel_names
    assert len(labs) == layer.out_channels() == 18
    assert [d["function"] for d in labs[:3]] == ["f0", "f1", "f2"]
    assert [d["alpha"] for d in labs[:9:3]] == [0.0, 100.0, 300.0]
    assert [d["tau"] for d in labs[8:10]] == [0.1, 0.2]
    assert labs == layer.channel_labels()


# ---------------------------------------------------------------------------------------------
# Learnable window, gradients
# ---------------------------------------------------------------------------------------------


def test_gradcheck_wrt_functions_and_log_tau():
    b = make_bases(5, n=10, k=5, configs=CONFIGS[:2])
    f = torch.randn(10, 2, dtype=torch.float64, requires_grad=True)
    layer = AWFTLayer(scales(b), learn_tau=True, chunk_size=4)
    assert isinstance(layer.log_tau, torch.nn.Parameter)
    assert [n for n, _ in layer.named_parameters()] == ["log_tau"]
    assert torch.autograd.gradcheck(lambda x: layer(x, b), (f,))

    def of_tau(log_tau):  # differentiate through a functional copy of the parameter
        return torch.func.functional_call(layer, {"log_tau": log_tau}, (f.detach(), b))

    lt = layer.log_tau.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(of_tau, (lt,))


def test_gradcheck_rbf_window_and_coeffs():
    b = make_bases(6, n=10, k=5, configs=CONFIGS[:1])
    f = torch.randn(10, 2, dtype=torch.float64)
    layer = AWFTLayer(scales(b), window="rbf", n_window_params=3, output="squared")
    w = (0.3 * torch.randn(2, 3, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda x: torch.func.functional_call(layer, {"window_weights": x}, (f, b)), (w,)
    )


def test_rbf_window_starts_as_heat_window(bases, funcs):
    taus = scales(bases)
    f = torch.as_tensor(funcs)
    heat = AWFTLayer(taus)(f, bases)
    rbf = AWFTLayer(taus, window="rbf")
    np.testing.assert_allclose(rbf(f, bases).detach().numpy(), heat.numpy(), atol=1e-13)
    with torch.no_grad():
        rbf.window_weights.normal_()
    assert (rbf(f, bases) - heat).abs().max() > 1e-4
    rbf.reset_parameters()
    assert torch.all(rbf.window_weights == 0)


def test_learn_tau_training_step_changes_tau(bases, funcs):
    layer = AWFTLayer(scales(bases), learn_tau=True)
    opt = torch.optim.SGD(layer.parameters(), lr=0.1)
    before = layer.taus.detach().clone()
    target = torch.rand(
        bases.n_vertices, 18, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    loss = (layer(torch.as_tensor(funcs), bases) - target).pow(2).sum()
    loss.backward()
    assert torch.isfinite(layer.log_tau.grad).all() and layer.log_tau.grad.abs().max() > 0
    opt.step()
    assert (layer.taus - before).abs().max() > 1e-6 * before.max()
    layer.reset_parameters()
    np.testing.assert_allclose(layer.taus.detach().numpy(), before.numpy(), rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# Devices, dtypes, configuration errors
# ---------------------------------------------------------------------------------------------


def test_dtype_and_meta_moves():
    layer = AWFTLayer((0.1, 0.2))
    assert layer.tau_values.dtype == torch.float64
    assert "tau_values" in layer.state_dict()
    assert layer.float().tau_values.dtype == torch.float32
    assert layer.double().tau_values.dtype == torch.float64
    learn = AWFTLayer((0.1, 0.2), learn_tau=True, window="rbf").to(torch.float32)
    assert learn.log_tau.dtype == learn.window_weights.dtype == torch.float32
    meta = AWFTLayer(
        (0.1, 0.2), learn_tau=True, window="rbf", operators=CONFIGS[:1], function_names=["x"]
    ).to("meta")
    assert meta.log_tau.device.type == "meta" and meta.window_weights.device.type == "meta"
    assert len(meta.channel_names) == 2  # labels still work without data
    buf = AWFTLayer((0.1,)).to("meta")
    assert buf.tau_values.device.type == "meta"


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(bases, funcs):
    taus = scales(bases)
    layer = AWFTLayer(taus, learn_tau=True)
    cpu = layer(torch.as_tensor(funcs), bases).detach()
    cl = layer.to("cuda")
    assert cl.log_tau.device.type == "cuda"
    for dtype, tol in ((torch.float64, 1e-10), (torch.float32, 1e-5)):
        out = cl(torch.as_tensor(funcs, dtype=dtype, device="cuda"), bases)
        assert out.device.type == "cuda" and out.dtype == dtype
        np.testing.assert_allclose(out.detach().double().cpu().numpy(), cpu.numpy(), atol=tol)
        bb = collate_bases([bases], device="cuda", dtype=dtype)
        out_b = cl(torch.as_tensor(funcs, dtype=dtype, device="cuda")[None], bb)
        np.testing.assert_allclose(out_b[0].detach().double().cpu().numpy(), cpu.numpy(), atol=tol)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"taus": ()}, "taus"),
        ({"taus": (0.1, -1.0)}, "taus"),
        ({"output": "power"}, "'output' must be one of"),
        ({"window": "gauss"}, "'window' must be one of"),
        ({"n_eig": 0}, "n_eig"),
        ({"freq0": -1}, "freq0"),
        ({"n_eig": 3, "freq0": 3}, "freq0"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"operators": [1.0]}, "operators"),
    ],
)
def test_config_errors(kwargs, match):
    kwargs = {"taus": (0.1,), **kwargs}
    with pytest.raises(ConfigError, match=match):
        AWFTLayer(**kwargs)


def test_forward_errors(bases, funcs):
    f = torch.as_tensor(funcs)
    with pytest.raises(ValueError, match="expected 2 input functions"):
        AWFTLayer((0.1,), function_names=["a", "b"])(f, bases)
    with pytest.raises(ValueError, match="vertices"):
        AWFTLayer((0.1,))(f[:10], bases)
    with pytest.raises(TypeError, match="SpectralBases or BatchedBases"):
        AWFTLayer((0.1,))(f, {"evecs": 0})
    with pytest.raises(ValueError, match="batch size"):
        AWFTLayer((0.1,))(f[None].expand(3, -1, -1), collate_bases([bases, bases]))
    with pytest.raises(KeyError, match="not in"):
        AWFTLayer((0.1,), operators=[(100.0, 1.0)])(f, bases)


# ---------------------------------------------------------------------------------------------
# PyG adapter
# ---------------------------------------------------------------------------------------------


def test_from_pyg_duck_typed():
    pos = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    face = torch.tensor([[0, 0, 0, 1], [1, 2, 3, 2], [2, 3, 1, 3]])
    v, f = from_pyg(SimpleNamespace(pos=pos, face=face))
    assert v.dtype == np.float64 and v.shape == (4, 3)
    assert f.dtype == np.int64 and f.shape == (4, 3)
    np.testing.assert_array_equal(f[1], [0, 2, 3])
    with pytest.raises(MeshError, match=r"\(3, F\)"):
        from_pyg(SimpleNamespace(pos=pos, face=face.T))
    with pytest.raises(MeshError, match="indices"):
        from_pyg(SimpleNamespace(pos=pos, face=face + 1))
    with pytest.raises(MeshError, match="needs .pos"):
        from_pyg(SimpleNamespace(pos=pos))
    with pytest.raises(MeshError, match="integer"):
        from_pyg(SimpleNamespace(pos=pos, face=face.float()))
