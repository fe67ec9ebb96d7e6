"""Interest-point evaluation of Dutagaci, Cheung, Godil (Vis. Comput. 2012), protocols §2.2–2.3.

Layer 3 (numpy/scipy only, no torch): every function takes plain arrays, so it scores the
points of any detector.

Measures at a tolerance ``r`` (a fraction of the geodesic diameter ``D_M``), with ``N_G``
ground-truth points ``g_i`` of ``n_i`` votes, ``N_A`` detected points and ``N_C(r)`` matched
pairs (one-to-one, distance ``≤ r·D_M``)::

    FNE(r) = 1 − N_C(r) / N_G          (false negative error)
    FPE(r) = 1 − N_C(r) / N_A          (false positive error)
    WME(r) = 1 − Σ_i n_i δ_i(r) / Σ_i n_i   (weighted miss error, δ_i = g_i matched)

evaluated on ``r = 0, 0.001, …, 0.12`` (:data:`DEFAULT_RADII`) and summarised by the AUC
``(1/0.12) ∫₀^0.12 E(r) dr`` (trapezoid rule; in [0, 1], lower is better).

Open choices (protocols §2.2), defaults first:

* matching: ``"greedy"`` — pairs (g, a) with ``d ≤ r·D_M`` in increasing distance, accepted when
  neither point is used yet (ties: lower GT index, then lower detection index); alternative
  ``"bipartite"``, a maximum-cardinality matching (``scipy.sparse.csgraph``);
* AUC normalisation: divided by the range of ``r`` (``normalize=True``); ``False`` gives the
  raw area (at most 0.12);
* ground truth from several annotators: ``sigma = 0.03``, ``min_votes = 2``, merge distance
  ``2·sigma·D_M``; for a single annotator (the BIM proxy, §2.3) no merging
  (:func:`load_proxy_ground_truth`);
* geodesics: Dijkstra on the edge graph (``"dijkstra"``, the PSB code's choice); the heat method
  of potpourri3d (``"heat"``) is the recorded alternative. The diameter is estimated by
  repeated double sweeps (a lower bound that is exact on most shapes). :class:`MeshGeodesics`
  is the one :class:`~torch_awft.eval.geodesics.GeodesicSolver` with these defaults (float64
  rows computed per query, a search ``limit`` for cheap NMS, the sweep diameter).

Modules: :mod:`~torch_awft.eval.saliency.metrics` (the geodesics, matching, error curves and
AUCs) and :mod:`~torch_awft.eval.saliency.ground_truth` (point files, annotators' marks, the
voting ground truth).

Conventions for degenerate inputs: an empty ground truth raises ``ValueError``; an empty
detection gives ``FNE = WME = 1`` and ``FPE = zero_division`` (default 1: no credit for
detecting nothing).
"""

from __future__ import annotations

from torch_awft.eval.saliency.ground_truth import (
    GroundTruth,
    build_ground_truth,
    close_pairs,
    load_annotations,
    load_proxy_ground_truth,
    read_point_file,
)
from torch_awft.eval.saliency.metrics import (
    DEFAULT_RADII,
    ErrorCurves,
    MeshGeodesics,
    auc,
    error_curves,
    geodesic_diameter,
    match_points,
    mean_curves,
    summarize,
)

__all__ = [
    "DEFAULT_RADII",
    "ErrorCurves",
    "MeshGeodesics",
    "GroundTruth",
    "auc",
    "build_ground_truth",
    "close_pairs",
    "error_curves",
    "geodesic_diameter",
    "load_annotations",
    "load_proxy_ground_truth",
    "match_points",
    "mean_curves",
    "read_point_file",
    "summarize",
]
