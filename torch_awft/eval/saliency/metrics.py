"""Saliency evaluation metrics (Dutagaci et al. 2012): geodesics, matching, FNE / FPE / WME
curves and their AUCs; see :mod:`torch_awft.eval.saliency` for the definitions.

Layer 3 (numpy / scipy only, no torch).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import maximum_bipartite_matching

from torch_awft.eval.geodesics import GeodesicSolver

__all__ = [
    "DEFAULT_RADII",
    "ErrorCurves",
    "MeshGeodesics",
    "auc",
    "error_curves",
    "geodesic_diameter",
    "match_points",
    "mean_curves",
    "summarize",
]

#: The tolerance grid r = 0, 0.001, …, 0.12 (fractions of the geodesic diameter).
DEFAULT_RADII: NDArray[np.float64] = np.round(np.arange(121) * 0.001, 12)

GeodesicMethod = Literal["dijkstra", "heat"]
Matching = Literal["greedy", "bipartite"]


# --------------------------------------------------------------------------------------------
# Geodesics
# --------------------------------------------------------------------------------------------


class MeshGeodesics(GeodesicSolver):
    """Geodesic distances on one mesh, "factor once, query many": the
    :class:`~torch_awft.eval.geodesics.GeodesicSolver` with the saliency evaluation's defaults.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, 0-based
    method : {"dijkstra", "heat"}
        Dijkstra on the edge graph (default, protocols §2.1 open choice) or the heat method of
        potpourri3d.

    Notes
    -----
    Rows are float64 and computed per query (``keep_rows=False``, no disk cache): use
    :meth:`~torch_awft.eval.geodesics.GeodesicSolver.distances` with its search ``limit``.
    ``method`` is the name given (``"dijkstra"`` or ``"heat"``, as saliency results record
    it) and :meth:`diameter` defaults to the farthest-point sweep estimate.
    """

    def __init__(
        self, vertices: ArrayLike, faces: ArrayLike, method: GeodesicMethod = "dijkstra"
    ) -> None:
        if method not in ("dijkstra", "heat"):
            raise ValueError(f"geodesic method must be 'dijkstra' or 'heat', got {method!r}")
        super().__init__(vertices, faces, method, dtype=np.float64, keep_rows=False)

    @property
    def method(self) -> str:  # type: ignore[override]  # the short name, as results record it
        """The method name, ``"dijkstra"`` or ``"heat"``."""
        return self.kind

    def diameter(  # type: ignore[override]  # the saliency signature: sweeps first
        self, n_sweeps: int = 4, start: int = 0, mode: str = "sweep"
    ) -> float:
        """Geodesic diameter estimate ``D_M`` by farthest-point sweeps (computed once; see
        :meth:`GeodesicSolver.diameter <torch_awft.eval.geodesics.GeodesicSolver.diameter>`)."""
        return super().diameter(mode, n_sweeps, start)


def geodesic_diameter(
    vertices: ArrayLike | None = None,
    faces: ArrayLike | None = None,
    *,
    method: GeodesicMethod = "dijkstra",
    n_sweeps: int = 4,
    start: int = 0,
    solver: GeodesicSolver | None = None,
) -> float:
    """Geodesic diameter ``D_M = max d(x, y)`` estimated by repeated farthest-point sweeps.

    From ``start``, jump to the farthest vertex and repeat ``n_sweeps`` times; the largest
    distance seen is returned. It is a lower bound of the true diameter (of the chosen metric),
    exact for most shapes after two sweeps. On a mesh with several components the largest
    finite distance is used. ``solver`` (any :class:`~torch_awft.eval.geodesics.GeodesicSolver`)
    defaults to a :class:`MeshGeodesics` of ``method``.
    """
    if solver is None:
        if vertices is None or faces is None:
            raise ValueError("give vertices and faces, or a solver")
        solver = MeshGeodesics(vertices, faces, method)
    return GeodesicSolver.diameter(solver, "sweep", n_sweeps, start)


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
