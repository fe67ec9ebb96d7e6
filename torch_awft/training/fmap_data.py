"""Data of the deep functional-map trainer: the dataset and each shape's cached inputs.

Layer training.  :func:`prepare_shapes` computes every shape's
:class:`~torch_awft.nn.fmap_net.FmapShape` once (input channels, isotropic eigenpairs, tangent
gradient operators) and keeps the arrays content-addressed in ``<cache>/fmap_inputs/<key>.npz``
(key: mesh bytes, input, frames, K, code hash), so a rerun or a resume skips them.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft._atomic import atomic_write
from torch_awft.errors import ConfigError, TorchAWFTError
from torch_awft.nn.descriptor_cache import descriptor_code_hash
from torch_awft.training.common import resolve_cache

__all__ = ["make_dataset", "model_code_hash", "prepare_shapes", "remeshed_copies"]


@functools.lru_cache(maxsize=1)
def model_code_hash() -> str:
    """Hash of the sources that compute the model's inputs and features (the descriptor code,
    the gradient operators, DiffusionNet and the fmap model)."""
    h = hashlib.sha256(descriptor_code_hash().encode())
    for mod in ("torch_awft.geometry.gradients", "torch_awft.nn.diffusion_net",
                "torch_awft.nn.fmap_inputs", "torch_awft.nn.fmap_layer",
                "torch_awft.nn.fmap_losses", "torch_awft.nn.fmap_net"):
        h.update(Path(importlib.import_module(mod).__file__).read_bytes())
    return h.hexdigest()[:16]


def _inputs_code_hash() -> str:
    h = hashlib.sha256(descriptor_code_hash().encode())
    for mod in ("torch_awft.geometry.gradients", "torch_awft.nn.fmap_inputs"):
        h.update(Path(importlib.import_module(mod).__file__).read_bytes())
    return h.hexdigest()[:16]


def make_dataset(cfg: Mapping[str, Any], split: str = "train"):
    """The configured dataset, with lazy bases (the ``paper-awft`` operators) via the cache."""
    from torch_awft.nn.descriptors import preset_config

    cache = resolve_cache(cfg["cache"])
    kw = {"cache": None if cache is None else str(cache),
          "precompute_config": preset_config("paper-awft", cfg["frames"])}
    if cfg["dataset"] == "synthetic":
        from torch_awft.data.synthetic import SyntheticHumans

        return SyntheticHumans(**cfg["synthetic"], **kw)
    from torch_awft.data.faust_r import FaustR

    return FaustR(cfg["data_root"], split=split, **kw)


def remeshed_copies(cfg: Mapping[str, Any], dataset: Any,
                    indices: Sequence[int]) -> tuple[Any, list[int]]:
    """The folder ``train.augment_remeshed`` as a :class:`~torch_awft.data.MeshFolder` (bases
    through the same cache and precompute config as ``dataset``) and, for each of
    ``indices`` (shapes of ``dataset``), the index of its copy in it (same file stem).

    Raises
    ------
    ConfigError
        The folder does not exist, holds no meshes, or lacks the copy of one of the shapes.
    """
    from torch_awft.data.folder import MeshFolder

    root = Path(cfg["train"]["augment_remeshed"]).expanduser()
    try:
        copies = MeshFolder(root, cache=dataset.cache, precompute_config=dataset.precompute_config)
    except TorchAWFTError as exc:
        raise ConfigError(f"train.augment_remeshed: {exc}") from None
    where = {name: i for i, name in enumerate(copies.names)}
    out = []
    for i in indices:
        name = dataset.names[i]
        if name not in where:
            raise ConfigError(f"train.augment_remeshed: {root} has no copy of {name}")
        out.append(where[name])
    return copies, out


def _input_key(sample: Any, cfg: Mapping[str, Any]) -> str:
    """Content key of one shape's cached inputs (mesh bytes, input, frames, K_d, code)."""
    from torch_awft.geometry.cache import cache_key

    params = {"what": "fmap-net-input", "version": 2, "input": cfg["input"],
              "frames": cfg["frames"], "k_diffusion": int(cfg["model"]["k_diffusion"]),
              "code": _inputs_code_hash()}
    return cache_key(sample.mesh.vertices, sample.mesh.faces, params)


_ARRAYS = ("desc", "evecs", "evals", "mass", "grad_rows", "grad_cols", "grad_vals", "area")


def _load_inputs(path: Path | None, n: int, kd: int) -> dict[str, np.ndarray] | None:
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError):
        return None
    ok = (d["desc"].shape[0] == n and d["evecs"].shape == (n, kd) and d["evals"].shape == (kd,)
          and d["mass"].shape == (n,) and d["grad_rows"].shape == d["grad_vals"].shape
          and all(np.isfinite(d[k]).all() for k in ("desc", "evecs", "evals", "mass",
                                                    "grad_vals")))
    return d if ok else None


def prepare_shapes(dataset: Any, indices: Sequence[int], cfg: Mapping[str, Any], *,
                   progress: bool = True, desc: str = "shapes") -> dict[int, Any]:
    """:class:`~torch_awft.nn.fmap_net.FmapShape` of each shape (inputs, eigenpairs, gradient
    operators), computed once and kept in ``<cache>/fmap_inputs/<key>.npz``."""
    from tqdm import tqdm

    from torch_awft.nn.fmap_net import make_shape, shape_arrays

    kd = int(cfg["model"]["k_diffusion"])
    cache = resolve_cache(cfg["cache"])
    folder = None if cache is None else cache / "fmap_inputs"
    learn = cfg["input"] == "awft-learn"
    out: dict[int, Any] = {}
    for i in tqdm(list(indices), desc=desc, unit="shape", disable=not progress, file=sys.stderr):
        if not 0 <= i < len(dataset):
            raise ConfigError(f"shape index {i} outside {dataset!r} (0..{len(dataset) - 1})")
        s = dataset[i]
        if s.vts is None:
            raise ConfigError(f"{s.name}: no correspondence rows (vts); cannot train on it")
        path = None if folder is None else folder / f"{_input_key(s, cfg)}.npz"
        arrays = _load_inputs(path, s.n_vertices, kd)
        if arrays is None:
            arrays = shape_arrays(s.mesh, cfg["input"], s.bases, k_diffusion=kd,
                                  frames=cfg["frames"])
            if path is not None:
                with atomic_write(path) as fh:
                    np.savez(fh, **arrays)
        out[int(i)] = make_shape(arrays, name=s.name, bases=s.bases if learn else None,
                                 vertices=s.mesh.vertices, vts=s.vts)
    return out


