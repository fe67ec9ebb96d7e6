"""Descriptor presets: shapes, names, invariances, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from torch_awft import ConfigError, load_mesh, precompute
from torch_awft.nn.descriptors import PRESETS, compute_descriptor, preset_config

EXPECTED_CHANNELS = {
    "paper-awft": 100, "paper-awft80": 80, "paper-wft": 50, "wft": 10, "bmm": 200,
    "segmentation": 400, "saliency": 60, "hks": 100, "wks": 100, "gps": 20,
}


@pytest.fixture(scope="module")
def shape():
    s = trimesh.creation.icosphere(subdivisions=3)
    v = s.vertices * np.array([1.0, 0.7, 0.5])
    v = v * (1 + 0.1 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return load_mesh(v, s.faces, source="<bumpy>")


@pytest.fixture(scope="module")
def bases(shape):
    cfg = preset_config("saliency").replace()  # 12 angles at α=300 ...
    b_sal = precompute(shape, config=cfg)
    b = precompute(shape, config=preset_config("paper-awft"))
    return {"saliency": b_sal, "default": b}


@pytest.mark.parametrize("name", sorted(EXPECTED_CHANNELS))
def test_preset_shapes_and_names(shape, bases, name):
    b = bases["saliency"] if name == "saliency" else bases["default"]
    desc, names = compute_descriptor(shape, name, bases=b)
    assert desc.shape == (shape.n_vertices, EXPECTED_CHANNELS[name])
    assert len(names) == desc.shape[1] and len(set(names)) == len(names) or name == "paper-awft"
    assert np.isfinite(desc).all()
    if PRESETS[name].normalize and PRESETS[name].kind == "transform":
        np.testing.assert_allclose(np.linalg.norm(desc, axis=0), 1.0, rtol=1e-10)


def test_paper_awft_duplicates_the_isotropic_block(shape, bases):
    desc, _ = compute_descriptor(shape, "paper-awft", bases=bases["default"])
    np.testing.assert_allclose(desc[:, 0:5], desc[:, 5:10], atol=1e-12)
    d80, _ = compute_descriptor(shape, "paper-awft80", bases=bases["default"])
    np.testing.assert_allclose(d80[:, :40], desc[:, 10:50], atol=1e-12)


def test_awft_is_invariant_to_rigid_motion_and_scale(shape, bases):
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    moved = load_mesh(2.0 * shape.vertices @ q.T + 5.0, shape.faces)
    a, _ = compute_descriptor(shape, "paper-awft80", bases=bases["default"])
    b, _ = compute_descriptor(moved, "paper-awft80")
    np.testing.assert_allclose(b, a, atol=1e-6)


def test_float32_matches_float64(shape, bases):
    a, _ = compute_descriptor(shape, "paper-awft80", bases=bases["default"])
    b, _ = compute_descriptor(shape, "paper-awft80", bases=bases["default"],
                              dtype=torch.float32)
    assert np.abs(a - b).max() < 1e-5


def test_errors(shape, bases):
    with pytest.raises(ConfigError, match="unknown preset"):
        compute_descriptor(shape, "sift", bases=bases["default"])
    small = bases["default"].truncate(10)
    with pytest.raises(ConfigError, match="needs 200 eigenpairs"):
        compute_descriptor(shape, "paper-awft", bases=small)


def test_isotropic_channels_equal_the_wft(shape, bases):
    awft, _ = compute_descriptor(shape, "paper-awft", bases=bases["default"])
    wft, _ = compute_descriptor(shape, "wft", bases=bases["default"])
    np.testing.assert_allclose(awft[:, 0:5], wft[:, 0:5], atol=1e-12)
    np.testing.assert_allclose(awft[:, 50:55], wft[:, 5:10], atol=1e-12)


def test_theta_and_theta_plus_pi_give_identical_channels(shape):
    from torch_awft.geometry.bases import OperatorConfig, SpectralBases
    from torch_awft.geometry.curvature import principal_curvature
    from torch_awft.geometry.eigen import eigenpairs
    from torch_awft.geometry.frames import face_frames
    from torch_awft.geometry.laplacian import anisotropic_stiffness, lumped_mass
    from torch_awft.nn.layer import AWFTLayer

    v, f = shape.vertices, shape.faces_oriented
    pc = principal_curvature(v, f, mode="robust")
    mass = lumped_mass(v, f)
    pairs = [eigenpairs(anisotropic_stiffness(v, f, face_frames(v, f, pc, th), 100.0), mass, 40)
             for th in (np.pi / 4, np.pi / 4 + np.pi)]
    # two separately computed operators (no canonicalisation): same channels
    configs = [OperatorConfig(100.0, 0.1), OperatorConfig(100.0, 0.2)]
    b = SpectralBases(mass, float(mass.sum()), configs,
                      np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]))
    fx = torch.as_tensor(shape.vertices[:, :2] ** 2, dtype=torch.float64)
    out = AWFTLayer(taus=(0.002, 0.05)).double()(fx, b)  # channels τ → operator → function
    out = out.reshape(shape.n_vertices, 2, 2, 2)
    np.testing.assert_allclose(out[:, :, 0].numpy(), out[:, :, 1].numpy(), atol=1e-9)
