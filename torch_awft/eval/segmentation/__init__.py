"""Segmentation metrics: Fidelity/Goodness (AWFT Table 1) and the PSB metrics (protocols §1.3–§1.4).

Layer 3 (numpy/scipy on plain arrays, no torch): every function takes label arrays and, where
the definition needs them, mesh arrays, so it scores any method's output.

Conventions
-----------
* Labels are per **face** ``(F,) int`` (any non-negative or negative integers; only equality
  matters) unless a name says ``vertex``. ``S1`` is the segmentation evaluated (the
  algorithm's), ``S2`` the reference (a human's).
* Areas ``μ`` are face areas where the PSB code uses them (Hamming distance, the area-based
  GCE/LCE); face counts elsewhere (Rand index, GCEf/LCEf).
* All PSB metrics are **errors** (lower is better); Fidelity and Goodness are scores in (0, 1]
  (higher is better).

Functions
---------
:func:`fidelity_goodness`
    Protocols §1.3, on any point set (vertices or faces) with optional point weights, and
    uniform (default) or size-weighted means over segments.
:func:`rand_index_error`
    ``1 − RI`` on face counts (the PSB's column); ``psb_exact=True`` reproduces the integer
    denominator ``N·⌊(N−1)/2⌋`` of the C code.
:func:`hamming_distance`
    ``(HD, Rm, Rf)`` with face areas.
:func:`consistency_errors`
    ``(GCE, LCE)``, area version by default (the PSB's plotted columns), count version with
    ``face_areas=None``; both 0 when either segmentation has a single segment or one segment
    per face (as the PSB code).
:func:`cut_discrepancy`
    PSB-code version (default: pooled mean over the cut vertices of both segmentations, divided
    by the average radius) or the paper's (sum of the two directional means). **Distances are an
    approximation of geodesics**: shortest paths along mesh edges with Euclidean edge lengths
    (multi-source Dijkstra, :func:`scipy.sparse.csgraph.dijkstra`, started from all cut
    vertices of the other segmentation at once) — the same approximation the PSB code uses.
    ``nan`` when either segmentation has no cut (the PSB writes no entry; the pair drops out of
    the averages).
:func:`split_face_components`
    One label per edge-connected patch, as the PSB's ``segPreprocess`` applies to an
    algorithm's output before scoring (optional in :func:`evaluate_segmentation`).
:func:`evaluate_segmentation`
    Every metric of one model, averaged over its human segmentations.
:func:`human_baseline`
    The same, leave-one-out among the human segmentations (the benchmark's "Human" row).
:func:`aggregate`
    Per-category means over models, and the overall mean of the category values.
:func:`target_n_segments`
    The PSB rule for the number of segments an algorithm is given ("ByModel" default).

Open choices (protocols §1.3) — the default comes first
-------------------------------------------------------
* Ground truth: each human segmentation in ``PSB/seg`` with each label one segment, averaged
  over the model's human segmentations (not the paper's semantic per-category labelling).
* Points = vertices for Fidelity/Goodness (keys ``fidelity``/``goodness``): a vertex takes the
  human label held by the largest total area of its incident faces (ties: lowest label,
  :func:`face_to_vertex_labels`). Also reported on faces (``fidelity_face``/``goodness_face``,
  the method's face labels from the vertex-majority rule) and area-weighted on faces
  (``fidelity_area``/``goodness_area``: areas for ``μ`` and segment-area-weighted means, which
  equals ``1 − Rm`` / ``1 − Rf``).
* Unweighted means over segments (the paper's wording) for the default keys.
* Every vertex takes its hard label; none is left unassigned.

Modules
-------
* :mod:`~torch_awft.eval.segmentation.metrics`: label transfer and the set-overlap metrics;
* :mod:`~torch_awft.eval.segmentation.cuts`: cut vertices, patches, Cut Discrepancy;
* :mod:`~torch_awft.eval.segmentation.evaluate`: per-model evaluation and aggregation;
* :mod:`~torch_awft.eval.segmentation.psb`: ``.seg`` files and the PSB segment-count rules.

Every public name is re-exported here.
"""

from __future__ import annotations

from torch_awft.eval.geodesics import edge_graph
from torch_awft.eval.segmentation.cuts import (
    average_radius,
    cut_discrepancy,
    cut_vertices,
    split_face_components,
)
from torch_awft.eval.segmentation.evaluate import (
    METRIC_KEYS,
    aggregate,
    evaluate_segmentation,
    human_baseline,
)
from torch_awft.eval.segmentation.metrics import (
    Hamming,
    consistency_errors,
    contingency,
    face_to_vertex_labels,
    fidelity_goodness,
    hamming_distance,
    rand_index_error,
)
from torch_awft.eval.segmentation.psb import (
    PSB_BY_CATEGORY,
    PSB_BY_DATASET,
    read_seg,
    target_n_segments,
)

__all__ = [
    "METRIC_KEYS",
    "PSB_BY_CATEGORY",
    "PSB_BY_DATASET",
    "Hamming",
    "aggregate",
    "average_radius",
    "consistency_errors",
    "contingency",
    "cut_discrepancy",
    "cut_vertices",
    "edge_graph",
    "evaluate_segmentation",
    "face_to_vertex_labels",
    "fidelity_goodness",
    "hamming_distance",
    "human_baseline",
    "rand_index_error",
    "read_seg",
    "split_face_components",
    "target_n_segments",
]
