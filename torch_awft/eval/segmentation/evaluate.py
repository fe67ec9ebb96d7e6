"""Every segmentation metric of one model against its human segmentations, the leave-one-out
"Human" row, and the per-category aggregation (protocols §1.3–§1.4).

Layer eval (numpy / scipy).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from torch_awft.eval.geodesics import edge_graph
from torch_awft.eval.segmentation.cuts import average_radius, cut_discrepancy, split_face_components
from torch_awft.eval.segmentation.metrics import (
    _labels,
    consistency_errors,
    face_to_vertex_labels,
    fidelity_goodness,
    hamming_distance,
    rand_index_error,
)
from torch_awft.geometry.mesh.topology import face_areas

__all__ = ["METRIC_KEYS", "aggregate", "evaluate_segmentation", "human_baseline"]

#: Keys of :func:`evaluate_segmentation`, in report order.
METRIC_KEYS = (
    "fidelity", "goodness", "fidelity_face", "goodness_face", "fidelity_area", "goodness_area",
    "cd", "cd_paper", "hd", "rm", "rf", "ri", "gce", "lce", "gcef", "lcef",
)


class _MeshCtx(NamedTuple):
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    areas: NDArray[np.float64]
    graph: sp.csr_matrix
    radius: float


def _ctx(vertices: ArrayLike, faces: ArrayLike) -> _MeshCtx:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    return _MeshCtx(v, f, face_areas(v, f), edge_graph(v, f), average_radius(v, f))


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
