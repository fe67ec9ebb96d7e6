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

Modules
-------
* :mod:`~torch_awft.eval.report.pair`: one pair (:func:`evaluate_pair`,
  :func:`evaluate_point_map`, :data:`METRIC_NAMES`);
* :mod:`~torch_awft.eval.report.runner`: many pairs and methods (:class:`Pair`,
  :func:`evaluate_methods`, :func:`evaluate_maps`, worker processes);
* :mod:`~torch_awft.eval.report.results`: :class:`EvaluationResults`, its writers and
  :func:`read_curves_csv`.

Every public name is re-exported here.
"""

from __future__ import annotations

from torch_awft.eval.report.pair import METRIC_NAMES, evaluate_pair, evaluate_point_map
from torch_awft.eval.report.results import (
    HEADLINE,
    EvaluationResults,
    PairRecord,
    read_curves_csv,
)
from torch_awft.eval.report.runner import Pair, evaluate_maps, evaluate_methods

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
