"""Curves from ranks and distances: the CMC of 1-based ranks (protocols §3.2) and ROC curves
with their AUC, equal error rate and TPR at a given FPR (§3.3).

Layer eval (numpy); no descriptors here: :mod:`~torch_awft.eval.matching.statistics` turns
descriptors into the ranks and distances these curves read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_MAX_RANK",
    "ROC_FPR_GRID",
    "RocCurve",
    "cmc_from_ranks",
    "equal_error_rate",
    "roc_auc",
    "roc_from_distances",
    "roc_from_histograms",
    "roc_from_positive_counts",
    "tpr_at_fpr",
]

#: CMC ranks reported (1..100, protocols §3.2).
DEFAULT_MAX_RANK = 100
#: FPR grid on which ROC curves are averaged, stored and plotted: 0 and 10^-5..1 log-spaced.
ROC_FPR_GRID: NDArray[np.float64] = np.concatenate([[0.0], np.logspace(-5, 0, 251)])


def cmc_from_ranks(ranks: ArrayLike, max_rank: int = DEFAULT_MAX_RANK) -> NDArray[np.float64]:
    """CMC(k) = fraction of ranks ≤ k for k = 1..max_rank.

    Parameters
    ----------
    ranks : ndarray of shape (q,), int, 1-based
    max_rank : int

    Returns
    -------
    ndarray of shape (max_rank,), float64, non-decreasing in [0, 1]
    """
    r = np.asarray(ranks, dtype=np.int64)
    if max_rank < 1:
        raise ValueError(f"max_rank must be >= 1, got {max_rank}")
    if r.size == 0:
        raise ValueError("no ranks")
    counts = np.bincount(np.clip(r, 1, max_rank + 1) - 1, minlength=max_rank + 1)[:max_rank]
    return np.cumsum(counts) / r.size


def roc_auc(fpr: ArrayLike, tpr: ArrayLike) -> float:
    """Area under the ROC curve by the trapezoid rule over FPR ∈ [0, 1]."""
    f, t = np.asarray(fpr, np.float64), np.asarray(tpr, np.float64)
    return float(np.sum(np.diff(f) * (t[1:] + t[:-1]) * 0.5))


def equal_error_rate(fpr: ArrayLike, tpr: ArrayLike) -> float:
    """The rate where FPR = 1 − TPR, by linear interpolation along the curve.

    Parameters
    ----------
    fpr, tpr : ndarray of shape (r,), non-decreasing, from (0, 0) to (1, 1)

    Returns
    -------
    float
    """
    f, t = np.asarray(fpr, np.float64), np.asarray(tpr, np.float64)
    gap = f + t - 1.0  # -1 at (0, 0), +1 at (1, 1), non-decreasing
    j = int(np.searchsorted(gap, 0.0, side="left"))
    if j >= len(gap):
        return float(f[-1])
    if j == 0 or gap[j] == 0.0:
        return float(f[j])
    a = -gap[j - 1] / (gap[j] - gap[j - 1])
    return float(f[j - 1] + a * (f[j] - f[j - 1]))


def tpr_at_fpr(fpr: ArrayLike, tpr: ArrayLike, target: ArrayLike) -> NDArray[np.float64] | float:
    """TPR where the curve crosses FPR = ``target`` (linear interpolation along the curve;
    at a vertical step the highest TPR at that FPR).

    ``target`` may be a scalar or an ndarray of shape (g,) (e.g. :data:`ROC_FPR_GRID`).
    """
    f, t = np.asarray(fpr, np.float64), np.asarray(tpr, np.float64)
    x = np.asarray(target, np.float64)
    j = np.searchsorted(f, x, side="right")  # first point with fpr > x
    jj = np.clip(j, 1, len(f) - 1)
    f0, f1, t0, t1 = f[jj - 1], f[jj], t[jj - 1], t[jj]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(f1 > f0, (x - f0) / (f1 - f0), 0.0)
    out = np.where(j >= len(f), t[-1], t0 + np.clip(a, 0.0, 1.0) * (t1 - t0))
    out = np.where(j == 0, t[0], out)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class RocCurve:
    """An ROC curve (protocols §3.3).

    Attributes
    ----------
    fpr, tpr : ndarray of shape (r,), float64
        From (0, 0) to (1, 1), non-decreasing.
    thresholds : ndarray of shape (r,), float64
        Descriptor-distance threshold of each point (−inf for the first).
    n_pos, n_neg : int
        Numbers of positive and negative pairs.
    negatives : str or None
        ``"sampled"``, ``"all"`` (or None when built from raw distances).
    symmetric : bool
        Whether (x, s_Y(π(x))) counted as positive.
    exclude_radius : float or None
        Near-miss exclusion radius used for the negatives.
    """

    fpr: NDArray[np.float64]
    tpr: NDArray[np.float64]
    thresholds: NDArray[np.float64]
    n_pos: int
    n_neg: int
    negatives: str | None = None
    symmetric: bool = False
    exclude_radius: float | None = None

    @property
    def auc(self) -> float:
        """Area under the curve (trapezoid rule)."""
        return roc_auc(self.fpr, self.tpr)

    @property
    def eer(self) -> float:
        """Equal error rate."""
        return equal_error_rate(self.fpr, self.tpr)

    def tpr_at(self, fpr: ArrayLike) -> NDArray[np.float64] | float:
        """TPR at the given FPR value(s), see :func:`tpr_at_fpr`."""
        return tpr_at_fpr(self.fpr, self.tpr, fpr)

    def on_grid(self, grid: ArrayLike = ROC_FPR_GRID) -> NDArray[np.float64]:
        """TPR resampled on an FPR ``grid`` (g,), for averaging and plotting."""
        return np.asarray(self.tpr_at(np.asarray(grid, np.float64)), np.float64)


def roc_from_distances(pos: ArrayLike, neg: ArrayLike) -> RocCurve:
    """ROC from positive and negative distances, sweeping the threshold over all observed values.

    Parameters
    ----------
    pos : ndarray of shape (p,), float
        Descriptor distances of corresponding pairs.
    neg : ndarray of shape (k,), float
        Distances of non-corresponding pairs.

    Returns
    -------
    RocCurve
        One point per distinct distance plus (0, 0); TPR(t) = #{pos ≤ t}/p, FPR likewise.
    """
    p = np.asarray(pos, np.float64).ravel()
    ng = np.asarray(neg, np.float64).ravel()
    if p.size == 0 or ng.size == 0:
        raise ValueError(f"an ROC needs positives and negatives, got {p.size} and {ng.size}")
    # one sort of all distances; the last copy of each distinct value is a threshold, and
    # the positives are counted where they land among the thresholds
    v = np.sort(np.concatenate([p, ng]))
    last = np.flatnonzero(np.r_[v[1:] != v[:-1], True])
    thr = v[last]
    n_pos = np.cumsum(np.bincount(np.searchsorted(thr, p), minlength=len(thr)))
    tpr = n_pos / p.size
    fpr = (last + 1 - n_pos) / ng.size
    return RocCurve(
        np.concatenate([[0.0], fpr]),
        np.concatenate([[0.0], tpr]),
        np.concatenate([[-np.inf], thr]),
        int(p.size),
        int(ng.size),
    )


def roc_from_positive_counts(
    pos_sorted: ArrayLike, n_below: ArrayLike, n_upto: ArrayLike
) -> RocCurve:
    """The ROC of :func:`roc_from_distances` from where each negative lies among the sorted
    positives, without the negatives' values: its corners only.

    The curve of :func:`roc_from_distances` has one point per distinct distance; between two
    consecutive distinct positive values its points run horizontally. This curve keeps the
    points at each distinct positive value u (FPR = #neg ≤ u), the last point before it
    (FPR = #neg < u, threshold the float just below u) and (1, 1) (threshold +inf where
    negatives lie above every positive), and drops the interior points of the horizontal
    runs: the same polyline, so the same AUC, EER and TPR at any FPR up to float64 rounding
    of the sums (the trapezoids of a run are added as one).

    Parameters
    ----------
    pos_sorted : ndarray of shape (p,), float, non-decreasing
        Descriptor distances of corresponding pairs.
    n_below, n_upto : ndarray of shape (k,), int
        Per negative distance v: #{pos < v} and #{pos ≤ v}.

    Returns
    -------
    RocCurve
    """
    p = np.asarray(pos_sorted, np.float64).ravel()
    below = np.asarray(n_below, np.int64).ravel()
    upto = np.asarray(n_upto, np.int64).ravel()
    if p.size == 0 or below.size == 0:
        raise ValueError(f"an ROC needs positives and negatives, got {p.size} and {below.size}")
    # distinct positive values u_i, with #pos < u_i = before[i] and #pos ≤ u_i = after[i];
    # a negative v is < u_i iff #{pos ≤ v} ≤ before[i], and ≤ u_i iff #{pos < v} ≤ before[i]
    last = np.flatnonzero(np.r_[p[1:] != p[:-1], True])
    after = last + 1
    before = np.r_[0, after[:-1]]
    neg_lt = np.cumsum(np.bincount(upto, minlength=p.size + 1))[before]
    neg_le = np.cumsum(np.bincount(below, minlength=p.size + 1))[before]
    u = p[last]
    n_neg = below.size
    fp = np.concatenate([[0], np.stack([neg_lt, neg_le], axis=1).ravel(), [n_neg]])
    tp = np.concatenate([[0], np.stack([before, after], axis=1).ravel(), [p.size]])
    thr = np.concatenate([[-np.inf], np.stack([np.nextafter(u, -np.inf), u], axis=1).ravel(),
                          [np.inf]])
    # drop repeated points (no negative between two positive values, none above the last)
    keep = np.r_[True, (fp[1:] != fp[:-1]) | (tp[1:] != tp[:-1])]
    return RocCurve(fp[keep] / n_neg, tp[keep] / p.size, thr[keep], int(p.size), int(n_neg))


def roc_from_histograms(edges: ArrayLike, pos_counts: ArrayLike, neg_counts: ArrayLike) -> RocCurve:
    """ROC from binned distances (thresholds at the upper bin edges; resolution one bin).

    Parameters
    ----------
    edges : ndarray of shape (b + 1,), float
    pos_counts, neg_counts : ndarray of shape (b,), int
    """
    e = np.asarray(edges, np.float64)
    cp = np.cumsum(np.asarray(pos_counts, np.int64))
    cn = np.cumsum(np.asarray(neg_counts, np.int64))
    if cp[-1] == 0 or cn[-1] == 0:
        raise ValueError(f"an ROC needs positives and negatives, got {cp[-1]} and {cn[-1]}")
    keep = np.ones(len(cp), dtype=bool)
    keep[1:] = (np.diff(cp) > 0) | (np.diff(cn) > 0)
    keep[0] = cp[0] > 0 or cn[0] > 0
    tpr, fpr, thr = cp[keep] / cp[-1], cn[keep] / cn[-1], e[1:][keep]
    return RocCurve(
        np.concatenate([[0.0], fpr]),
        np.concatenate([[0.0], tpr]),
        np.concatenate([[-np.inf], thr]),
        int(cp[-1]),
        int(cn[-1]),
    )
