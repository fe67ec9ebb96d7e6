"""Geodesic distances on triangle meshes for the matching evaluation (protocols §3.5).

Layer 3 (numpy / scipy on plain arrays; potpourri3d for the heat method and edge flips,
tvb-gdist optional for exact distances; no torch).

Methods (``method=``)
---------------------
``"heat"`` (default)
    The heat method of Crane, Weischedel & Wardetzky (2013) as implemented by potpourri3d
    (``MeshHeatMethodDistanceSolver``, intrinsic-Delaunay "robust" Laplacian, ``t = t_coef·h²``).
    Factored once per mesh; one row (all N distances from a source) costs two sparse
    back-solves (about 3 ms on a 6890-vertex FAUST shape, so the full matrix takes ~25 s).
    Smooth approximation: on FAUST the median relative error against exact polyhedral
    geodesics is about 2 %, larger within a few edges of the source.
``"exact"``
    Exact polyhedral geodesics (MMP algorithm) from the optional package ``tvb-gdist``
    (``import gdist``). About 0.3 s per row on FAUST: use it for a few sources or small meshes.
``"edgeflip"``
    potpourri3d's ``EdgeFlipGeodesicSolver`` (FlipOut, Sharp & Crane 2020): the length of the
    geodesic path obtained by straightening the Dijkstra path with edge flips. Exact for the
    polyhedral metric as long as the locally shortest path it converges to is the shortest
    one (almost always). One path per *pair*: use :meth:`GeodesicSolver.pairwise`; rows are
    computed pair by pair and are slow.
``"dijkstra"``
    Shortest paths on the edge graph (:func:`dijkstra_distances`, ``scipy.sparse.csgraph``).
    No extra dependency; over-estimates (about 5 % median on FAUST, up to ~15 % along
    directions that zig-zag across the triangulation).

Entry points
------------
:class:`GeodesicSolver`
    Factor once per target shape, then ``rows(sources)`` on demand (in memory and, with a
    ``cache``, on disk) and ``pairwise(a, b)`` for the d(a_i, b_i) the CQC needs.
:func:`geodesic_matrix`
    One-shot ``(S, N)`` rows (all pairs when ``sources=None``).
:func:`dijkstra_distances`, :func:`edge_graph`
:class:`GeodesicRows`
    Wrap a precomputed matrix (e.g. one a dataset ships) in the same lookup interface.
:class:`GeodesicCache`
    The on-disk cache: ``.npy`` files keyed by a SHA-256 of the mesh bytes, the method and its
    parameters (and the source set), written atomically (temporary file + ``os.replace``).
:func:`surface_area`, :func:`normaliser`, :func:`geodesic_diameter`
    The error normalisers Z_Y: ``"sqrt_area"`` (default, √A_Y) or ``"diameter"`` (D_Y).

Memory: a full FAUST matrix is 6890² float32 = 190 MB. Rows are float32 by default
(``dtype=``); :meth:`GeodesicSolver.pairwise` returns float64.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra

from torch_awft._atomic import atomic_write
from torch_awft._validation import Options, validate

__all__ = [
    "CACHE_FORMAT",
    "GEODESIC_METHODS",
    "NORMALISERS",
    "GeodesicCache",
    "GeodesicLookup",
    "GeodesicRows",
    "GeodesicSolver",
    "as_geodesic",
    "dijkstra_distances",
    "edge_graph",
    "geodesic_diameter",
    "geodesic_matrix",
    "normaliser",
    "surface_area",
]

log = logging.getLogger(__name__)

#: The accepted ``method`` names.
GEODESIC_METHODS = ("heat", "exact", "edgeflip", "dijkstra")
#: The accepted normaliser kinds: √A (default), geodesic diameter, or 1 (no normalisation).
NORMALISERS = ("sqrt_area", "diameter", "none")
#: Version of the on-disk cache layout; part of every key.
CACHE_FORMAT = 1


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _mesh_arrays(vertices: ArrayLike, faces: ArrayLike) -> tuple[NDArray, NDArray]:
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an ndarray of shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be an ndarray of shape (f, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        if not np.array_equal(f, np.round(f)):
            raise ValueError("faces must hold integer vertex indices")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(
            f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]"
        )
    if not np.isfinite(v).all():
        raise ValueError("vertices contain non-finite coordinates")
    return v, f


def _indices(idx: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    a = np.asarray(idx)
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be integer vertex indices, got dtype {a.dtype}")
    a = a.astype(np.int64, copy=False)
    if a.size and (a.min() < 0 or a.max() >= n):
        raise ValueError(f"{name} must lie in [0, {n}), got range [{a.min()}, {a.max()}]")
    return a


def _check_method(method: str) -> str:
    validate({"method": method}, {"method": [Options(GEODESIC_METHODS)]}, "geodesics")
    return method


# --------------------------------------------------------------------------------------------
# Plain functions
# --------------------------------------------------------------------------------------------


def surface_area(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Total area A of a triangle mesh.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int, 0-based

    Returns
    -------
    float
    """
    v, f = _mesh_arrays(vertices, faces)
    e1 = v[f[:, 1]] - v[f[:, 0]]
    e2 = v[f[:, 2]] - v[f[:, 0]]
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())


def edge_graph(vertices: ArrayLike, faces: ArrayLike) -> sp.csr_matrix:
    """The symmetric edge graph weighted by Euclidean edge length.

    Returns
    -------
    scipy.sparse.csr_matrix of shape (n, n), float64
        ``G[i, j] = |v_i - v_j|`` for every mesh edge (i, j), both directions.
    """
    v, f = _mesh_arrays(vertices, faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    w = np.maximum(w, 1e-300)  # a zero-length edge must stay an edge for csgraph
    n = len(v)
    g = sp.coo_matrix(
        (
            np.concatenate([w, w]),
            (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])),
        ),
        shape=(n, n),
    )
    return g.tocsr()


def dijkstra_distances(
    vertices: ArrayLike,
    faces: ArrayLike,
    sources: ArrayLike | None = None,
    *,
    dtype: Any = np.float32,
    chunk_size: int = 256,
) -> NDArray:
    """Shortest-path distances on the edge graph (Dijkstra, ``scipy.sparse.csgraph``).

    An upper bound of the surface geodesic distance (paths are restricted to edges).
    Unreachable vertices (another connected component) get ``inf``.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int
    sources : ndarray of shape (s,), int, optional
        Source vertices; all ``n`` when omitted.
    dtype : output dtype (float32 by default)
    chunk_size : sources solved per call, bounding the float64 temporary to
        ``chunk_size × n``.

    Returns
    -------
    ndarray of shape (s, n), ``dtype``
    """
    v, f = _mesh_arrays(vertices, faces)
    n = len(v)
    src = np.arange(n) if sources is None else _indices(sources, n, "sources").ravel()
    g = edge_graph(v, f)
    out = np.empty((len(src), n), dtype=dtype)
    for lo in range(0, len(src), chunk_size):
        out[lo : lo + chunk_size] = dijkstra(g, directed=False, indices=src[lo : lo + chunk_size])
    return out


# --------------------------------------------------------------------------------------------
# Disk cache
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Lookup interface
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Solver
# --------------------------------------------------------------------------------------------


def _import_gdist():
    try:
        import gdist  # type: ignore[import-not-found]
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "method='exact' needs the optional package tvb-gdist: pip install tvb-gdist"
        ) from exc
    return gdist


def _import_pp3d():
    try:
        import potpourri3d as pp3d
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "this geodesic method needs potpourri3d: pip install potpourri3d"
        ) from exc
    return pp3d


class GeodesicSolver:
    """Geodesic distances on one mesh: factor once, rows and pairs on demand.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int, 0-based
    method : {"heat", "exact", "edgeflip", "dijkstra"}
        See the module docstring; ``"heat"`` by default.
    dtype : dtype of stored rows (float32 by default; 190 MB for all FAUST pairs).
    cache : GeodesicCache, path or None
        On-disk cache of rows (:class:`GeodesicCache`); a path is wrapped in one.
    keep_rows : bool
        Keep computed rows in memory (default), so that later requests, e.g. from another
        method's matches, cost nothing. With False, :meth:`pairwise` streams chunks of
        ``chunk_size`` rows and keeps nothing.
    heat_t_coef : float
        Heat-method time step factor (potpourri3d ``t_coef``, 1.0).
    chunk_size : int
        Rows computed per batch (bounds temporaries; 256).

    Attributes
    ----------
    method : str
        A description such as ``"heat (potpourri3d, t_coef=1.0)"``, for reports.
    n_vertices : int
    """

    def __init__(
        self,
        vertices: ArrayLike,
        faces: ArrayLike,
        method: str = "heat",
        *,
        dtype: Any = np.float32,
        cache: GeodesicCache | str | os.PathLike | None = None,
        keep_rows: bool = True,
        heat_t_coef: float = 1.0,
        chunk_size: int = 256,
    ) -> None:
        self.vertices, self.faces = _mesh_arrays(vertices, faces)
        self.kind = _check_method(method)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, got {self.dtype}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        self.cache = GeodesicCache(cache) if isinstance(cache, (str, os.PathLike)) else cache
        self.keep_rows = keep_rows
        self.heat_t_coef = float(heat_t_coef)
        self.chunk_size = int(chunk_size)
        self.n_vertices = int(len(self.vertices))
        self._impl: Any = None
        self._src = np.empty(0, dtype=np.int64)
        self._rows = np.empty((0, self.n_vertices), dtype=self.dtype)
        params: dict[str, Any] = {"method": self.kind, "dtype": self.dtype.name}
        if self.kind == "heat":
            params["t_coef"] = self.heat_t_coef
            params["robust"] = True
        self.params = params
        self._key: str | None = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle without the factorisation (not picklable) and the held rows (a worker
        process reads them from the disk cache, or computes them, on first use)."""
        state = dict(self.__dict__)
        state["_impl"] = None
        state["_src"] = np.empty(0, dtype=np.int64)
        state["_rows"] = np.empty((0, self.n_vertices), dtype=self.dtype)
        return state

    # -- description ------------------------------------------------------------------------

    @property
    def method(self) -> str:
        """Human-readable method, recorded beside results."""
        return {
            "heat": f"heat (potpourri3d, t_coef={self.heat_t_coef:g})",
            "exact": "exact (tvb-gdist MMP)",
            "edgeflip": "edgeflip (potpourri3d FlipOut)",
            "dijkstra": "dijkstra (edge graph)",
        }[self.kind]

    def __repr__(self) -> str:
        return (
            f"GeodesicSolver(n_vertices={self.n_vertices}, method={self.kind!r}, "
            f"rows_held={len(self._src)})"
        )

    @property
    def key(self) -> str:
        """Cache key of this mesh and parameter set."""
        if self._key is None:
            self._key = GeodesicCache.key(self.vertices, self.faces, self.params)
        return self._key

    # -- computation -------------------------------------------------------------------------

    def _solver(self) -> Any:
        if self._impl is None:
            if self.kind == "heat":
                pp3d = _import_pp3d()
                self._impl = pp3d.MeshHeatMethodDistanceSolver(
                    self.vertices, self.faces, t_coef=self.heat_t_coef, use_robust=True
                )
            elif self.kind == "edgeflip":
                self._impl = _import_pp3d().EdgeFlipGeodesicSolver(self.vertices, self.faces)
            elif self.kind == "dijkstra":
                self._impl = edge_graph(self.vertices, self.faces)
            else:
                self._impl = _import_gdist()
        return self._impl

    def _path_lengths(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.float64]:
        s = self._solver()
        out = np.zeros(len(a), dtype=np.float64)
        for i in np.flatnonzero(a != b):  # one geodesic path per pair
            p = np.asarray(s.find_geodesic_path(int(a[i]), int(b[i])))
            out[i] = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        return out

    def _compute(self, src: NDArray[np.int64]) -> NDArray:
        """Rows for ``src`` (no caching), ``(len(src), n)`` of ``self.dtype``."""
        n = self.n_vertices
        out = np.empty((len(src), n), dtype=self.dtype)
        s = self._solver()
        if self.kind == "dijkstra":
            for lo in range(0, len(src), self.chunk_size):
                out[lo : lo + self.chunk_size] = dijkstra(
                    s, directed=False, indices=src[lo : lo + self.chunk_size]
                )
        elif self.kind == "heat":
            for i, v in enumerate(src):
                out[i] = s.compute_distance(int(v))
        elif self.kind == "exact":
            f32 = self.faces.astype(np.int32)
            for i, v in enumerate(src):
                out[i] = s.compute_gdist(
                    self.vertices, f32, source_indices=np.array([v], dtype=np.int32)
                )
        else:  # edgeflip: pair by pair
            allv = np.arange(n, dtype=np.int64)
            for i, v in enumerate(src):
                out[i] = self._path_lengths(np.full(n, v, dtype=np.int64), allv)
        out[np.arange(len(src)), src] = 0.0
        return out

    def _load_or_compute(self, src: NDArray[np.int64]) -> NDArray:
        full = len(src) == self.n_vertices
        if self.cache is not None:
            rows = self.cache.load(self.key, src, self.n_vertices, self.dtype)
            if rows is not None:
                log.debug("geodesic cache hit: %d rows (%s)", len(src), self.kind)
                return rows
        rows = self._compute(src)
        if self.cache is not None:
            self.cache.save(self.key, None if full else src, rows)
        return rows

    def iter_rows(
        self, sources: ArrayLike | None = None, chunk_size: int | None = None
    ) -> Iterator[tuple[NDArray[np.int64], NDArray]]:
        """Yield ``(sources_chunk (c,), rows_chunk (c, n))`` without storing anything.

        Rows already held in memory are served from there.
        """
        src = (
            np.arange(self.n_vertices)
            if sources is None
            else _indices(sources, self.n_vertices, "sources").ravel()
        )
        c = chunk_size or self.chunk_size
        for lo in range(0, len(src), c):
            chunk = src[lo : lo + c]
            pos, ok = self._held(chunk)
            rows = np.empty((len(chunk), self.n_vertices), dtype=self.dtype)
            rows[ok] = self._rows[pos[ok]]
            if not ok.all():
                rows[~ok] = self._compute(chunk[~ok])
            yield chunk, rows

    def _held(self, a: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        if len(self._src) == self.n_vertices:  # every row held: row i is vertex i
            return a, np.ones(len(a), dtype=bool)
        if len(self._src) == 0:
            return np.zeros(len(a), dtype=np.int64), np.zeros(len(a), dtype=bool)
        p = np.minimum(np.searchsorted(self._src, a), len(self._src) - 1)
        return p, self._src[p] == a

    def prefetch(self, sources: ArrayLike) -> None:
        """Make the rows of ``sources`` available in memory (from the disk cache or computed).

        Does nothing when ``keep_rows`` is False. Announce the whole source set at once (e.g.
        ``np.union1d(gt, gt_sym)``) so that the disk cache stores and finds it as one entry.
        """
        if not self.keep_rows or self.kind == "edgeflip" or len(self._src) == self.n_vertices:
            return
        src = np.unique(_indices(sources, self.n_vertices, "sources"))
        _, ok = self._held(src)
        missing = src[~ok]
        if len(missing) == 0:
            return
        rows = self._load_or_compute(missing)
        if len(self._src) == 0:
            self._src, self._rows = missing, rows
        else:
            allsrc = np.concatenate([self._src, missing])
            order = np.argsort(allsrc, kind="stable")
            self._src = allsrc[order]
            self._rows = np.concatenate([self._rows, rows])[order]

    def rows(self, sources: ArrayLike | None = None) -> NDArray:
        """Distances from each source to every vertex.

        Parameters
        ----------
        sources : ndarray of shape (s,), int, optional
            All vertices when omitted.

        Returns
        -------
        ndarray of shape (s, n), ``self.dtype``
            ``rows[i, j] = d(sources[i], j)``; ``rows[i, sources[i]] = 0``. With
            ``sources=None`` and ``keep_rows`` a read-only view of the held matrix.
        """
        src = (
            np.arange(self.n_vertices)
            if sources is None
            else _indices(sources, self.n_vertices, "sources").ravel()
        )
        if self.keep_rows and self.kind != "edgeflip":
            self.prefetch(src)
            if sources is None:  # all rows held: a read-only view, no 2nd copy
                view = self._rows.view()
                view.flags.writeable = False
                return view
            pos, _ = self._held(src)
            return self._rows[pos]
        uniq, inv = np.unique(src, return_inverse=True)
        if self.kind == "edgeflip":
            return self._compute(uniq)[inv]
        return self._load_or_compute(uniq)[inv]

    def pairwise(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Geodesic distances d(a_i, b_i), computed from the sources ``a``.

        Parameters
        ----------
        a, b : ndarray of shape (k,), int (any equal shapes)

        Returns
        -------
        ndarray of the shape of ``a``, float64 (0 where ``a_i == b_i``).
        """
        a = _indices(a, self.n_vertices, "a")
        b = _indices(b, self.n_vertices, "b")
        if a.shape != b.shape:
            raise ValueError(f"a and b must have the same shape, got {a.shape} and {b.shape}")
        a1, b1 = a.ravel(), b.ravel()
        if self.kind == "edgeflip":
            return self._path_lengths(a1, b1).reshape(a.shape)
        out = np.empty(a1.shape, dtype=np.float64)
        if self.keep_rows:
            self.prefetch(a1)
            pos, _ = self._held(a1)
            out[:] = self._rows[pos, b1]
        else:
            uniq, inv = np.unique(a1, return_inverse=True)
            for lo in range(0, len(uniq), self.chunk_size):
                sel = (inv >= lo) & (inv < lo + self.chunk_size)
                rows = self._load_or_compute(uniq[lo : lo + self.chunk_size])
                out[sel] = rows[inv[sel] - lo, b1[sel]]
        out[a1 == b1] = 0.0
        return out.reshape(a.shape)

    def clear(self) -> None:
        """Drop the rows held in memory."""
        self._src = np.empty(0, dtype=np.int64)
        self._rows = np.empty((0, self.n_vertices), dtype=self.dtype)

    # -- normalisers -------------------------------------------------------------------------

    def diameter(self, mode: str = "exhaustive", n_sweeps: int = 4, start: int = 0) -> float:
        """Geodesic diameter D = max d(x, y).

        Parameters
        ----------
        mode : {"exhaustive", "sweep"}
            ``"exhaustive"`` (default, the definition) takes the maximum over all n rows
            (computed and kept when ``keep_rows``, else streamed in chunks). ``"sweep"`` is
            the iterated farthest-point heuristic from ``start`` (``n_sweeps`` rows), a lower
            bound that is usually exact on elongated shapes.
        """
        if mode == "exhaustive":
            if self.keep_rows and self.kind != "edgeflip":
                self.prefetch(np.arange(self.n_vertices))
            if len(self._src) == self.n_vertices:
                return float(np.max(self._rows))
            return float(max(np.max(r) for _, r in self.iter_rows()))
        if mode == "sweep":
            best, v = 0.0, int(start)
            for _ in range(max(1, n_sweeps)):
                ((_, row),) = self.iter_rows(np.array([v]))
                v = int(np.argmax(row[0]))
                best = max(best, float(row[0, v]))
            return best
        raise ValueError(f"mode must be 'exhaustive' or 'sweep', got {mode!r}")

    def area(self) -> float:
        """Surface area A."""
        return surface_area(self.vertices, self.faces)

    def normaliser(self, kind: str = "sqrt_area", **diameter_kw: Any) -> float:
        """Error normaliser Z: ``"sqrt_area"`` √A (default), ``"diameter"`` D, ``"none"`` 1."""
        return normaliser(self.vertices, self.faces, kind, geodesic=self, **diameter_kw)


# --------------------------------------------------------------------------------------------
# One-shot wrappers
# --------------------------------------------------------------------------------------------


def geodesic_matrix(
    vertices: ArrayLike,
    faces: ArrayLike,
    sources: ArrayLike | None = None,
    method: str = "heat",
    *,
    dtype: Any = np.float32,
    cache: GeodesicCache | str | os.PathLike | None = None,
    **solver_kw: Any,
) -> NDArray:
    """Geodesic distances from ``sources`` (all vertices when None) to every vertex.

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int
    sources : ndarray of shape (s,), int, optional
    method : {"heat", "exact", "edgeflip", "dijkstra"}, see the module docstring.
    dtype : float32 (default) or float64
    cache : on-disk :class:`GeodesicCache` (or its folder), optional
    **solver_kw : passed to :class:`GeodesicSolver` (``heat_t_coef``, ``chunk_size``)

    Returns
    -------
    ndarray of shape (s, n), ``dtype``
    """
    solver = GeodesicSolver(
        vertices, faces, method, dtype=dtype, cache=cache, keep_rows=False, **solver_kw
    )
    return solver.rows(sources)


def geodesic_diameter(
    vertices: ArrayLike, faces: ArrayLike, method: str = "heat", mode: str = "exhaustive", **kw: Any
) -> float:
    """Geodesic diameter D of a mesh (see :meth:`GeodesicSolver.diameter`)."""
    return GeodesicSolver(vertices, faces, method, keep_rows=False).diameter(mode, **kw)


def normaliser(
    vertices: ArrayLike,
    faces: ArrayLike,
    kind: str = "sqrt_area",
    *,
    geodesic: GeodesicSolver | None = None,
    method: str = "heat",
    mode: str = "exhaustive",
    **diameter_kw: Any,
) -> float:
    """The geodesic-error normaliser Z_Y of protocols §3.5.

    Parameters
    ----------
    kind : {"sqrt_area", "diameter", "none"}
        ``"sqrt_area"`` (default): √A_Y (Kim et al. 2011, FAUST_r literature).
        ``"diameter"``: the geodesic diameter D_Y (FMNet / SHREC'19 style), computed with
        ``geodesic`` (or a new ``method`` solver) in ``mode``. ``"none"``: 1.
        The two ratios differ per shape; compute both rather than converting.
    """
    if kind == "sqrt_area":
        return float(np.sqrt(surface_area(vertices, faces)))
    if kind == "diameter":
        solver = (
            geodesic
            if geodesic is not None
            else GeodesicSolver(vertices, faces, method, keep_rows=False)
        )
        return solver.diameter(mode, **diameter_kw)
    if kind == "none":
        return 1.0
    raise ValueError(f"kind must be one of {NORMALISERS}, got {kind!r}")
