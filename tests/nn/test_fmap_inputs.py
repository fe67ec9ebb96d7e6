"""The inputs of the deep functional-map model: the paper's AWFT formula (no per-vertex window
normalisation, spec §12 item 6), the WKS-128 / HKS-16 presets and the input table."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from conftest import make_icosphere  # noqa: E402

from torch_awft.geometry.mesh import load_mesh  # noqa: E402
from torch_awft.geometry.precompute import precompute  # noqa: E402
from torch_awft.nn.descriptors import PRESETS, compute_descriptor, preset_layer  # noqa: E402
from torch_awft.nn.fmap_net import INPUTS, input_precompute_config  # noqa: E402
from torch_awft.nn.transform import heat_window, total_weighted_power  # noqa: E402


def _mesh():
    v, f = make_icosphere(3)
    r = 1.0 + 0.1 * np.random.default_rng(0).random(len(v))
    return load_mesh(v * r[:, None], f)


def test_paper_formula_differs_from_the_code_by_the_squared_window_norms():
    mesh = _mesh()
    b = precompute(mesh, alphas=(100.0,), thetas=(0.0,), k=40)
    evecs = torch.as_tensor(np.asarray(b.evecs), dtype=torch.float64)
    evals = torch.as_tensor(b.evals, dtype=torch.float64)
    mass = torch.as_tensor(b.mass, dtype=torch.float64)
    f = torch.as_tensor(np.c_[np.ones(mesh.n_vertices), mesh.vertices[:, 2]])
    taus = torch.tensor([0.002, 0.05], dtype=torch.float64)
    kw = dict(area=float(b.area), normalize=False)
    code = total_weighted_power(evecs, evals, mass, f, taus, **kw)  # (N, T·O·F)
    paper = total_weighted_power(evecs, evals, mass, f, taus, window_norm=False, **kw)
    g = heat_window(evals[None], torch.tensor([float(b.area)], dtype=torch.float64), taus, 0)[0]
    c2 = (evecs.square() @ g.square().transpose(-1, -2))  # (O, N, T): ‖translated window‖²
    c2 = c2.permute(1, 2, 0)[:, :, :, None].expand(-1, -1, -1, 2).reshape(mesh.n_vertices, -1)
    assert torch.allclose(paper, code * c2, rtol=1e-8, atol=1e-14 * float(paper.abs().max()))
    assert not torch.allclose(paper / paper.norm(dim=0), code / code.norm(dim=0), rtol=1e-3)


def test_presets_behind_the_inputs():
    mesh = _mesh()
    b = precompute(mesh, alphas=(), thetas=(), k=200)
    assert compute_descriptor(mesh, "wks128", bases=b)[0].shape == (mesh.n_vertices, 128)
    assert compute_descriptor(mesh, "hks16", bases=b)[0].shape == (mesh.n_vertices, 16)
    assert not preset_layer("paper-awft80-eq").window_norm
    assert preset_layer("paper-awft80").window_norm
    assert preset_layer("paper-awft80", learn_tau=True).learn_tau
    assert all(p in PRESETS for ps in INPUTS.values() for p in ps)
    assert len(input_precompute_config("wks").alphas) == 0
    assert len(input_precompute_config("awft").alphas) == 2
