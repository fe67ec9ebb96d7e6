"""Every matching metric of one (X, Y) pair, from descriptors (:func:`evaluate_pair`) or from a
vertex map (:func:`evaluate_point_map`), protocols §3.2–§3.5.

Layer eval (numpy on plain arrays, no torch).  :data:`METRIC_NAMES` lists the scalars both
report, NaN where a metric is not defined (CMC / ROC for a map).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.eval.geodesics import as_geodesic
from torch_awft.eval.matching import (
    CQC_THRESHOLDS,
    DEFAULT_MAX_RANK,
    ROC_FPR_GRID,
    SYMMETRIC_MODES,
    cmc_from_ranks,
    cqc_auc,
    cqc_curve,
    match_statistics,
    pair_errors,
)

__all__ = ["METRIC_NAMES", "evaluate_pair", "evaluate_point_map"]

#: Every scalar metric :func:`evaluate_pair` reports (NaN where not computable).
METRIC_NAMES: tuple[str, ...] = (
    "n_queries",
    "cmc@1",
    "cmc@10",
    "cmc_sym@1",
    "cmc_sym@10",
    "roc_auc",
    "roc_eer",
    "roc_tpr@1e-2",
    "roc_tpr@1e-3",
    "roc_sym_auc",
    "roc_sym_eer",
    "cqc@0",
    "cqc@0.05",
    "cqc@0.1",
    "cqc@0.25",
    "cqc_auc@0.25",
    "mean_error",
    "cqc_sym@0",
    "cqc_sym@0.05",
    "cqc_sym@0.1",
    "cqc_sym@0.25",
    "cqc_sym_auc@0.25",
    "mean_error_sym",
    "mean_error_sym_pointwise",
    "flip_rate",
    "map_flipped",
)

_CQC_AT = (0.0, 0.05, 0.1, 0.25)


def _fmt_r(r: float) -> str:
    return f"{r:g}"


def evaluate_pair(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    gt: ArrayLike,
    gt_sym: ArrayLike | None = None,
    geodesic_y: Any = None,
    normaliser: float = 1.0,
    *,
    queries: ArrayLike | None = None,
    max_rank: int = DEFAULT_MAX_RANK,
    thresholds: ArrayLike | None = None,
    negatives: str | None = "sampled",
    n_negatives: int = 100,
    seed: int | np.random.Generator = 0,
    exclude_radius: float | None = None,
    normalize: str = "column_l2",
    symmetric: str = "per_map",
    flip_exclusion: float = 0.1,
    roc_grid: ArrayLike = ROC_FPR_GRID,
    n_bins: int = 1 << 16,
    chunk_size: int | None = None,
    keep_matches: bool = False,
) -> dict[str, Any]:
    """All matching metrics of one pair (protocols §3.2–§3.5) from one pass over the distances.

    Parameters
    ----------
    desc_x : ndarray of shape (n, c), float
        Descriptors of the query shape X.
    desc_y : ndarray of shape (m, c), float
        Descriptors of the target shape Y.
    gt : ndarray of shape (q,), int
        π(x) per query (q = n when ``queries`` is None).
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)); enables the symmetric CMC / ROC / CQC and the flip rate.
    geodesic_y : GeodesicSolver, GeodesicRows, (m, m) ndarray or callable, optional
        Geodesics of Y; without it the CQC metrics are NaN.
    normaliser : float
        Z_Y (default protocol: √A_Y, :func:`~torch_awft.eval.geodesics.normaliser`).
    queries : ndarray of shape (q,), int, optional
    max_rank : CMC length (100).
    thresholds : CQC thresholds (:data:`~torch_awft.eval.matching.CQC_THRESHOLDS`).
    negatives, n_negatives, seed, exclude_radius, n_bins :
        ROC negatives, see :func:`~torch_awft.eval.matching.match_statistics`
        (``negatives=None`` skips the ROC).
    normalize : descriptor normalisation ("column_l2", "zscore", "none").
    symmetric : {"per_map", "pointwise"}
        Which symmetric CQC feeds ``cqc_sym`` / ``mean_error_sym`` (both curves are stored).
    flip_exclusion : float
        Flip-rate exclusion, in units of Z_Y (0.1).
    roc_grid : FPR grid on which the ROC curve is stored.
    chunk_size : queries per distance block.
    keep_matches : also return the nearest-neighbour map.

    Returns
    -------
    dict
        ``"metrics"``: {name: float} for every name in :data:`METRIC_NAMES`;
        ``"curves"``: {name: (x (r,) float64, y (r,) float64)};
        ``"settings"``: the protocol choices used (geodesic method, normaliser, negatives, ...);
        ``"matches"``: (q,) int64 when ``keep_matches``.
    """
    if symmetric not in SYMMETRIC_MODES:
        raise ValueError(f"symmetric must be one of {SYMMETRIC_MODES}, got {symmetric!r}")
    thr = CQC_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    grid = np.asarray(roc_grid, np.float64)
    lookup = as_geodesic(geodesic_y) if geodesic_y is not None else None
    st = match_statistics(
        desc_x, desc_y, gt, queries=queries, gt_sym=gt_sym, normalize=normalize,
        negatives=negatives, n_negatives=n_negatives, seed=seed, exclude_radius=exclude_radius,
        geodesic=lookup, normaliser=normaliser, n_bins=n_bins, chunk_size=chunk_size,
    )
    has_sym = st.gt_sym is not None
    m: dict[str, float] = dict.fromkeys(METRIC_NAMES, math.nan)
    curves: dict[str, tuple[NDArray, NDArray]] = {}
    m["n_queries"] = float(len(st.queries))

    ranks_x = np.arange(1, max_rank + 1, dtype=np.float64)
    c = cmc_from_ranks(st.ranks, max_rank)
    curves["cmc"] = (ranks_x, c)
    m["cmc@1"] = float(c[0])
    m["cmc@10"] = float(c[min(9, max_rank - 1)]) if max_rank >= 10 else math.nan
    if has_sym:
        cs = cmc_from_ranks(st.ranks_sym, max_rank)
        curves["cmc_sym"] = (ranks_x, cs)
        m["cmc_sym@1"] = float(cs[0])
        m["cmc_sym@10"] = float(cs[9]) if max_rank >= 10 else math.nan

    if negatives is not None:
        r = st.roc()
        curves["roc"] = (grid, r.on_grid(grid))
        m["roc_auc"], m["roc_eer"] = r.auc, r.eer
        m["roc_tpr@1e-2"], m["roc_tpr@1e-3"] = float(r.tpr_at(1e-2)), float(r.tpr_at(1e-3))
        if has_sym:
            rs = st.roc(symmetric=True)
            curves["roc_sym"] = (grid, rs.on_grid(grid))
            m["roc_sym_auc"], m["roc_sym_eer"] = rs.auc, rs.eer

    if lookup is not None:
        _geodesic_metrics(st.matches, st.gt, st.gt_sym, lookup, normaliser, thr, symmetric,
                          flip_exclusion, m, curves)

    settings = {
        "normalize": normalize,
        "queries": "all" if queries is None else "subset",
        "n_queries": int(len(st.queries)),
        "negatives": negatives,
        "n_negatives": n_negatives if negatives == "sampled" else None,
        "seed": seed if isinstance(seed, int) else "generator",
        "exclude_radius": exclude_radius,
        "symmetric": symmetric if has_sym else None,
        "flip_exclusion": flip_exclusion if has_sym else None,
        "geodesic": getattr(lookup, "method", None) if lookup is not None else None,
        "normaliser": float(normaliser),
    }
    out: dict[str, Any] = {"metrics": m, "curves": curves, "settings": settings}
    if keep_matches:
        out["matches"] = st.matches
    return out


def _geodesic_metrics(
    matches: NDArray[np.int64],
    gt: NDArray[np.int64],
    gt_sym: NDArray[np.int64] | None,
    lookup: Any,
    normaliser: float,
    thr: NDArray[np.float64],
    symmetric: str,
    flip_exclusion: float,
    m: dict[str, float],
    curves: dict[str, tuple[NDArray, NDArray]],
) -> None:
    """Fill ``m`` and ``curves`` with the CQC / mean-error / flip metrics of one map."""
    err = pair_errors(matches, gt, lookup, normaliser, gt_sym)
    variants = [("", err.exact)]
    if gt_sym is not None:
        variants.append(("_sym", err.symmetric(symmetric)))
        curves["cqc_sym_pointwise"] = (thr, cqc_curve(err.symmetric("pointwise"), thr))
        m["mean_error_sym_pointwise"] = float(np.mean(err.symmetric("pointwise")))
        m["flip_rate"] = err.flip_rate(flip_exclusion)
        m["map_flipped"] = float(err.map_flipped)
    for suffix, e in variants:
        curve = cqc_curve(e, thr)
        curves[f"cqc{suffix}"] = (thr, curve)
        for rr in _CQC_AT:
            m[f"cqc{suffix}@{_fmt_r(rr)}"] = float(np.mean(e <= rr))
        m[f"mean_error{suffix}"] = float(np.mean(e))
        if thr[0] <= 0 and thr[-1] >= 0.25 - 1e-12:
            m[f"cqc{suffix}_auc@0.25"] = cqc_auc(thr, curve, 0.25)


def evaluate_point_map(
    matches: ArrayLike,
    gt: ArrayLike,
    gt_sym: ArrayLike | None = None,
    geodesic_y: Any = None,
    normaliser: float = 1.0,
    *,
    queries: ArrayLike | None = None,
    thresholds: ArrayLike | None = None,
    symmetric: str = "per_map",
    flip_exclusion: float = 0.1,
) -> dict[str, Any]:
    """The geodesic metrics (CQC, mean error, flip rate) of a given vertex map X -> Y.

    For pipelines that output a map rather than descriptors (functional maps, ZoomOut, a
    learned functional map): CMC and ROC need a ranking of all target vertices and are NaN.

    Parameters
    ----------
    matches : ndarray of shape (n,) int (the match of every vertex of X) or, with ``queries``
        None, of shape (q,) (the match of each query)
    gt : ndarray of shape (q,), int
        π(x) per query.
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)); enables the symmetric CQC, the flip rate and the flipped-map flag.
    geodesic_y : GeodesicSolver, GeodesicRows, (m, m) ndarray or callable
        Geodesics of Y (required).
    normaliser : float
        Z_Y.
    queries : ndarray of shape (q,), int, optional
        Query vertices of X; ``matches`` is then indexed by them.
    thresholds, symmetric, flip_exclusion : as in :func:`evaluate_pair`.

    Returns
    -------
    dict with ``"metrics"`` (every name of :data:`METRIC_NAMES`, NaN where not computable),
    ``"curves"`` (``cqc``, ``cqc_sym``, ``cqc_sym_pointwise``) and ``"settings"``.
    """
    if symmetric not in SYMMETRIC_MODES:
        raise ValueError(f"symmetric must be one of {SYMMETRIC_MODES}, got {symmetric!r}")
    if geodesic_y is None:
        raise ValueError("evaluate_point_map needs the geodesics of Y (geodesic_y)")
    thr = CQC_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    mt = np.asarray(matches, dtype=np.int64)
    if queries is not None:
        q = np.asarray(queries, dtype=np.int64)
        if mt.ndim != 1 or (len(q) and (q.min() < 0 or q.max() >= len(mt))):
            raise ValueError(f"queries index outside the map of {mt.shape[0]} vertices")
        mt = mt[q]
    g = np.asarray(gt, dtype=np.int64)
    if mt.shape != g.shape:
        raise ValueError(f"the map gives {mt.shape} matches for {g.shape} ground-truth rows")
    gs = None if gt_sym is None else np.asarray(gt_sym, dtype=np.int64)
    lookup = as_geodesic(geodesic_y)
    m: dict[str, float] = dict.fromkeys(METRIC_NAMES, math.nan)
    m["n_queries"] = float(len(g))
    curves: dict[str, tuple[NDArray, NDArray]] = {}
    _geodesic_metrics(mt, g, gs, lookup, normaliser, thr, symmetric, flip_exclusion, m, curves)
    settings = {
        "queries": "all" if queries is None else "subset",
        "n_queries": int(len(g)),
        "symmetric": symmetric if gs is not None else None,
        "flip_exclusion": flip_exclusion if gs is not None else None,
        "geodesic": getattr(lookup, "method", None),
        "normaliser": float(normaliser),
    }
    return {"metrics": m, "curves": curves, "settings": settings}
