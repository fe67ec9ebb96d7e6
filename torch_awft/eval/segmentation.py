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
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components, dijkstra

from torch_awft.eval.geodesics import edge_graph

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

log = logging.getLogger(__name__)

#: PSB "ByCategory" segment counts of the eight AWFT categories (protocols §1.2 step 7).
PSB_BY_CATEGORY: dict[str, int] = {
    "airplane": 6, "ant": 11, "octopus": 9, "teddy": 8,
    "hand": 6, "plier": 5, "fish": 8, "bird": 5,
}
#: PSB "ByDataset" segment count.
PSB_BY_DATASET = 7

#: Keys of :func:`evaluate_segmentation`, in report order.
METRIC_KEYS = (
    "fidelity", "goodness", "fidelity_face", "goodness_face", "fidelity_area", "goodness_area",
    "cd", "cd_paper", "hd", "rm", "rf", "ri", "gce", "lce", "gcef", "lcef",
)


def _labels(x: ArrayLike, name: str) -> NDArray[np.int64]:
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D label array, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.mod(a, 1) == 0):
            raise ValueError(f"{name} must hold integer labels")
    return a.astype(np.int64)


def _pair(s1: ArrayLike, s2: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    a, b = _labels(s1, "s1"), _labels(s2, "s2")
    if a.shape != b.shape:
        raise ValueError(f"segmentations differ in size: {a.size} vs {b.size}")
    if a.size == 0:
        raise ValueError("empty segmentations")
    return a, b


def read_seg(path: str | os.PathLike, n_faces: int | None = None) -> NDArray[np.int64]:
    """Read a PSB ``.seg`` file: one integer label per line, in face order; ``(F,) int64``.

    Raises ``ValueError`` naming the file when it is unreadable or (with ``n_faces``) has the
    wrong number of lines.
    """
    p = Path(path)
    try:
        lab = np.loadtxt(p, dtype=np.int64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p}: cannot read segmentation ({exc})") from None
    if n_faces is not None and lab.size != n_faces:
        raise ValueError(f"{p}: {lab.size} labels for a mesh with {n_faces} faces")
    return lab


# --------------------------------------------------------------------------------------------
# Label transfer
# --------------------------------------------------------------------------------------------


def face_to_vertex_labels(
    face_labels: ArrayLike, faces: ArrayLike, face_areas: ArrayLike, n_vertices: int
) -> NDArray[np.int64]:
    """Vertex labels from face labels: the label of the largest incident area (protocols §1.3).

    Ties go to the lowest label; a vertex no face uses gets label ``-1``.

    Parameters
    ----------
    face_labels : (F,) int
    faces : (F, 3) int
    face_areas : (F,) float
    n_vertices : N

    Returns
    -------
    (N,) int64, values from ``face_labels`` (or ``-1``)
    """
    fl = _labels(face_labels, "face_labels")
    f = np.asarray(faces, dtype=np.int64)
    ar = np.asarray(face_areas, dtype=np.float64)
    uniq, inv = np.unique(fl, return_inverse=True)
    acc = sp.coo_matrix(
        (np.repeat(ar, 3), (f.ravel(), np.repeat(inv, 3))), shape=(n_vertices, uniq.size)
    ).toarray()  # sums duplicates
    out = uniq[np.argmax(acc, axis=1)]  # first maximum = lowest label
    out[acc.max(axis=1) <= 0] = -1
    return out


# --------------------------------------------------------------------------------------------
# Set-overlap metrics
# --------------------------------------------------------------------------------------------


def contingency(
    s1: ArrayLike, s2: ArrayLike, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Overlap matrix ``M[i, j] = μ(S1_i ∩ S2_j)``, ``(n1, n2)`` float64.

    Rows/columns follow the sorted distinct labels of ``s1``/``s2``; ``μ`` counts points, or
    sums ``weights (P,)``.
    """
    a, b = _pair(s1, s2)
    ua, ia = np.unique(a, return_inverse=True)
    ub, ib = np.unique(b, return_inverse=True)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    if w is not None and w.shape != a.shape:
        raise ValueError(f"weights must have shape {a.shape}, got {w.shape}")
    m = np.bincount(ia * ub.size + ib, weights=w, minlength=ua.size * ub.size)
    return m.reshape(ua.size, ub.size).astype(np.float64)


def fidelity_goodness(
    pred: ArrayLike,
    gt: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    segment_weighting: str = "uniform",
) -> tuple[float, float]:
    """Fidelity and Goodness of the AWFT paper (§5.1; protocols §1.3).

    ``Fid = mean_j max_i μ(S_i ∩ H_j) / μ(H_j)`` over the ground-truth segments ``H_j``;
    ``Good = mean_i max_j μ(S_i ∩ H_j) / μ(S_i)`` over the computed segments ``S_i``.

    Parameters
    ----------
    pred : (P,) int, the method's labels ``S`` (per vertex or per face)
    gt : (P,) int, the ground truth ``H`` on the same points
    weights : (P,) float, optional point weights for ``μ`` (default: counts)
    segment_weighting : ``"uniform"`` (default, the paper's mean over segments) or ``"size"``
        (means weighted by ``μ`` of the segment, i.e. ``Σ_j max_i μ(S_i∩H_j) / μ(total)``)

    Returns
    -------
    (fidelity, goodness), floats in (0, 1]; both 1 when ``pred`` and ``gt`` agree up to a
    renaming of labels.
    """
    if segment_weighting not in ("uniform", "size"):
        raise ValueError(f"segment_weighting must be 'uniform' or 'size', got "
                         f"{segment_weighting!r}")
    m = contingency(pred, gt, weights)
    size_h, size_s = m.sum(axis=0), m.sum(axis=1)
    best_h, best_s = m.max(axis=0), m.max(axis=1)
    if segment_weighting == "uniform":
        keep_h, keep_s = size_h > 0, size_s > 0  # zero-weight segments carry no points
        fid = float(np.mean(best_h[keep_h] / size_h[keep_h]))
        good = float(np.mean(best_s[keep_s] / size_s[keep_s]))
    else:
        total = m.sum()
        fid, good = float(best_h.sum() / total), float(best_s.sum() / total)
    return fid, good


def rand_index_error(s1: ArrayLike, s2: ArrayLike, *, psb_exact: bool = False) -> float:
    """``1 − RI`` on face counts (the PSB column; protocols §1.4).

    ``(Σ_i C(n_i,2) + Σ_j C(m_j,2) − 2 Σ_ij C(n_ij,2)) / C(N,2)``: the fraction of face pairs on
    which the two segmentations disagree about "same segment". ``psb_exact=True`` uses the C
    code's denominator ``N·⌊(N−1)/2⌋`` (relative effect < 1e-4). 0 for ``N = 1``.
    """
    m = contingency(s1, s2)
    n = float(m.sum())
    if n < 2:
        return 0.0

    def c2(x: NDArray) -> float:
        return float(np.sum(x * (x - 1.0)) / 2.0)

    num = c2(m.sum(axis=1)) + c2(m.sum(axis=0)) - 2.0 * c2(m)
    den = n * ((int(n) - 1) // 2) if psb_exact else n * (n - 1.0) / 2.0
    return num / den if den > 0 else 0.0


class Hamming(NamedTuple):
    """Hamming distance ``hd = (rm + rf) / 2``; missing rate ``rm``, false-alarm rate ``rf``."""

    hd: float
    rm: float
    rf: float


def hamming_distance(s1: ArrayLike, s2: ArrayLike, face_areas: ArrayLike | None) -> Hamming:
    """Hamming distance of Huang & Dom with face areas, as the PSB code (protocols §1.4).

    ``Rm = Σ_j [μ(S2_j) − max_i μ(S2_j ∩ S1_i)] / A`` (human segments not covered by their best
    algorithm segment), ``Rf`` the same with the roles swapped, ``HD = (Rm + Rf)/2``.
    ``face_areas=None`` uses face counts (the samesh variant; not the PSB's numbers).
    """
    m = contingency(s1, s2, face_areas)
    total = float(m.sum())
    if total <= 0:
        raise ValueError("total area is zero")
    rm = (total - float(m.max(axis=0).sum())) / total
    rf = (total - float(m.max(axis=1).sum())) / total
    return Hamming(0.5 * (rm + rf), rm, rf)


def consistency_errors(
    s1: ArrayLike, s2: ArrayLike, face_areas: ArrayLike | None = None
) -> tuple[float, float]:
    """Global and Local Consistency Errors of Martin et al. 2001, as the PSB code.

    Per face ``E12(f) = 1 − μ(R1(f) ∩ R2(f)) / μ(R1(f))`` and ``E21`` alike;
    ``GCE = min(Σ E12, Σ E21) / N``, ``LCE = Σ min(E12, E21) / N`` with ``N`` faces. With
    ``face_areas`` ``μ`` is area inside ``E`` but the mean stays uniform over faces (the PSB's
    plotted "GCE/LCE"); with ``None`` ``μ`` is the face count ("GCEf/LCEf"). Both are 0 when
    either segmentation has one segment or one segment per face.

    Returns
    -------
    (gce, lce)
    """
    a, b = _pair(s1, s2)
    n_faces = a.size
    counts = contingency(a, b)
    n1, n2 = counts.shape
    if n1 in (1, n_faces) or n2 in (1, n_faces):
        return 0.0, 0.0
    mu = counts if face_areas is None else contingency(a, b, face_areas)
    with np.errstate(divide="ignore", invalid="ignore"):
        e12 = 1.0 - mu / mu.sum(axis=1, keepdims=True)
        e21 = 1.0 - mu / mu.sum(axis=0, keepdims=True)
    e12 = np.nan_to_num(e12)
    e21 = np.nan_to_num(e21)
    gce = min(float((e12 * counts).sum()), float((e21 * counts).sum())) / n_faces
    lce = float((np.minimum(e12, e21) * counts).sum()) / n_faces
    return gce, lce


# --------------------------------------------------------------------------------------------
# Cut discrepancy
# --------------------------------------------------------------------------------------------


class _EdgeFaces(NamedTuple):
    edges: NDArray[np.int64]  # (E, 2) vertex pairs of every edge (sorted pair)
    starts: NDArray[np.int64]  # (E,) offset of each edge's face group in `faces_by_edge`
    inner: NDArray[np.bool_]  # (E,) edge has at least two faces (not a boundary edge)
    faces_by_edge: NDArray[np.int64]  # (3F,) face ids grouped by edge


def _edge_faces(faces: NDArray[np.int64], n_vertices: int) -> _EdgeFaces:
    f = faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    fid = np.tile(np.arange(f.shape[0]), 3)
    key = e[:, 0] * n_vertices + e[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    count = np.diff(np.r_[starts, ks.size])
    return _EdgeFaces(e[order[starts]], starts, count >= 2, fid[order])


def cut_vertices(
    faces: ArrayLike, face_labels: ArrayLike, n_vertices: int, _edges: _EdgeFaces | None = None
) -> NDArray[np.int64]:
    """Sorted ids of the cut vertices: endpoints of interior edges whose faces' labels differ.

    Boundary edges (one face) are never cuts; a non-manifold edge is a cut when its faces do not
    all share one label.
    """
    f = np.asarray(faces, dtype=np.int64)
    lab = _labels(face_labels, "face_labels")
    ef = _edge_faces(f, n_vertices) if _edges is None else _edges
    fl = lab[ef.faces_by_edge]
    lo = np.minimum.reduceat(fl, ef.starts)
    hi = np.maximum.reduceat(fl, ef.starts)
    return np.unique(ef.edges[ef.inner & (lo != hi)].ravel())


def split_face_components(face_labels: ArrayLike, faces: ArrayLike) -> NDArray[np.int64]:
    """Give every edge-connected patch of equally labelled faces its own label.

    The PSB's ``segPreprocess`` does this to an algorithm's segmentation before evaluation
    (faces are connected through shared edges); every human segmentation of the eight AWFT
    categories already has one patch per label. New labels ``0..m-1`` are ordered by the
    original label, then by the first face of the patch.

    Returns
    -------
    (F,) int64
    """
    f = np.asarray(faces, dtype=np.int64)
    lab = _labels(face_labels, "face_labels")
    nf = f.shape[0]
    ef = _edge_faces(f, int(f.max()) + 1)
    st = ef.starts[ef.inner]
    a, b = ef.faces_by_edge[st], ef.faces_by_edge[st + 1]  # first two faces of each edge
    keep = lab[a] == lab[b]
    adj = sp.coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(nf, nf))
    n_comp, comp = connected_components(adj.tocsr(), directed=False)
    first = np.full(n_comp, nf, dtype=np.int64)
    np.minimum.at(first, comp, np.arange(nf))
    order = np.lexsort((first, lab[first]))
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    return rank[comp]


def average_radius(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Area-weighted mean distance of face centroids to the area-weighted surface centroid."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    ar = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cen = tri.mean(axis=1)
    c0 = (ar[:, None] * cen).sum(axis=0) / ar.sum()
    return float((ar * np.linalg.norm(cen - c0, axis=1)).sum() / ar.sum())


def cut_discrepancy(
    vertices: ArrayLike,
    faces: ArrayLike,
    s1: ArrayLike,
    s2: ArrayLike,
    *,
    variant: str = "psb",
    graph: sp.csr_matrix | None = None,
    radius: float | None = None,
) -> float:
    """Cut Discrepancy between two face segmentations (protocols §1.4).

    ``d_G(p, C)`` is the shortest-path distance along mesh edges (Euclidean edge lengths) from
    vertex ``p`` to the nearest cut vertex of ``C`` — an approximation of the geodesic distance,
    the same the PSB code uses; one multi-source Dijkstra per direction.

    * ``variant="psb"`` (default): ``[Σ_{p∈C1} d_G(p,C2) + Σ_{p∈C2} d_G(p,C1)] /
      ((|C1|+|C2|) r̄)``, the pooled mean of the PSB code;
    * ``variant="paper"``: ``[mean_{p∈C1} d_G(p,C2) + mean_{p∈C2} d_G(p,C1)] / r̄`` (Chen et al.).

    ``r̄`` is :func:`average_radius`. Returns ``nan`` when either segmentation has no cut. Cut
    vertices that cannot reach the other cut (another connected component) are left out of the
    means; ``nan`` if none can.

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    s1, s2 : (F,) int, face labels
    variant : ``"psb"`` or ``"paper"``
    graph : optional precomputed :func:`edge_graph`
    radius : optional precomputed :func:`average_radius`
    """
    if variant not in ("psb", "paper"):
        raise ValueError(f"variant must be 'psb' or 'paper', got {variant!r}")
    a, b = _pair(s1, s2)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = v.shape[0]
    ef = _edge_faces(f, n)
    c1, c2 = cut_vertices(f, a, n, ef), cut_vertices(f, b, n, ef)
    if c1.size == 0 or c2.size == 0:
        return float("nan")
    g = edge_graph(v, f) if graph is None else graph
    r = average_radius(v, f) if radius is None else radius
    d_to_c2 = dijkstra(g, directed=False, indices=c2, min_only=True)[c1]
    d_to_c1 = dijkstra(g, directed=False, indices=c1, min_only=True)[c2]
    d_to_c2 = d_to_c2[np.isfinite(d_to_c2)]
    d_to_c1 = d_to_c1[np.isfinite(d_to_c1)]
    if d_to_c1.size == 0 or d_to_c2.size == 0:
        return float("nan")
    if variant == "psb":
        return float((d_to_c2.sum() + d_to_c1.sum()) / ((d_to_c2.size + d_to_c1.size) * r))
    return float((d_to_c2.mean() + d_to_c1.mean()) / r)


# --------------------------------------------------------------------------------------------
# Per-model evaluation and aggregation
# --------------------------------------------------------------------------------------------


class _MeshCtx(NamedTuple):
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    areas: NDArray[np.float64]
    graph: sp.csr_matrix
    radius: float


def _ctx(vertices: ArrayLike, faces: ArrayLike) -> _MeshCtx:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    ar = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return _MeshCtx(v, f, ar, edge_graph(v, f), average_radius(v, f))


def _pair_metrics(
    ctx: _MeshCtx,
    pred_f: NDArray[np.int64],
    pred_v: NDArray[np.int64],
    gt_f: NDArray[np.int64],
    pred_psb: NDArray[np.int64] | None = None,
) -> dict[str, float]:
    n = ctx.vertices.shape[0]
    gt_v = face_to_vertex_labels(gt_f, ctx.faces, ctx.areas, n)
    used = gt_v >= 0
    out: dict[str, float] = {}
    out["fidelity"], out["goodness"] = fidelity_goodness(pred_v[used], gt_v[used])
    out["fidelity_face"], out["goodness_face"] = fidelity_goodness(pred_f, gt_f)
    out["fidelity_area"], out["goodness_area"] = fidelity_goodness(
        pred_f, gt_f, ctx.areas, segment_weighting="size"
    )
    if pred_psb is not None:  # the PSB metrics on the component-split prediction
        pred_f = pred_psb
    out["cd"] = cut_discrepancy(ctx.vertices, ctx.faces, pred_f, gt_f, graph=ctx.graph,
                                radius=ctx.radius)
    out["cd_paper"] = cut_discrepancy(ctx.vertices, ctx.faces, pred_f, gt_f, variant="paper",
                                      graph=ctx.graph, radius=ctx.radius)
    out["hd"], out["rm"], out["rf"] = hamming_distance(pred_f, gt_f, ctx.areas)
    out["ri"] = rand_index_error(pred_f, gt_f)
    out["gce"], out["lce"] = consistency_errors(pred_f, gt_f, ctx.areas)
    out["gcef"], out["lcef"] = consistency_errors(pred_f, gt_f)
    return out


def _mean_dicts(rows: Sequence[Mapping[str, float]]) -> dict[str, float]:
    out = {}
    for k in rows[0]:
        vals = np.array([r[k] for r in rows], dtype=np.float64)
        out[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    return out


def evaluate_segmentation(
    vertices: ArrayLike,
    faces: ArrayLike,
    pred_face_labels: ArrayLike,
    humans: Sequence[ArrayLike],
    *,
    pred_vertex_labels: ArrayLike | None = None,
    split_components: bool = False,
) -> dict[str, float]:
    """Every metric of one model, averaged over its human segmentations (protocols §1.3–§1.4).

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    pred_face_labels : (F,) int, the algorithm's face labels (S1)
    humans : sequence of (F,) int, the human segmentations (S2)
    pred_vertex_labels : (N,) int, optional
        The algorithm's own vertex labels for the vertex Fidelity/Goodness; default: derived
        from the face labels by :func:`face_to_vertex_labels`.
    split_components : bool
        Score the PSB metrics (CD, HD/Rm/Rf, RI, GCE/LCE) on
        :func:`split_face_components` of the prediction, as the PSB's ``segPreprocess`` does
        (default False: the labels as they are, protocols §1.2 step 6). Fidelity/Goodness always
        use the labels as they are.

    Returns
    -------
    dict with the keys of :data:`METRIC_KEYS` (means over the human segmentations; an
    undefined CD is skipped, ``nan`` if undefined for all), plus ``n_humans``,
    ``n_segments`` (of the prediction) and ``n_segments_human`` (mean).
    """
    ctx = _ctx(vertices, faces)
    nf = ctx.faces.shape[0]
    pred_f = _labels(pred_face_labels, "pred_face_labels")
    if pred_f.size != nf:
        raise ValueError(f"pred_face_labels has {pred_f.size} entries for {nf} faces")
    if pred_vertex_labels is None:
        pred_v = face_to_vertex_labels(pred_f, ctx.faces, ctx.areas, ctx.vertices.shape[0])
    else:
        pred_v = _labels(pred_vertex_labels, "pred_vertex_labels")
    if not humans:
        raise ValueError("no human segmentations given")
    pred_psb = split_face_components(pred_f, ctx.faces) if split_components else None
    rows = []
    for j, h in enumerate(humans):
        hf = _labels(h, f"humans[{j}]")
        if hf.size != nf:
            raise ValueError(f"humans[{j}] has {hf.size} labels for {nf} faces")
        rows.append(_pair_metrics(ctx, pred_f, pred_v, hf, pred_psb))
    out = _mean_dicts(rows)
    out["n_humans"] = float(len(humans))
    out["n_segments"] = float(np.unique(pred_f).size)
    if pred_psb is not None:
        out["n_segments_split"] = float(np.unique(pred_psb).size)
    out["n_segments_human"] = float(np.mean([np.unique(np.asarray(h)).size for h in humans]))
    return out


def human_baseline(
    vertices: ArrayLike, faces: ArrayLike, humans: Sequence[ArrayLike]
) -> dict[str, float]:
    """Leave-one-out scores among the human segmentations of one model ("Human" row).

    Each human segmentation in turn plays S1 against all the others (S2); the per-S1 means are
    averaged. Needs at least two segmentations.
    """
    if len(humans) < 2:
        raise ValueError("human_baseline needs at least two human segmentations")
    ctx = _ctx(vertices, faces)
    n = ctx.vertices.shape[0]
    per = []
    for j, h in enumerate(humans):
        hf = _labels(h, f"humans[{j}]")
        hv = face_to_vertex_labels(hf, ctx.faces, ctx.areas, n)
        rows = [_pair_metrics(ctx, hf, hv, _labels(o, "human")) for k, o in enumerate(humans)
                if k != j]
        per.append(_mean_dicts(rows))
    out = _mean_dicts(per)
    out["n_humans"] = float(len(humans))
    out["n_segments"] = out["n_segments_human"] = float(
        np.mean([np.unique(np.asarray(h)).size for h in humans])
    )
    return out


def aggregate(
    rows: Iterable[Mapping[str, Any]],
    metrics: Sequence[str] = METRIC_KEYS,
    *,
    group: str = "category",
) -> dict[str, dict[str, float]]:
    """Per-group means over models, then ``"mean"`` = mean of the group values.

    Parameters
    ----------
    rows : one mapping per model with ``group`` and metric keys (e.g. CSV rows)
    metrics : metric keys to aggregate
    group : the grouping key

    Returns
    -------
    ``{group_value: {metric: mean}, ..., "mean": {metric: mean over groups}}`` plus
    ``"n_models"`` per group; ``nan`` entries are skipped (undefined CD). With 20 models in
    every category the overall mean equals the PSB's mean over all models.
    """
    by: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by.setdefault(str(r[group]), []).append(r)
    out: dict[str, dict[str, float]] = {}
    for g, rs in by.items():
        d = {}
        for m in metrics:
            vals = np.array([float(r[m]) for r in rs if m in r and r[m] not in ("", None)])
            vals = vals[np.isfinite(vals)]
            d[m] = float(vals.mean()) if vals.size else float("nan")
        d["n_models"] = float(len(rs))
        out[g] = d
    if out:
        mean = {}
        for m in metrics:
            vals = np.array([out[g][m] for g in out])
            vals = vals[np.isfinite(vals)]
            mean[m] = float(vals.mean()) if vals.size else float("nan")
        mean["n_models"] = float(sum(out[g]["n_models"] for g in out))
        out["mean"] = mean
    return out


def target_n_segments(
    humans: Sequence[ArrayLike], rule: str = "by_model", category: str | None = None
) -> int:
    """The number of segments the PSB gives an algorithm (protocols §1.2 step 7).

    * ``"by_model"`` (default): the most common segment count among the model's human
      segmentations; ties go to the count closest to their median (then to the smaller);
    * ``"by_category"``: :data:`PSB_BY_CATEGORY` of ``category``;
    * ``"by_dataset"``: 7.

    (The benchmark's "BySegmentation" rule — one run per human count — is handled by the
    caller, e.g. ``benchmarks/segmentation_psb.py``.)
    """
    if rule == "by_dataset":
        return PSB_BY_DATASET
    if rule == "by_category":
        if category not in PSB_BY_CATEGORY:
            raise ValueError(f"no ByCategory count for category {category!r}")
        return PSB_BY_CATEGORY[category]
    if rule != "by_model":
        raise ValueError(f"rule must be 'by_model', 'by_category' or 'by_dataset', got {rule!r}")
    counts = [int(np.unique(np.asarray(h)).size) for h in humans]
    if not counts:
        raise ValueError("no human segmentations given")
    freq = Counter(counts)
    top = max(freq.values())
    modes = sorted(c for c, k in freq.items() if k == top)
    med = float(np.median(counts))
    return min(modes, key=lambda c: (abs(c - med), c))
