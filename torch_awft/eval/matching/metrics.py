"""One metric each from descriptors: :func:`match_ranks`, :func:`cmc` (protocols §3.2) and
:func:`roc` (§3.3), each a view of :func:`~torch_awft.eval.matching.match_statistics`.

Layer eval (numpy).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.eval.matching.curves import DEFAULT_MAX_RANK, RocCurve, cmc_from_ranks
from torch_awft.eval.matching.statistics import match_statistics

__all__ = ["cmc", "match_ranks", "roc"]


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
    st = match_statistics(desc_x, desc_y, gt, queries=queries, gt_sym=gt_sym,
                          normalize=normalize, negatives=None, chunk_size=chunk_size)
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
    r = match_ranks(desc_x, desc_y, gt, queries=queries, gt_sym=gt_sym, normalize=normalize,
                    chunk_size=chunk_size)
    return cmc_from_ranks(r, max_rank)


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
        desc_x, desc_y, gt, queries=queries, gt_sym=gt_sym, normalize=normalize,
        negatives=negatives, n_negatives=n_negatives, seed=seed, exclude_radius=exclude_radius,
        geodesic=geodesic, normaliser=normaliser, n_bins=n_bins, chunk_size=chunk_size,
    )
    return st.roc(symmetric=gt_sym is not None)
