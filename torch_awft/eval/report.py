"""Evaluate descriptors over pairs of shapes and write CSV curves and Markdown tables.

Layer 3 (numpy on plain arrays; tqdm for the optional progress bar; no torch). Inputs are
descriptor arrays of any method, so the CLI (or a notebook) only has to load shapes, compute
descriptors and ground truth, and hand them over.

Entry points
------------
:func:`evaluate_pair`
    Every metric of protocols §3.2–§3.5 for one (X, Y) pair, as a dict.
:class:`Pair`, :func:`evaluate_methods`
    Loop over pairs × methods (one tqdm bar, ``progress`` switch) into
    :class:`EvaluationResults`.
:func:`evaluate_point_map`, :func:`evaluate_maps`
    The same geodesic metrics (CQC, mean error, flip rate) for methods that output a vertex
    map instead of descriptors (functional maps, ZoomOut); CMC / ROC are NaN there and the
    Markdown tables print "–".
:class:`EvaluationResults`
    Per-pair records, mean curves per method (optionally per pair group such as FAUST's
    intra-/inter-subject subsets), and writers: ``curves.csv`` (long format ``method, pair,
    curve, x, y``), ``pairs.csv`` (per-pair headline numbers), ``summary.csv`` and
    ``summary.md`` (headline table per method). :func:`read_curves_csv` reads the curves back
    for :mod:`torch_awft.eval.plots`.

Curves (names in the CSV)
-------------------------
``cmc`` / ``cmc_sym``: x = rank 1..R, y = hit rate. ``roc`` / ``roc_sym``: x = FPR on
:data:`~torch_awft.eval.matching.ROC_FPR_GRID`, y = TPR (vertical averaging). ``cqc`` /
``cqc_sym`` (per-map) / ``cqc_sym_pointwise``: x = normalised geodesic error threshold, y =
fraction of queries. Means over pairs weight each pair equally.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._atomic import atomic_write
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

__all__ = [
    "HEADLINE",
    "METRIC_NAMES",
    "EvaluationResults",
    "Pair",
    "PairRecord",
    "evaluate_maps",
    "evaluate_methods",
    "evaluate_pair",
    "evaluate_point_map",
    "read_curves_csv",
]

#: Columns of the Markdown table: (metric key, column label, scale factor).
HEADLINE: tuple[tuple[str, str, float], ...] = (
    ("cmc@1", "CMC@1", 1.0),
    ("cmc@10", "CMC@10", 1.0),
    ("cmc_sym@1", "sym CMC@1", 1.0),
    ("roc_auc", "ROC AUC", 1.0),
    ("roc_eer", "EER", 1.0),
    ("cqc@0.05", "CQC@0.05", 1.0),
    ("cqc@0.1", "CQC@0.10", 1.0),
    ("mean_error", "100·ē", 100.0),
    ("mean_error_sym", "100·ē sym", 100.0),
    ("flip_rate", "flip rate", 1.0),
    ("map_flipped", "flipped maps", 1.0),
)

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


# --------------------------------------------------------------------------------------------
# One pair
# --------------------------------------------------------------------------------------------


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
        desc_x,
        desc_y,
        gt,
        queries=queries,
        gt_sym=gt_sym,
        normalize=normalize,
        negatives=negatives,
        n_negatives=n_negatives,
        seed=seed,
        exclude_radius=exclude_radius,
        geodesic=lookup,
        normaliser=normaliser,
        n_bins=n_bins,
        chunk_size=chunk_size,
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


# --------------------------------------------------------------------------------------------
# Many pairs, many methods
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pair:
    """One evaluation pair (query shape ``x``, target shape ``y``).

    Attributes
    ----------
    x, y : str
        Shape names used to look the descriptors up.
    gt : ndarray of shape (q,), int
        π(x) per query.
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)).
    geodesic : GeodesicSolver, GeodesicRows, (m, m) ndarray or callable, optional
        Geodesics of ``y``; share one solver between the pairs with the same target so its
        rows are computed once.
    normaliser : float
        Z_Y.
    normaliser_kind : str
        How Z_Y was obtained ("sqrt_area", "diameter", ...), for the report.
    queries : ndarray of shape (q,), int, optional
    name : str, optional
        Defaults to ``"x-y"``.
    groups : tuple of str
        Subsets this pair belongs to (e.g. ``("intra",)``), summarised separately.
    """

    x: str
    y: str
    gt: NDArray[np.int64]
    gt_sym: NDArray[np.int64] | None = None
    geodesic: Any = None
    normaliser: float = 1.0
    normaliser_kind: str = "sqrt_area"
    queries: NDArray[np.int64] | None = None
    name: str | None = None
    groups: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        """The pair's name in reports."""
        return self.name or f"{self.x}-{self.y}"


@dataclass(frozen=True)
class PairRecord:
    """The result of one (method, pair)."""

    method: str
    pair: str
    x: str
    y: str
    groups: tuple[str, ...]
    metrics: dict[str, float]
    curves: dict[str, tuple[NDArray, NDArray]]
    settings: dict[str, Any]


DescriptorSource = Mapping[str, Any] | Callable[[str], Any]


def _lookup(source: Any, key: Any, label: str, method: str, what: str, mapping: str) -> Any:
    """``source[label]`` for a mapping, ``source(key)`` for a callable.

    ``what`` ("descriptors for shape") and ``mapping`` ("shape -> (n, c) ndarray") word the
    errors."""
    if isinstance(source, Mapping):
        if label not in source:
            raise KeyError(f"method {method!r} has no {what} {label!r}")
        return source[label]
    if callable(source):
        return source(key)
    raise TypeError(f"{what.split()[0]} of method {method!r} must be a mapping {mapping} or a "
                    f"callable, got {type(source).__name__}")


def _lookup_descriptors(source: DescriptorSource, shape: str, method: str) -> Any:
    return _lookup(source, shape, shape, method, "descriptors for shape",
                   "shape -> (n, c) ndarray")


def _record(method: str, pair: Pair, res: dict[str, Any]) -> PairRecord:
    res["settings"]["normaliser_kind"] = pair.normaliser_kind
    return PairRecord(method, pair.label, pair.x, pair.y, tuple(pair.groups), res["metrics"],
                      res["curves"], res["settings"])


def evaluate_methods(
    descriptors: Mapping[str, DescriptorSource],
    pairs: Iterable[Pair],
    *,
    progress: bool = True,
    jobs: int = 1,
    **pair_kw: Any,
) -> EvaluationResults:
    """Evaluate every method on every pair.

    Parameters
    ----------
    descriptors : {method: {shape name: ndarray of shape (n, c)} or callable(shape) -> ndarray}
        Descriptors per method and shape (any library; torch tensors must be converted with
        ``.numpy()`` first). A callable is called once per (method, pair side).
    pairs : iterable of :class:`Pair`
        Ordering pairs by target shape keeps each target's geodesic rows reused.
    progress : show a tqdm bar over pairs (default True).
    jobs : worker processes (default 1: in this process). With more, the pairs are split
        into groups sharing a geodesic lookup (one target shape), each group evaluated in a
        worker with one BLAS thread, which also computes or loads that target's geodesic
        rows; the records come back in the serial order and are identical to it. Needs
        mapping (not callable) descriptor sources.
    **pair_kw : passed to :func:`evaluate_pair` (``negatives``, ``seed``, ``symmetric``, ...).

    Returns
    -------
    EvaluationResults
    """
    pairs = list(pairs)
    methods = list(descriptors)
    if not methods:
        raise ValueError("no methods to evaluate")
    if jobs > 1 and len(pairs) > 1:
        return _in_workers("methods", descriptors, pairs, jobs, progress, pair_kw)
    from tqdm import tqdm

    records: list[PairRecord] = []
    for p in tqdm(pairs, desc="evaluate", unit="pair", disable=not progress):
        for method in methods:
            src = descriptors[method]
            res = evaluate_pair(
                _lookup_descriptors(src, p.x, method),
                _lookup_descriptors(src, p.y, method),
                p.gt,
                p.gt_sym,
                p.geodesic,
                p.normaliser,
                queries=p.queries,
                **pair_kw,
            )
            records.append(_record(method, p, res))
    return EvaluationResults(records)


MapSource = Mapping[str, Any] | Callable[["Pair"], Any]


def evaluate_maps(
    maps: Mapping[str, MapSource],
    pairs: Iterable[Pair],
    *,
    progress: bool = True,
    jobs: int = 1,
    **map_kw: Any,
) -> EvaluationResults:
    """Evaluate methods that output vertex maps X -> Y (see :func:`evaluate_point_map`).

    Parameters
    ----------
    maps : {method: {pair label: ndarray of shape (n_x,)} or callable(Pair) -> ndarray (n_x,)}
        The match on Y of every vertex of X (the pair's ``queries`` select the rows).
    pairs : iterable of :class:`Pair`
    progress : show a tqdm bar over pairs.
    jobs : worker processes, as in :func:`evaluate_methods` (mapping sources only).
    **map_kw : passed to :func:`evaluate_point_map` (``symmetric``, ``flip_exclusion``, ...).

    Returns
    -------
    EvaluationResults
        CMC / ROC metrics are NaN; combine with :func:`evaluate_methods`'s records with
        ``EvaluationResults(a.records + b.records)``.
    """
    pairs = list(pairs)
    if not maps:
        raise ValueError("no methods to evaluate")
    if jobs > 1 and len(pairs) > 1:
        return _in_workers("maps", maps, pairs, jobs, progress, map_kw)
    from tqdm import tqdm

    records: list[PairRecord] = []
    for p in tqdm(pairs, desc="evaluate maps", unit="pair", disable=not progress):
        for method, src in maps.items():
            p2p = _lookup(src, p, p.label, method, "map for pair", "pair label -> (n_x,) ndarray")
            res = evaluate_point_map(p2p, p.gt, p.gt_sym, p.geodesic, p.normaliser,
                                     queries=p.queries, **map_kw)
            records.append(_record(method, p, res))
    return EvaluationResults(records)


def _in_workers(
    kind: str,
    sources: Mapping[str, Any],
    pairs: list[Pair],
    jobs: int,
    progress: bool,
    kw: dict[str, Any],
) -> EvaluationResults:
    """:func:`evaluate_methods` (``kind="methods"``) or :func:`evaluate_maps` (``"maps"``) of
    ``pairs`` in ``jobs`` processes, one task per geodesic lookup (target shape)."""
    from tqdm import tqdm

    from torch_awft._pool import process_pool

    for method, src in sources.items():
        if not isinstance(src, Mapping):
            raise ValueError(f"jobs > 1 needs a mapping of arrays for method {method!r}, "
                             f"got {type(src).__name__} (a callable cannot cross processes)")
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(pairs):
        groups.setdefault(id(p.geodesic), []).append(i)
    tasks = []
    for idx in groups.values():
        ps = [pairs[i] for i in idx]
        keys = {p.label for p in ps} if kind == "maps" else {n for p in ps for n in (p.x, p.y)}
        sub = {m: {k: src[k] for k in keys if k in src} for m, src in sources.items()}
        tasks.append((idx, sub, ps))
    out: list[list[PairRecord] | None] = [None] * len(pairs)
    with process_pool(min(jobs, len(tasks))) as pool, tqdm(
        total=len(pairs), desc="evaluate" if kind == "methods" else "evaluate maps",
        unit="pair", disable=not progress,
    ) as bar:
        futures = {pool.submit(_evaluate_group, kind, sub, ps, kw): idx for idx, sub, ps in tasks}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            idx = futures[fut]
            recs = fut.result()
            n_methods = len(recs) // len(idx)
            for k, i in enumerate(idx):
                out[i] = recs[k * n_methods : (k + 1) * n_methods]
            bar.update(len(idx))
    return EvaluationResults([r for group in out for r in group])


def _evaluate_group(
    kind: str, sources: Mapping[str, Any], pairs: list[Pair], kw: dict[str, Any]
) -> list[PairRecord]:
    """One worker task of :func:`_in_workers` (one BLAS thread)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        fn = evaluate_methods if kind == "methods" else evaluate_maps
        return fn(sources, pairs, progress=False, **kw).records


@dataclass
class EvaluationResults:
    """Per-pair records of :func:`evaluate_methods`, with aggregation and writers."""

    records: list[PairRecord] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        """Methods in order of first appearance."""
        return list(dict.fromkeys(r.method for r in self.records))

    @property
    def groups(self) -> list[str]:
        """Pair groups in order of first appearance."""
        return list(dict.fromkeys(g for r in self.records for g in r.groups))

    def select(self, method: str | None = None, group: str | None = None) -> list[PairRecord]:
        """Records of one method and/or group (None: all)."""
        return [
            r
            for r in self.records
            if (method is None or r.method == method) and (group is None or group in r.groups)
        ]

    def mean_curves(
        self, method: str, group: str | None = None
    ) -> dict[str, tuple[NDArray, NDArray]]:
        """Mean over pairs of each curve of ``method`` ({name: (x (r,), mean y (r,))})."""
        recs = self.select(method, group)
        out: dict[str, tuple[NDArray, NDArray]] = {}
        names = dict.fromkeys(n for r in recs for n in r.curves)
        for name in names:
            have = [r.curves[name] for r in recs if name in r.curves]
            x = have[0][0]
            if any(len(h[0]) != len(x) or not np.allclose(h[0], x) for h in have):
                raise ValueError(f"curve {name!r} of {method!r} has different x grids across pairs")
            out[name] = (x, np.mean([h[1] for h in have], axis=0))
        return out

    def all_mean_curves(
        self, group: str | None = None
    ) -> dict[str, dict[str, tuple[NDArray, NDArray]]]:
        """{method: mean curves} (see :meth:`mean_curves`)."""
        return {m: self.mean_curves(m, group) for m in self.methods if self.select(m, group)}

    def summary(self, group: str | None = None) -> dict[str, dict[str, float]]:
        """{method: {metric: mean over pairs (NaN-skipping), "pairs": count}}."""
        out: dict[str, dict[str, float]] = {}
        for method in self.methods:
            recs = self.select(method, group)
            if not recs:
                continue
            row: dict[str, float] = {"pairs": float(len(recs))}
            for name in METRIC_NAMES:
                vals = np.array([r.metrics.get(name, math.nan) for r in recs], dtype=np.float64)
                row[name] = float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan
            out[method] = row
        return out

    def settings(self) -> dict[str, list[Any]]:
        """Distinct non-None values of each protocol setting over all records."""
        keys = dict.fromkeys(k for r in self.records for k in r.settings)
        out: dict[str, list[Any]] = {}
        for k in keys:
            vals = []
            for r in self.records:
                v = r.settings.get(k)
                if k == "normaliser" or k == "n_queries":
                    continue
                if v is not None and v not in vals:
                    vals.append(v)
            if vals:
                out[k] = vals
        return out

    # -- writers -------------------------------------------------------------------------------

    def write_curves_csv(self, path: str | os.PathLike) -> Path:
        """Every curve of every record, long format ``method, pair, curve, x, y``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["method", "pair", "curve", "x", "y"])
            for r in self.records:
                for name, (x, y) in r.curves.items():
                    w.writerows(
                        (r.method, r.pair, name, f"{a:.10g}", f"{b:.10g}")
                        for a, b in zip(x, y, strict=True)
                    )
        return path

    def write_pairs_csv(self, path: str | os.PathLike) -> Path:
        """One row per (method, pair): shapes, groups, every metric of :data:`METRIC_NAMES`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["method", "pair", "x", "y", "groups", *METRIC_NAMES])
            for r in self.records:
                w.writerow(
                    [
                        r.method,
                        r.pair,
                        r.x,
                        r.y,
                        ";".join(r.groups),
                        *(f"{r.metrics.get(k, math.nan):.10g}" for k in METRIC_NAMES),
                    ]
                )
        return path

    def write_summary_csv(
        self, path: str | os.PathLike, groups: Sequence[str | None] | None = None
    ) -> Path:
        """Mean metrics per (group, method); group ``all`` is every pair."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        groups = [None, *self.groups] if groups is None else list(groups)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", "method", "pairs", *METRIC_NAMES])
            for g in groups:
                for method, row in self.summary(g).items():
                    w.writerow(
                        [
                            g or "all",
                            method,
                            int(row["pairs"]),
                            *(f"{row[k]:.10g}" for k in METRIC_NAMES),
                        ]
                    )
        return path

    def markdown_table(
        self,
        group: str | None = None,
        columns: Sequence[tuple[str, str, float]] = HEADLINE,
        digits: int = 3,
    ) -> str:
        """A Markdown table of headline numbers, one row per method (means over pairs)."""
        head = ["method", "pairs", *(label for _, label, _ in columns)]
        lines = [
            "| " + " | ".join(head) + " |",
            "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|",
        ]
        for method, row in self.summary(group).items():
            cells = [method, str(int(row["pairs"]))]
            for key, _, scale in columns:
                v = row.get(key, math.nan)
                cells.append("–" if not np.isfinite(v) else f"{v * scale:.{digits}f}")
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def markdown(
        self, title: str = "Matching evaluation", groups: Sequence[str | None] | None = None
    ) -> str:
        """A Markdown report: the protocol settings, then one table per group (``all`` first)."""
        groups = [None, *self.groups] if groups is None else list(groups)
        out = [f"# {title}", ""]
        for k, vals in self.settings().items():
            out.append(f"- {k}: " + ", ".join(str(v) for v in vals))
        out += [
            "- CMC: fraction of queries with the ground truth among the k nearest descriptors; "
            "sym: ground truth or its mirror image",
            "- CQC@r: fraction of nearest-neighbour matches with geodesic error ≤ r·Z_Y; "
            "100·ē: mean error ×100",
            "- flip rate: queries nearer to the mirror image than to the truth (excluding "
            "points near the symmetry plane); flipped maps: pairs whose mirrored ground truth "
            "fits better",
        ]
        if any(not np.isfinite(r.metrics.get("cmc@1", math.nan))
               and np.isfinite(r.metrics.get("mean_error", math.nan)) for r in self.records):
            out.append("- –: not defined for the method (a pipeline that outputs a vertex map, "
                       "e.g. a functional map, has no descriptor ranking for CMC / ROC)")
        out.append("")
        for g in groups:
            if not self.select(group=g):
                continue
            out += [f"## {g or 'all pairs'}", "", self.markdown_table(g), ""]
        return "\n".join(out)

    def write_markdown(self, path: str | os.PathLike, **kw: Any) -> Path:
        """Write :meth:`markdown` to ``path``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", encoding="utf-8") as fh:
            fh.write(self.markdown(**kw) + "\n")
        return path

    def write(self, out_dir: str | os.PathLike, prefix: str = "") -> dict[str, Path]:
        """Write ``curves.csv``, ``pairs.csv``, ``summary.csv``, ``summary.md`` to ``out_dir``."""
        d = Path(out_dir)
        return {
            "curves": self.write_curves_csv(d / f"{prefix}curves.csv"),
            "pairs": self.write_pairs_csv(d / f"{prefix}pairs.csv"),
            "summary_csv": self.write_summary_csv(d / f"{prefix}summary.csv"),
            "summary_md": self.write_markdown(d / f"{prefix}summary.md"),
        }


def read_curves_csv(
    path: str | os.PathLike, pairs: Iterable[str] | None = None
) -> dict[str, dict[str, tuple[NDArray, NDArray]]]:
    """Mean curves per method from a ``curves.csv`` written by
    :meth:`EvaluationResults.write_curves_csv` (optionally over a subset of pair names).

    Returns
    -------
    {method: {curve: (x (r,) float64, mean y (r,) float64)}}
    """
    keep = None if pairs is None else set(pairs)
    acc: dict[tuple[str, str], dict[str, list[tuple[float, float]]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if keep is not None and row["pair"] not in keep:
                continue
            acc.setdefault((row["method"], row["curve"]), {}).setdefault(row["pair"], []).append(
                (float(row["x"]), float(row["y"]))
            )
    out: dict[str, dict[str, tuple[NDArray, NDArray]]] = {}
    for (method, curve), per_pair in acc.items():
        arrs = [np.asarray(v, dtype=np.float64) for v in per_pair.values()]
        x = arrs[0][:, 0]
        out.setdefault(method, {})[curve] = (x, np.mean([a[:, 1] for a in arrs], axis=0))
    return out
