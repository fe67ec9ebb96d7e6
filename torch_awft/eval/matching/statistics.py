"""One blocked pass over the descriptor distances: nearest neighbours, ranks and the ROC
distances or histograms of a pair (:func:`match_statistics`, :class:`MatchStatistics`).

Layer eval (numpy).  Each block of queries is screened in float32 (:class:`_Screen`) and the
uncertain comparisons decided in float64, so matches, ranks and ROC are those of the float64
distances; descriptors too close for float32 (e.g. HKS) and ``negatives="all"`` use float64
blocks of :func:`~torch_awft.spectral.neighbours.squared_distances` throughout.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Options, validate
from torch_awft.eval.geodesics import GeodesicLookup, as_geodesic
from torch_awft.eval.matching.curves import (
    RocCurve,
    roc_from_distances,
    roc_from_histograms,
    roc_from_positive_counts,
)
from torch_awft.eval.matching.inputs import _block_rows, _pair, _queries
from torch_awft.eval.matching.neighbours import _ranks_in_block, _Screen
from torch_awft.spectral.neighbours import squared_distances

__all__ = ["ROC_NEGATIVES", "MatchStatistics", "match_statistics"]

#: Negative sets for the ROC (§3.3): seeded uniform sample (default) or all pairs.
ROC_NEGATIVES = ("sampled", "all")

log = logging.getLogger(__name__)

#: The last seeded draw of sampled negatives: {"last": (key, (neg, neg_sym))}.
_NEGATIVES_MEMO: dict[str, Any] = {}

_SCREEN_ELEMENTS = 1 << 20  # float32 elements per screened block (4 MB)
#: Entries per query the float32 screen may recompute in its first block before the pair
#: falls back to float64 blocks (where the screen costs more than it saves).
_SCREEN_MAX_OPEN = 4


class _OnDemand:
    """A dataclass field that may be given as a zero-argument callable: computed on first
    read, then kept (the float64 negative distances, which the screened ROC does not need)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = "_" + name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return None  # the field's default
        value = obj.__dict__[self.slot]
        if callable(value):
            value = value()
            obj.__dict__[self.slot] = value
        return value

    def __set__(self, obj: Any, value: Any) -> None:
        obj.__dict__[self.slot] = value


@dataclass(frozen=True)
class MatchStatistics:
    """What one blocked pass over the descriptor distances yields (see :func:`match_statistics`).

    Attributes
    ----------
    queries, gt : ndarray of shape (q,), int64
    gt_sym : ndarray of shape (q,), int64, or None
    matches : ndarray of shape (q,), int64
        Nearest neighbour T(x) of each query (ties by index).
    ranks : ndarray of shape (q,), int64
        1-based rank of π(x) among all M targets.
    ranks_mirror : ndarray of shape (q,), int64, or None
        Rank of s_Y(π(x)).
    d_pos, d_pos_mirror : ndarray of shape (q,), float64 (or None)
        Descriptor distances of (x, π(x)) and (x, s_Y(π(x))).
    d_neg, d_neg_sym : ndarray of shape (q, k), float64, or None
        Sampled negative distances (exact / symmetric negative set); on the float32-screened
        path computed on first access (the ROC is decided without them).
    neg_targets, neg_targets_sym : ndarray of shape (q, k), int64, or None
        The sampled negative target vertices behind ``d_neg`` / ``d_neg_sym`` (read-only:
        the same seeded draw is shared by later calls with the same ground truth).
    hist_edges : ndarray of shape (b + 1,) or None
        Histogram bin edges for ``negatives="all"``; ``hist_neg``, ``hist_pos``,
        ``hist_neg_sym``, ``hist_pos_sym`` are ``(b,) int64`` counts.
    negatives : str or None
        How negatives were formed (``"sampled"``, ``"all"``), with ``n_negatives``.
    exclude_radius : float or None
        Near-miss exclusion radius (in units of the normaliser) if used.
    """

    queries: NDArray[np.int64]
    gt: NDArray[np.int64]
    gt_sym: NDArray[np.int64] | None
    matches: NDArray[np.int64]
    ranks: NDArray[np.int64]
    ranks_mirror: NDArray[np.int64] | None
    d_pos: NDArray[np.float64]
    d_pos_mirror: NDArray[np.float64] | None
    d_neg: NDArray[np.float64] | None = _OnDemand()
    d_neg_sym: NDArray[np.float64] | None = _OnDemand()
    neg_targets: NDArray[np.int64] | None = None
    neg_targets_sym: NDArray[np.int64] | None = None
    hist_edges: NDArray[np.float64] | None = None
    hist_neg: NDArray[np.int64] | None = None
    hist_pos: NDArray[np.int64] | None = None
    hist_neg_sym: NDArray[np.int64] | None = None
    hist_pos_sym: NDArray[np.int64] | None = None
    negatives: str | None = None
    n_negatives: int | None = None
    exclude_radius: float | None = None
    n_targets: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def ranks_sym(self) -> NDArray[np.int64]:
        """Symmetry-aware rank min(r(π(x)), r(s_Y(π(x)))) (requires ``gt_sym``)."""
        if self.ranks_mirror is None:
            raise ValueError("symmetric ranks need gt_sym")
        return np.minimum(self.ranks, self.ranks_mirror)

    def roc(self, symmetric: bool = False) -> RocCurve:
        """The ROC curve from the stored distances or histograms; where the float32 screen
        decided the sampled negatives, the corners of that curve
        (:func:`~torch_awft.eval.matching.roc_from_positive_counts`)."""
        if symmetric and self.gt_sym is None:
            raise ValueError("the symmetric ROC needs gt_sym")
        screened = self.extra.get("roc")
        if self.negatives == "sampled" and screened is not None:
            r = screened[symmetric]
        elif self.negatives == "sampled":
            if symmetric:
                distinct = self.gt_sym != self.gt
                pos = np.concatenate([self.d_pos, self.d_pos_mirror[distinct]])
                neg = self.d_neg_sym
            else:
                pos, neg = self.d_pos, self.d_neg
            r = roc_from_distances(pos, neg.ravel())
        elif self.negatives == "all":
            if symmetric:
                r = roc_from_histograms(self.hist_edges, self.hist_pos_sym, self.hist_neg_sym)
            else:
                r = roc_from_histograms(self.hist_edges, self.hist_pos, self.hist_neg)
        else:
            raise ValueError("no negatives were collected (negatives=None)")
        return RocCurve(
            r.fpr,
            r.tpr,
            r.thresholds,
            r.n_pos,
            r.n_neg,
            negatives=self.negatives,
            symmetric=symmetric,
            exclude_radius=self.exclude_radius,
        )


def _sample_negatives(
    rng: np.random.Generator,
    m: int,
    gt: NDArray[np.int64],
    gs: NDArray[np.int64] | None,
    k: int,
) -> NDArray[np.int64]:
    """``(q, k)`` targets drawn uniformly (with replacement) from all y ∉ {π(x)} (∪ {s(π(x))})."""
    e1 = gt if gs is None else np.minimum(gt, gs)
    e2 = gt if gs is None else np.maximum(gt, gs)
    distinct = e1 != e2
    avail = m - 1 - distinct
    if (avail < 1).any():
        raise ValueError(f"the target shape has too few vertices ({m}) to draw negatives")
    r = np.floor(rng.random((len(gt), k)) * avail[:, None]).astype(np.int64)
    y = r + (r >= e1[:, None])
    y += distinct[:, None] & (y >= e2[:, None])
    return y


def _resample_near_misses(
    rng: np.random.Generator,
    m: int,
    gt: NDArray[np.int64],
    gs: NDArray[np.int64] | None,
    neg: NDArray[np.int64],
    near: Any,
    max_rounds: int = 100,
) -> NDArray[np.int64]:
    bad = near(np.broadcast_to(gt[:, None], neg.shape), neg)
    for _ in range(max_rounds):
        if not bad.any():
            return neg
        rows = np.flatnonzero(bad.any(axis=1))
        fresh = _sample_negatives(rng, m, gt[rows], None if gs is None else gs[rows], neg.shape[1])
        sub = neg[rows]
        sub[bad[rows]] = fresh[bad[rows]]
        neg[rows] = sub
        bad[rows] = near(np.broadcast_to(gt[rows, None], sub.shape), sub)
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(
            f"could not draw negatives outside the near-miss radius for query {i} "
            f"(target {gt[i]}) in {max_rounds} rounds"
        )
    return neg


def match_statistics(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    gt: ArrayLike,
    *,
    queries: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    normalize: str = "column_l2",
    negatives: str | None = "sampled",
    n_negatives: int = 100,
    seed: int | np.random.Generator = 0,
    exclude_radius: float | None = None,
    geodesic: Any = None,
    normaliser: float = 1.0,
    n_bins: int = 1 << 16,
    chunk_size: int | None = None,
) -> MatchStatistics:
    """One blocked pass over ‖f(x) − g(y)‖: nearest neighbours, ranks, ROC distances.

    Parameters
    ----------
    desc_x : ndarray of shape (n, c), float
        Descriptors of the query shape X.
    desc_y : ndarray of shape (m, c), float
        Descriptors of the target shape Y.
    gt : ndarray of shape (q,), int
        π(x) per query (q = n when ``queries`` is None).
    queries : ndarray of shape (q,), int, optional
        Query vertices of X (repeats allowed, e.g. FAUST_r samples hitting one vertex).
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)) per query; enables the symmetry-aware ranks and ROC.
    normalize : {"column_l2", "zscore", "none"}, see :func:`normalize_descriptors`.
    negatives : {"sampled", "all", None}
        ROC negatives (protocols §3.3). ``"sampled"`` (default): ``n_negatives`` (100) targets
        per query drawn uniformly with replacement, with ``seed``, from all non-corresponding
        vertices (for the symmetric set also ≠ s_Y(π(x))). ``"all"``: every non-corresponding
        pair, streamed into an ``n_bins`` histogram on [0, max‖f‖ + max‖g‖]. None: no ROC.
    exclude_radius : float, optional
        Alternative of §3.3: drop near-misses y with d_Y(π(x), y) < ``exclude_radius`` ·
        ``normaliser`` from the negatives (e.g. 0.01 with normaliser √A_Y). Needs ``geodesic``.
    geodesic : GeodesicLookup, (m, m) ndarray or callable, optional
        Geodesics of Y, only for ``exclude_radius``.
    normaliser : float
        Z_Y for ``exclude_radius``.
    n_bins : histogram bins for ``negatives="all"``.
    chunk_size : queries per distance block (default about 16 MB of float64).

    Returns
    -------
    MatchStatistics
    """
    x, y = _pair(desc_x, desc_y, normalize)
    n, m = len(x), len(y)
    q, g, s = _queries(n, m, gt, queries, gt_sym)
    if negatives is not None:
        validate({"negatives": negatives}, {"negatives": [Options(ROC_NEGATIVES)]},
                 "match_statistics")
    rng = np.random.default_rng(seed)

    near = None
    if exclude_radius is not None:
        if geodesic is None:
            raise ValueError("exclude_radius needs the geodesics of Y (geodesic=...)")
        lookup: GeodesicLookup = as_geodesic(geodesic)
        lookup.prefetch(g)
        radius = float(exclude_radius) * float(normaliser)

        def near(a: NDArray, b: NDArray) -> NDArray[np.bool_]:
            return (lookup.pairwise(np.ascontiguousarray(a), b) < radius) & (b != a)

    neg_idx = neg_idx_sym = None
    if negatives == "sampled":
        if n_negatives < 1:
            raise ValueError(f"n_negatives must be >= 1, got {n_negatives}")
        key = None
        if near is None and isinstance(seed, (int, np.integer)):
            # the draws depend only on these: every method of a pair (and, with FAUST's
            # identity ground truth, every pair of a target) draws the same negatives
            h = hashlib.blake2b(g.tobytes(), digest_size=16)
            if s is not None:
                h.update(s.tobytes())
            key = (int(seed), m, n_negatives, s is not None, h.hexdigest())
        last = _NEGATIVES_MEMO.get("last")  # one (key, value) tuple: read atomically
        if key is not None and last is not None and last[0] == key:
            neg_idx, neg_idx_sym = last[1]
        else:
            neg_idx = _sample_negatives(rng, m, g, None, n_negatives)
            if near is not None:
                neg_idx = _resample_near_misses(rng, m, g, None, neg_idx, near)
            if s is not None:
                neg_idx_sym = _sample_negatives(rng, m, g, s, n_negatives)
                if near is not None:
                    neg_idx_sym = _resample_near_misses(rng, m, g, s, neg_idx_sym, near)
            if key is not None:
                for a in (neg_idx, neg_idx_sym):
                    if a is not None:
                        a.flags.writeable = False  # shared by later calls
                _NEGATIVES_MEMO["last"] = (key, (neg_idx, neg_idx_sym))

    ysq = np.einsum("ij,ij->i", y, y)
    cols = np.arange(m, dtype=np.int64)
    nq = len(q)
    matches = np.empty(nq, dtype=np.int64)
    ranks = np.empty(nq, dtype=np.int64)
    d_pos = np.empty(nq, dtype=np.float64)
    ranks_m = np.empty(nq, dtype=np.int64) if s is not None else None
    d_pos_m = np.empty(nq, dtype=np.float64) if s is not None else None
    # squared positive distances, and the bins of the screen's bounds on the negative ones
    sq_pos = np.empty(nq, dtype=np.float64)
    sq_pos_m = np.empty(nq, dtype=np.float64) if s is not None else None
    bounds = {k: (np.empty(a.shape, np.int32), np.empty(a.shape, np.int32))
              for k, a in (("neg", neg_idx), ("neg_sym", neg_idx_sym)) if a is not None}
    d_neg = np.empty(neg_idx.shape) if neg_idx is not None else None
    d_neg_s = np.empty(neg_idx_sym.shape) if neg_idx_sym is not None else None
    hist: dict[str, NDArray[np.int64]] = {}
    edges = None
    if negatives == "all":
        upper = (np.sqrt(np.einsum("ij,ij->i", x, x).max()) + np.sqrt(ysq.max())) * (1 + 1e-9)
        upper = upper if upper > 0 else 1.0
        edges = np.linspace(0.0, upper, n_bins + 1)
        width = upper / n_bins
        for name in ("neg", "pos", "neg_sym", "pos_sym"):
            hist[name] = np.zeros(n_bins, dtype=np.int64)

    # every statistic but the all-pairs histogram needs only comparisons within a row and a
    # few distances: screen them in float32 and decide the rest in float64 (_Screen), unless
    # the descriptors are too close for float32 (e.g. HKS, whose nearest neighbours lie at
    # 1e-5 of the norms), which the first block shows by how many entries it had to open
    screen = None
    if negatives != "all":
        xsq = np.einsum("ij,ij->i", x, x)
        screen = _Screen(x, y, xsq, ysq)
        grid = _Grid((np.sqrt(xsq.max()) + np.sqrt(ysq.max())) ** 2)
        b = _block_rows(m, chunk_size, _SCREEN_ELEMENTS)
    lo = 0
    while lo < nq:
        if screen is not None:
            sl = slice(lo, min(lo + b, nq))
            qb = q[sl]
            e = screen.block(qb)
            mb = screen.argmin(e, qb)
            rb, dt = screen.ranks(e, qb, g[sl])
            if s is not None:
                rbs, dts = screen.ranks(e, qb, s[sl])
            if lo == 0 and screen.opened > _SCREEN_MAX_OPEN * len(qb):
                log.debug("float32 screen opened %d of %d entries: float64 distances",
                          screen.opened, e.size)
                screen = None
                continue
            matches[sl], ranks[sl], d_pos[sl], sq_pos[sl] = mb, rb, np.sqrt(dt), dt
            if s is not None:
                ranks_m[sl], d_pos_m[sl], sq_pos_m[sl] = rbs, np.sqrt(dts), dts
            for name, idx in (("neg", neg_idx), ("neg_sym", neg_idx_sym)):
                if idx is not None:
                    value, width = screen.estimates(e, qb, idx[sl])
                    width += 2.0**-48 * np.abs(value)
                    bounds[name][0][sl] = grid.bin(value - width)
                    bounds[name][1][sl] = grid.bin(value + width)
            lo = sl.stop
            continue
        sl = slice(lo, min(lo + _block_rows(m, chunk_size), nq))
        lo = sl.stop
        d = squared_distances(x[q[sl]], y, ysq)
        rows = np.arange(len(d))
        gb = g[sl]
        matches[sl] = np.argmin(d, axis=1)
        ranks[sl] = _ranks_in_block(d, gb, cols)
        d_pos[sl] = np.sqrt(d[rows, gb])
        if s is not None:
            sb = s[sl]
            ranks_m[sl] = _ranks_in_block(d, sb, cols)
            d_pos_m[sl] = np.sqrt(d[rows, sb])
        if d_neg is not None:
            d_neg[sl] = np.sqrt(d[rows[:, None], neg_idx[sl]])
        if d_neg_s is not None:
            d_neg_s[sl] = np.sqrt(d[rows[:, None], neg_idx_sym[sl]])
        if negatives == "all":
            bins = np.minimum((np.sqrt(d) / width).astype(np.int64), n_bins - 1)
            is_neg = np.ones(d.shape, dtype=bool)
            is_neg[rows, gb] = False
            if near is not None:
                is_neg &= ~near(
                    np.broadcast_to(gb[:, None], d.shape), np.broadcast_to(cols, d.shape)
                )
            pos_bins = bins[rows, gb]
            hist["neg"] += np.bincount(bins[is_neg], minlength=n_bins)
            hist["pos"] += np.bincount(pos_bins, minlength=n_bins)
            if s is not None:
                distinct = sb != gb
                is_neg[rows, sb] = False
                hist["neg_sym"] += np.bincount(bins[is_neg], minlength=n_bins)
                hist["pos_sym"] += np.bincount(pos_bins, minlength=n_bins) + np.bincount(
                    bins[rows[distinct], sb[distinct]], minlength=n_bins
                )

    extra: dict[str, Any] = {}
    if screen is not None and negatives == "sampled":
        extra["roc"] = {False: _screened_roc(sq_pos, bounds["neg"], neg_idx, q, screen, grid)}
        d_neg = partial(_negative_distances, screen, q, neg_idx)
        if s is not None:
            distinct = s != g
            extra["roc"][True] = _screened_roc(
                np.concatenate([sq_pos, sq_pos_m[distinct]]), bounds["neg_sym"], neg_idx_sym,
                q, screen, grid)
            d_neg_s = partial(_negative_distances, screen, q, neg_idx_sym)

    return MatchStatistics(
        queries=q,
        gt=g,
        gt_sym=s,
        matches=matches,
        ranks=ranks,
        ranks_mirror=ranks_m,
        d_pos=d_pos,
        d_pos_mirror=d_pos_m,
        d_neg=d_neg,
        d_neg_sym=d_neg_s,
        neg_targets=neg_idx,
        neg_targets_sym=neg_idx_sym,
        hist_edges=edges,
        hist_neg=hist.get("neg"),
        hist_pos=hist.get("pos"),
        hist_neg_sym=hist.get("neg_sym") if s is not None else None,
        hist_pos_sym=hist.get("pos_sym") if s is not None else None,
        negatives=negatives,
        n_negatives=n_negatives if negatives == "sampled" else None,
        exclude_radius=exclude_radius,
        n_targets=m,
        extra=extra,
    )


def _negative_distances(screen: _Screen, q: NDArray[np.int64],
                        idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """float64 distances of each query ``q[r]`` to its sampled negatives ``idx[r]``, ``(q, k)``
    (the bits of the float64 block path, see
    :func:`~torch_awft.spectral.neighbours.paired_squared_distances`)."""
    return np.sqrt(screen.exact_rows(q, idx))


class _Grid:
    """Uniform bins of squared distances on [0, ``upper``]: a monotone bin index (float32
    rounding, scaling and truncation are all monotone, which is all the screened ROC needs),
    below 0 and above ``upper`` clipped into bins of their own."""

    BINS = 1 << 20

    def __init__(self, upper: float) -> None:
        self.scale = np.float32(self.BINS / upper if upper > 1e-30 else 1.0)

    def bin(self, d2: NDArray[np.float64]) -> NDArray[np.int32]:
        """Bin index in [0, BINS + 2] of each squared distance."""
        t = d2.astype(np.float32) * self.scale
        return np.clip(t, -1, self.BINS + 1, out=t).astype(np.int32) + 1


def _screened_roc(
    sq_pos: NDArray[np.float64],
    bounds: tuple[NDArray[np.int32], NDArray[np.int32]],
    idx: NDArray[np.int64],
    q: NDArray[np.int64],
    screen: _Screen,
    grid: _Grid,
) -> RocCurve:
    """The ROC of the float64 distances (corners, :func:`roc_from_positive_counts`) from the
    exact squared positive distances ``(p,)`` and the bins ``(q, k)`` of the lower and upper
    bounds of the negative ones that the screen gives.

    The bounds are the estimate ± its error half-width, widened by 2⁻⁴⁸ of the estimate. A
    negative whose bins from lower to upper bound hold no positive is placed among the
    positives by them: its float64 distance lies between the bounds, so on the same side of
    each positive, and more than 2⁻⁴⁸ relative from it, more than the rounding of a square
    root can close, so no tie is lost. The others (a few percent) are computed in float64 and
    placed by value.
    """
    psq = np.sort(sq_pos)
    pos = np.sqrt(psq)  # non-decreasing, the values roc_from_distances sorts
    lower, upper = bounds[0].ravel(), bounds[1].ravel()
    # counts[b] = #{positives in bins < b}: those lie below any distance of bin b
    counts = np.zeros(grid.BINS + 4, dtype=np.int32)
    np.cumsum(np.bincount(grid.bin(psq), minlength=grid.BINS + 3), out=counts[1:])
    below = counts[lower].astype(np.int64)
    unsure = np.flatnonzero(counts[upper + 1] != below)
    upto = below.copy()
    k = idx.shape[1]
    if unsure.size:
        v = np.sqrt(screen.exact(q[unsure // k], idx.ravel()[unsure]))
        below[unsure] = np.searchsorted(pos, v, side="left")
        upto[unsure] = np.searchsorted(pos, v, side="right")
    log.debug("screened ROC: %d of %d negatives decided in float64", unsure.size, lower.size)
    return roc_from_positive_counts(pos, below, upto)
