"""Stored geodesic rows: the on-disk cache and the lookup interface the metrics read.

Layer 3 (numpy). :class:`GeodesicCache` keeps ``.npy`` rows keyed by the mesh bytes and the
solver parameters; :class:`GeodesicLookup` is what the matching metrics need
(``pairwise``/``prefetch``), served by the solver, by :class:`GeodesicRows` (a precomputed
matrix) or by a callable (:func:`as_geodesic`).
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._atomic import atomic_write
from torch_awft.eval.geodesics._inputs import _indices

__all__ = ["CACHE_FORMAT", "GeodesicCache", "GeodesicLookup", "GeodesicRows", "as_geodesic"]

#: Version of the on-disk cache layout; part of every key.
CACHE_FORMAT = 1


class GeodesicCache:
    """A folder of cached geodesic rows, one ``.npy`` per (mesh, method, parameters, sources).

    Entries
    -------
    ``<key>.full.npy``
        The all-pairs ``(n, n)`` matrix; serves any source subset (read through a memmap).
    ``<key>.<set>.npy`` + ``<key>.<set>.src.npy``
        Rows for one sorted source set ``(s,) int64`` (``<set>`` hashes it).

    ``key`` is the SHA-256 of the float64 vertex / int64 face bytes, canonical JSON of the
    method parameters, the row dtype and :data:`CACHE_FORMAT`. Files are written to a
    temporary name in the same folder and moved into place with :func:`os.replace` (sources
    before rows), so a reader never sees a half-written entry; a bad entry is reported with a
    warning and treated as a miss.

    Parameters
    ----------
    root : folder, created on the first write
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    @staticmethod
    def key(vertices: NDArray, faces: NDArray, params: dict[str, Any]) -> str:
        """Hex SHA-256 of the mesh bytes and ``params`` (see the class docstring)."""
        h = hashlib.sha256()
        v = np.ascontiguousarray(vertices, dtype="<f8")
        f = np.ascontiguousarray(faces, dtype="<i8")
        for a in (v, f):
            h.update(np.asarray(a.shape, dtype="<i8").tobytes())
            h.update(a.tobytes())
        h.update(json.dumps({"format": CACHE_FORMAT, **params}, sort_keys=True).encode())
        return h.hexdigest()

    @staticmethod
    def _set_id(sources: NDArray[np.int64]) -> str:
        return hashlib.sha256(np.ascontiguousarray(sources, dtype="<i8").tobytes()).hexdigest()[:16]

    def _paths(self, key: str, sources: NDArray[np.int64] | None) -> tuple[Path, Path | None]:
        if sources is None:
            return self.root / f"{key}.full.npy", None
        sid = self._set_id(sources)
        return self.root / f"{key}.{sid}.npy", self.root / f"{key}.{sid}.src.npy"

    def load(self, key: str, sources: NDArray[np.int64], n: int, dtype: Any) -> NDArray | None:
        """Rows ``(len(sources), n)`` for the sorted unique ``sources``, or None on a miss."""
        full, _ = self._paths(key, None)
        try:
            if full.exists():
                m = np.load(full, mmap_mode="r", allow_pickle=False)
                self._check(m, (n, n), dtype, full)
                # sorted unique sources: all n of them are the whole file, read in one go
                return np.array(m) if len(sources) == n else np.array(m[sources])
            rows_p, src_p = self._paths(key, sources)
            if rows_p.exists() and src_p is not None and src_p.exists():
                stored = np.load(src_p, allow_pickle=False)
                if not np.array_equal(stored, sources):
                    raise ValueError("stored source set differs from the requested one")
                rows = np.load(rows_p, allow_pickle=False)
                self._check(rows, (len(sources), n), dtype, rows_p)
                return rows
        except (OSError, ValueError, EOFError) as exc:
            warnings.warn(
                f"{self.root}: ignoring bad geodesic cache entry {key[:16]} ({exc})", stacklevel=3
            )
        return None

    @staticmethod
    def _check(a: NDArray, shape: tuple[int, int], dtype: Any, path: Path) -> None:
        if a.shape != shape or a.dtype != np.dtype(dtype):
            raise ValueError(
                f"{path.name}: expected {shape} {np.dtype(dtype)}, found {a.shape} {a.dtype}"
            )

    def save(self, key: str, sources: NDArray[np.int64] | None, rows: NDArray) -> Path:
        """Write rows for ``sources`` (None: the full matrix) atomically; returns the path."""
        self.root.mkdir(parents=True, exist_ok=True)
        rows_p, src_p = self._paths(key, sources)
        if src_p is not None:
            self._atomic_save(src_p, np.asarray(sources, dtype=np.int64))
        self._atomic_save(rows_p, rows)
        return rows_p

    def _atomic_save(self, path: Path, a: NDArray) -> None:
        with atomic_write(path) as fh:
            np.save(fh, np.ascontiguousarray(a), allow_pickle=False)


class GeodesicLookup(Protocol):
    """What the matching metrics need: ``pairwise(a, b) -> (n,) float64`` = d(a_i, b_i).

    ``prefetch(sources)`` announces the sources about to be used (a no-op where rows are
    already at hand); ``method`` names how the distances were computed, for reports.
    """

    method: str

    def pairwise(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]: ...

    def prefetch(self, sources: ArrayLike) -> None: ...


class GeodesicRows:
    """A precomputed geodesic matrix (or a subset of its rows) as a :class:`GeodesicLookup`.

    Parameters
    ----------
    rows : ndarray of shape (s, n), float
        Distances from ``sources[i]`` to every vertex; a square all-pairs matrix when
        ``sources`` is None.
    sources : ndarray of shape (s,), int, optional
        The source vertex of each row; ``arange(n)`` when omitted (``rows`` must be square).
    method : str
        How the rows were computed, for reports (``"precomputed"`` by default).

    Notes
    -----
    ``pairwise(a, b)`` reads ``rows[a, b]``; where ``a_i`` is not a source but ``b_i`` is, it
    uses ``rows[b, a]`` (symmetry); a pair with neither raises ``KeyError``.
    """

    def __init__(
        self, rows: ArrayLike, sources: ArrayLike | None = None, method: str = "precomputed"
    ) -> None:
        r = np.asarray(rows)
        if r.ndim != 2:
            raise ValueError(f"rows must be an ndarray of shape (s, n), got {r.shape}")
        if sources is None:
            if r.shape[0] != r.shape[1]:
                raise ValueError(f"rows of shape {r.shape} need `sources` (not square)")
            self._src = np.arange(r.shape[0], dtype=np.int64)
            self._order = self._src
        else:
            s = _indices(sources, r.shape[1], "sources").ravel()
            if len(s) != r.shape[0]:
                raise ValueError(f"{len(s)} sources for {r.shape[0]} rows")
            order = np.argsort(s, kind="stable")
            self._src, self._order = s[order], order
        self.rows = r
        self.method = method
        self.n_vertices = int(r.shape[1])

    def _pos(self, a: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        p = np.searchsorted(self._src, a)
        p = np.minimum(p, len(self._src) - 1)
        ok = self._src[p] == a
        return self._order[p], ok

    def pairwise(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """d(a_i, b_i) for index arrays of one shape; returns float64 of that shape."""
        a = _indices(a, self.n_vertices, "a")
        b = _indices(b, self.n_vertices, "b")
        if a.shape != b.shape:
            raise ValueError(f"a and b must have the same shape, got {a.shape} and {b.shape}")
        a1, b1 = a.ravel(), b.ravel()
        out = np.empty(a1.shape, dtype=np.float64)
        pa, oka = self._pos(a1)
        out[oka] = self.rows[pa[oka], b1[oka]]
        rest = ~oka
        if rest.any():
            pb, okb = self._pos(b1[rest])
            if not okb.all():
                i = np.flatnonzero(rest)[~okb][0]
                raise KeyError(f"no geodesic row for vertex {a1[i]} or {b1[i]}")
            out[rest] = self.rows[pb, a1[rest]]
        out[a1 == b1] = 0.0
        return out.reshape(a.shape)

    def prefetch(self, sources: ArrayLike) -> None:  # noqa: D102 - rows are already here
        return None


class _CallableLookup:
    def __init__(self, fn: Callable[[NDArray, NDArray], ArrayLike], method: str) -> None:
        self.fn, self.method = fn, method

    def pairwise(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        out = np.asarray(self.fn(a, b), dtype=np.float64)
        if out.shape != a.shape:
            raise ValueError(f"geodesic callable returned shape {out.shape}, expected {a.shape}")
        return out

    def prefetch(self, sources: ArrayLike) -> None:
        return None


def as_geodesic(obj: Any, method: str | None = None) -> GeodesicLookup:
    """Coerce ``obj`` to a :class:`GeodesicLookup`.

    Accepts a :class:`GeodesicSolver`, :class:`GeodesicRows` or anything with ``pairwise`` and
    ``prefetch``; a square ndarray of shape (n, n) (all pairs); or a callable
    ``f(a, b) -> (k,)`` returning d(a_i, b_i).
    """
    if hasattr(obj, "pairwise"):
        if hasattr(obj, "prefetch") and hasattr(obj, "method"):
            return obj
        return _CallableLookup(obj.pairwise, method or getattr(obj, "method", type(obj).__name__))
    if isinstance(obj, np.ndarray):
        return GeodesicRows(obj, method=method or "precomputed")
    if callable(obj):
        return _CallableLookup(obj, method or getattr(obj, "__name__", "callable"))
    raise TypeError(
        "geodesic must be a GeodesicSolver/GeodesicRows, an (n, n) ndarray or a callable "
        f"f(a, b) -> distances, got {type(obj).__name__}"
    )
