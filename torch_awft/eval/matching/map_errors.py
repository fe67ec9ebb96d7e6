"""Geodesic errors of a vertex map: CQC, mean error and the symmetric flip rate (protocols §3.5).

Layer eval (numpy); the geodesics come from :mod:`torch_awft.eval.geodesics`.  Errors are
measured from the ground-truth side, ``e(x) = d_Y(T(x), π(x)) / Z_Y``, with the per-map
symmetric variant (default) or the point-wise lenient one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Options, validate
from torch_awft.eval.geodesics import as_geodesic

__all__ = [
    "CQC_THRESHOLDS",
    "SYMMETRIC_MODES",
    "GeodesicErrors",
    "cqc",
    "cqc_auc",
    "cqc_curve",
    "geodesic_errors",
    "mean_geodesic_error",
    "pair_errors",
    "symmetric_flip_rate",
]

#: CQC thresholds r = 0:0.001:0.30 (protocols §3.5), 301 values.
CQC_THRESHOLDS: NDArray[np.float64] = np.round(np.arange(301) * 0.001, 3)
#: Symmetric CQC variants (§3.5): per map (default) or point-wise minimum (lenient).
SYMMETRIC_MODES = ("per_map", "pointwise")


@dataclass(frozen=True)
class GeodesicErrors:
    """Normalised geodesic errors of a map (protocols §3.5).

    Attributes
    ----------
    exact : ndarray of shape (q,), float64
        e(x) = d_Y(T(x), π(x)) / Z_Y.
    mirrored : ndarray of shape (q,), float64, or None
        e_s(x) = d_Y(T(x), s_Y(π(x))) / Z_Y.
    mirror_gap : ndarray of shape (q,), float64, or None
        d_Y(π(x), s_Y(π(x))) / Z_Y, for the flip-rate exclusion.
    """

    exact: NDArray[np.float64]
    mirrored: NDArray[np.float64] | None = None
    mirror_gap: NDArray[np.float64] | None = None

    def _need_sym(self) -> None:
        if self.mirrored is None:
            raise ValueError("symmetric errors need gt_sym")

    @property
    def map_flipped(self) -> bool:
        """Whether the mirrored ground truth s_Y∘π has the lower mean error (per-map rule)."""
        self._need_sym()
        return bool(np.mean(self.mirrored) < np.mean(self.exact))

    def symmetric(self, mode: str = "per_map") -> NDArray[np.float64]:
        """Symmetric errors: ``"per_map"`` (default) the errors against whichever of π and
        s_Y∘π has the lower mean; ``"pointwise"`` (lenient) min(e(x), e_s(x))."""
        validate({"symmetric": mode}, {"symmetric": [Options(SYMMETRIC_MODES)]},
                 "GeodesicErrors")
        self._need_sym()
        if mode == "pointwise":
            return np.minimum(self.exact, self.mirrored)
        return self.mirrored if self.map_flipped else self.exact

    def flip_rate(self, exclusion: float = 0.1) -> float:
        """Fraction of queries with e_s(x) < e(x) among those whose true match lies at least
        ``exclusion`` · Z_Y from its mirror image (NaN when none qualifies)."""
        self._need_sym()
        keep = self.mirror_gap >= exclusion
        if not keep.any():
            return float("nan")
        return float(np.mean(self.mirrored[keep] < self.exact[keep]))


def _check_normaliser(z: float) -> float:
    z = float(z)
    if not np.isfinite(z) or z <= 0:
        raise ValueError(f"normaliser must be a positive finite number, got {z}")
    return z


def pair_errors(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    gt_sym: ArrayLike | None = None,
) -> GeodesicErrors:
    """Geodesic errors of a map against π (and s_Y∘π), normalised by Z_Y.

    Parameters
    ----------
    matches : ndarray of shape (q,), int
        T(x), the matched target vertex of each query (e.g. :func:`nearest_neighbours`).
    gt : ndarray of shape (q,), int
        π(x).
    geodesic : GeodesicLookup (e.g. :class:`~torch_awft.eval.geodesics.GeodesicSolver`),
        (m, m) ndarray or callable ``f(a, b) -> d(a_i, b_i)``
        Geodesics of Y; distances are computed from the ground-truth side (rows of π(x) and
        s_Y(π(x)), the same for every method).
    normaliser : float
        Z_Y (√A_Y by default in the protocols; see :func:`~torch_awft.eval.geodesics.normaliser`).
    gt_sym : ndarray of shape (q,), int, optional
        s_Y(π(x)).

    Returns
    -------
    GeodesicErrors
    """
    z = _check_normaliser(normaliser)
    mt = np.asarray(matches, dtype=np.int64)
    g = np.asarray(gt, dtype=np.int64)
    if mt.shape != g.shape or mt.ndim != 1:
        raise ValueError(
            f"matches and gt must be ndarrays of shape (q,), got {mt.shape}, {g.shape}"
        )
    lookup = as_geodesic(geodesic)
    if gt_sym is None:
        lookup.prefetch(g)
        return GeodesicErrors(lookup.pairwise(g, mt) / z)
    s = np.asarray(gt_sym, dtype=np.int64)
    if s.shape != g.shape:
        raise ValueError(f"gt_sym must have shape {g.shape}, got {s.shape}")
    lookup.prefetch(np.concatenate([g, s]))  # one source set (prefetch takes the unique ones)
    return GeodesicErrors(
        lookup.pairwise(g, mt) / z, lookup.pairwise(s, mt) / z, lookup.pairwise(g, s) / z
    )


def geodesic_errors(
    matches: ArrayLike, gt: ArrayLike, geodesic: Any, normaliser: float = 1.0
) -> NDArray[np.float64]:
    """e(x) = d_Y(T(x), π(x)) / Z_Y, ndarray of shape (q,), float64 (see :func:`pair_errors`)."""
    return pair_errors(matches, gt, geodesic, normaliser).exact


def cqc_curve(errors: ArrayLike, thresholds: ArrayLike | None = None) -> NDArray[np.float64]:
    """CQC(r) = fraction of errors ≤ r.

    Parameters
    ----------
    errors : ndarray of shape (q,), float
    thresholds : ndarray of shape (r,), float, optional
        :data:`CQC_THRESHOLDS` (0:0.001:0.30) by default.

    Returns
    -------
    ndarray of shape (r,), float64
    """
    e = np.sort(np.asarray(errors, np.float64).ravel())
    t = CQC_THRESHOLDS if thresholds is None else np.asarray(thresholds, np.float64)
    if e.size == 0:
        raise ValueError("no errors")
    return np.searchsorted(e, t, side="right") / e.size


def cqc_auc(thresholds: ArrayLike, curve: ArrayLike, r_max: float = 0.25) -> float:
    """Area under a CQC curve on [0, r_max] divided by r_max (protocols §3.5; in [0, 1])."""
    t, c = np.asarray(thresholds, np.float64), np.asarray(curve, np.float64)
    if t[0] > 0 or t[-1] < r_max - 1e-12:
        raise ValueError(f"thresholds must span [0, {r_max}], got [{t[0]}, {t[-1]}]")
    keep = t <= r_max + 1e-12
    t, c = t[keep], c[keep]
    return float(np.sum(np.diff(t) * (c[1:] + c[:-1]) * 0.5) / r_max)


def cqc(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    thresholds: ArrayLike | None = None,
    gt_sym: ArrayLike | None = None,
    symmetric: str = "per_map",
) -> NDArray[np.float64]:
    """Correspondence quality characteristic of a map (protocols §3.5).

    Without ``gt_sym`` the asymmetric curve of e(x); with ``gt_sym`` the symmetric one:
    ``symmetric="per_map"`` (default) uses s_Y∘π for the whole pair when its mean error is
    lower, ``"pointwise"`` (lenient, report under its own label) min(e(x), e_s(x)).

    Parameters
    ----------
    matches, gt, geodesic, normaliser, gt_sym : see :func:`pair_errors`.
    thresholds : ndarray of shape (r,), optional; :data:`CQC_THRESHOLDS` by default.

    Returns
    -------
    ndarray of shape (r,), float64
    """
    err = pair_errors(matches, gt, geodesic, normaliser, gt_sym)
    e = err.exact if gt_sym is None else err.symmetric(symmetric)
    return cqc_curve(e, thresholds)


def mean_geodesic_error(
    matches: ArrayLike,
    gt: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    gt_sym: ArrayLike | None = None,
    symmetric: str = "per_map",
) -> float:
    """Mean of e(x) over the queries (the symmetric variant with ``gt_sym``, see :func:`cqc`)."""
    err = pair_errors(matches, gt, geodesic, normaliser, gt_sym)
    return float(np.mean(err.exact if gt_sym is None else err.symmetric(symmetric)))


def symmetric_flip_rate(
    matches: ArrayLike,
    gt: ArrayLike,
    gt_sym: ArrayLike,
    geodesic: Any,
    normaliser: float = 1.0,
    *,
    exclusion: float = 0.1,
) -> float:
    """Fraction of queries matched nearer to the mirror image than to the truth (§3.5).

    Counts e_s(x) < e(x) among the queries whose true match is at least ``exclusion`` · Z_Y
    (default 0.1) from its mirror image, d_Y(π(x), s_Y(π(x))) ≥ 0.1 Z_Y, which excludes points
    near the symmetry plane. NaN when no query qualifies.
    """
    return pair_errors(matches, gt, geodesic, normaliser, gt_sym).flip_rate(exclusion)
