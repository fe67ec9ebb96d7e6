"""Descriptors of dataset samples for the correspondence methods, their bases shared.

Layer 5.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft.apps.correspondence.methods import _apply_head, _load_head, method_preset
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.nn.descriptor_cache import DescriptorCache, descriptor_key
from torch_awft.nn.descriptors import compute_descriptor, preset_config

__all__ = ["describe_samples"]


def describe_samples(
    samples: Sequence[Any],
    methods: Iterable[str],
    *,
    frames: str = "aligned",
    cache: Any = None,
    progress: bool = True,
    jobs: int = 1,
    descriptor_cache: Any = True,
) -> dict[str, dict[str, np.ndarray]]:
    """Descriptors ``{method: {shape name: (N, C) float64}}`` of dataset samples.

    Each sample's bases are computed once (through the precompute cache) and shared by all
    methods; a method ``awft+head:PATH`` applies the checkpointed head to ``awft``.
    With ``jobs > 1`` the shapes are described in that many worker processes (one thread
    each); the descriptors are the same.

    ``descriptor_cache``: True (default) keeps every descriptor in ``<cache>/descriptors``
    when a bases ``cache`` is given and reads it from there on later runs, without touching
    the bases (:mod:`torch_awft.nn.descriptor_cache`: keyed by the mesh, the bases' config and
    dtype, the preset, the frames and the code; a corrupt entry is recomputed with a
    warning); a folder keeps them there; False or None computes every time.  Samples whose
    bases were set by hand (unknown origin) are always computed.
    """
    from tqdm import tqdm

    methods = list(methods)
    presets = {m: method_preset(m) for m in methods}
    heads = {m: _load_head(m.split(":", 1)[1]) for m in methods if "+head:" in m}
    out: dict[str, dict[str, np.ndarray]] = {m: {} for m in methods}
    wanted = list(dict.fromkeys(presets.values()))
    dcache = _descriptor_cache(descriptor_cache, cache)
    # cache hits are read here, so that a fully cached run starts no worker
    described = [_read_cached(s, wanted, frames, cache, dcache) for s in samples]
    todo = [i for i, memo in enumerate(described) if len(memo) < len(wanted)]
    bar = tqdm(total=len(samples), desc="describe", unit="shape", disable=not progress)
    bar.update(len(samples) - len(todo))

    def missing(i: int) -> list[str]:
        return [p for p in wanted if p not in described[i]]

    if jobs > 1 and len(todo) > 1:
        from torch_awft._pool import process_pool

        with process_pool(min(jobs, len(todo))) as pool:
            futures = {i: pool.submit(_describe_one, samples[i], missing(i), frames, cache,
                                      dcache, True) for i in todo}
            for i, fut in futures.items():
                described[i].update(fut.result())
                bar.update()
    else:
        for i in todo:
            described[i].update(_describe_one(samples[i], missing(i), frames, cache, dcache))
            bar.update()
    bar.close()
    for s, memo in zip(samples, described, strict=True):
        for m in methods:
            d = memo[presets[m]]
            out[m][s.name] = _apply_head(heads[m], d) if m in heads else d
    return out


def _descriptor_cache(value: Any, cache: Any) -> DescriptorCache | None:
    """The :class:`DescriptorCache` of ``describe_samples(descriptor_cache=value)``."""
    if value is None or value is False:
        return None
    if value is True:
        if cache is None:
            return None
        root = cache.root if isinstance(cache, BasesCache) else Path(cache)
        return DescriptorCache(root / "descriptors")
    return value if isinstance(value, DescriptorCache) else DescriptorCache(value)


def _bases_config(sample: Any, frames: str, cache: Any) -> PrecomputeConfig | None:
    """The config of the bases :func:`_bases_for` serves ``sample`` with, its ``cache_dtype``
    the dtype they come in (float64 without a cache), without computing or reading them;
    None when their origin is unknown (bases set by hand)."""
    if getattr(sample, "has_bases", False):
        recipe = getattr(sample, "bases_recipe", None)
        if recipe is None:
            return None
        if recipe.config.frames == frames:
            config, cache = recipe.config, recipe.cache
        else:
            config = preset_config("paper-awft", frames)
    else:
        config = preset_config("paper-awft", frames)
    if cache is None:
        return config.replace(cache_dtype="float64")
    if isinstance(cache, BasesCache):
        return config.replace(cache_dtype=cache.dtype.name)
    return config  # a folder: precompute opens it with the config's dtype


def _keys(sample: Any, presets: Sequence[str], frames: str, cache: Any,
          dcache: DescriptorCache | None) -> dict[str, str]:
    """``{preset: descriptor cache key}`` of one sample (empty: not cached)."""
    config = None if dcache is None else _bases_config(sample, frames, cache)
    if config is None:
        return {}
    return {p: descriptor_key(sample.mesh, p, frames, config) for p in presets}


def _read_cached(sample: Any, presets: Sequence[str], frames: str, cache: Any,
                 dcache: DescriptorCache | None) -> dict[str, np.ndarray]:
    """``{preset: (N, C) float64}`` of the presets found in the descriptor cache."""
    found = {}
    for p, key in _keys(sample, presets, frames, cache, dcache).items():
        d = dcache.load(key, sample.n_vertices)
        if d is not None:
            found[p] = d
    return found


def _describe_one(sample: Any, presets: Sequence[str], frames: str, cache: Any,
                  dcache: DescriptorCache | None = None,
                  single_thread: bool = False) -> dict[str, np.ndarray]:
    """``{preset: (N, C) descriptor}`` of one sample, its bases shared by the presets, each
    written to ``dcache`` when given (also a worker task of :func:`describe_samples`)."""
    if single_thread:
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        with threadpool_limits(1):
            return _describe_one(sample, presets, frames, cache, dcache)
    bases = _bases_for(sample, frames, cache)
    keys = _keys(sample, presets, frames, cache, dcache)
    out = {}
    for p in presets:
        out[p] = compute_descriptor(sample.mesh, p, frames=frames, bases=bases)[0]
        if p in keys:
            dcache.save(keys[p], out[p])
    return out


def _bases_for(sample: Any, frames: str, cache: Any):
    from torch_awft.geometry.precompute import precompute

    if getattr(sample, "has_bases", False) and sample.bases.meta.get("frames") == frames:
        return sample.bases
    return precompute(sample.mesh, config=preset_config("paper-awft", frames), cache=cache)


def _isotropic_bases(sample: Any, frames: str, cache: Any):
    """The sample's bases reduced to the isotropic operator, float64."""
    from torch_awft.geometry.bases import SpectralBases

    b = _bases_for(sample, frames, cache).select([(0.0, 0.0)])
    return SpectralBases(b.mass, b.area, b.configs, b.evals.astype(np.float64),
                         b.evecs.astype(np.float64), b.meta)
