"""The bases cache checks content, not only structure (issue 15, item 6): garbage values with
the right key, descending eigenvalues, temporaries of a writer killed with SIGKILL, and racing
writers with different K."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from torch_awft._atomic import remove_stale_temporaries
from torch_awft.errors import CacheError
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute

KW = dict(alphas=[100.0], thetas=[0.0])


def bumpy():
    s = trimesh.creation.icosphere(subdivisions=2)
    v = s.vertices * np.array([1.0, 0.7, 0.5])
    v = v * (1 + 0.1 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return load_mesh(v, s.faces, source="<bumpy>")


def _rewrite(entry: Path, **changes) -> None:
    with np.load(entry) as z:
        arrays = dict(z)
    arrays.update({k: f(arrays[k]) for k, f in changes.items()})
    with open(entry, "wb") as fh:
        np.savez(fh, **arrays)


@pytest.mark.parametrize("damage, message", [
    ({"evecs": lambda e: e * 4.0}, "not A-orthonormal"),  # max|ΦᵀAΦ−I| = 15
    ({"evals": lambda e: e[:, ::-1].copy()}, "not ascending"),
    ({"evecs": lambda e: np.where(np.arange(e.shape[2]) == e.shape[2] - 1, 0.0, e)
      .astype(e.dtype)}, "not A-orthonormal"),  # the last column zeroed
])
def test_garbage_values_with_the_right_key_are_recomputed(tmp_path, damage, message):
    m = bumpy()
    a = precompute(m, k=8, cache=tmp_path, **KW)
    (entry,) = tmp_path.glob("*.npz")
    _rewrite(entry, **damage)
    with pytest.warns(UserWarning, match=message):
        b = precompute(m, k=8, cache=tmp_path, **KW)
    assert "cache_path" not in b.meta  # recomputed, not served
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-6)
    assert "cache_path" in precompute(m, k=8, cache=tmp_path, **KW).meta  # and rewritten


def test_documented_limit_permuted_eigenvectors_pass_the_sampled_check(tmp_path):
    """Without the operator there is no residual: A-orthonormal columns in the wrong order
    under ascending eigenvalues are served (README, Guarantees)."""
    m = bumpy()
    a = precompute(m, k=8, cache=tmp_path, **KW)
    (entry,) = tmp_path.glob("*.npz")
    _rewrite(entry, evecs=lambda e: e[:, :, ::-1].copy())
    assert BasesCache(tmp_path).load(a.meta["key"], 8) is not None


def test_a_valid_entry_passes_the_content_check_in_both_dtypes(tmp_path):
    m = bumpy()
    for dtype in ("float32", "float64"):
        cache = BasesCache(tmp_path / dtype, dtype=dtype)
        b = precompute(m, k=30, cache=cache, **KW)
        assert cache.load(b.meta["key"], 30) is not None


_KILLED_WRITER = r"""
import sys, time
import numpy as np
import torch_awft.geometry.cache as c
from torch_awft.geometry.bases import SpectralBases

def half_then_hang(fh, **arrays):
    fh.write(b"PK\x03\x04" + b"\0" * 4096)  # the start of a zip, never finished
    fh.flush()
    open(sys.argv[2], "w").close()
    time.sleep(600)

c.np.savez = half_then_hang
b = SpectralBases(np.ones(4), 4.0, [(0.0, 0.0)], np.zeros((1, 2)), np.zeros((1, 4, 2)))
c.BasesCache(sys.argv[1]).save("0" * 64, b)
"""


def test_temporary_file_of_a_writer_killed_mid_write_is_removed_on_the_next_run(tmp_path):
    cache = tmp_path / "cache"
    ready = tmp_path / "ready"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    child = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(cache), str(ready)],
                             env=env)
    deadline = time.monotonic() + 120
    while not ready.exists() and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ready.exists(), "the writer never started writing"
    assert remove_stale_temporaries(cache, min_age=0.0) == 0  # alive: its file is kept
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    (tmp,) = cache.glob(".*.tmp")
    assert not list(cache.glob("*.npz"))  # nothing half-written in place
    old = time.time() - 3600
    os.utime(tmp, (old, old))  # as the next run finds it, an hour later
    m = bumpy()
    b = precompute(m, k=6, cache=cache, **KW)  # the next run: sweeps, computes, writes
    assert not tmp.exists() and not list(cache.glob(".*.tmp"))
    assert "cache_path" in precompute(m, k=6, cache=cache, **KW).meta
    assert b.k == 6


def test_a_fresh_or_locked_temporary_file_is_not_removed(tmp_path):
    young = tmp_path / ".x.npz.abc.tmp"
    young.write_bytes(b"partial")
    old = time.time() - 300
    os.utime(young, (old, old))  # 5 min: maybe a writer of an older version, which did not lock
    assert remove_stale_temporaries(tmp_path) == 0 and young.exists()
    old = time.time() - 3600
    os.utime(young, (old, old))
    assert remove_stale_temporaries(tmp_path) == 1 and not young.exists()


def test_fewer_eigenpairs_never_replace_more(tmp_path):
    m = bumpy()
    big = precompute(m, k=12, **KW)
    small = big.truncate(5)
    cache = BasesCache(tmp_path)
    key = big.meta["key"]
    cache.save(key, big, big.meta)
    before = cache.path(key).read_bytes()
    cache.save(key, small, small.meta)
    assert cache.path(key).read_bytes() == before and cache.load(key, 12).k == 12
    # a damaged entry with more pairs is replaced
    _rewrite(cache.path(key), evecs=lambda e: e * 3.0)
    cache.save(key, small, small.meta)
    with np.load(cache.path(key)) as z:
        assert z["evals"].shape == (2, 5)


def _race(args):
    root, k, barrier_path, rounds = args
    m = bumpy()
    b = precompute(m, k=12, **KW).truncate(k)
    cache = BasesCache(root)
    while not Path(barrier_path).exists():
        time.sleep(0.001)
    for _ in range(rounds):
        cache.save(b.meta["key"], b, b.meta)
    return b.meta["key"]


def test_racing_writers_with_different_k_leave_the_larger_entry(tmp_path):
    go = tmp_path / "go"
    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        res = pool.map_async(_race, [(str(tmp_path / "c"), 12, str(go), 6),
                                     (str(tmp_path / "c"), 4, str(go), 6)])
        time.sleep(1.0)
        go.touch()
        key, _ = res.get(timeout=300)
    assert BasesCache(tmp_path / "c").load(key, 12).k == 12
    assert not list((tmp_path / "c").glob(".*.tmp"))


@pytest.mark.parametrize("mixup", ["entry is a folder", "cache is a file"])
def test_cache_path_mixups_are_one_line_cache_errors(tmp_path, mixup):
    m = bumpy()
    b = precompute(m, k=4, **KW)
    if mixup == "entry is a folder":
        cache = BasesCache(tmp_path / "c")
        cache.path(b.meta["key"]).mkdir(parents=True)
    else:
        (tmp_path / "c").write_text("not a folder")
        cache = BasesCache(tmp_path / "c")
    with pytest.raises(CacheError, match="cannot write cache entry") as info:
        cache.save(b.meta["key"], b, b.meta)
    assert "\n" not in str(info.value) and b.meta["key"][:16] in str(info.value)
