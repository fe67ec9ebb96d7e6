"""DiffusionNet and its operators: tangent gradients, gradcheck of the blocks in float64,
invariance of the features to rigid motions (intrinsic inputs) and equivariance to vertex
permutations, and the geomfum drop-in (skipped without geomfum).

Meshes are small (a bumpy icosphere of 642 vertices, no symmetry, so its eigenvalues are
simple; SyntheticHumans at 602 vertices for the AWFT input).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from conftest import make_icosphere  # noqa: E402

from torch_awft.geometry.gradients import gradient_operator, tangent_frames  # noqa: E402
from torch_awft.geometry.mesh import load_mesh  # noqa: E402
from torch_awft.geometry.precompute import precompute  # noqa: E402
from torch_awft.nn.diffusion_net import (  # noqa: E402
    DiffusionNet,
    DiffusionNetBlock,
    SurfaceOperators,
)
from torch_awft.nn.fmap_net import FmapNet, make_shape, shape_arrays  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _bumpy_sphere(subdivisions: int = 2, seed: int = 0):
    v, f = make_icosphere(subdivisions)
    r = 1.0 + 0.15 * np.random.default_rng(seed).random(len(v))
    return load_mesh(v * r[:, None], f)


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# ---------------------------------------------------------------------------------------------
# Tangent gradients (geometry layer)
# ---------------------------------------------------------------------------------------------


def test_gradient_of_a_linear_function_on_a_plane_is_exact():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8)), -1).reshape(-1, 2)
    v = np.c_[g, np.zeros(len(g))]
    idx = np.arange(64).reshape(8, 8)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), \
        idx[1:, 1:].ravel()
    f = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    gx, gy, n = gradient_operator(v, f)
    e1, e2 = tangent_frames(n)
    w = np.array([0.7, -1.3, 0.0])
    fv = v @ w
    assert np.allclose(gx @ fv, e1 @ w, atol=1e-10)
    assert np.allclose(gy @ fv, e2 @ w, atol=1e-10)
    assert np.allclose(gx @ np.ones(64), 0) and np.allclose(gy @ np.ones(64), 0)
    assert np.allclose(np.cross(e1, e2), n)


def test_gradient_on_a_sphere_is_tangent_and_close_to_the_projection():
    v, f = make_icosphere(3)
    gx, gy, n = gradient_operator(v, f)
    e1, e2 = tangent_frames(n)
    w = np.array([0.3, -1.0, 0.5])
    proj = w - (n @ w)[:, None] * n  # the true surface gradient of x ↦ w·x
    est = (gx @ (v @ w))[:, None] * e1 + (gy @ (v @ w))[:, None] * e2
    assert np.abs(est - proj).max() < 0.05 * np.linalg.norm(w)


# ---------------------------------------------------------------------------------------------
# DiffusionNet blocks
# ---------------------------------------------------------------------------------------------


def _ops(mesh, k: int, dtype=torch.float64) -> SurfaceOperators:
    b = precompute(mesh, alphas=(), thetas=(), k=k)
    gx, gy, _ = gradient_operator(mesh.vertices, mesh.faces_oriented)
    ev, phi = b.basis(0.0, 0.0)
    return SurfaceOperators.from_numpy(phi, ev, b.mass, gx, gy, dtype=dtype)


def test_diffusion_net_block_gradcheck_float64():
    mesh = _bumpy_sphere(1)  # 42 vertices
    ops = _ops(mesh, 10)
    torch.manual_seed(0)
    block = DiffusionNetBlock(4, mlp_hidden=(5,)).double()
    with torch.no_grad():
        block.diffusion_time.uniform_(0.01, 0.1)  # away from |t|'s kink at 0
    params = dict(block.named_parameters())
    names = list(params)
    h = torch.randn(mesh.n_vertices, 4, dtype=torch.float64, requires_grad=True)

    def fn(h, *p):
        return torch.func.functional_call(block, dict(zip(names, p, strict=True)), (h, ops))

    inputs = (h, *(params[n].detach().clone().requires_grad_(True) for n in names))
    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-5)


def test_diffusion_net_diffusion_time_zero_is_the_spectral_projection_and_large_is_the_mean():
    mesh = _bumpy_sphere(1)
    ops = _ops(mesh, 10)
    block = DiffusionNetBlock(3).double()
    h = torch.randn(mesh.n_vertices, 3, dtype=torch.float64)
    from torch_awft.nn.diffusion_net import spectral_diffusion

    t0 = spectral_diffusion(h, torch.zeros(3, dtype=torch.float64), ops.evecs, ops.evals,
                            ops.mass)
    proj = ops.evecs @ (ops.evecs.T @ (ops.mass[:, None] * h))
    assert torch.allclose(t0, proj)
    tinf = spectral_diffusion(h, torch.full((3,), 1e6, dtype=torch.float64), ops.evecs,
                              ops.evals, ops.mass)
    mean = (ops.mass[:, None] * h).sum(0) / ops.mass.sum()
    assert torch.allclose(tinf, mean.expand_as(tinf), atol=1e-10)
    assert block(h, ops).shape == h.shape


def test_diffusion_net_runs_in_float32_and_checks_its_inputs():
    mesh = _bumpy_sphere(1)
    ops = _ops(mesh, 12, torch.float32)
    net = DiffusionNet(5, 7, width=8, n_blocks=2, k_eig=12)
    y = net(torch.randn(mesh.n_vertices, 5), ops)
    assert y.shape == (mesh.n_vertices, 7) and y.dtype == torch.float32
    assert DiffusionNet(**net.config()).config() == net.config()
    with pytest.raises(ValueError, match="eigenpairs"):
        DiffusionNet(5, 7, width=8, k_eig=20)(torch.randn(mesh.n_vertices, 5), ops)
    with pytest.raises(ValueError, match="input rows"):
        net(torch.randn(3, 5), ops)


# ---------------------------------------------------------------------------------------------
# Invariance and equivariance of the features
# ---------------------------------------------------------------------------------------------


def _net(in_channels: int, input_name: str, shapes) -> FmapNet:
    torch.manual_seed(1)
    net = FmapNet(in_channels, input=input_name, out_channels=16, width=16, n_blocks=2, k=10,
                  k_diffusion=20).double()
    net.fit_normalization(shapes)
    with torch.no_grad():  # non-zero diffusion times and rotations, so that both matter
        for b in net.net.blocks:
            b.diffusion_time.uniform_(0.0, 0.05)
    return net.eval()


def _shape(mesh, input_name, bases):
    return make_shape(shape_arrays(mesh, input_name, bases, k_diffusion=20),
                      dtype=torch.float64)


def test_wks_features_are_invariant_to_rigid_motions():
    mesh = _bumpy_sphere(3)
    moved = load_mesh(mesh.vertices @ _rotation(3).T + [0.4, -2.0, 1.0], mesh.faces)
    a = _shape(mesh, "wks", precompute(mesh, alphas=(), thetas=(), k=200))
    b = _shape(moved, "wks", precompute(moved, alphas=(), thetas=(), k=200))  # own bases
    net = _net(128, "wks", [a])
    with torch.no_grad():
        fa, fb = net.features(a), net.features(b)
    assert torch.allclose(fa, fb, atol=1e-5 * fa.abs().max())
    # the gradient features are on: a mirror image changes the features
    mirror = load_mesh(mesh.vertices * [-1.0, 1.0, 1.0], mesh.faces[:, ::-1])
    c = _shape(mirror, "wks", precompute(mirror, alphas=(), thetas=(), k=200))
    with torch.no_grad():
        fc = net.features(c)
    assert (fa - fc).abs().max() > 1e-3 * fa.abs().max()


def test_awft_features_are_invariant_to_rigid_motions():
    from torch_awft.data import SyntheticHumans
    from torch_awft.nn.descriptors import preset_config

    mesh = SyntheticHumans(n_subjects=1, n_poses=1, resolution=1)[0].mesh
    moved = load_mesh(mesh.vertices @ _rotation(5).T + [1.0, 2.0, -3.0], mesh.faces)
    # the bases of a rigid motion are the same matrices; they are shared so that the test
    # is about the network, the gradient operators and the AWFT's curvature input
    bases = precompute(mesh, config=preset_config("paper-awft"))
    from torch_awft.geometry.bases import SpectralBases
    from torch_awft.geometry.cache import mesh_key

    # the same matrices, declared as the moved mesh's (bases of one mesh are refused for another)
    moved_bases = SpectralBases(bases.mass, bases.area, bases.configs, bases.evals, bases.evecs,
                                {**bases.meta, "mesh_key": mesh_key(moved.vertices, moved.faces)})
    a, b = _shape(mesh, "awft", bases), _shape(moved, "awft", moved_bases)
    assert torch.allclose(a.desc, b.desc, rtol=1e-4, atol=1e-6)
    net = _net(80, "awft", [a])
    with torch.no_grad():
        fa, fb = net.features(a), net.features(b)
    assert torch.allclose(fa, fb, atol=1e-4 * fa.abs().max())


def test_features_are_equivariant_to_vertex_permutations():
    mesh = _bumpy_sphere(3)
    perm = np.random.default_rng(7).permutation(mesh.n_vertices)
    inv = np.argsort(perm)
    permuted = load_mesh(mesh.vertices[perm], inv[mesh.faces])
    bases = precompute(mesh, alphas=(), thetas=(), k=200)
    from torch_awft.geometry.bases import SpectralBases
    from torch_awft.geometry.cache import mesh_key

    pb = SpectralBases(bases.mass[perm], bases.area, bases.configs, bases.evals,
                       bases.evecs[:, perm],
                       {**bases.meta, "mesh_key": mesh_key(permuted.vertices, permuted.faces)})
    a, b = _shape(mesh, "wks", bases), _shape(permuted, "wks", pb)
    net = _net(128, "wks", [a])
    with torch.no_grad():
        fa, fb = net.features(a), net.features(b)
    assert torch.allclose(fa[perm], fb, atol=1e-8 * fa.abs().max())


# ---------------------------------------------------------------------------------------------
# geomfum drop-in (README snippet)
# ---------------------------------------------------------------------------------------------


def test_awft_layer_feeds_geomfum_diffusionnet_and_gradients_reach_the_window():
    pytest.importorskip("geomfum")
    from geomfum.shape import TriangleMesh
    from geomfum.wrap.diffusionnet import DiffusionnetFeatureExtractor

    from torch_awft import AWFTLayer
    from torch_awft.data import SyntheticHumans

    mesh = SyntheticHumans(n_subjects=1, n_poses=1, resolution=1)[0].mesh
    bases = precompute(mesh, alphas=[100.0], thetas=[0.0], k=30)  # isotropic + 1 anisotropic
    awft = AWFTLayer(taus=(0.002, 0.05), learn_tau=True)
    f = torch.tensor(mesh.vertices, dtype=torch.float32)  # any per-vertex input functions
    shape = TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    net = DiffusionnetFeatureExtractor(in_channels=12, out_channels=16, k=30)
    ops = [t.float().unsqueeze(0) for t in net._get_operators(shape, k=30)]
    opt = torch.optim.Adam([*net.parameters(), *awft.parameters()], lr=1e-2)
    tau0 = awft.taus.detach().clone()
    feat = net.model(f[None], None, awft(f, bases)[None], *ops)  # (1, N, 16)
    assert feat.shape == (1, mesh.n_vertices, 16)
    feat.square().mean().backward()
    assert awft.log_tau.grad is not None and torch.all(awft.log_tau.grad != 0)
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())
    opt.step()
    assert not torch.equal(awft.taus.detach(), tau0)
