"""Content-addressed, atomic, validated on-disk cache of :class:`SpectralBases`.

Layer 2 (numpy only).  One ``.npz`` file per (shape, parameter set), named by a SHA-256 of

* the float64 vertex bytes and int64 face bytes (the *raw* faces as loaded),
* every parameter that changes the result (operators, frames mode, smoothing, shift),
* :data:`FORMAT_VERSION`.

The number of eigenpairs K is *not* part of the key: an entry with more pairs serves a request
for fewer, a request for more recomputes and replaces it.  Entries are written to a temporary
file in the same folder and moved into place with :func:`os.replace`, so a reader never sees a
half-written file and two processes writing the same entry both leave a valid one.  Files are
read with ``allow_pickle=False`` and checked (names, shapes, dtypes, finiteness, key); a bad
entry is reported with a warning and treated as a miss.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._atomic import atomic_write
from torch_awft.geometry.bases import OperatorConfig, SpectralBases

__all__ = ["FORMAT_VERSION", "BasesCache", "cache_key"]

FORMAT_VERSION = 1
log = logging.getLogger(__name__)


def cache_key(vertices: NDArray, faces: NDArray, params: dict[str, Any]) -> str:
    """Hex SHA-256 of the mesh bytes (canonical dtypes) and canonical JSON of ``params``."""
    h = hashlib.sha256()
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i8")
    h.update(np.asarray(v.shape, dtype="<i8").tobytes())
    h.update(v.tobytes())
    h.update(np.asarray(f.shape, dtype="<i8").tobytes())
    h.update(f.tobytes())
    h.update(json.dumps({"format": FORMAT_VERSION, **params}, sort_keys=True).encode())
    return h.hexdigest()


class BasesCache:
    """A folder of cached spectral bases.

    Parameters
    ----------
    root : folder (created on first write)
    dtype : storage dtype of the eigenvectors, ``"float32"`` (default, half the size; error
        ≲ 1e-7 relative) or ``"float64"``.  Eigenvalues and mass are always float64.
    """

    def __init__(self, root: str | os.PathLike, dtype: str = "float32") -> None:
        self.root = Path(root)
        if dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {dtype!r}")
        self.dtype = np.dtype(dtype)

    def path(self, key: str) -> Path:
        return self.root / f"{key}.npz"

    def __contains__(self, key: str) -> bool:
        return self.path(key).exists()

    def load(self, key: str, k: int, n_vertices: int | None = None) -> SpectralBases | None:
        """The entry for ``key`` truncated to ``k`` pairs, or None (miss, too few pairs, bad)."""
        path = self.path(key)
        if not path.exists():
            return None
        try:
            bases = self._read(path, key, n_vertices)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            warnings.warn(f"{path}: ignoring corrupt or stale cache entry ({exc})", stacklevel=3)
            return None
        if bases.k < k:
            log.info("%s holds %d eigenpairs, %d requested: recomputing", path, bases.k, k)
            return None
        return bases.truncate(k) if bases.k > k else bases

    def _read(self, path: Path, key: str, n_vertices: int | None) -> SpectralBases:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in ("mass", "evals", "evecs", "configs", "meta")}
        meta = json.loads(str(arrays["meta"]))
        if meta.get("key") != key or meta.get("format") != FORMAT_VERSION:
            raise ValueError("key or format version mismatch")
        mass, evals, evecs, configs = (arrays[n] for n in ("mass", "evals", "evecs", "configs"))
        n = mass.shape[0]
        if n_vertices is not None and n != n_vertices:
            raise ValueError(f"{n} vertices stored, mesh has {n_vertices}")
        o, k = evals.shape
        if evecs.shape != (o, n, k) or configs.shape != (o, 2):
            raise ValueError(f"inconsistent shapes {evals.shape}, {evecs.shape}, {configs.shape}")
        if mass.dtype != np.float64 or evals.dtype != np.float64:
            raise ValueError("mass and eigenvalues must be float64")
        if evecs.dtype not in (np.float32, np.float64):
            raise ValueError(f"unexpected eigenvector dtype {evecs.dtype}")
        for name, a in (("mass", mass), ("evals", evals), ("evecs", evecs)):
            if not np.isfinite(a).all():
                raise ValueError(f"non-finite values in {name}")
        if (mass <= 0).any():
            raise ValueError("non-positive mass")
        cfgs = [OperatorConfig(float(a), float(t)) for a, t in configs]
        meta["cache_path"] = str(path)
        return SpectralBases(mass, float(mass.sum()), cfgs, evals, evecs, meta)

    def save(self, key: str, bases: SpectralBases, meta: dict[str, Any] | None = None) -> Path:
        """Write the entry atomically; returns its path."""
        path = self.path(key)
        record = {**(meta or {}), "key": key, "format": FORMAT_VERSION}
        with atomic_write(path, fsync=True) as fh:
            np.savez(
                fh,
                mass=np.asarray(bases.mass, np.float64),
                evals=np.asarray(bases.evals, np.float64),
                evecs=np.asarray(bases.evecs, self.dtype),
                configs=np.asarray([tuple(c) for c in bases.configs], np.float64),
                meta=np.asarray(json.dumps(record, sort_keys=True, default=str)),
            )
        return path
