"""The triplet trainer's data: the datasets and pairs of a config, and what training keeps of
each shape (:class:`ShapeData`: the untrained AWFT descriptor, ground truth, geodesics, and
for the learned window its bases and input functions), computed once through the caches.

Layer training.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torch_awft.errors import ConfigError
from torch_awft.training.common import resolve_cache
from torch_awft.training.triplet_config import input_preset, window_operators

__all__ = ["ShapeData", "check_disjoint", "index_pairs", "make_datasets", "prepare_shapes"]

log = logging.getLogger("torch_awft.training")


@dataclass(eq=False)
class ShapeData:
    """What training keeps of one shape (no mesh, no bases unless the window is learned).

    ``desc`` (N, C) float32 is the untrained AWFT; ``geodesics`` the edge-graph Dijkstra of
    training shapes; ``functions`` (N, F) float32 and ``bases`` (a one-shape
    :class:`~torch_awft.nn.batching.BatchedBases`) only for ``model: learned_window``.
    """

    name: str
    n_vertices: int
    area: float
    vts: np.ndarray
    vts_sym: np.ndarray | None
    subject: int | None
    desc: torch.Tensor
    geodesics: Any = None
    functions: torch.Tensor | None = None
    bases: Any = None


def make_datasets(cfg: Mapping[str, Any]):
    """(training dataset, validation dataset) with lazy bases through the cache."""
    from torch_awft.nn.descriptors import preset_config

    pc = preset_config(input_preset(cfg), cfg["frames"])
    cache = resolve_cache(cfg["cache"])
    kw = {"cache": None if cache is None else str(cache), "precompute_config": pc}
    if cfg["dataset"] == "synthetic":
        from torch_awft.data.synthetic import SyntheticHumans

        syn = dict(cfg["synthetic"])
        val = {**syn, **{k: v for k, v in cfg["synthetic_val"].items() if v is not None}}
        return SyntheticHumans(**syn, **kw), SyntheticHumans(**val, **kw)
    root = cfg["data_root"]
    if cfg["dataset"] == "faust":
        from torch_awft.data.faust import FaustRegistrations as cls
    else:
        from torch_awft.data.faust_r import FaustR as cls
    return (cls(root, split=cfg["train"]["split"], **kw),
            cls(root, split=cfg["val"]["split"], **kw))


def index_pairs(dataset: Any, spec: Any, n: int | None = None) -> list[tuple[int, int]]:
    if isinstance(spec, str):
        pairs = dataset.pairs(spec)
    else:
        pairs = []
        for p in spec:
            if len(p) != 2:
                raise ConfigError(f"pairs: each entry must be [i, j], got {p!r}")
            pairs.append(tuple(dataset._index(q) for q in p))
    if not pairs:
        raise ConfigError(f"no pairs from {spec!r} in {dataset!r}")
    return pairs[:n] if n is not None else pairs


def check_disjoint(cfg: Mapping[str, Any], train_ds: Any, train_idx: Sequence[int],
                    val_ds: Any, val_idx: Sequence[int]) -> None:
    """Refuse validation shapes that are training shapes."""
    if cfg["dataset"] == "synthetic":
        a, b = train_ds, val_ds
        same = (a.seed, a.resolution, a.pose_scale) == (b.seed, b.resolution, b.pose_scale)
        if not same:
            return
        train_names = {a.names[i] for i in train_idx}
    else:
        train_names = {train_ds.names[i] for i in train_idx}
    both = sorted(train_names & {val_ds.names[i] for i in val_idx})
    if both:
        raise ConfigError(f"validation pairs use training shapes {both[:4]}; choose other "
                          "val.pairs (or synthetic_val subjects / seed)")


def prepare_shapes(
    dataset: Any,
    indices: Sequence[int],
    cfg: Mapping[str, Any],
    *,
    geodesics: bool,
    progress: bool = True,
    desc: str = "shapes",
) -> dict[int, ShapeData]:
    """Compute (or read) each shape's bases once and keep what training needs."""
    from tqdm import tqdm

    from torch_awft.data.triplets import EdgeGeodesics
    from torch_awft.nn.batching import collate_bases
    from torch_awft.nn.descriptor_cache import DescriptorCache, descriptor_key
    from torch_awft.nn.descriptors import compute_descriptor, preset_config, preset_functions

    preset = input_preset(cfg)
    window = cfg["model"] == "learned_window"
    cache = resolve_cache(cfg["cache"])
    dcache = (DescriptorCache(cache / "descriptors")
              if cache is not None and cfg["descriptor_cache"] else None)
    # the datasets' bases come from this config through a cache of its dtype (make_datasets)
    bases_config = preset_config(preset, cfg["frames"])
    out: dict[int, ShapeData] = {}
    indices = list(indices)
    t0 = time.perf_counter()
    for n, i in enumerate(tqdm(indices, desc=desc, unit="shape", disable=not progress,
                               file=sys.stderr)):
        if not progress and n and n % 10 == 0:
            log.info("%s: %d/%d (%.0f s)", desc, n, len(indices), time.perf_counter() - t0)
        s = dataset[i]
        if s.vts is None:
            raise ConfigError(f"{s.name}: no correspondence rows (vts); cannot train on it")
        bases = s.bases.truncate(preset.k) if window else None

        def describe(s=s, bases=bases):
            b = s.bases.truncate(preset.k) if bases is None else bases
            return compute_descriptor(s.mesh, preset, frames=cfg["frames"], bases=b)[0]

        if dcache is None:
            d = np.asarray(describe(), np.float32)
        else:
            key = descriptor_key(s.mesh, preset, cfg["frames"], bases_config)
            d = dcache.get(key, s.n_vertices, describe, dtype=np.float32)
        rec = ShapeData(
            name=s.name, n_vertices=s.n_vertices, area=float(s.mesh.area),
            vts=np.asarray(s.vts, np.int64),
            vts_sym=None if s.vts_sym is None else np.asarray(s.vts_sym, np.int64),
            subject=s.subject, desc=torch.as_tensor(d, dtype=torch.float32),
        )
        if geodesics:
            rec.geodesics = EdgeGeodesics(s.mesh)
        if window:
            assert bases is not None
            f = preset_functions(preset, s.mesh, bases, cfg["frames"])
            rec.functions = torch.as_tensor(f, dtype=torch.float32)
            rec.bases = collate_bases([bases], operators=window_operators(preset),
                                      n_eig=preset.k, dtype=torch.float32)
        out[int(i)] = rec
    return out
