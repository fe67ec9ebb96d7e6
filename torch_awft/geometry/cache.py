"""Content-addressed, atomic, validated on-disk cache of :class:`SpectralBases`.

Layer 2 (numpy only).  One ``.npz`` file per (shape, parameter set), named by a SHA-256 of

* the float64 vertex bytes and int64 face bytes (the *raw* faces as loaded),
* every parameter that changes the result (operators, frames mode, smoothing, shift),
* :data:`FORMAT_VERSION`.

The number of eigenpairs K is *not* part of the key: an entry with more pairs serves a request
for fewer, a request for more recomputes and replaces it.  Entries are written to a temporary
file in the same folder and moved into place with :func:`os.replace`, so a reader never sees a
half-written file and two processes writing the same entry both leave a valid one; under a
lock of the folder, a writer with fewer eigenpairs than a valid entry already there keeps that
entry (racing writers never lose pairs).  Temporary files of writers that were killed
(unlocked, 10 minutes old) are removed the first time a process reads or writes the folder
(:func:`~torch_awft._atomic.remove_stale_temporaries`).

Files are read with ``allow_pickle=False`` and checked for structure (names, shapes, dtypes,
finiteness, key) *and* content: eigenvalues ascending per operator and A-orthonormality
``|ΦᵀAΦ − I|`` on four sampled columns of every operator (:meth:`BasesCache.check_content`;
≈ 8 ms on a FAUST-sized 50 MB entry, +9 % on its ≈ 90 ms load, benchmarks/RESULTS.md).  A bad
entry is reported with a warning and treated as a miss.  :meth:`BasesCache.probe` is the cheap
structural check (zip directory, array headers, meta: ≈ 1 ms) for callers that cannot afford
to read whole entries (``precompute_collection(verify="structure")`` on huge collections).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._atomic import atomic_write, file_lock, remove_stale_temporaries
from torch_awft.errors import CacheError
from torch_awft.geometry.bases import OperatorConfig, SpectralBases

__all__ = ["FORMAT_VERSION", "BasesCache", "cache_key", "mesh_key"]

FORMAT_VERSION = 1
log = logging.getLogger(__name__)
_MEMBERS = ("mass", "evals", "evecs", "configs", "meta")
#: max |ΦᵀAΦ − I| accepted on load, by storage dtype (the solver guarantees 1e-8 in float64;
#: float32 storage adds ≈ 1e-7); a damaged entry is off by O(1)
_ORTH_TOL = {np.dtype(np.float32): 1e-5, np.dtype(np.float64): 1e-7}
_SWEPT: set[str] = set()  # cache folders whose stale temporaries this process removed


def _mesh_hash(vertices: NDArray, faces: NDArray) -> Any:
    h = hashlib.sha256()
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i8")
    h.update(np.asarray(v.shape, dtype="<i8").tobytes())
    h.update(v.tobytes())
    h.update(np.asarray(f.shape, dtype="<i8").tobytes())
    h.update(f.tobytes())
    return h


def cache_key(vertices: NDArray, faces: NDArray, params: dict[str, Any]) -> str:
    """Hex SHA-256 of the mesh bytes (canonical dtypes) and canonical JSON of ``params``."""
    h = _mesh_hash(vertices, faces)
    h.update(json.dumps({"format": FORMAT_VERSION, **params}, sort_keys=True).encode())
    return h.hexdigest()


def mesh_key(vertices: NDArray, faces: NDArray) -> str:
    """Hex SHA-256 of the mesh alone (vertices as float64, raw faces as int64): the identity
    :class:`SpectralBases` carry as ``meta["mesh_key"]`` to refuse being used on another shape.
    """
    return _mesh_hash(vertices, faces).hexdigest()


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

    def _sweep_once(self) -> None:
        """Remove temporaries of killed writers, once per process and folder."""
        root = str(self.root.absolute())
        if root not in _SWEPT:
            _SWEPT.add(root)
            remove_stale_temporaries(self.root)

    def load(self, key: str, k: int, n_vertices: int | None = None) -> SpectralBases | None:
        """The entry for ``key`` truncated to ``k`` pairs, or None (miss, too few pairs, bad)."""
        self._sweep_once()
        path = self.path(key)
        if not path.exists():
            return None
        try:
            bases = self._read(path, key, n_vertices)
        except _BAD_ENTRY as exc:
            warnings.warn(f"{path}: ignoring corrupt or stale cache entry ({exc})", stacklevel=3)
            return None
        if bases.k < k:
            log.info("%s holds %d eigenpairs, %d requested: recomputing", path, bases.k, k)
            return None
        return bases.truncate(k) if bases.k > k else bases

    def probe(self, key: str, k: int, n_vertices: int | None = None) -> bool:
        """Whether the entry looks whole without reading its arrays: the zip directory (at
        the end of the file), the meta (key, format) and the array headers (consistent
        shapes, ``k`` pairs or more, ``n_vertices`` when given).

        Catches a missing, truncated or foreign file; values are checked by :meth:`load`.
        """
        path = self.path(key)
        try:
            with zipfile.ZipFile(path) as z:
                names = set(z.namelist())
                if not {f"{m}.npy" for m in _MEMBERS} <= names:
                    return False
                heads = {}
                for m in ("mass", "evals", "evecs", "configs"):
                    with z.open(f"{m}.npy") as fh:
                        heads[m] = _npy_header(fh)
                with z.open("meta.npy") as fh:
                    meta = json.loads(str(np.lib.format.read_array(fh, allow_pickle=False)))
        except _BAD_ENTRY:
            return False
        if meta.get("key") != key or meta.get("format") != FORMAT_VERSION:
            return False
        (n,), (o, kk), evecs = heads["mass"][0], heads["evals"][0], heads["evecs"][0]
        return (evecs == (o, n, kk) and kk >= k
                and (n_vertices is None or n == n_vertices))

    def check_content(self, mass: NDArray, evals: NDArray, evecs: NDArray, key: str) -> None:
        """Raise ValueError unless eigenvalues ascend per operator and four sampled columns of
        every operator are A-orthonormal (``evals (O, K)``, ``evecs (O, N, K)``, ``mass (N,)``).
        """
        o, k = evals.shape
        steps = np.diff(evals, axis=1)
        if (steps < -1e-9 * np.maximum(1.0, np.abs(evals[:, 1:]))).any():
            raise ValueError("eigenvalues not ascending")
        rng = np.random.default_rng(zlib.crc32(key.encode()))  # deterministic, per entry
        cols = np.unique(np.r_[0, k - 1, rng.choice(k, size=min(k, 2), replace=False)])
        phi = np.asarray(evecs[:, :, cols], np.float64)
        gram = np.einsum("oni,n,onj->oij", phi, mass, phi)
        err = float(np.abs(gram - np.eye(cols.size)).max())
        if not err <= _ORTH_TOL[np.dtype(evecs.dtype)]:
            raise ValueError(f"eigenvectors not A-orthonormal (max|ΦᵀAΦ−I| = {err:.3g} on "
                             f"sampled columns {cols.tolist()})")

    def _read(self, path: Path, key: str, n_vertices: int | None) -> SpectralBases:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in _MEMBERS}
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
        self.check_content(mass, evals, evecs, key)
        cfgs = [OperatorConfig(float(a), float(t)) for a, t in configs]
        meta["cache_path"] = str(path)
        return SpectralBases(mass, float(mass.sum()), cfgs, evals, evecs, meta)

    def save(self, key: str, bases: SpectralBases, meta: dict[str, Any] | None = None) -> Path:
        """Write the entry atomically; returns its path.

        A valid entry already there with more eigenpairs is kept (two writers racing with
        different K leave the larger one).  An entry path that cannot be written (a folder
        in its place, a read-only cache) raises :class:`~torch_awft.errors.CacheError`.
        """
        self._sweep_once()
        path = self.path(key)
        record = {**(meta or {}), "key": key, "format": FORMAT_VERSION}

        def commit(tmp: Path, dest: Path) -> None:
            with file_lock(self.root / ".lock"):  # check-and-replace, one writer at a time
                if self._has_more(dest, key, bases.k):
                    log.info("%s: kept, it holds more than %d eigenpairs", dest, bases.k)
                    return
                os.replace(tmp, dest)

        try:
            with atomic_write(path, fsync=True, commit=commit) as fh:
                np.savez(
                    fh,
                    mass=np.asarray(bases.mass, np.float64),
                    evals=np.asarray(bases.evals, np.float64),
                    evecs=np.asarray(bases.evecs, self.dtype),
                    configs=np.asarray([tuple(c) for c in bases.configs], np.float64),
                    meta=np.asarray(json.dumps(record, sort_keys=True, default=str)),
                )
        except OSError as exc:
            raise CacheError(f"{path}: cannot write cache entry "
                             f"({exc.strerror or type(exc).__name__})") from None
        return path

    def _has_more(self, path: Path, key: str, k: int) -> bool:
        """Whether ``path`` is a valid entry with more than ``k`` pairs (then it is kept)."""
        if not path.is_file():
            return False
        try:
            with zipfile.ZipFile(path) as z, z.open("evals.npy") as fh:
                stored = _npy_header(fh)[0][1]
            return stored > k and self._read(path, key, None).k > k
        except _BAD_ENTRY:
            return False


_BAD_ENTRY = (OSError, ValueError, KeyError, IndexError, zipfile.BadZipFile, EOFError)


def _npy_header(fh: Any) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` of the ``.npy`` stream ``fh`` (data not read)."""
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fh)
    return np.lib.format.read_array_header_2_0(fh)
