"""Probabilistic consensus segmentation of a mesh from per-vertex features (protocols §1.1–§1.2).

numpy/scipy only: no torch anywhere in the algorithm (the descriptors it consumes may come from
the torch side, :func:`torch_awft.nn.descriptors.compute_descriptor`, as plain numpy arrays).

The method is the consensus clustering of Rodolà, Rota Bulò, Cremers (SGP/CGF 2014), the ℓ2
member of the probabilistic evidence-accumulation family (Lourenço et al., Machine Learning
2015), as restated in ``shared/docs/protocols.md`` §1.2:

1. **Ensemble** — ``T`` base clusterings of the vertices (:class:`KMeansEnsemble`: k-means++
   and Lloyd on a random half of the feature columns, ``k_t`` uniform in ``{K..2K}``).
2. **Atoms** — vertices with identical label vectors over the ``T`` runs
   (:func:`ensemble_atoms`); weight = vertex count (or area).
3. **Co-association** — ``c̄_ij`` = fraction of runs in which atoms ``i`` and ``j`` share a
   label (:class:`CoAssociation`, stored as integer counts, ``c̄_ii = 1``).
4. **Objective** (:func:`consensus_objective`), with ``N_ij = w_i w_j``, ``C_ij = N_ij c̄_ij``::

       J(Y) = Σ_{i≠j} N_ij (y_iᵀy_j − c̄_ij)² + Σ_i N_ii (1 − 2 c̄_ii) ‖y_i‖²,

   each column ``y_i`` of ``Y (K, n_atoms)`` on the probability simplex.
5. **Solver** (:func:`solve_consensus`) — greedy (Gauss–Southwell) pairwise mass exchange on one
   simplex per iteration with the exact closed-form line search; every iterate stays on the
   simplices and ``J`` never increases (``J(α) = J(0) − 4γα + 2hα²`` with the step
   ``α = min(γ/h, Y_vi)``, or ``Y_vi`` when ``h ≤ 0``).
6. **Labels** — ``argmax_u Y_ui`` (ties: smallest ``u``), per-vertex confidence
   ``max_u Y_u,atom(v)``.

Entry points
------------
:func:`prepare_features`
    Column scaling of a raw descriptor matrix (protocols §1.1 open choice: per-column L2 norm,
    default; z-score; none).
:func:`consensus_segmentation`
    Features ``(N, D)`` → :class:`SegmentationResult` (vertex and face labels, confidence, soft
    assignments, objective history).
:func:`segment_mesh`
    Mesh + descriptor preset → :class:`SegmentationResult` (calls
    :func:`torch_awft.nn.descriptors.compute_descriptor`, then the two functions above).
:func:`render_segmentation`
    A PNG of a segmented mesh (matplotlib's Agg canvas, imported lazily).
:func:`torch_awft.cli.segment.run_segment`
    The ``torch-awft segment`` subcommand (its arguments and body live in :mod:`torch_awft.cli`).

Vertex → face labels
--------------------
A face takes the majority label of its three vertices; when the three labels differ it takes
the label of the vertex with the largest lumped area (``mass``; without ``mass``, the first
corner of the face). This is the face rule of protocols §1.3 (:func:`vertex_to_face_labels`).

Open choices (protocols §1.1–§1.2) — the default comes first
------------------------------------------------------------
* Column scaling: ``"l2"`` (divide each column by its Euclidean norm over vertices), ``"zscore"``,
  ``"none"`` (:func:`prepare_features`).
* Ensemble: ``T = 100`` k-means runs, k-means++ init, ≤ 100 Lloyd iterations, one restart,
  ``⌈D/2⌉`` random columns per run, ``k_t`` uniform in ``{K..2K}``, per-run seeds spawned from
  one master seed (:class:`KMeansEnsemble`; ``backend="scipy"`` uses ``scipy.cluster.vq.kmeans2``
  instead of the own vectorised k-means). Any callable ``(features, n_segments, seed_sequence)
  -> (T, N) int`` can be plugged in.
* Atom weights: ``"count"`` (number of vertices) or ``"area"`` (sum of lumped areas, rescaled so
  the weights sum to ``N``, which keeps the tolerance on the same scale as with counts).
* Solver updates: ``"sequential"`` (the exact greedy rule of the reference) or ``"batched"``
  (non-default; select the ``batch_size`` atoms of largest violation at once, then take exact
  steps on each in turn — a different trajectory, still monotone, recorded in ``params``).
* Confidence: ``"max"`` (probability of the chosen label) or ``"entropy"``
  (``1 − H(y)/log K``).
* Connectivity: ``"keep"`` (a label may cover several patches; the number of connected
  patches is reported as :attr:`SegmentationResult.n_components`) or ``"split"`` (each
  connected patch becomes its own segment).
* The number of segments ``K`` is the caller's (the PSB "ByModel" rule lives in
  :func:`torch_awft.eval.segmentation.target_n_segments`).

Modules: :mod:`._options` (option values and constraints), :mod:`.features`, :mod:`.ensemble`
(k-means and the base clusterings), :mod:`.atoms` (atoms, co-association), :mod:`.solver`
(objective, consensus solver), :mod:`.labels` (face labels, components), :mod:`.pipeline`
(:func:`consensus_segmentation`, :func:`segment_mesh`), :mod:`.render`; the command line is
:mod:`torch_awft.cli.segment`.
"""

from __future__ import annotations

from torch_awft.apps.segmentation._options import (
    CONFIDENCES,
    CONNECTIVITIES,
    SCALINGS,
    SOLVER_MODES,
    WEIGHTINGS,
)
from torch_awft.apps.segmentation.atoms import CoAssociation, ensemble_atoms
from torch_awft.apps.segmentation.ensemble import EnsembleGenerator, KMeansEnsemble, kmeans
from torch_awft.apps.segmentation.features import prepare_features
from torch_awft.apps.segmentation.labels import label_components, vertex_to_face_labels
from torch_awft.apps.segmentation.pipeline import (
    SegmentationResult,
    consensus_segmentation,
    segment_mesh,
)
from torch_awft.apps.segmentation.render import render_segmentation
from torch_awft.apps.segmentation.solver import SolverResult, consensus_objective, solve_consensus

__all__ = [
    "CONFIDENCES",
    "CONNECTIVITIES",
    "SCALINGS",
    "SOLVER_MODES",
    "WEIGHTINGS",
    "CoAssociation",
    "EnsembleGenerator",
    "KMeansEnsemble",
    "SegmentationResult",
    "SolverResult",
    "consensus_objective",
    "consensus_segmentation",
    "ensemble_atoms",
    "kmeans",
    "label_components",
    "prepare_features",
    "render_segmentation",
    "segment_mesh",
    "solve_consensus",
    "vertex_to_face_labels",
]
