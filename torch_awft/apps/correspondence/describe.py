"""Descriptors of dataset samples for the correspondence methods, their bases shared.

Layer 5.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from torch_awft.apps.correspondence.methods import _apply_head, _load_head, method_preset
from torch_awft.nn.descriptors import compute_descriptor

__all__ = ["describe_samples"]


def describe_samples(
    samples: Sequence[Any],
    methods: Iterable[str],
    *,
    frames: str = "aligned",
    cache: Any = None,
    progress: bool = True,
    jobs: int = 1,
) -> dict[str, dict[str, np.ndarray]]:
    """Descriptors ``{method: {shape name: (N, C) float64}}`` of dataset samples.

    Each sample's bases are computed once (through the precompute cache) and shared by all
    methods; a method ``awft+head:PATH`` applies the checkpointed head to ``awft``.
    With ``jobs > 1`` the shapes are described in that many worker processes (one thread
    each); the descriptors are the same.
    """
    from tqdm import tqdm

    methods = list(methods)
    presets = {m: method_preset(m) for m in methods}
    heads = {m: _load_head(m.split(":", 1)[1]) for m in methods if "+head:" in m}
    out: dict[str, dict[str, np.ndarray]] = {m: {} for m in methods}
    wanted = list(dict.fromkeys(presets.values()))
    bar = tqdm(total=len(samples), desc="describe", unit="shape", disable=not progress)
    if jobs > 1 and len(samples) > 1:
        from torch_awft._pool import process_pool

        with process_pool(min(jobs, len(samples))) as pool:
            futures = [pool.submit(_describe_one, s, wanted, frames, cache, True)
                       for s in samples]
            described = []
            for fut in futures:
                described.append(fut.result())
                bar.update()
    else:
        described = []
        for s in samples:
            described.append(_describe_one(s, wanted, frames, cache))
            bar.update()
    bar.close()
    for s, memo in zip(samples, described, strict=True):
        for m in methods:
            d = memo[presets[m]]
            out[m][s.name] = _apply_head(heads[m], d) if m in heads else d
    return out


def _describe_one(sample: Any, presets: Sequence[str], frames: str, cache: Any,
                  single_thread: bool = False) -> dict[str, np.ndarray]:
    """``{preset: (N, C) descriptor}`` of one sample, its bases shared by the presets (also
    a worker task of :func:`describe_samples`)."""
    if single_thread:
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        with threadpool_limits(1):
            return _describe_one(sample, presets, frames, cache)
    bases = _bases_for(sample, frames, cache)
    return {p: compute_descriptor(sample.mesh, p, frames=frames, bases=bases)[0]
            for p in presets}


def _bases_for(sample: Any, frames: str, cache: Any):
    from torch_awft.geometry.precompute import precompute
    from torch_awft.nn.descriptors import preset_config

    if getattr(sample, "has_bases", False) and sample.bases.meta.get("frames") == frames:
        return sample.bases
    return precompute(sample.mesh, config=preset_config("paper-awft", frames), cache=cache)


def _isotropic_bases(sample: Any, frames: str, cache: Any):
    """The sample's bases reduced to the isotropic operator, float64."""
    from torch_awft.geometry.bases import SpectralBases

    b = _bases_for(sample, frames, cache).select([(0.0, 0.0)])
    return SpectralBases(b.mass, b.area, b.configs, b.evals.astype(np.float64),
                         b.evecs.astype(np.float64), b.meta)
