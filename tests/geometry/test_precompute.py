"""precompute(): spectra with known answers, invariances, the cache and the CLI."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

import torch_awft
from torch_awft.cli.main import main
from torch_awft.errors import MeshError
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import operator_configs, precompute

DATA_ROOT = os.environ.get("AWFT_DATA_ROOT")


def sphere(subdivisions: int, radius: float = 1.0):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return load_mesh(s.vertices, s.faces, source=f"<icosphere {subdivisions}>")


def bumpy(subdivisions: int = 2):
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.array([1.0, 0.7, 0.5])
    v = v * (1 + 0.1 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return load_mesh(v, s.faces, source="<bumpy>")


def test_sphere_spectrum_converges_with_multiplicities():
    # λ_l = l(l+1)/r², multiplicity 2l+1: l = 0..4 fills 25 eigenpairs
    exact = np.concatenate([[d * (d + 1)] * (2 * d + 1) for d in range(5)]) / 2.0**2
    errors = []
    for sub in (3, 4):
        b = precompute(sphere(sub, radius=2.0), alphas=[], thetas=[], k=25)
        ev = b.evals[0]
        assert abs(ev[0]) < 1e-8
        errors.append(np.abs(ev[1:] - exact[1:]).max() / exact[-1])
        # eigenvalue clusters: gaps inside a multiplet are far smaller than between them
        for d in range(1, 5):  # degree d: eigenpairs d² .. (d+1)² − 1
            block = ev[d * d:(d + 1) ** 2]
            assert np.ptp(block) < 0.05 * (exact[(d + 1) ** 2 - 1] - exact[d * d - 1])
    assert errors[1] < errors[0] / 2.5  # discretisation error shrinks (≈ h², here ~4x)
    assert errors[1] < 0.01


def test_bases_contract_and_orthonormality():
    b = precompute(bumpy(), k=20)
    assert isinstance(b, torch_awft.SpectralBases)
    assert b.configs[0] == (0.0, 0.0) and len(b.configs) == 9
    assert b.evals.shape == (9, 20) and b.evecs.shape == (9, b.n_vertices, 20)
    assert np.isclose(b.area, b.mass.sum())
    for o in range(9):
        assert np.all(np.diff(b.evals[o]) >= 0) and b.evals[o, 0] > -1e-10
        gram = b.evecs[o].T @ (b.mass[:, None] * b.evecs[o])
        assert np.abs(gram - np.eye(20)).max() < 1e-8
    assert b.index(100, math.pi) == b.index(100, 0.0)


def test_duplicate_operators_are_computed_once():
    cfgs = operator_configs([0.0, 100.0], [0.0, math.pi, 2 * math.pi, math.pi / 4])
    assert cfgs == [(0.0, 0.0), (100.0, 0.0), (100.0, math.pi / 4)]


def test_eigenvalues_scale_as_inverse_square_and_rigid_invariance():
    m = bumpy()
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    moved = load_mesh(3.0 * m.vertices @ q.T + 1.0, m.faces)
    a = precompute(m, alphas=[100], thetas=[math.pi / 4], k=15)
    b = precompute(moved, alphas=[100], thetas=[math.pi / 4], k=15)
    np.testing.assert_allclose(b.evals[:, 1:], a.evals[:, 1:] / 9.0, rtol=1e-8)


def test_vertex_permutation_equivariance_of_the_spectrum():
    m = bumpy()
    perm = np.random.default_rng(5).permutation(m.n_vertices)
    p = load_mesh(m.vertices[perm], np.argsort(perm)[m.faces])
    a = precompute(m, alphas=[300], thetas=[math.pi / 2], k=12)
    b = precompute(p, alphas=[300], thetas=[math.pi / 2], k=12)
    np.testing.assert_allclose(b.evals[:, 1:], a.evals[:, 1:], rtol=1e-8)
    np.testing.assert_allclose(b.mass, a.mass[perm], rtol=1e-13)


def test_cache_roundtrip_truncation_and_recompute(tmp_path):
    m = bumpy()
    cache = BasesCache(tmp_path / "c", dtype="float64")
    a = precompute(m, k=12, cache=cache)
    assert "cache_path" not in a.meta
    files = list((tmp_path / "c").glob("*.npz"))
    assert len(files) == 1 and not list((tmp_path / "c").glob("*.tmp"))
    b = precompute(m, k=12, cache=cache)
    assert "cache_path" in b.meta
    np.testing.assert_array_equal(a.evals, b.evals)
    np.testing.assert_array_equal(a.evecs, b.evecs)
    c = precompute(m, k=5, cache=cache)  # fewer pairs: served from the same entry
    assert "cache_path" in c.meta and c.k == 5
    np.testing.assert_array_equal(c.evecs, a.evecs[:, :, :5])
    d = precompute(m, k=16, cache=cache)  # more: recomputed and replaced
    assert "cache_path" not in d.meta and d.k == 16
    assert len(list((tmp_path / "c").glob("*.npz"))) == 1
    assert precompute(m, k=16, cache=cache).k == 16


def test_cache_key_depends_on_what_changes_the_result(tmp_path):
    m = bumpy()
    cache = tmp_path / "c"
    precompute(m, k=6, cache=cache)
    precompute(m, k=6, cache=cache, frames="reference")
    precompute(m, k=6, cache=cache, alphas=[50.0])
    moved = load_mesh(m.vertices + 1e-9, m.faces)
    precompute(moved, k=6, cache=cache)
    assert len(list(Path(cache).glob("*.npz"))) == 4


def test_corrupt_cache_entry_is_recomputed_with_a_warning(tmp_path):
    m = bumpy()
    a = precompute(m, k=6, cache=tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:200])
    with pytest.warns(UserWarning, match="corrupt or stale"):
        b = precompute(m, k=6, cache=tmp_path)
    assert "cache_path" not in b.meta
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-9)
    assert "cache_path" in precompute(m, k=6, cache=tmp_path).meta


def _write_entry(args):
    root, seed = args
    m = bumpy()
    b = precompute(m, k=6, alphas=[100], thetas=[0.0])
    cache = BasesCache(root)
    from torch_awft.geometry.cache import cache_key

    key = b.meta["key"]
    for _ in range(5):
        cache.save(key, b, b.meta)
    return cache_key(m.vertices, m.faces, {}) != key


def test_concurrent_writers_leave_a_valid_entry(tmp_path):
    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        assert all(pool.map(_write_entry, [(str(tmp_path), 0), (str(tmp_path), 1)]))
    (entry,) = tmp_path.glob("*.npz")
    assert not list(tmp_path.glob(".*.tmp"))
    m = bumpy()
    b = precompute(m, k=6, alphas=[100], thetas=[0.0], cache=tmp_path)
    assert "cache_path" in b.meta


def test_bad_mesh_writes_nothing(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]], float)
    f = np.array([[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]])
    with pytest.raises(MeshError):
        precompute((v, f), k=2, cache=tmp_path / "c")
    assert not (tmp_path / "c").exists() or not list((tmp_path / "c").iterdir())


def test_cli_precompute_and_cache_hit(tmp_path, capsys):
    m = bumpy()
    path = tmp_path / "bumpy.ply"
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(path)
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("precompute:\n  alphas: [100]\n  thetas_deg: [0, 90]\n  k: 8\n")
    cache = tmp_path / "cache"
    rc = main(["precompute", str(path), str(bad), "--config", str(cfg), "--cache", str(cache)])
    assert rc == 1  # the bad mesh failed, the good one went through
    err = capsys.readouterr().err
    assert "bad.off" in err and "1 of 2 meshes failed" in err
    assert len(list(cache.glob("*.npz"))) == 1
    assert main(["precompute", str(path), "--config", str(cfg), "--cache", str(cache)]) == 0
    assert ": cached" in capsys.readouterr().out


def test_cli_bad_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("precompute:\n  alphas: [100]\n  colour: red\n")
    assert main(["precompute", "x.off", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "colour" in err and "cfg.yaml" in err


@pytest.mark.skipif(not DATA_ROOT, reason="AWFT_DATA_ROOT not set (research data absent)")
def test_faust_registration_end_to_end(tmp_path):
    path = Path(DATA_ROOT) / "MPI-FAUST/training/registrations/tr_reg_000.ply"
    if not path.exists():
        pytest.skip(f"{path} not found")
    b = precompute(path, k=20, cache=tmp_path)
    assert b.n_vertices == 6890 and b.n_operators == 9
    assert "cache_path" in precompute(path, k=20, cache=tmp_path).meta


def test_cli_describe_writes_npy_and_json(tmp_path, capsys):
    import json

    m = bumpy()
    path = tmp_path / "bumpy.off"
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(path)
    out = tmp_path / "out"
    rc = main(["describe", str(path), "--preset", "segmentation", "--cache",
               str(tmp_path / "c"), "--out", str(out)])
    assert rc == 0
    desc = np.load(out / "bumpy.npy")
    meta = json.loads((out / "bumpy.json").read_text())
    assert desc.shape == (m.n_vertices, 400) and len(meta["channels"]) == 400
    assert np.isfinite(desc).all() and (desc >= 0).all()


def test_stacking_the_pairs_frees_each_and_equals_np_stack():
    """precompute stacks the eigen-solves into (O, N, K) while letting go of each (N, K)
    pair once copied (peak one copy, not two; issue #16 item 4): same arrays as np.stack."""
    import weakref

    from torch_awft.geometry.precompute import _draining, _stack_pairs

    class Vecs(np.ndarray):  # an ndarray that can be weakly referenced
        pass

    rng = np.random.default_rng(0)
    pairs = [(rng.random(4), rng.random((6, 4)).view(Vecs)) for _ in range(4)]
    want_vals, want_vecs = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    refs = [weakref.ref(p[1]) for p in pairs]
    alive = []

    def watched():  # counts the pairs alive each time the next one is asked for
        for pair in _draining(pairs):
            alive.append(sum(r() is not None for r in refs))
            yield pair
            del pair

    evals, evecs = _stack_pairs(watched(), 4)
    # asking for pair i: pairs i..3 (list, this generator) and pair i-1 (being copied) only
    assert alive == [4, 4, 3, 2] and pairs == [] and all(r() is None for r in refs)
    assert type(evecs) is np.ndarray and evals.dtype == evecs.dtype == np.float64
    assert np.array_equal(evals, want_vals) and np.array_equal(evecs, want_vecs)
    with pytest.raises(ValueError, match="2 eigen-solves for 3 operators"):
        _stack_pairs(iter([(want_vals[0], want_vecs[0])] * 2), 3)
