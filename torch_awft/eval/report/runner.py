"""Every method on every pair: :class:`Pair`, :func:`evaluate_methods` (descriptors) and
:func:`evaluate_maps` (vertex maps), serially or in worker processes, into
:class:`~torch_awft.eval.report.results.EvaluationResults`.

Layer eval (numpy; tqdm for the optional progress bar, threadpoolctl in the workers).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.eval.report.pair import evaluate_pair, evaluate_point_map
from torch_awft.eval.report.results import EvaluationResults, PairRecord

__all__ = ["Pair", "evaluate_maps", "evaluate_methods"]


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
    return _evaluate("methods", descriptors, pairs, progress, jobs, pair_kw)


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
    pairs, progress : as in :func:`evaluate_methods`.
    jobs : worker processes, as in :func:`evaluate_methods` (mapping sources only).
    **map_kw : passed to :func:`evaluate_point_map` (``symmetric``, ``flip_exclusion``, ...).

    Returns
    -------
    EvaluationResults
        CMC / ROC metrics are NaN; combine with :func:`evaluate_methods`'s records with
        ``EvaluationResults(a.records + b.records)``.
    """
    return _evaluate("maps", maps, pairs, progress, jobs, map_kw)


#: Progress-bar label of each kind of evaluation.
_BAR = {"methods": "evaluate", "maps": "evaluate maps"}


def _evaluate_one(kind: str, method: str, src: Any, p: Pair, kw: dict[str, Any]) -> PairRecord:
    """The record of one method on one pair: :func:`evaluate_pair` of its descriptors
    (``kind="methods"``) or :func:`evaluate_point_map` of its map (``"maps"``)."""
    if kind == "methods":
        res = evaluate_pair(
            _lookup_descriptors(src, p.x, method),
            _lookup_descriptors(src, p.y, method),
            p.gt, p.gt_sym, p.geodesic, p.normaliser, queries=p.queries, **kw,
        )
    else:
        p2p = _lookup(src, p, p.label, method, "map for pair", "pair label -> (n_x,) ndarray")
        res = evaluate_point_map(p2p, p.gt, p.gt_sym, p.geodesic, p.normaliser,
                                 queries=p.queries, **kw)
    return _record(method, p, res)


def _evaluate(
    kind: str,
    sources: Mapping[str, Any],
    pairs: Iterable[Pair],
    progress: bool,
    jobs: int,
    kw: dict[str, Any],
) -> EvaluationResults:
    """:func:`evaluate_methods` (``kind="methods"``) or :func:`evaluate_maps` (``"maps"``):
    every method of ``sources`` on every pair, in this process or in ``jobs`` workers."""
    pairs = list(pairs)
    if not sources:
        raise ValueError("no methods to evaluate")
    if jobs > 1 and len(pairs) > 1:
        return _in_workers(kind, sources, pairs, jobs, progress, kw)
    from tqdm import tqdm

    records = [
        _evaluate_one(kind, method, src, p, kw)
        for p in tqdm(pairs, desc=_BAR[kind], unit="pair", disable=not progress)
        for method, src in sources.items()
    ]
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
        total=len(pairs), desc=_BAR[kind], unit="pair", disable=not progress,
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
        return _evaluate(kind, sources, pairs, False, 1, kw).records
