"""Nearest neighbours in descriptor space, and the float32 screen of the float64 distances
that gives :func:`~torch_awft.eval.matching.match_statistics` its matches and ranks.

Layer eval (numpy).  The distances are those of the package's one kernel,
:mod:`torch_awft.spectral.neighbours` (``‖x‖² + ‖y‖² − 2 x·y`` in float64, clamped at 0);
:class:`_Screen` decides the comparisons on them from one float32 product per block with a
rigorous error bound, recomputing only the uncertain entries in float64.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.eval.matching.inputs import _block_rows, _idx, _pair
from torch_awft.spectral.neighbours import nearest_rows, paired_squared_distances

__all__ = ["nearest_neighbours"]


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
    xq = x if queries is None else x[_idx(queries, len(x), "queries")]
    return nearest_rows(xq, y, k=k, method="brute", dtype=np.float64,
                        return_distance=return_distance, row_constant=True,
                        block_rows=_block_rows(len(y), chunk_size))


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
    ``count_nonzero(axis=1)``, which converts the mask first; into uint16 where a row is
    short enough, twice as fast again as into int32)."""
    acc = np.uint16 if mask.shape[1] < 1 << 16 else np.int32
    return mask.view(np.uint8).sum(axis=1, dtype=acc).astype(np.int64)


class _Screen:
    """Float32 screening of the float64 descriptor distances, with a rigorous error bound.

    The nearest neighbour, the ranks and the ROC distances of :func:`match_statistics` are
    defined on the float64 squared distances ``d = (‖x‖² + ‖y‖²) − 2 x·y`` (clamped at 0) of
    :func:`~torch_awft.spectral.neighbours.squared_distances`. Computing them all in float64
    costs a float64 matrix product and many float64 passes over each (q, M) block. Here each
    block is computed once in float32 as ``e = s²(‖y − c‖² − 2 (x − c)·(y − c))`` (one
    augmented matrix product; c the mean descriptor, a common shift that leaves distances
    unchanged and removes the cancellation of large norms; s a power of two; the row constant
    ‖x − c‖² dropped, as it orders nothing within a row), and every comparison is decided from
    ``e`` where the bound ``|e − s²(d − ‖x − c‖²)| ≤ δ`` makes it certain; the few entries
    inside the band are recomputed in float64
    (:func:`~torch_awft.spectral.neighbours.paired_squared_distances`) and compared there. The
    decisions are those of the float64 computation, up to float64 rounding of the recomputed
    entries against another summation order, which only matters for distances equal in their
    last bits.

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
        self.column = np.empty(m, dtype=np.int64)  # block column of each target
        self.column[self.perm] = np.arange(m)
        stops = [r.stop for r in self.ranges]
        self.target_range = np.searchsorted(stops, self.column, side="right")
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
        return paired_squared_distances(self.x, self.y, self.xsq, self.ysq, i, j[:, None])[:, 0]

    def exact_rows(self, qb: NDArray[np.int64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
        """float64 ``d`` of each query ``qb[r]`` to the targets ``idx[r]``, ``(b, k)``."""
        return paired_squared_distances(self.x, self.y, self.xsq, self.ysq, qb, idx)

    def estimates(
        self, e: NDArray[np.float32], qb: NDArray[np.int64], idx: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``d`` of each query ``qb[r]`` to the targets ``idx[r]`` read off the block, and a
        half-width that bounds its error: ``|d − estimate| ≤ width``, ``(b, k)`` float64 each."""
        xoff = self.xoff[qb, None]
        est = e[np.arange(len(qb))[:, None], self.column[idx]].astype(np.float64)
        est /= self.s2  # exact: a power of two
        est += xoff
        width = self.delta[qb[:, None], self.target_range[idx]] / self.s2
        width += 4.0 * 2.0**-53 * (np.abs(est) + np.abs(xoff))  # the rounding of the sum
        return est, width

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
