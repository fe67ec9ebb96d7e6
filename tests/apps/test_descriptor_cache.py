"""The descriptor cache (torch_awft.nn.descriptor_cache) and the evaluation's describe step
that reads it: hits are the computed arrays, any changed ingredient misses, a damaged entry
is recomputed with a warning, and the trainer's keys are those of its first descriptor cache.

Two synthetic humans (602 vertices) with the presets cut to K = 50 eigenpairs.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from torch_awft import load_mesh
from torch_awft.apps.correspondence import describe, describe_samples
from torch_awft.nn import descriptors
from torch_awft.nn.descriptor_cache import DescriptorCache, descriptor_code_hash, descriptor_key
from torch_awft.nn.descriptors import preset_config

METHODS = ["awft", "hks"]

@pytest.fixture(scope="module")
def k50():
    """The presets behind METHODS (and the bases config) at K = 50, to keep the solves short;
    one BLAS and one torch thread for the module (recomputations compare bit for bit)."""
    import torch
    from threadpoolctl import threadpool_limits

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    with pytest.MonkeyPatch.context() as mp, threadpool_limits(1):
        for name in ("paper-awft", "paper-awft80", "hks"):
            mp.setitem(descriptors.PRESETS, name,
                       dataclasses.replace(descriptors.PRESETS[name], k=50))
        yield
    torch.set_num_threads(n)


def humans():
    from torch_awft.data import SyntheticHumans

    ds = SyntheticHumans(n_subjects=1, n_poses=2, resolution=1, seed=0)
    return [ds[i] for i in range(len(ds))]


@pytest.fixture(scope="module")
def first_run(k50, tmp_path_factory):
    """(bases cache folder, descriptors of a first, cache-filling run)."""
    cache = tmp_path_factory.mktemp("bases")
    return cache, describe_samples(humans(), METHODS, cache=cache, progress=False)


def no_bases(*args, **kwargs):
    raise AssertionError("the bases were read although every descriptor was cached")


def test_a_hit_returns_the_computed_arrays_without_the_bases(first_run, monkeypatch):
    cache, first = first_run
    entries = sorted((cache / "descriptors").glob("*.npy"))
    assert len(entries) == 2 * len(METHODS)  # 2 shapes x 2 presets
    monkeypatch.setattr(describe, "_bases_for", no_bases)
    again = describe_samples(humans(), METHODS, cache=cache, progress=False, jobs=2)
    for m in METHODS:
        assert again[m].keys() == first[m].keys()
        for name, d in first[m].items():
            assert again[m][name].dtype == np.float64
            np.testing.assert_array_equal(again[m][name], d)


def test_the_cached_arrays_are_those_computed_without_a_cache(first_run):
    cache, first = first_run
    fresh = describe_samples(humans(), METHODS, cache=cache, progress=False,
                             descriptor_cache=False)
    for m in METHODS:
        for name, d in first[m].items():
            np.testing.assert_array_equal(fresh[m][name], d)


def test_opting_out_neither_reads_nor_writes(k50, tmp_path):
    describe_samples(humans()[:1], ["hks"], cache=tmp_path, progress=False,
                     descriptor_cache=None)
    assert not (tmp_path / "descriptors").exists()


def test_another_frames_mode_misses_and_is_cached_beside(first_run, monkeypatch):
    cache, _ = first_run
    before = set((cache / "descriptors").glob("*.npy"))
    ref = describe_samples(humans()[:1], ["awft"], frames="reference", cache=cache,
                           progress=False)
    new = set((cache / "descriptors").glob("*.npy")) - before
    assert len(new) == 1
    monkeypatch.setattr(describe, "_bases_for", no_bases)
    again = describe_samples(humans()[:1], ["awft"], frames="reference", cache=cache,
                             progress=False)
    name = next(iter(ref["awft"]))
    np.testing.assert_array_equal(again["awft"][name], ref["awft"][name])


def test_every_ingredient_changes_the_key(k50, monkeypatch):
    mesh = humans()[0].mesh
    preset = descriptors.PRESETS["paper-awft80"]
    config = preset_config("paper-awft", "aligned")
    key = descriptor_key(mesh, preset, "aligned", config)
    assert key == descriptor_key(mesh, "paper-awft80", "aligned", config)  # name or preset
    moved = load_mesh((mesh.vertices + 1e-9, mesh.faces))
    others = [
        descriptor_key(moved, preset, "aligned", config),
        descriptor_key(mesh, "hks", "aligned", config),
        descriptor_key(mesh, dataclasses.replace(preset, taus=(0.002, 0.06)), "aligned", config),
        descriptor_key(mesh, dataclasses.replace(preset, k=40), "aligned", config),
        descriptor_key(mesh, preset, "reference", config),
        descriptor_key(mesh, preset, "aligned", config.replace(cache_dtype="float64")),
        descriptor_key(mesh, preset, "aligned", config.replace(smoothing=5)),
    ]
    from torch_awft.nn import descriptor_cache

    monkeypatch.setattr(descriptor_cache, "descriptor_code_hash", lambda: "another version")
    others.append(descriptor_key(mesh, preset, "aligned", config))
    assert len({key, *others}) == len(others) + 1


@pytest.mark.parametrize("damage", ["truncated", "garbage", "nan", "rows", "ints"])
def test_a_damaged_entry_is_recomputed_with_a_warning(first_run, damage):
    cache, first = first_run
    sample = humans()[1]
    config = describe._bases_config(sample, "aligned", cache)
    path = DescriptorCache(cache / "descriptors").path(
        descriptor_key(sample.mesh, "hks", "aligned", config))
    good = np.load(path)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:-100])
    elif damage == "garbage":
        path.write_bytes(b"not an npy file")
    elif damage == "nan":
        np.save(path, np.full_like(good, np.nan))
    elif damage == "rows":
        np.save(path, good[:-1])
    else:
        np.save(path, good.astype(np.int64))
    with pytest.warns(UserWarning, match="corrupt descriptor cache entry"):
        got = describe_samples([sample], ["hks"], cache=cache, progress=False)
    np.testing.assert_array_equal(got["hks"][sample.name], first["hks"][sample.name])
    np.testing.assert_array_equal(np.load(path), good)  # the entry is whole again
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        describe_samples([sample], ["hks"], cache=cache, progress=False)


def test_a_float32_entry_serves_float32_but_not_float64(tmp_path):
    dc = DescriptorCache(tmp_path)
    d = np.random.default_rng(0).standard_normal((7, 3))
    np.save(dc.path("k"), d.astype(np.float32))
    assert dc.load("k", 7, np.float64) is None
    np.testing.assert_array_equal(dc.load("k", 7, np.float32), d.astype(np.float32))
    got = dc.get("k", 7, lambda: d)  # recomputed and replaced by the float64 array
    np.testing.assert_array_equal(got, d)
    assert np.load(dc.path("k")).dtype == np.float64
    np.testing.assert_array_equal(dc.load("k", 7, np.float32), d.astype(np.float32))


def test_a_non_finite_result_is_not_cached(tmp_path):
    dc = DescriptorCache(tmp_path)
    assert dc.save("k", np.array([[np.inf, 1.0]])) is None
    assert not dc.path("k").exists()


def test_the_trainer_keys_are_those_of_its_first_descriptor_cache(k50):
    """``training/triplet_data.py`` keyed its entries with this formula before the key moved
    to the nn layer: the entries written since stay valid."""
    from torch_awft.geometry.cache import cache_key
    from torch_awft.training.common import plain

    mesh = humans()[0].mesh
    for frames in ("aligned", "reference"):
        preset = dataclasses.replace(descriptors.PRESETS["paper-awft80"], k=30)
        first = cache_key(mesh.vertices, mesh.faces, {
            "what": "training-input-descriptor", "version": 1, "frames": frames,
            "preset": plain(dataclasses.asdict(preset)),
            "precompute": preset_config(preset, frames).to_dict(),
            "code": descriptor_code_hash(),
        })
        assert descriptor_key(mesh, preset, frames, preset_config(preset, frames)) == first
