"""Interest-point evaluation of Dutagaci, Cheung, Godil (Vis. Comput. 2012), protocols §2.2–2.3.

Layer 3 (numpy/scipy only, no torch): every function takes plain arrays, so it scores the
points of any detector.

Measures at a tolerance ``r`` (a fraction of the geodesic diameter ``D_M``), with ``N_G``
ground-truth points ``g_i`` of ``n_i`` votes, ``N_A`` detected points and ``N_C(r)`` matched
pairs (one-to-one, distance ``≤ r·D_M``)::

    FNE(r) = 1 − N_C(r) / N_G          (false negative error)
    FPE(r) = 1 − N_C(r) / N_A          (false positive error)
    WME(r) = 1 − Σ_i n_i δ_i(r) / Σ_i n_i   (weighted miss error, δ_i = g_i matched)

evaluated on ``r = 0, 0.001, …, 0.12`` (:data:`DEFAULT_RADII`) and summarised by the AUC
``(1/0.12) ∫₀^0.12 E(r) dr`` (trapezoid rule; in [0, 1], lower is better).

Open choices (protocols §2.2), defaults first:

* matching: ``"greedy"`` — pairs (g, a) with ``d ≤ r·D_M`` in increasing distance, accepted when
  neither point is used yet (ties: lower GT index, then lower detection index); alternative
  ``"bipartite"``, a maximum-cardinality matching (``scipy.sparse.csgraph``);
* AUC normalisation: divided by the range of ``r`` (``normalize=True``); ``False`` gives the
  raw area (at most 0.12);
* ground truth from several annotators: ``sigma = 0.03``, ``min_votes = 2``, merge distance
  ``2·sigma·D_M``; for a single annotator (the BIM proxy, §2.3) no merging
  (:func:`load_proxy_ground_truth`);
* geodesics: Dijkstra on the edge graph (``"dijkstra"``, the PSB code's choice); the heat method
  of potpourri3d (``"heat"``) is the recorded alternative. The diameter is estimated by
  repeated double sweeps (a lower bound that is exact on most shapes). :class:`MeshGeodesics`
  is deliberately small (Dijkstra first, with a search ``limit`` for cheap NMS); the matching
  evaluation's :mod:`torch_awft.eval.geodesics` has the fuller solver (heat, exact, caches).

Conventions for degenerate inputs: an empty ground truth raises ``ValueError``; an empty
detection gives ``FNE = WME = 1`` and ``FPE = zero_division`` (default 1: no credit for
detecting nothing).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra, maximum_bipartite_matching

from torch_awft.eval.geodesics import edge_graph

__all__ = [
    "DEFAULT_RADII",
    "ErrorCurves",
    "MeshGeodesics",
    "GroundTruth",
    "auc",
    "build_ground_truth",
    "close_pairs",
    "error_curves",
    "geodesic_diameter",
    "load_annotations",
    "load_proxy_ground_truth",
    "match_points",
    "mean_curves",
    "read_point_file",
    "summarize",
]

log = logging.getLogger(__name__)

#: The tolerance grid r = 0, 0.001, …, 0.12 (fractions of the geodesic diameter).
DEFAULT_RADII: NDArray[np.float64] = np.round(np.arange(121) * 0.001, 12)

GeodesicMethod = Literal["dijkstra", "heat"]
Matching = Literal["greedy", "bipartite"]


# --------------------------------------------------------------------------------------------
# Geodesics
# --------------------------------------------------------------------------------------------


class MeshGeodesics:
    """Geodesic distances on one mesh, "factor once, query many".

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, 0-based
    method : {"dijkstra", "heat"}
        Dijkstra on the edge graph (default, protocols §2.1 open choice) or the heat method of
        potpourri3d (an optional dependency, imported when used).
    """

    def __init__(
        self, vertices: ArrayLike, faces: ArrayLike, method: GeodesicMethod = "dijkstra"
    ) -> None:
        if method not in ("dijkstra", "heat"):
            raise ValueError(f"geodesic method must be 'dijkstra' or 'heat', got {method!r}")
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.method = method
        self.n_vertices = int(self.vertices.shape[0])
        self.graph = edge_graph(self.vertices, self.faces)
        self._heat: Any = None
        self._diameter: float | None = None

    def distances(self, sources: ArrayLike, limit: float | None = None) -> NDArray[np.float64]:
        """Distances from each source vertex to every vertex, ``(S, N) float64``.

        ``limit``: farther vertices get ``inf`` (Dijkstra stops its search there).
        Unreachable vertices (another component) are ``inf``.
        """
        src = np.atleast_1d(np.asarray(sources, dtype=np.int64))
        if src.size == 0:
            return np.zeros((0, self.n_vertices))
        if src.min() < 0 or src.max() >= self.n_vertices:
            raise ValueError(f"source ids out of range [0, {self.n_vertices})")
        if self.method == "dijkstra":
            lim = np.inf if limit is None else float(limit)
            d = dijkstra(self.graph, directed=False, indices=src, limit=lim)
            return np.atleast_2d(d)
        if self._heat is None:
            try:
                import potpourri3d as pp3d
            except ImportError as exc:  # pragma: no cover - optional dependency
                raise ImportError(
                    "geodesic method 'heat' needs potpourri3d (pip install potpourri3d)"
                ) from exc
            self._heat = pp3d.MeshHeatMethodDistanceSolver(self.vertices, self.faces)
        d = np.stack([np.asarray(self._heat.compute_distance(int(s)), np.float64) for s in src])
        d[np.arange(src.size), src] = 0.0
        if limit is not None:
            d[d > limit] = np.inf
        return d

    def diameter(self, n_sweeps: int = 4, start: int = 0) -> float:
        """Geodesic diameter estimate ``D_M`` by :func:`geodesic_diameter` (cached)."""
        if self._diameter is None:
            self._diameter = geodesic_diameter(solver=self, n_sweeps=n_sweeps, start=start)
        return self._diameter


def geodesic_diameter(
    vertices: ArrayLike | None = None,
    faces: ArrayLike | None = None,
    *,
    method: GeodesicMethod = "dijkstra",
    n_sweeps: int = 4,
    start: int = 0,
    solver: MeshGeodesics | None = None,
) -> float:
    """Geodesic diameter ``D_M = max d(x, y)`` estimated by repeated farthest-point sweeps.

    From ``start``, jump to the farthest vertex and repeat ``n_sweeps`` times; the largest
    distance seen is returned. It is a lower bound of the true diameter (of the chosen metric),
    exact for most shapes after two sweeps. On a mesh with several components the largest
    finite distance is used.
    """
    if solver is None:
        if vertices is None or faces is None:
            raise ValueError("give vertices and faces, or a solver")
        solver = MeshGeodesics(vertices, faces, method)
    cur, best = int(start), 0.0
    for _ in range(max(1, int(n_sweeps))):
        d = solver.distances([cur])[0]
        d = np.where(np.isfinite(d), d, -1.0)
        nxt = int(np.argmax(d))
        if d[nxt] <= best:
            break
        best, cur = float(d[nxt]), nxt
    return best


# --------------------------------------------------------------------------------------------
# Matching and curves
# --------------------------------------------------------------------------------------------


def match_points(
    dist: ArrayLike, radius: float, matching: Matching = "greedy"
) -> NDArray[np.int64]:
    """One-to-one matches between ground-truth rows and detection columns within ``radius``.

    Parameters
    ----------
    dist : (G, A) float64
        Geodesic distance from each ground-truth point to each detected point.
    radius : float
        Absolute distance tolerance (``r·D_M``); pairs with ``d ≤ radius`` may match.
    matching : {"greedy", "bipartite"}
        Greedy in increasing distance (default) or maximum cardinality.

    Returns
    -------
    (C, 2) int64
        Matched ``(gt index, detection index)`` pairs.
    """
    d = np.asarray(dist, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"dist must have shape (G, A), got {d.shape}")
    gi, ai = np.nonzero(d <= radius)
    if gi.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if matching == "greedy":
        order = np.lexsort((ai, gi, d[gi, ai]))
        used_g = np.zeros(d.shape[0], bool)
        used_a = np.zeros(d.shape[1], bool)
        out = []
        for g, a in zip(gi[order], ai[order], strict=True):
            if not used_g[g] and not used_a[a]:
                used_g[g] = used_a[a] = True
                out.append((g, a))
        return np.asarray(out, dtype=np.int64).reshape(-1, 2)
    if matching == "bipartite":
        graph = sp.csr_matrix((np.ones(gi.size), (gi, ai)), shape=d.shape)
        m = maximum_bipartite_matching(graph, perm_type="column")  # row -> column or -1
        rows = np.nonzero(m >= 0)[0]
        return np.stack([rows, m[rows]], axis=1).astype(np.int64)
    raise ValueError(f"matching must be 'greedy' or 'bipartite', got {matching!r}")


@dataclass(frozen=True, eq=False)
class ErrorCurves:
    """FNE, FPE and WME of one model as functions of the tolerance ``r``.

    Attributes
    ----------
    radii : (R,) float64
        Tolerances as fractions of the geodesic diameter.
    fne, fpe, wme : (R,) float64
        The three error curves, each in [0, 1].
    n_gt, n_detected : int
        ``N_G`` and ``N_A``.
    matched : (R,) int64
        ``N_C(r)``.
    """

    radii: NDArray[np.float64]
    fne: NDArray[np.float64]
    fpe: NDArray[np.float64]
    wme: NDArray[np.float64]
    n_gt: int
    n_detected: int
    matched: NDArray[np.int64]

    def auc(self, normalize: bool = True) -> dict[str, float]:
        """``{"FNE": …, "FPE": …, "WME": …}`` areas under the curves (see :func:`auc`)."""
        return {
            "FNE": auc(self.fne, self.radii, normalize),
            "FPE": auc(self.fpe, self.radii, normalize),
            "WME": auc(self.wme, self.radii, normalize),
        }


def error_curves(
    gt_points: ArrayLike,
    detected: ArrayLike,
    *,
    gt_distances: ArrayLike | None = None,
    solver: MeshGeodesics | None = None,
    diameter: float | None = None,
    radii: ArrayLike = DEFAULT_RADII,
    votes: ArrayLike | None = None,
    matching: Matching = "greedy",
    zero_division: float = 1.0,
) -> ErrorCurves:
    """FNE(r), FPE(r), WME(r) of one model (protocols §2.2).

    Parameters
    ----------
    gt_points : (G,) int
        Ground-truth vertex ids (0-based), G ≥ 1.
    detected : (A,) int
        Detected vertex ids (0-based); may be empty.
    gt_distances : (G, N) float64, optional
        Geodesic distance from each ground-truth point to every vertex (computed with
        ``solver`` when omitted). Precompute it to score several detectors on one model.
    solver : MeshGeodesics, optional
        Needed when ``gt_distances`` or ``diameter`` is omitted.
    diameter : float, optional
        ``D_M`` (default ``solver.diameter()``).
    radii : (R,) float64
        Tolerances as fractions of ``D_M`` (default :data:`DEFAULT_RADII`).
    votes : (G,) float, optional
        Vote counts ``n_i`` (default all 1, then WME = FNE).
    matching : {"greedy", "bipartite"}
    zero_division : float
        FPE when nothing is detected.

    Returns
    -------
    ErrorCurves
    """
    gt = np.atleast_1d(np.asarray(gt_points, dtype=np.int64))
    det = np.atleast_1d(np.asarray(detected, dtype=np.int64))
    r = np.atleast_1d(np.asarray(radii, dtype=np.float64))
    if gt.size == 0:
        raise ValueError("the ground truth is empty: FNE and WME are undefined")
    w = np.ones(gt.size) if votes is None else np.asarray(votes, dtype=np.float64)
    if w.shape != gt.shape:
        raise ValueError(f"votes has shape {w.shape}, expected {gt.shape}")
    if gt_distances is None:
        if solver is None:
            raise ValueError("give gt_distances or a solver")
        gd = solver.distances(gt)
    else:
        gd = np.asarray(gt_distances, dtype=np.float64)
        if gd.ndim != 2 or gd.shape[0] != gt.size:
            raise ValueError(f"gt_distances has shape {gd.shape}, expected ({gt.size}, N)")
    if diameter is None:
        if solver is None:
            raise ValueError("give diameter or a solver")
        diameter = solver.diameter()
    n_a = det.size
    fne = np.ones(r.size)
    fpe = np.full(r.size, float(zero_division))
    wme = np.ones(r.size)
    matched = np.zeros(r.size, dtype=np.int64)
    if n_a:
        d = gd[:, det]  # (G, A)
        for i, ri in enumerate(r):
            m = match_points(d, ri * diameter, matching)
            nc = m.shape[0]
            matched[i] = nc
            fne[i] = 1.0 - nc / gt.size
            fpe[i] = 1.0 - nc / n_a
            hit = np.zeros(gt.size, bool)
            hit[m[:, 0]] = True
            wme[i] = 1.0 - float(w[hit].sum()) / float(w.sum())
    return ErrorCurves(r, fne, fpe, wme, int(gt.size), int(n_a), matched)


def auc(values: ArrayLike, radii: ArrayLike = DEFAULT_RADII, normalize: bool = True) -> float:
    """Area under an error curve by the trapezoid rule.

    ``normalize=True`` (default, protocols §2.2 open choice) divides by the range of ``radii``
    (0.12 for the default grid), so the AUC lies in [0, 1] and lower is better.
    """
    y = np.asarray(values, dtype=np.float64)
    x = np.asarray(radii, dtype=np.float64)
    if y.shape != x.shape or x.ndim != 1:
        raise ValueError(f"values {y.shape} and radii {x.shape} must be equal 1-D shapes")
    if x.size < 2:
        raise ValueError("need at least two radii for an area")
    area = float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))
    return area / float(x[-1] - x[0]) if normalize else area


def mean_curves(curves: Sequence[ErrorCurves]) -> dict[str, NDArray[np.float64]]:
    """Curves averaged over models: ``{"radii", "FNE", "FPE", "WME"}``, each (R,)."""
    if not curves:
        raise ValueError("no curves to average")
    r = curves[0].radii
    for c in curves:
        if c.radii.shape != r.shape or not np.allclose(c.radii, r):
            raise ValueError("curves on different radius grids cannot be averaged")
    return {
        "radii": r,
        "FNE": np.mean([c.fne for c in curves], axis=0),
        "FPE": np.mean([c.fpe for c in curves], axis=0),
        "WME": np.mean([c.wme for c in curves], axis=0),
    }


def summarize(curves: Sequence[ErrorCurves], normalize: bool = True) -> dict[str, float]:
    """Mean AUCs over models ``{"FNE", "FPE", "WME"}`` (AUC of the mean curve = mean AUC)."""
    m = mean_curves(curves)
    return {k: auc(m[k], m["radii"], normalize) for k in ("FNE", "FPE", "WME")}


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground-truth interest points of one model.

    Attributes
    ----------
    points : (G,) int64
        0-based vertex ids.
    votes : (G,) int64
        ``n_i``, the number of distinct annotators behind each point (1 for the proxy).
    n_annotators : int
    source : str
        Where it came from (for messages and reports).
    meta : dict
        Parameters (``sigma``, ``min_votes``, merge distance, …).
    """

    points: NDArray[np.int64]
    votes: NDArray[np.int64]
    n_annotators: int
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def build_ground_truth(
    annotations: Sequence[ArrayLike],
    solver: MeshGeodesics,
    *,
    diameter: float | None = None,
    sigma: float = 0.03,
    min_votes: int | Literal["majority"] = 2,
    merge_factor: float | None = 2.0,
    source: str = "",
) -> GroundTruth:
    """Voting ground truth from several annotators' marks (protocols §2.2, Dutagaci et al.).

    1. For each mark, gather the marks within ``sigma·D_M`` (geodesic); each annotator counts
       once.
    2. With at least ``min_votes`` distinct annotators the region is a candidate; its
       representative is the mark with the smallest total distance to the region's other marks.
    3. Candidates closer than ``merge_factor·sigma·D_M`` are merged, keeping the one with more
       votes (ties: smaller total distance, then lower vertex id). ``merge_factor=None`` keeps
       all (the single-annotator proxy default of §2.3).

    Parameters
    ----------
    annotations : sequence of (P_s,) int arrays
        One array of 0-based vertex ids per annotator.
    solver : MeshGeodesics
    diameter : float, optional
        ``D_M`` (default ``solver.diameter()``).
    sigma : float
        Region radius as a fraction of ``D_M``.
    min_votes : int or "majority"
        ``n``; ``"majority"`` = ⌈annotators / 2⌉.
    merge_factor : float or None

    Returns
    -------
    GroundTruth
    """
    n_sub = len(annotations)
    if n_sub == 0:
        raise ValueError("no annotations given")
    nmin = int(np.ceil(n_sub / 2)) if min_votes == "majority" else int(min_votes)
    if diameter is None:
        diameter = solver.diameter()
    marks = [np.atleast_1d(np.asarray(a, dtype=np.int64)) for a in annotations]
    ids = np.concatenate(marks) if marks else np.zeros(0, np.int64)
    who = np.concatenate([np.full(m.size, s) for s, m in enumerate(marks)])
    meta = {"sigma": sigma, "min_votes": nmin, "merge_factor": merge_factor}
    if ids.size == 0:
        return GroundTruth(np.zeros(0, np.int64), np.zeros(0, np.int64), n_sub, source, meta)
    rad = sigma * diameter
    dm = solver.distances(ids)[:, ids]  # (P, P)
    dm = np.minimum(dm, dm.T)
    reps: list[tuple[int, float, int]] = []  # (votes, total distance, vertex)
    for i in range(ids.size):
        region = np.nonzero(dm[i] <= rad)[0]
        votes = np.unique(who[region]).size
        if votes < nmin:
            continue
        tot = dm[np.ix_(region, region)].sum(axis=1)
        j = region[int(np.argmin(tot))]
        reps.append((votes, float(tot.min()), int(ids[j])))
    # unique representatives, strongest first
    uniq: dict[int, tuple[int, float]] = {}
    for v, t, x in reps:
        if x not in uniq or (v, -t) > (uniq[x][0], -uniq[x][1]):
            uniq[x] = (v, t)
    order = sorted(uniq.items(), key=lambda kv: (-kv[1][0], kv[1][1], kv[0]))
    pts = np.asarray([x for x, _ in order], dtype=np.int64)
    vts = np.asarray([v for _, (v, _) in order], dtype=np.int64)
    if merge_factor is not None and pts.size > 1:
        dp = solver.distances(pts)[:, pts]
        dp = np.minimum(dp, dp.T)
        keep: list[int] = []
        for i in range(pts.size):
            if all(dp[i, j] >= merge_factor * rad for j in keep):
                keep.append(i)
        pts, vts = pts[keep], vts[keep]
    meta["merge_distance"] = None if merge_factor is None else merge_factor * rad
    return GroundTruth(pts, vts, n_sub, source, meta)


def close_pairs(points: ArrayLike, solver: MeshGeodesics, threshold: float) -> int:
    """Number of unordered pairs of ``points`` closer than ``threshold`` (absolute distance)."""
    p = np.atleast_1d(np.asarray(points, dtype=np.int64))
    if p.size < 2:
        return 0
    d = solver.distances(p)[:, p]
    iu = np.triu_indices(p.size, 1)
    return int(np.sum(d[iu] < threshold))


# --------------------------------------------------------------------------------------------
# Loaders
# --------------------------------------------------------------------------------------------

_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _snap(xyz: NDArray[np.float64], vertices: NDArray[np.float64]) -> NDArray[np.int64]:
    from scipy.spatial import cKDTree

    _, idx = cKDTree(vertices).query(xyz)
    return np.asarray(idx, dtype=np.int64)


def _ids_from_table(
    table: NDArray[np.float64],
    vertices: NDArray[np.float64] | None,
    n_vertices: int | None,
    index_base: int | Literal["auto"],
    source: str,
) -> NDArray[np.int64]:
    """Vertex ids from a table: ``(P,)``/``(P,1)`` ids, ``(P,3)`` xyz or ``(P,4)`` id + xyz."""
    t = np.atleast_2d(np.asarray(table, dtype=np.float64))
    if t.shape[0] == 1 and t.shape[1] not in (3, 4):
        t = t.T  # a row vector of ids
    if t.size == 0:
        return np.zeros(0, np.int64)
    cols = t.shape[1]
    if cols == 3 or (cols >= 3 and not np.allclose(t[:, 0], np.round(t[:, 0]))):
        if vertices is None:
            raise ValueError(f"{source}: coordinates need the mesh vertices to be snapped")
        return _snap(t[:, -3:] if cols != 3 else t, vertices)
    ids = t[:, 0]
    if not np.allclose(ids, np.round(ids)):
        raise ValueError(f"{source}: the id column holds non-integers")
    ids = np.round(ids).astype(np.int64)
    n = vertices.shape[0] if vertices is not None else n_vertices
    base = index_base
    if base == "auto":
        if cols >= 4 and vertices is not None:  # decide by the coordinates
            err = [
                np.abs(vertices[np.clip(ids - b, 0, len(vertices) - 1)] - t[:, 1:4]).max()
                for b in (0, 1)
            ]
            base = int(np.argmin(err))
        elif ids.min() == 0:
            base = 0
        elif n is not None and ids.max() == n:
            base = 1
        else:
            base = 0
            if ids.min() >= 1:
                log.debug("%s: no id 0 and max < N; reading the ids as 0-based", source)
    ids = ids - int(base)
    if n is not None and (ids.min() < 0 or ids.max() >= n):
        raise ValueError(f"{source}: vertex ids outside [0, {n}) after index base {base}")
    return ids


def read_point_file(
    path: str | os.PathLike,
    *,
    vertices: ArrayLike | None = None,
    n_vertices: int | None = None,
    index_base: int | Literal["auto"] = "auto",
    variable: str | None = None,
) -> NDArray[np.int64]:
    """Interest points of one annotator (or one ground truth) as 0-based vertex ids.

    Accepted contents:

    * text, one point per line: ``id`` (0- or 1-based), ``id x y z`` (the BIM layout; the base
      is decided by the coordinates), or ``x y z`` (snapped to the nearest vertex); blank lines
      and ``#`` comments are skipped;
    * a MATLAB ``.mat`` file: ``variable`` or the first numeric array among ``GT_MODEL``,
      ``points``, ``ids``, ``IP`` (then any numeric array), read as above.

    ``index_base="auto"``: 0-based when an id 0 occurs, 1-based when the id ``N`` occurs,
    otherwise 0-based (the layout of ``shared/data/PSB/points``). Pass 0 or 1 to force it.

    Returns
    -------
    (P,) int64
    """
    p = Path(path)
    src = str(path)
    v = None if vertices is None else np.asarray(vertices, dtype=np.float64)
    if not p.is_file():
        raise FileNotFoundError(f"{src}: file not found")
    if p.suffix.lower() == ".mat":
        from scipy.io import loadmat

        data = loadmat(str(p))
        names = [variable] if variable else ["GT_MODEL", "points", "ids", "IP"]
        arr = next((data[k] for k in names if k in data), None)
        if arr is None:
            arr = next(
                (
                    a
                    for k, a in data.items()
                    if not k.startswith("__")
                    and isinstance(a, np.ndarray)
                    and a.dtype.kind in "iuf"
                    and a.size
                ),
                None,
            )
        if arr is None:
            raise ValueError(f"{src}: no numeric point array found")
        return _ids_from_table(np.asarray(arr, np.float64), v, n_vertices, index_base, src)
    rows = []
    for line in p.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        nums = [float(x) for x in _NUM.findall(line)]
        if nums:
            rows.append(nums)
    if not rows:
        return np.zeros(0, np.int64)
    width = {len(r) for r in rows}
    if len(width) != 1:
        raise ValueError(f"{src}: lines have different numbers of values {sorted(width)}")
    return _ids_from_table(np.asarray(rows), v, n_vertices, index_base, src)


_POINT_EXT = (".txt", ".vts", ".pts", ".mat", ".csv")


def _find_model_file(folder: Path, model: str) -> Path | None:
    for ext in _POINT_EXT:
        cand = folder / f"{model}{ext}"
        if cand.is_file():
            return cand
    return None


def load_annotations(
    root: str | os.PathLike,
    model: str | int,
    *,
    vertices: ArrayLike | None = None,
    n_vertices: int | None = None,
    index_base: int | Literal["auto"] = "auto",
) -> dict[str, NDArray[np.int64]]:
    """All annotators' marks of one model, ``{annotator: (P,) int64 vertex ids}``.

    Layouts searched, in order (``<model>`` with any of ``.txt .vts .pts .mat .csv``):

    1. ``root/<model>/<annotator>.<ext>`` — one file per annotator in a model folder;
    2. ``root/<annotator>/<model>.<ext>`` — one folder per annotator (the Dutagaci user data);
    3. ``root/points/<model>.txt`` or ``root/<model>.<ext>`` — a single annotator (the proxy
       layout of ``shared/data/PSB``), returned under the name ``"0"``.

    Raises ``FileNotFoundError`` naming ``root`` and ``model`` when nothing is found.
    """
    base = Path(root)
    name = str(model)
    kw = {"vertices": vertices, "n_vertices": n_vertices, "index_base": index_base}
    out: dict[str, NDArray[np.int64]] = {}
    mdir = base / name
    if mdir.is_dir():
        for f in sorted(mdir.iterdir()):
            if f.is_file() and f.suffix.lower() in _POINT_EXT:
                out[f.stem] = read_point_file(f, **kw)
        if out:
            return out
    if base.is_dir():
        for sub in sorted(d for d in base.iterdir() if d.is_dir() and d.name != name):
            f = _find_model_file(sub, name)
            if f is not None and sub.name != "points":
                out[sub.name] = read_point_file(f, **kw)
    if out:
        return out
    for folder in (base / "points", base):
        f = _find_model_file(folder, name)
        if f is not None:
            return {"0": read_point_file(f, **kw)}
    raise FileNotFoundError(f"no interest points for model {name!r} under {base}")


def load_proxy_ground_truth(
    data_root: str | os.PathLike, model: str | int, n_vertices: int | None = None
) -> GroundTruth:
    """The BIM landmarks of ``PSB/points/<model>.txt`` as a single-annotator ground truth.

    ``data_root`` is either ``shared/data`` or ``shared/data/PSB``. Ids are 0-based
    (``shared/data/README.md`` §3b); every landmark is one point with ``n_i = 1`` and none are
    merged (protocols §2.3 open choice). This is a PROXY, not the Dutagaci ground truth.
    """
    root = Path(data_root)
    if (root / "PSB" / "points").is_dir():
        root = root / "PSB"
    path = root / "points" / f"{model}.txt"
    pts = read_point_file(path, n_vertices=n_vertices, index_base=0)
    return GroundTruth(
        pts,
        np.ones(pts.size, np.int64),
        1,
        str(path),
        {"proxy": "BIM landmarks (Kim et al. 2011), one annotator", "merge_factor": None},
    )
