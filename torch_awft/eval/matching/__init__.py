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
  those of the float64 distances; descriptors too close for float32 (e.g. HKS) and
  ``negatives="all"`` use float64 blocks throughout.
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

Modules
-------
* :mod:`~torch_awft.eval.matching.inputs`: normalisation, index checks, query sets;
* :mod:`~torch_awft.eval.matching.neighbours`: nearest neighbours and the float32 screen, on
  the package's one distance kernel :mod:`torch_awft.spectral.neighbours`;
* :mod:`~torch_awft.eval.matching.statistics`: the blocked pass;
* :mod:`~torch_awft.eval.matching.curves`: CMC and ROC curves;
* :mod:`~torch_awft.eval.matching.metrics`: one metric from descriptors;
* :mod:`~torch_awft.eval.matching.map_errors`: geodesic errors, CQC, flip rate.

Every public name is re-exported here.
"""

from __future__ import annotations

from torch_awft.eval.matching.curves import (
    DEFAULT_MAX_RANK,
    ROC_FPR_GRID,
    RocCurve,
    cmc_from_ranks,
    equal_error_rate,
    roc_auc,
    roc_from_distances,
    roc_from_histograms,
    roc_from_positive_counts,
    tpr_at_fpr,
)
from torch_awft.eval.matching.inputs import NORMALIZATIONS, normalize_descriptors, random_queries
from torch_awft.eval.matching.map_errors import (
    CQC_THRESHOLDS,
    SYMMETRIC_MODES,
    GeodesicErrors,
    cqc,
    cqc_auc,
    cqc_curve,
    geodesic_errors,
    mean_geodesic_error,
    pair_errors,
    symmetric_flip_rate,
)
from torch_awft.eval.matching.metrics import cmc, match_ranks, roc
from torch_awft.eval.matching.neighbours import nearest_neighbours
from torch_awft.eval.matching.statistics import ROC_NEGATIVES, MatchStatistics, match_statistics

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
    "roc_from_positive_counts",
    "symmetric_flip_rate",
    "tpr_at_fpr",
]
