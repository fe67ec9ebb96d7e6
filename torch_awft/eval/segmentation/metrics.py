"""Label transfer and the set-overlap metrics of two segmentations: Fidelity / Goodness (AWFT
Table 1), Rand index, Hamming distance, GCE / LCE (protocols §1.3–§1.4).

Layer eval (numpy / scipy on label arrays).  Labels are per face ``(F,) int`` unless a name says
``vertex``; ``S1`` is the segmentation evaluated, ``S2`` the reference.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Hamming",
    "consistency_errors",
    "contingency",
    "face_to_vertex_labels",
    "fidelity_goodness",
    "hamming_distance",
    "rand_index_error",
]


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
