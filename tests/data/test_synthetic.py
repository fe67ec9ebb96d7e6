"""SyntheticHumans: topology, exact symmetry, near-isometric poses, determinism, precompute."""

from __future__ import annotations

import pickle
import time
import warnings

import numpy as np
import pytest
import torch

from torch_awft import PrecomputeConfig, load_mesh
from torch_awft.data import ShapePair, ShapeSample, SyntheticHumans
from torch_awft.data.synthetic import (
    BONE_MIRROR,
    BONES,
    PoseParams,
    SubjectParams,
    coarse_body,
    loop_subdivision,
    synthetic_template,
)
from torch_awft.errors import TorchAWFTError

torch.set_num_threads(1)
MIRROR = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def humans() -> SyntheticHumans:
    return SyntheticHumans(n_subjects=2, n_poses=3, seed=0)


@pytest.fixture(scope="module")
def samples(humans: SyntheticHumans) -> list[ShapeSample]:
    return [humans[i] for i in range(len(humans))]


def _edges(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _edge_lengths(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _load_strict(v: np.ndarray, f: np.ndarray):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any MeshWarning (components, boundary, ...) fails
        return load_mesh(v, f)


def test_template_is_closed_oriented_single_component_manifold(humans):
    t = humans.template()
    mesh = _load_strict(t.mesh.vertices, t.mesh.faces)
    r = mesh.report
    assert r.closed and r.n_components == 1 and r.n_nonmanifold_vertices == 0
    assert r.orientation_consistent and not mesh.reoriented
    assert r.euler_characteristic == 2  # genus 0
    assert _signed_volume(mesh.vertices, mesh.faces) > 0  # outward normals


def test_every_posed_shape_is_valid(samples):
    for s in samples:
        mesh = _load_strict(s.mesh.vertices, s.mesh.faces)
        assert mesh.report.closed and mesh.report.n_components == 1
        assert _signed_volume(mesh.vertices, mesh.faces) > 0


def test_sizes_per_resolution():
    counts = [synthetic_template(resolution=r)[0].shape[0] for r in range(3)]
    assert counts == [152, 602, 2402]
    n = SyntheticHumans(1, 1)[0].n_vertices
    assert 1000 <= n <= 3000  # the default is small


def test_symmetry_map_is_exact_involution_and_mirrors_template(humans):
    t = humans.template()
    sym = t.sym
    n = t.n_vertices
    assert sym.dtype == np.int64 and sym.shape == (n,)
    assert np.array_equal(sym[sym], np.arange(n))
    v = t.mesh.vertices
    assert np.array_equal(v[sym], v * MIRROR)  # bit-exact mirror images
    fixed = sym == np.arange(n)
    assert np.all(v[fixed, 0] == 0.0) and 0 < fixed.sum() < n // 10
    # the mirrored triangles are triangles of the mesh (with reversed orientation)
    f = t.mesh.faces
    mirrored = sym[f][:, ::-1]
    canon = {tuple(np.roll(x, -int(np.argmin(x)))) for x in f}
    assert all(tuple(np.roll(x, -int(np.argmin(x)))) in canon for x in mirrored)
    # every subject's rest shape is exactly symmetric too
    for s in range(humans.n_subjects):
        vs = humans.template(s).mesh.vertices
        assert np.array_equal(vs[sym], vs * MIRROR)


def test_coarse_body_and_weights_are_symmetric():
    v, quads, w, perm = coarse_body()
    assert np.array_equal(v[perm], v * MIRROR)
    assert np.array_equal(perm[perm], np.arange(v.shape[0]))
    assert quads.shape[1] == 4 and w.shape == (v.shape[0], len(BONES))
    assert np.allclose(w.sum(axis=1), 1.0)
    assert np.allclose(w[perm][:, BONE_MIRROR], w)


def test_skinning_weights_partition_of_unity_and_mirror(humans):
    w = humans.skinning_weights
    sym = humans.symmetry_map()
    assert np.allclose(w.sum(axis=1), 1.0) and w.min() >= 0
    assert np.allclose(w[sym][:, BONE_MIRROR], w)


def test_samples_carry_identity_ground_truth_and_symmetry(humans, samples):
    s = samples[4]
    n = s.n_vertices
    assert s.name == "synth_s01_p01" and (s.subject, s.pose, s.index) == (1, 1, 4)
    assert np.array_equal(s.gt, np.arange(n)) and np.array_equal(s.vts, np.arange(n))
    assert np.array_equal(s.sym, humans.symmetry_map()) and np.array_equal(s.vts_sym, s.sym)
    assert s.mesh.vertices.shape == (n, 3) and s.mesh.faces.dtype == np.int64
    assert "synth_s01_p01" in repr(s) and "SyntheticHumans(6" in repr(humans)
    assert humans["synth_s01_p01"].name == s.name and humans[-1].name == "synth_s01_p02"
    with pytest.raises(IndexError):
        humans[6]
    pair = humans.pair(0, 4)
    assert isinstance(pair, ShapePair)
    assert np.array_equal(pair.query, np.arange(n)) and np.array_equal(pair.target, np.arange(n))
    assert np.array_equal(pair.target_sym, s.sym)


def test_identical_connectivity(samples, humans):
    for s in samples:
        assert np.array_equal(s.mesh.faces, samples[0].mesh.faces)
        assert np.array_equal(s.mesh.faces, humans.faces)


def test_poses_are_near_isometric_and_subjects_are_not(humans, samples):
    e = _edges(humans.faces)
    for subject in range(humans.n_subjects):
        rest = _edge_lengths(humans.template(subject).mesh.vertices, e)
        for s in samples:
            if s.subject != subject:
                continue
            rel = np.abs(_edge_lengths(s.mesh.vertices, e) / rest - 1.0)
            assert np.median(rel) < 0.05, (s.name, np.median(rel))
            assert np.percentile(rel, 90) < 0.2, (s.name, np.percentile(rel, 90))
    # same pose, different subjects: the proportions change (non-isometric)
    a, b = samples[0].mesh.vertices, samples[3].mesh.vertices
    rel = np.abs(_edge_lengths(b, e) / _edge_lengths(a, e) - 1.0)
    assert np.median(rel) > 0.02
    area = [s.mesh.area for s in (samples[0], samples[3])]
    assert abs(area[0] / area[1] - 1.0) > 0.02


def test_poses_are_asymmetric(samples):
    for s in samples:
        v = s.mesh.vertices
        # a posed shape is far from its own mirror image (left and right differ)
        gap = np.linalg.norm(v[s.sym] * MIRROR - v, axis=1)
        assert np.median(gap) > 0.02, s.name
    p = samples[0].extras["pose_params"]
    assert abs(p.arm_down[0] - p.arm_down[1]) >= 25.0


def test_deterministic_by_seed():
    a = SyntheticHumans(2, 2, seed=3)
    b = SyntheticHumans(2, 2, seed=3)
    c = SyntheticHumans(2, 2, seed=4)
    for i in range(4):
        assert np.array_equal(a[i].mesh.vertices, b[i].mesh.vertices)
    assert not np.allclose(a[3].mesh.vertices, c[3].mesh.vertices)
    # pose p has the same joint angles for every subject, as in FAUST
    assert a.poses[1] == a[1].extras["pose_params"] == a[3].extras["pose_params"]


def test_t_pose_with_zero_pose_scale():
    ds = SyntheticHumans(1, 2, pose_scale=0.0)
    rest = ds.template(0).mesh.vertices
    assert np.allclose(ds[1].mesh.vertices, rest, atol=1e-12)
    assert PoseParams().scaled(2.0) == PoseParams()
    assert SubjectParams() == SubjectParams(height=1.0)


def test_fast_generation():
    ds = SyntheticHumans(2, 2, seed=11)
    t0 = time.perf_counter()
    for i in range(len(ds)):
        ds[i]
    assert (time.perf_counter() - t0) / len(ds) < 1.0


def test_loop_subdivision_properties(meshes):
    v, f = meshes.icosphere(subdivisions=0)
    s, f2, edges = loop_subdivision(f, v.shape[0])
    assert s.shape == (v.shape[0] + edges.shape[0], v.shape[0])
    assert np.allclose(np.asarray(s.sum(axis=1)).ravel(), 1.0)
    v2 = np.asarray(s @ v)
    mesh = _load_strict(v2, f2)
    assert mesh.n_faces == 4 * f.shape[0] and mesh.report.euler_characteristic == 2
    assert _signed_volume(v2, f2) > 0
    r = np.linalg.norm(v2, axis=1)
    assert r.std() / r.mean() < 0.05  # an icosahedron smooths towards a sphere
    with pytest.raises(ValueError, match="closed manifold"):
        loop_subdivision(f[:-1], v.shape[0])


def test_precompute_through_cache(tmp_path):
    cfg = PrecomputeConfig(alphas=(100.0,), thetas_deg=(0.0, 90.0), k=8)
    ds = SyntheticHumans(1, 1, resolution=1, cache=tmp_path / "bases", precompute_config=cfg)
    s = ds[0]
    assert s.has_bases
    b = s.bases
    o, n = len(b.configs), s.n_vertices
    assert b.evals.shape == (o, 8) and b.evecs.shape == (o, n, 8) and b.mass.shape == (n,)
    assert o == 3  # isotropic + two anisotropic operators
    gram = b.evecs[0].T.astype(np.float64) @ (b.mass[:, None] * b.evecs[0])
    assert np.allclose(gram, np.eye(8), atol=1e-4)
    assert list((tmp_path / "bases").glob("*.npz"))
    again = ds[0].bases  # a fresh sample: served from the cache
    assert "cache_path" in again.meta
    assert np.allclose(again.evals, b.evals)
    # samples (with their lazy bases) survive pickling, e.g. DataLoader workers
    clone = pickle.loads(pickle.dumps(ds[0]))
    assert np.allclose(clone.bases.evals, b.evals)


def test_bases_without_config_raise_clear_error():
    s = SyntheticHumans(1, 1, resolution=0)[0]
    assert not s.has_bases
    with pytest.raises(TorchAWFTError, match="precompute_config"):
        _ = s.bases


def test_transform_is_applied():
    ds = SyntheticHumans(1, 2, resolution=0, transform=lambda s: s.name.upper())
    assert ds[1] == "SYNTH_S00_P01"


def test_pair_protocols():
    ds = SyntheticHumans(2, 3, resolution=0)
    assert len(ds.pairs()) == 30 and len(ds.pairs("first_to_rest")) == 5
    intra, inter = ds.pairs("intra_subject"), ds.pairs("inter_subject")
    assert len(intra) == 12 and len(inter) == 18
    with pytest.raises(ValueError, match="unknown protocol"):
        ds.pairs("nope")


@pytest.mark.parametrize(
    "kwargs", [{"n_subjects": 0}, {"n_poses": -1}, {"resolution": 7}, {"resolution": 1.5}]
)
def test_invalid_arguments(kwargs):
    with pytest.raises(ValueError):
        SyntheticHumans(**kwargs)
