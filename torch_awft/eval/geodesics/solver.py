"""The geodesic solver: one class for the matching evaluation, the saliency scores and triplets.

Layer 3 (numpy / scipy on plain arrays; potpourri3d for the heat method and edge flips,
tvb-gdist optional for exact distances; no torch). The methods are described in
:mod:`torch_awft.eval.geodesics`.

:class:`GeodesicSolver` serves three kinds of use with one factorisation per mesh:

* cached rows and pairs (``rows``, ``pairwise``, ``prefetch``; float32 by default, kept in
  memory and, with a ``cache``, on disk): the matching metrics (protocols §3.5);
* uncached float64 queries with a search ``limit`` (``distances``, ``within``): the saliency
  ground truth and NMS (protocols §2.2) and the triplet negatives' balls;
* the normalisers (``diameter``, ``area``, ``normaliser``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Options, validate
from torch_awft.eval.geodesics._inputs import _indices, _mesh_arrays
from torch_awft.eval.geodesics.cache import GeodesicCache
from torch_awft.eval.geodesics.graph import edge_graph, graph_rows
from torch_awft.geometry.mesh.topology import face_areas

__all__ = [
    "DIAMETER_MODES",
    "GEODESIC_METHODS",
    "NORMALISERS",
    "GeodesicSolver",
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
#: The accepted ``GeodesicSolver.diameter`` modes.
DIAMETER_MODES = ("exhaustive", "sweep")


def _check_method(method: str) -> str:
    validate({"method": method}, {"method": [Options(GEODESIC_METHODS)]}, "geodesics")
    return method


def surface_area(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Total area A of a triangle mesh (the sum of
    :func:`~torch_awft.geometry.mesh.topology.face_areas`).

    Parameters
    ----------
    vertices : ndarray of shape (n, 3), float
    faces : ndarray of shape (f, 3), int, 0-based

    Returns
    -------
    float
    """
    v, f = _mesh_arrays(vertices, faces)
    return float(face_areas(v, f).sum())


def _import_gdist():
    try:
        import gdist  # type: ignore[import-not-found]
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "method='exact' needs the optional package tvb-gdist: pip install tvb-gdist"
        ) from exc
    return gdist


def _import_pp3d():
    # potpourri3d is a required dependency, imported on first use (it is only needed by the
    # heat method, and importing it costs time at every CLI start)
    import potpourri3d as pp3d

    return pp3d


class GeodesicSolver:
    """Geodesic distances on one mesh: factor once, rows, pairs and limited queries on demand.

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
    kind : str
        The ``method`` name (one of :data:`GEODESIC_METHODS`).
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
        self._graph: sp.csr_matrix | None = None
        self._diameters: dict[tuple[str, int, int], float] = {}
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
            f"{type(self).__name__}(n_vertices={self.n_vertices}, method={self.kind!r}, "
            f"rows_held={len(self._src)})"
        )

    @property
    def key(self) -> str:
        """Cache key of this mesh and parameter set."""
        if self._key is None:
            self._key = GeodesicCache.key(self.vertices, self.faces, self.params)
        return self._key

    # -- computation -------------------------------------------------------------------------

    @property
    def graph(self) -> sp.csr_matrix:
        """The length-weighted edge graph :func:`~torch_awft.eval.geodesics.edge_graph`,
        ``(n, n)`` csr float64 (built on first use; what ``"dijkstra"`` searches)."""
        if self._graph is None:
            self._graph = edge_graph(self.vertices, self.faces)
        return self._graph

    def _solver(self) -> Any:
        if self.kind == "dijkstra":
            return self.graph
        if self._impl is None:
            if self.kind == "heat":
                pp3d = _import_pp3d()
                self._impl = pp3d.MeshHeatMethodDistanceSolver(
                    self.vertices, self.faces, t_coef=self.heat_t_coef, use_robust=True
                )
            elif self.kind == "edgeflip":
                self._impl = _import_pp3d().EdgeFlipGeodesicSolver(self.vertices, self.faces)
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

    def _compute(
        self, src: NDArray[np.int64], dtype: Any = None, limit: float = np.inf
    ) -> NDArray:
        """Rows for ``src`` (no caching), ``(len(src), n)`` of ``dtype`` (``self.dtype`` by
        default); distances beyond ``limit`` are ``inf`` (Dijkstra stops its search there)."""
        n = self.n_vertices
        s = self._solver()
        if self.kind == "dijkstra":
            dtype = self.dtype if dtype is None else dtype
            return graph_rows(s, src, dtype=dtype, chunk_size=self.chunk_size, limit=limit)
        out = np.empty((len(src), n), dtype=self.dtype if dtype is None else dtype)
        if self.kind == "heat":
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
        if limit < np.inf:
            out[out > limit] = np.inf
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

    def distances(self, sources: ArrayLike, limit: float | None = None) -> NDArray[np.float64]:
        """Distances from each source to every vertex, float64, computed afresh (no caches).

        Parameters
        ----------
        sources : int or ndarray of shape (s,), int
        limit : float, optional
            Farther vertices get ``inf``; Dijkstra stops its search there, so a small ball
            around each source is all it explores.

        Returns
        -------
        ndarray of shape (s, n), float64
            ``inf`` beyond ``limit`` and for unreachable vertices (another component).
        """
        src = _indices(np.atleast_1d(sources), self.n_vertices, "sources").ravel()
        return self._compute(src, np.float64, np.inf if limit is None else float(limit))

    def within(self, sources: ArrayLike, radius: float) -> NDArray[np.bool_]:
        """``(s, n) bool``: the vertices at distance ≤ ``radius`` of each source."""
        return self.distances(sources, radius) <= radius

    def clear(self) -> None:
        """Drop the rows held in memory."""
        self._src = np.empty(0, dtype=np.int64)
        self._rows = np.empty((0, self.n_vertices), dtype=self.dtype)

    # -- normalisers -------------------------------------------------------------------------

    def diameter(self, mode: str = "exhaustive", n_sweeps: int = 4, start: int = 0) -> float:
        """Geodesic diameter D = max d(x, y), computed once per ``(mode, n_sweeps, start)``.

        Parameters
        ----------
        mode : {"exhaustive", "sweep"}
            ``"exhaustive"`` (default, the definition) takes the maximum over all n rows
            (computed and kept when ``keep_rows``, else streamed in chunks). ``"sweep"``
            jumps from ``start`` to the farthest vertex while that distance grows, at most
            ``n_sweeps`` rows: a lower bound, exact for most shapes after two sweeps; vertices
            of another component (``inf``) are passed over.
        """
        if mode not in DIAMETER_MODES:
            raise ValueError(f"mode must be 'exhaustive' or 'sweep', got {mode!r}")
        key = (mode, 0, 0) if mode == "exhaustive" else (mode, int(n_sweeps), int(start))
        if key not in self._diameters:
            if mode == "exhaustive":
                self._diameters[key] = self._exhaustive_diameter()
            else:
                self._diameters[key] = self._sweep_diameter(int(n_sweeps), int(start))
        return self._diameters[key]

    def _exhaustive_diameter(self) -> float:
        if self.keep_rows and self.kind != "edgeflip":
            self.prefetch(np.arange(self.n_vertices))
        if len(self._src) == self.n_vertices:
            return float(np.max(self._rows))
        return float(max(np.max(r) for _, r in self.iter_rows()))

    def _sweep_diameter(self, n_sweeps: int, start: int) -> float:
        cur, best = start, 0.0
        for _ in range(max(1, n_sweeps)):
            ((_, row),) = self.iter_rows(np.array([cur]))
            d = np.where(np.isfinite(row[0]), row[0], -1.0)
            nxt = int(np.argmax(d))
            if d[nxt] <= best:
                break
            best, cur = float(d[nxt]), nxt
        return best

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
