"""Descriptor-matching metrics: CMC, ROC, CQC / geodesic error, symmetric flips (protocols §3).

Layer 3: numpy / scipy on plain arrays (no torch), so it scores descriptors from any library.
Shape letters: N vertices of the query shape X, M of the target shape Y, C descriptor channels,
Q queries, R points of a curve.

Conventions
-----------
* ``gt`` is the target vertex π(x) **per query** (aligned with ``queries``; with
  ``queries=None`` the queries are all N vertices of X and ``gt`` has length N). ``gt_sym`` is
  s_Y(π(x)) per query, the mirrored ground truth (e.g. FAUST_r ``.sym.vts``).
* Descriptor distances are Euclidean after :func:`normalize_descriptors` (default: each
  column divided by its Euclidean norm over the vertices of its own shape, protocols §3.2/§3.4,
  the same rule for every method; ``normalize="zscore"`` or ``"none"`` as alternatives).
* Distances are computed in blocks of ``chunk_size`` queries × M targets; no N × M array is
  ever formed beyond one block. Exact ranks need every distance, so blocked matrix products
  are used rather than a k-d tree (which degrades in the 50–500 dimensions of spectral
  descriptors). :func:`match_statistics` screens each block in float32 with a rigorous error
  bound and decides the uncertain comparisons in float64, so its matches, ranks and ROC are
  those of the float64 distances (``_Screen``); descriptors too close for float32 (e.g. HKS)
  and ``negatives="all"`` use float64 blocks throughout.
* Ranks are 1-based; ties are broken by vertex index (a lower index ranks first).

Metrics
-------
:func:`cmc`
    Cumulative match characteristic, exact or symmetry-aware (§3.2).
:func:`roc`
    ROC over positives (x, π(x)) and negatives (§3.3): by default 100 seeded uniform negatives
    per query (``negatives="sampled"``); ``negatives="all"`` streams every non-corresponding
    pair into a histogram. :attr:`RocCurve.auc`, :attr:`RocCurve.eer`, :meth:`RocCurve.tpr_at`.
:func:`cqc`, :func:`mean_geodesic_error`, :func:`symmetric_flip_rate`, :func:`geodesic_errors`
    Correspondence quality characteristic on nearest-neighbour maps (§3.5), with the per-map
    symmetric variant (default) or the point-wise lenient one.
:func:`match_statistics`
    One pass over the distance blocks computing everything the above need; used by
    :func:`torch_awft.eval.report.evaluate_pair`.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Options, validate
from torch_awft.eval.geodesics import GeodesicLookup, as_geodesic

__all__ = [
    "CQC_THRESHOLDS",
    "DEFAULT_MAX_RANK",
    "NORMALIZATIONS",
    "ROC_FPR_GRID",
    "ROC_NEGATIVES",
    "SYMMETRIC_MODES",
    "GeodesicErrors",
    "MatchStatistics",
    "RocCurve",
    "cmc",
    "cmc_from_ranks",
    "cqc",
    "cqc_auc",
    "cqc_curve",
    "equal_error_rate",
    "geodesic_errors",
    "match_ranks",
    "match_statistics",
    "mean_geodesic_error",
    "nearest_neighbours",
    "normalize_descriptors",
    "pair_errors",
    "random_queries",
    "roc",
    "roc_auc",
    "roc_from_distances",
    "roc_from_histograms",
    "symmetric_flip_rate",
    "tpr_at_fpr",
]

#: CMC ranks reported (1..100, protocols §3.2).
DEFAULT_MAX_RANK = 100
#: CQC thresholds r = 0:0.001:0.30 (protocols §3.5), 301 values.
CQC_THRESHOLDS: NDArray[np.float64] = np.round(np.arange(301) * 0.001, 3)
#: FPR grid on which ROC curves are averaged, stored and plotted: 0 and 10^-5..1 log-spaced.
ROC_FPR_GRID: NDArray[np.float64] = np.concatenate([[0.0], np.logspace(-5, 0, 251)])
#: Descriptor normalisations (§3.2 / §3.4): per-column L2 norm (default), z-score, none.
NORMALIZATIONS = ("column_l2", "zscore", "none")
#: Negative sets for the ROC (§3.3): seeded uniform sample (default) or all pairs.
ROC_NEGATIVES = ("sampled", "all")
#: Symmetric CQC variants (§3.5): per map (default) or point-wise minimum (lenient).
SYMMETRIC_MODES = ("per_map", "pointwise")

log = logging.getLogger(__name__)

#: The last seeded draw of sampled negatives: {"last": (key, (neg, neg_sym))}.
_NEGATIVES_MEMO: dict[str, Any] = {}

_BLOCK_ELEMENTS = 1 << 21  # float64 elements per distance block (16 MB)
_SCREEN_ELEMENTS = 1 << 20  # float32 elements per screened block (4 MB)
#: Entries per query the float32 screen may recompute in its first block before the pair
#: falls back to float64 blocks (where the screen costs more than it saves).
_SCREEN_MAX_OPEN = 4


# --------------------------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------------------------


def normalize_descriptors(desc: ArrayLike, mode: str = "column_l2") -> NDArray[np.float64]:
    """Normalise descriptor columns before distances are taken (protocols §3.2, §3.4).

    Parameters
    ----------
    desc : ndarray of shape (n, c), float
        One descriptor row per vertex of one shape.
    mode : {"column_l2", "zscore", "none"}
        ``"column_l2"`` (default, as the AWFT code does): each column divided by its Euclidean
        norm over the n vertices. ``"zscore"``: each column centred and divided by its standard
        deviation. ``"none"``: unchanged. Constant (zero-norm / zero-variance) columns are left
        unscaled.

    Returns
    -------
    ndarray of shape (n, c), float64 (a new array)
    """
    validate({"normalize": mode}, {"normalize": [Options(NORMALIZATIONS)]},
             "normalize_descriptors")
    d = np.array(desc, dtype=np.float64)  # copy
    if d.ndim == 1:
        d = d[:, None]
    if d.ndim != 2:
        raise ValueError(f"descriptors must be an ndarray of shape (n, c), got {d.shape}")
    bad = ~np.isfinite(d)
    if bad.any():
        r = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(f"descriptors hold {int(bad.sum())} non-finite values (first in row {r})")
    if mode == "column_l2":
        s = np.linalg.norm(d, axis=0)
        d /= np.where(s > 0, s, 1.0)
    elif mode == "zscore":
        d -= d.mean(axis=0)
        s = d.std(axis=0)
        d /= np.where(s > 0, s, 1.0)
    return d


def _pair(desc_x: ArrayLike, desc_y: ArrayLike, normalize: str) -> tuple[NDArray, NDArray]:
    x = normalize_descriptors(desc_x, normalize)
    y = normalize_descriptors(desc_y, normalize)
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"desc_x has {x.shape[1]} channels but desc_y has {y.shape[1]}; they must match"
        )
    return x, y


def _idx(a: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    v = np.asarray(a)
    if v.ndim != 1:
        raise ValueError(f"{name} must be an ndarray of shape (q,), got {v.shape}")
    if v.size and not np.issubdtype(v.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {v.dtype}")
    v = v.astype(np.int64, copy=False)
    if v.size and (v.min() < 0 or v.max() >= n):
        raise ValueError(f"{name} must lie in [0, {n}), got range [{v.min()}, {v.max()}]")
    return v


def _queries(
    n: int, m: int, gt: ArrayLike, queries: ArrayLike | None, gt_sym: ArrayLike | None
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64] | None]:
    q = np.arange(n, dtype=np.int64) if queries is None else _idx(queries, n, "queries")
    g = _idx(gt, m, "gt")
    if len(g) != len(q):
        what = "N (all vertices of X)" if queries is None else "len(queries)"
        raise ValueError(f"gt has {len(g)} entries, expected one per query: {what} = {len(q)}")
    if len(q) == 0:
        raise ValueError("no queries")
    s = None
    if gt_sym is not None:
        s = _idx(gt_sym, m, "gt_sym")
        if len(s) != len(q):
            raise ValueError(f"gt_sym has {len(s)} entries, expected {len(q)} (one per query)")
    return q, g, s


def _block_rows(m: int, chunk_size: int | None, elements: int = _BLOCK_ELEMENTS) -> int:
    if chunk_size is not None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        return int(chunk_size)
    return max(1, elements // max(m, 1))


def _sq_dists(xb: NDArray, y: NDArray, ysq: NDArray) -> NDArray[np.float64]:
    """Squared Euclidean distances ``(b, m)`` of one block (clamped at 0)."""
    d = np.einsum("ij,ij->i", xb, xb)[:, None] + ysq[None, :]
    d -= 2.0 * (xb @ y.T)
    np.maximum(d, 0.0, out=d)
    return d


def _ranks_in_block(d: NDArray, t: NDArray[np.int64], cols: NDArray[np.int64]) -> NDArray[np.int64]:
    """1-based rank of column ``t[i]`` in row i of ``d``; ties broken by column index."""
    dt = d[np.arange(len(t)), t][:, None]
    closer = _row_count(d < dt)
    tied = np.flatnonzero(_row_count(d <= dt) - closer > 1)  # ties besides t itself
    if tied.size:
        closer[tied] += _row_count((d[tied] == dt[tied]) & (cols[None, :] < t[tied, None]))
    return closer + 1


def _row_count(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """True entries per row of a C-contiguous 2-D mask (a uint8 sum: about twice as fast as
    ``count_nonzero(axis=1)``, which converts the mask first)."""
    return mask.view(np.uint8).sum(axis=1, dtype=np.int32).astype(np.int64)


def _exact_sq(
    x: NDArray, y: NDArray, xsq: NDArray, ysq: NDArray, i: NDArray[np.int64], j: NDArray[np.int64]
) -> NDArray[np.float64]:
    """float64 squared distances of the queries ``x[i]`` ``(b,)`` to the targets ``y[j]``
    ``(b, k)``, by the formula of :func:`_sq_dists` (clamped at 0), shape ``(b, k)``.

    Every entry goes through the same einsum reduction whatever its position, so one
    (query vertex, target) pair gets the same bits wherever it occurs (as a positive of one
    query and a sampled negative of another: FAUST_r repeats query vertices), as the entries
    of one float64 block did. Sub-blocks of about 3200 pairs keep the gathered targets in
    cache."""
    out = np.empty(j.shape, dtype=np.float64)
    step = max(1, 3200 // max(j.shape[1], 1))
    for lo in range(0, len(i), step):
        qs, js = i[lo : lo + step], j[lo : lo + step]
        g = np.einsum("ikc,ic->ik", y[js], x[qs])
        out[lo : lo + step] = (xsq[qs, None] + ysq[js]) - 2.0 * g
    return np.maximum(out, 0.0, out=out)


class _Screen:
    """Float32 screening of the float64 descriptor distances, with a rigorous error bound.

    The nearest neighbour, the ranks and the ROC distances of :func:`match_statistics` are
    defined on the float64 squared distances ``d = (‖x‖² + ‖y‖²) − 2 x·y`` (clamped at 0) of
    :func:`_sq_dists`. Computing them all in float64 costs a float64 matrix product and many
    float64 passes over each (q, M) block. Here each block is computed once in float32 as
    ``e = s²(‖y − c‖² − 2 (x − c)·(y − c))`` (one augmented matrix product; c the mean
    descriptor, a common shift that leaves distances unchanged and removes the cancellation
    of large norms; s a power of two; the row constant ‖x − c‖² dropped, as it orders nothing
    within a row), and every comparison is decided from ``e`` where the bound
    ``|e − s²(d − ‖x − c‖²)| ≤ δ`` makes it certain; the few entries inside the band are
    recomputed in float64 (:func:`_exact_sq`) and compared there. The decisions are those of
    the float64 computation, up to float64 rounding of the recomputed entries against another
    summation order, which only matters for distances equal in their last bits.

    Bound: the float32 product of the (C + 1)-term augmented rows carries an error of at most
    ``(γ_{C+1} + 2u)(s²‖x − c‖² + 2 s²‖y − c‖²)`` with u = 2⁻²⁴ (inputs rounded to float32,
    any summation order, FMA or not); δ doubles it and adds the float64 error of ``d``
    itself. The targets are sorted by ‖y − c‖² and cut into a few column ranges, each with
    the bound of its largest norm, so that a few large descriptors do not widen every band.
    """

    #: Quantiles of ‖y − c‖² at which the sorted targets are cut into column ranges.
    CUTS = (0.5, 0.8, 0.95)

    def __init__(self, x: NDArray, y: NDArray, xsq: NDArray, ysq: NDArray) -> None:
        c = x.shape[1]
        mid = 0.5 * (x.mean(axis=0) + y.mean(axis=0))
        xc, yc = x - mid, y - mid
        amax = max(float(np.abs(xc).max(initial=0.0)), float(np.abs(yc).max(initial=0.0)))
        # a power of two: exact in float64, keeps float32 far from overflow (entries < 2)
        scale = 2.0 ** -np.floor(np.log2(amax)) if amax > 0 else 1.0
        xc *= scale
        yc *= scale
        xcsq, ycsq = np.einsum("ij,ij->i", xc, xc), np.einsum("ij,ij->i", yc, yc)
        self.perm = np.argsort(ycsq, kind="stable")  # column k of a block is target perm[k]
        self.xa = np.empty((len(x), c + 1), dtype=np.float32)
        self.xa[:, :c] = xc
        self.xa[:, c] = 1.0
        self.ya = np.empty((len(y), c + 1), dtype=np.float32)
        self.ya[:, :c] = -2.0 * yc[self.perm]
        self.ya[:, c] = ycsq[self.perm]
        m = len(y)
        edges = sorted({0, m, *(int(round(q * m)) for q in self.CUTS)})
        self.ranges = [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
        ymax = np.array([ycsq[self.perm[r.stop - 1]] for r in self.ranges])
        u, u64, k = 2.0**-24, 2.0**-53, c + 1
        gamma = k * u / (1 - k * u)
        s2 = scale * scale
        # δ (n, ranges): float32 error, doubled, + the float64 error of d (uncentred norms)
        # + 2^-100 for float32 products that underflow
        self.delta = 2.0 * (gamma + 2.0 * u) * (xcsq[:, None] + 2.0 * ymax[None, :])
        self.delta += 2.0 * (c + 4) * u64 * s2 * (xsq + float(ysq.max(initial=0.0)))[:, None]
        self.delta += 2.0**-100
        self.s2 = s2
        self.xoff = xcsq / s2  # ‖x_i − c‖², the row constant e leaves out
        self.x, self.y, self.xsq, self.ysq = x, y, xsq, ysq
        self.opened = 0  # entries recomputed in float64 so far

    def block(self, qb: NDArray[np.int64]) -> NDArray[np.float32]:
        """``e`` of the queries ``qb`` against every target (columns in ``perm`` order),
        ``(b, M)`` float32."""
        return self.xa[qb] @ self.ya.T

    def exact(self, i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.float64]:
        """float64 ``d`` of the pairs (query vertex i_k, target j_k), ``(k,)``."""
        return _exact_sq(self.x, self.y, self.xsq, self.ysq, i, j[:, None])[:, 0]

    def exact_rows(self, qb: NDArray[np.int64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
        """float64 ``d`` of each query ``qb[r]`` to the targets ``idx[r]``, ``(b, k)``."""
        return _exact_sq(self.x, self.y, self.xsq, self.ysq, qb, idx)

    def _open(self, e, qb, lo, hi, rows):
        """``(row, target)`` of the entries with lo ≤ e ≤ hi in ``rows`` (thresholds
        ``(b, ranges)``), original target indices."""
        rs, js = [], []
        for c, cr in enumerate(self.ranges):
            sub = e[rows, cr]
            r, j = np.nonzero((sub >= lo[rows, c, None]) & (sub <= hi[rows, c, None]))
            rs.append(rows[r])
            js.append(self.perm[cr.start + j])
        r, j = np.concatenate(rs), np.concatenate(js)
        self.opened += len(r)
        return r, j

    def argmin(self, e: NDArray[np.float32], qb: NDArray[np.int64]) -> NDArray[np.int64]:
        """The float64 nearest neighbour (first minimum) of each row of the block."""
        k0 = np.argmin(e, axis=1)
        rows = np.arange(len(e))
        dl = self.delta[qb]
        c0 = np.searchsorted([cr.stop for cr in self.ranges], k0, side="right")
        # the true minimum j* has e_j* ≤ e_k0 + δ(k0) + δ(j*)
        cut = e[rows, k0].astype(np.float64)[:, None] + dl[rows, c0][:, None] + dl
        hi = np.nextafter(cut.astype(np.float32), np.float32(np.inf))
        n = sum(_row_count(e[:, cr] <= hi[:, c, None]) for c, cr in enumerate(self.ranges))
        out = self.perm[k0]
        amb = np.flatnonzero(n > 1)
        if amb.size == 0:
            return out
        lo = np.full_like(hi, -np.inf)
        r, j = self._open(e, qb, lo, hi, amb)
        d = self.exact(qb[r], j)
        order = np.lexsort((j, d, r))  # by row, then distance, then index
        r, j = r[order], j[order]
        first = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
        out[r[first]] = j[first]
        return out

    def ranks(
        self, e: NDArray[np.float32], qb: NDArray[np.int64], t: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """1-based float64 ranks of the targets ``t`` (ties by index) and their ``d``."""
        dt = self.exact(qb, t)
        mid = ((dt - self.xoff[qb]) * self.s2)[:, None]
        dl = self.delta[qb]
        lo = np.nextafter((mid - dl).astype(np.float32), np.float32(-np.inf))
        hi = np.nextafter((mid + dl).astype(np.float32), np.float32(np.inf))
        below = upto = 0
        for c, cr in enumerate(self.ranges):
            sub = e[:, cr]
            below = below + _row_count(sub < lo[:, c, None])
            upto = upto + _row_count(sub <= hi[:, c, None])
        rank = below + 1
        amb = np.flatnonzero(upto - below > 1)  # more than t itself inside the band
        if amb.size:
            r, j = self._open(e, qb, lo, hi, amb)
            d, dr, tr = self.exact(qb[r], j), dt[r], t[r]
            closer = ((d < dr) | ((d == dr) & (j < tr))) & (j != tr)
            rank += np.bincount(r[closer], minlength=len(e))
        return rank, dt


def random_queries(
    n: int, size: int = 1000, seed: int | np.random.Generator = 0
) -> NDArray[np.int64]:
    """A seeded random subset of ``min(size, n)`` vertex ids (sorted), the §3.2 query set for
    large meshes.

    Returns
    -------
    ndarray of shape (min(size, n),), int64
    """
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=min(size, n), replace=False)).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Nearest neighbours and ranks
# --------------------------------------------------------------------------------------------


def nearest_neighbours(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    *,
    k: int = 1,
    queries: ArrayLike | None = None,
    normalize: str = "column_l2",
    chunk_size: int | None = None,
    return_distance: bool = False,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Nearest target vertices in descriptor space: the map T(x) = argmin_y ‖f(x) − g(y)‖.

    Parameters
    ----------
    desc_x : ndarray of shape (n, c), float
    desc_y : ndarray of shape (m, c), float
    k : int
        Neighbours per query (1 by default).
    queries : ndarray of shape (q,), int, optional
        Query vertices of X (all n when omitted).
    normalize : see :func:`normalize_descriptors`.
    chunk_size : queries per distance block (default: blocks of about 16 MB).
    return_distance : also return the Euclidean distances.

    Returns
    -------
    ndarray of shape (q,) int64 for ``k=1``, else (q, k) sorted by distance (ties by index);
    with ``return_distance`` also the float64 distances of the same shape.
    """
    x, y = _pair(desc_x, desc_y, normalize)
    n, m = len(x), len(y)
    if not 1 <= k <= m:
        raise ValueError(f"k must lie in [1, {m}], got {k}")
    q = np.arange(n, dtype=np.int64) if queries is None else _idx(queries, n, "queries")
    ysq = np.einsum("ij,ij->i", y, y)
    b = _block_rows(m, chunk_size)
    idx = np.empty((len(q), k), dtype=np.int64)
    dist = np.empty((len(q), k), dtype=np.float64)
    for lo in range(0, len(q), b):
        d = _sq_dists(x[q[lo : lo + b]], y, ysq)
        rows = np.arange(len(d))[:, None]
        if k == 1:
            j = np.argmin(d, axis=1)[:, None]  # first minimum = lowest index
        else:
            # exactly the k smallest, ties at the k-th value resolved by index
            kth = np.partition(d, k - 1, axis=1)[:, k - 1 : k]
            need = k - np.count_nonzero(d < kth, axis=1, keepdims=True)
            eq = d == kth
            sel = (d < kth) | (eq & (np.cumsum(eq, axis=1) <= need))
            j = np.nonzero(sel)[1].reshape(len(d), k)
            order = np.lexsort((j, d[rows, j]), axis=1)
            j = np.take_along_axis(j, order, axis=1)
        idx[lo : lo + b] = j
        dist[lo : lo + b] = np.sqrt(d[rows, j])
    if k == 1:
        idx, dist = idx[:, 0], dist[:, 0]
    return (idx, dist) if return_distance else idx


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
        Sampled negative distances (exact / symmetric negative set).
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
    d_neg: NDArray[np.float64] | None = None
    d_neg_sym: NDArray[np.float64] | None = None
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
        """The ROC curve from the stored distances or histograms."""
        if symmetric and self.gt_sym is None:
            raise ValueError("the symmetric ROC needs gt_sym")
        if self.negatives == "sampled":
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
        screen = _Screen(x, y, np.einsum("ij,ij->i", x, x), ysq)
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
            matches[sl], ranks[sl], d_pos[sl] = mb, rb, np.sqrt(dt)
            if s is not None:
                ranks_m[sl], d_pos_m[sl] = rbs, np.sqrt(dts)
            for dn, idx in ((d_neg, neg_idx), (d_neg_s, neg_idx_sym)):
                if dn is not None:
                    dn[sl] = np.sqrt(screen.exact_rows(qb, idx[sl]))
            lo = sl.stop
            continue
        sl = slice(lo, min(lo + _block_rows(m, chunk_size), nq))
        lo = sl.stop
        d = _sq_dists(x[q[sl]], y, ysq)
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
    )


# --------------------------------------------------------------------------------------------
# CMC
# --------------------------------------------------------------------------------------------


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


def match_ranks(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    gt: ArrayLike,
    *,
    queries: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    normalize: str = "column_l2",
    chunk_size: int | None = None,
) -> NDArray[np.int64]:
    """1-based rank of π(x) (or, with ``gt_sym``, min over π(x) and s_Y(π(x))) per query.

    See :func:`match_statistics` for the parameters. Returns ndarray of shape (q,), int64.
    """
    st = match_statistics(
        desc_x,
        desc_y,
        gt,
        queries=queries,
        gt_sym=gt_sym,
        normalize=normalize,
        negatives=None,
        chunk_size=chunk_size,
    )
    return st.ranks if gt_sym is None else st.ranks_sym


def cmc(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    gt: ArrayLike,
    *,
    max_rank: int = DEFAULT_MAX_RANK,
    queries: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    normalize: str = "column_l2",
    chunk_size: int | None = None,
) -> NDArray[np.float64]:
    """Cumulative match characteristic (protocols §3.2).

    CMC(k) is the fraction of queries x whose ground truth π(x) is among the k nearest targets
    in descriptor space (ties by vertex index). With ``gt_sym`` the symmetry-aware variant:
    the rank is min(r(π(x)), r(s_Y(π(x)))).

    Parameters
    ----------
    desc_x : ndarray of shape (n, c), float
    desc_y : ndarray of shape (m, c), float
    gt : ndarray of shape (q,), int
        π(x) per query (q = n when ``queries`` is None).
    max_rank : int
        Curve length R (100).
    queries : ndarray of shape (q,), int, optional
        Query vertices (default all n; §3.2 open choice: a seeded subset of 1000 on larger
        meshes, :func:`random_queries`).
    gt_sym : ndarray of shape (q,), int, optional
    normalize : {"column_l2", "zscore", "none"}
    chunk_size : queries per distance block.

    Returns
    -------
    ndarray of shape (max_rank,), float64
        ``cmc[k - 1]`` = CMC(k).
    """
    r = match_ranks(
        desc_x,
        desc_y,
        gt,
        queries=queries,
        gt_sym=gt_sym,
        normalize=normalize,
        chunk_size=chunk_size,
    )
    return cmc_from_ranks(r, max_rank)


# --------------------------------------------------------------------------------------------
# ROC
# --------------------------------------------------------------------------------------------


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


def roc(
    desc_x: ArrayLike,
    desc_y: ArrayLike,
    gt: ArrayLike,
    *,
    queries: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    negatives: str = "sampled",
    n_negatives: int = 100,
    seed: int | np.random.Generator = 0,
    exclude_radius: float | None = None,
    geodesic: Any = None,
    normaliser: float = 1.0,
    n_bins: int = 1 << 16,
    normalize: str = "column_l2",
    chunk_size: int | None = None,
) -> RocCurve:
    """ROC of descriptor distances (protocols §3.3).

    Positives are (x, π(x)) for every query; negatives per ``negatives`` (default: 100 seeded
    uniform non-corresponding targets per query; ``"all"``: every non-corresponding pair,
    histogrammed). With ``gt_sym`` the symmetric variant: (x, s_Y(π(x))) also counts as a
    positive and is dropped from the negatives. ``exclude_radius`` (alternative): negatives
    within ``exclude_radius · normaliser`` of π(x) on Y are dropped (needs ``geodesic``).
    Parameters as in :func:`match_statistics`.

    Returns
    -------
    RocCurve
        With ``.auc``, ``.eer``, ``.tpr_at(1e-2)``.
    """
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
        geodesic=geodesic,
        normaliser=normaliser,
        n_bins=n_bins,
        chunk_size=chunk_size,
    )
    return st.roc(symmetric=gt_sym is not None)


# --------------------------------------------------------------------------------------------
# Geodesic errors, CQC, symmetric flips
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GeodesicErrors:
    """Normalised geodesic errors of a map (protocols §3.5).

    Attributes
    ----------
    exact : ndarray of shape (q,), float64
        e(x) = d_Y(T(x), π(x)) / Z_Y.
    mirrored : ndarray of shape (q,), float64, or None
        e_s(x) = d_Y(T(x), s_Y(π(x))) / Z_Y.
    mirror_gap : ndarray of shape (q,), float64, or None
        d_Y(π(x), s_Y(π(x))) / Z_Y, for the flip-rate exclusion.
    """

    exact: NDArray[np.float64]
    mirrored: NDArray[np.float64] | None = None
    mirror_gap: NDArray[np.float64] | None = None

    def _need_sym(self) -> None:
        if self.mirrored is None:
            raise ValueError("symmetric errors need gt_sym")

    @property
    def map_flipped(self) -> bool:
        """Whether the mirrored ground truth s_Y∘π has the lower mean error (per-map rule)."""
        self._need_sym()
        return bool(np.mean(self.mirrored) < np.mean(self.exact))

    def symmetric(self, mode: str = "per_map") -> NDArray[np.float64]:
        """Symmetric errors: ``"per_map"`` (default) the errors against whichever of π and
        s_Y∘π has the lower mean; ``"pointwise"`` (lenient) min(e(x), e_s(x))."""
        validate({"symmetric": mode}, {"symmetric": [Options(SYMMETRIC_MODES)]},
                 "GeodesicErrors")
        self._need_sym()
        if mode == "pointwise":
            return np.minimum(self.exact, self.mirrored)
        return self.mirrored if self.map_flipped else self.exact

    def flip_rate(self, exclusion: float = 0.1) -> float:
        """Fraction of queries with e_s(x) < e(x) among those whose true match lies at least
        ``exclusion`` · Z_Y from its mirror image (NaN when none qualifies)."""
        self._need_sym()
        keep = self.mirror_gap >= exclusion
        if not keep.any():
            return float("nan")
        return float(np.mean(self.mirrored[keep] < self.exact[keep]))


def _check_normaliser(z: float) -> float:
    z = float(z)
    if not np.isfinite(z) or z <= 0:
        raise ValueError(f"normaliser must be a positive finite number, got {z}")
    return z


def pair_errors(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    gt_sym: ArrayLike | None = None,
) -> GeodesicErrors:
    """Geodesic errors of a map against π (and s_Y∘π), normalised by Z_Y.

    Parameters
    ----------
    matches : ndarray of shape (q,), int
        T(x), the matched target vertex of each query (e.g. :func:`nearest_neighbours`).
    gt : ndarray of shape (q,), int
        π(x).
    geodesic : GeodesicLookup (e.g. :class:`~torch_awft.eval.geodesics.GeodesicSolver`),
        (m, m) ndarray or callable ``f(a, b) -> d(a_i, b_i)``
        Geodesics of Y; distances are computed from the ground-truth side (rows of π(x) and
        s_Y(π(x)), the same for every method).
    normaliser : float
        Z_Y (√A_Y by default in the protocols; see :func:`~torch_awft.eval.geodesics.normaliser`).
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)).

    Returns
    -------
    GeodesicErrors
    """
    z = _check_normaliser(normaliser)
    mt = np.asarray(matches, dtype=np.int64)
    g = np.asarray(gt, dtype=np.int64)
    if mt.shape != g.shape or mt.ndim != 1:
        raise ValueError(
            f"matches and gt must be ndarrays of shape (q,), got {mt.shape}, {g.shape}"
        )
    lookup = as_geodesic(geodesic)
    if gt_sym is None:
        lookup.prefetch(g)
        return GeodesicErrors(lookup.pairwise(g, mt) / z)
    s = np.asarray(gt_sym, dtype=np.int64)
    if s.shape != g.shape:
        raise ValueError(f"gt_sym must have shape {g.shape}, got {s.shape}")
    lookup.prefetch(np.concatenate([g, s]))  # one source set (prefetch takes the unique ones)
    return GeodesicErrors(
        lookup.pairwise(g, mt) / z, lookup.pairwise(s, mt) / z, lookup.pairwise(g, s) / z
    )


def geodesic_errors(
    matches: ArrayLike, gt: ArrayLike, geodesic: Any, normaliser: float = 1.0
) -> NDArray[np.float64]:
    """e(x) = d_Y(T(x), π(x)) / Z_Y, ndarray of shape (q,), float64 (see :func:`pair_errors`)."""
    return pair_errors(matches, gt, geodesic, normaliser).exact


def cqc_curve(errors: ArrayLike, thresholds: ArrayLike | None = None) -> NDArray[np.float64]:
    """CQC(r) = fraction of errors ≤ r.

    Parameters
    ----------
    errors : ndarray of shape (q,), float
    thresholds : ndarray of shape (r,), float, optional
        :data:`CQC_THRESHOLDS` (0:0.001:0.30) by default.

    Returns
    -------
    ndarray of shape (r,), float64
    """
    e = np.sort(np.asarray(errors, np.float64).ravel())
    t = CQC_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    if e.size == 0:
        raise ValueError("no errors")
    return np.searchsorted(e, t, side="right") / e.size


def cqc_auc(thresholds: ArrayLike, curve: ArrayLike, r_max: float = 0.25) -> float:
    """Area under a CQC curve on [0, r_max] divided by r_max (protocols §3.5; in [0, 1])."""
    t, c = np.asarray(thresholds, np.float64), np.asarray(curve, np.float64)
    if t[0] > 0 or t[-1] < r_max - 1e-12:
        raise ValueError(f"thresholds must span [0, {r_max}], got [{t[0]}, {t[-1]}]")
    keep = t <= r_max + 1e-12
    t, c = t[keep], c[keep]
    return float(np.sum(np.diff(t) * (c[1:] + c[:-1]) * 0.5) / r_max)


def cqc(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    thresholds: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    symmetric: str = "per_map",
) -> NDArray[np.float64]:
    """Correspondence quality characteristic of a map (protocols §3.5).

    Without ``gt_sym`` the asymmetric curve of e(x); with ``gt_sym`` the symmetric one:
    ``symmetric="per_map"`` (default) uses s_Y∘π for the whole pair when its mean error is
    lower, ``"pointwise"`` (lenient, report under its own label) min(e(x), e_s(x)).

    Parameters
    ----------
    matches, gt, geodesic, normaliser, gt_sym : see :func:`pair_errors`.
    thresholds : ndarray of shape (r,), optional; :data:`CQC_THRESHOLDS` by default.

    Returns
    -------
    ndarray of shape (r,), float64
    """
    err = pair_errors(matches, gt, geodesic, normaliser, gt_sym)
    e = err.exact if gt_sym is None else err.symmetric(symmetric)
    return cqc_curve(e, thresholds)


def mean_geodesic_error(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    gt_sym: ArrayLike | None = None,
    symmetric: str = "per_map",
) -> float:
    """Mean of e(x) over the queries (the symmetric variant with ``gt_sym``, see :func:`cqc`)."""
    err = pair_errors(matches, gt, geodesic, normaliser, gt_sym)
    return float(np.mean(err.exact if gt_sym is None else err.symmetric(symmetric)))


def symmetric_flip_rate(
    matches: ArrayLike,
    gt: ArrayLike,
    gt_sym: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    exclusion: float = 0.1,
) -> float:
    """Fraction of queries matched nearer to the mirror image than to the truth (§3.5).

    Counts e_s(x) < e(x) among the queries whose true match is at least ``exclusion`` · Z_Y
    (default 0.1) from its mirror image, d_Y(π(x), s_Y(π(x))) ≥ 0.1 Z_Y, which excludes points
    near the symmetry plane. NaN when no query qualifies.
    """
    return pair_errors(matches, gt, geodesic, normaliser, gt_sym).flip_rate(exclusion)
