"""Content-addressed, atomic, validated on-disk cache of computed descriptors.

Layer nn.  One ``<key>.npy`` per (shape, descriptor), the ``(N, C)`` float64 array that
:func:`~torch_awft.nn.descriptors.compute_descriptor` returned.  The key
(:func:`descriptor_key`) is a SHA-256 of what the bases cache key is made of (the mesh bytes,
raw faces) plus everything else that changes the descriptor:

* the preset (every field of :class:`~torch_awft.nn.descriptors.DescriptorPreset`) and the
  frames mode,
* the :class:`~torch_awft.geometry.config.PrecomputeConfig` of the bases it was computed
  from, with the storage dtype of those bases (float32 from a float32 bases cache),
* :func:`descriptor_code_hash`, the source of the modules that compute it, so that a code
  change misses the cache.

Like the bases cache, an entry stands for the bases of its key whatever K the bases entry held
(the first K pairs of a larger solve agree with a K-pair solve to the solver's tolerance).
The triplet trainer (:mod:`torch_awft.training.triplet_data`) and the correspondence
evaluation (:func:`torch_awft.apps.correspondence.describe_samples`) share the entries.

Entries are written through :func:`~torch_awft._atomic.atomic_write` and read with
``allow_pickle=False``; an entry that cannot be read, has another shape, a non-float dtype or
non-finite values is reported with a warning and recomputed (:meth:`DescriptorCache.get`).
A float32 entry (written by versions that stored the trainer's float32 copy) serves float32
requests; a float64 request recomputes and replaces it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import logging
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._atomic import atomic_write, remove_stale_temporaries
from torch_awft.geometry.cache import cache_key
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import Mesh

__all__ = ["DescriptorCache", "descriptor_code_hash", "descriptor_key"]

log = logging.getLogger(__name__)

#: The modules whose source is hashed into every key (a sub-package counts whole).
_CODE_MODULES = (
    "torch_awft.nn.descriptors", "torch_awft.geometry.functions", "torch_awft.nn.transform",
    "torch_awft.nn.windows", "torch_awft.nn._chunks", "torch_awft.nn.layer",
    "torch_awft.nn.batching", "torch_awft.geometry.curvature", "torch_awft.geometry.precompute",
    "torch_awft.geometry.eigen", "torch_awft.geometry.laplacian", "torch_awft.geometry.frames",
    "torch_awft.geometry.mesh",  # mesh/topology: areas, adjacency, edges
)
_SWEPT: set[str] = set()  # folders whose stale temporaries this process removed


@functools.lru_cache(maxsize=1)
def descriptor_code_hash() -> str:
    """Hash (16 hex digits) of the source of the modules that compute the descriptors (part of
    the cached descriptors' keys, so that a code change misses the cache)."""
    h = hashlib.sha256()
    for mod in _CODE_MODULES:
        path = Path(importlib.import_module(mod).__file__)
        files = sorted(path.parent.glob("*.py")) if path.name == "__init__.py" else [path]
        for file in files:
            h.update(file.read_bytes())
    return h.hexdigest()[:16]


def descriptor_key(mesh: Mesh, preset: Any, frames: str, bases_config: PrecomputeConfig) -> str:
    """Content key (hex SHA-256) of ``preset``'s descriptor of ``mesh`` computed from the bases
    of ``bases_config`` (its ``cache_dtype`` being the dtype the bases were served in).

    ``preset`` is a preset name or a :class:`~torch_awft.nn.descriptors.DescriptorPreset`.
    The parameters keep the names of the trainer's first descriptor cache (``"what"``,
    ``"version": 1``), so its entries stay valid.
    """
    from torch_awft.nn.descriptors import _preset

    params = {
        "what": "training-input-descriptor", "version": 1, "frames": frames,
        "preset": dataclasses.asdict(_preset(preset)),
        "precompute": bases_config.to_dict(),
        "code": descriptor_code_hash(),
    }
    return cache_key(mesh.vertices, mesh.faces, params)


class DescriptorCache:
    """A folder of cached descriptors, ``<root>/<key>.npy``.

    Parameters
    ----------
    root : folder (created on first write); by convention ``<bases cache>/descriptors``
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"DescriptorCache({str(self.root)!r})"

    def path(self, key: str) -> Path:
        return self.root / f"{key}.npy"

    def load(self, key: str, n_vertices: int, dtype: Any = np.float64) -> NDArray | None:
        """The entry as ``(n_vertices, C)`` of ``dtype``, or None when it is missing, unusable
        (with a warning) or less precise than ``dtype`` (a float32 entry for float64)."""
        path = self.path(key)
        if not path.is_file():
            return None
        self._sweep_once()
        dtype = np.dtype(dtype)
        try:
            a = np.load(path, allow_pickle=False)
            problem = _problem(a, n_vertices)
        except (OSError, ValueError, EOFError) as exc:  # truncated, not an .npy, unreadable
            problem = f"unreadable: {exc}"
        if problem:
            warnings.warn(f"{path}: ignoring corrupt descriptor cache entry ({problem}); "
                          "recomputing it", stacklevel=2)
            return None
        if a.dtype.itemsize < dtype.itemsize:
            log.debug("%s: a %s entry for a %s request; recomputing", path, a.dtype, dtype)
            return None
        return a.astype(dtype, copy=False)

    def save(self, key: str, desc: NDArray) -> Path | None:
        """Write ``desc`` (N, C) atomically; a non-finite array is not cached (returns None)."""
        desc = np.asarray(desc)
        if desc.ndim != 2 or not np.isfinite(desc).all():
            log.warning("%s: not caching a descriptor of shape %s with non-finite values",
                        self.root, desc.shape)
            return None
        path = self.path(key)
        self._sweep_once()
        with atomic_write(path) as fh:  # a file object: np.save would append ".npy" to a name
            np.save(fh, desc, allow_pickle=False)
        return path

    def get(self, key: str, n_vertices: int, compute: Callable[[], NDArray],
            dtype: Any = np.float64) -> NDArray:
        """The cached entry, or ``compute()`` written to the cache (as returned) and given back
        as ``dtype``."""
        hit = self.load(key, n_vertices, dtype)
        if hit is not None:
            return hit
        desc = compute()
        self.save(key, desc)
        return np.asarray(desc).astype(dtype, copy=False)

    def _sweep_once(self) -> None:
        """Remove temporaries of killed writers, once per process and folder."""
        root = str(self.root.absolute())
        if root not in _SWEPT and self.root.is_dir():
            _SWEPT.add(root)
            remove_stale_temporaries(self.root)


def _problem(a: NDArray, n_vertices: int) -> str:
    """Why ``a`` cannot be a descriptor of ``n_vertices`` rows ("" when it can)."""
    if a.ndim != 2 or a.shape[0] != n_vertices or a.shape[1] == 0:
        return f"shape {a.shape}, expected ({n_vertices}, C)"
    if a.dtype not in (np.float32, np.float64):
        return f"dtype {a.dtype}"
    if not np.isfinite(a).all():
        return "non-finite values"
    return ""
