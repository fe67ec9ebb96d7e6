"""Functional maps between two shapes' isotropic Laplacian bases, ZoomOut refinement, point maps.

Layer 3 (numpy / scipy only, no torch): plain arrays in, plain arrays out, so the evaluation
package, the CLI and the learned pipeline all share these formulas.

Conventions (those of pyFM, Magnet et al., so that results can be compared one to one)
------------------------------------------------------------------------------------
A functional map ``C`` of shape ``(k_tgt, k_src)`` transfers functions from the *source*
shape to the *target*: the coefficients ``a`` of ``f = Φ_src a`` become ``C a`` on the target.
A point map goes the other way: :func:`point_map` returns, for every *target* vertex, the
source vertex it corresponds to (``p2p_ts``), because a vertex map ``T: target -> source``
induces ``C = Φ_tgt⁺ Π_T Φ_src`` (pull-back ``f ∘ T``).  To match every vertex of X to Y (the
direction of :mod:`torch_awft.eval.matching`), solve the map with ``source = Y`` and
``target = X``; :func:`match_shapes` does exactly that.

Energy (Ovsjanikov et al. 2012; Nogneng & Ovsjanikov 2017; Ren et al. 2018)
--------------------------------------------------------------------------
For descriptor coefficients ``A = Φ_srcᵀ M_src F_src`` (k_src, p) and ``B`` (k_tgt, p)::

    E(C) = ½ μ_d ‖C A − B‖²                           descriptor preservation
         + ½ μ_l Σ_ij mask_ij C_ij²                    Laplacian commutativity (diagonal)
         + ½ μ_c Σ_i ‖C D_i^src − D_i^tgt C‖²          descriptor commutativity
         + ½ μ_o Σ_i ‖C G_i^src − G_i^tgt C‖²          orientation preservation

``D_i = Φᵀ M diag(f_i) Φ`` (pointwise multiplication by descriptor ``i``) and ``G_i`` the
reduced operator of ``g ↦ ⟨n × ∇f_i, ∇g⟩`` (per face, averaged to the vertices).  ``E`` is a
quadratic in ``C``; with only the first two terms it separates per row of ``C`` and
:meth:`FmapProblem.solve` uses the per-row closed form, with the commutativity terms it
solves the ``(k_tgt k_src)²`` normal equations exactly (``k ≤ 50``) or runs L-BFGS.  The first
column of ``C`` (constant functions go to constants, scaled by √(area_tgt / area_src)) is
fixed, as in pyFM.

ZoomOut (Melzi et al. 2019)
---------------------------
:func:`zoomout` alternates point map ↔ functional map while growing ``k``;
:func:`zoomout_energy` is the paper's objective Σ_k (1/k) ‖C_kᵀ C_k − I_k‖², evaluated on the
point map for every size ``k`` of a schedule.

Modules
-------
The code lives by concern in :mod:`~torch_awft.spectral.operators` (per-shape terms and
:class:`SpectralShape`), :mod:`~torch_awft.spectral.energy` (the energy, its weights and
solvers), :mod:`~torch_awft.spectral.pointmaps` (point maps),
:mod:`~torch_awft.spectral.neighbours` (the nearest-neighbour kernel) and
:mod:`~torch_awft.spectral.zoomout`; this module holds the one-call pipeline
(:class:`FmapSettings`, :func:`match_shapes`) and re-exports the public names of the others.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._validation import Interval, Options, Satisfies, register, validate
from torch_awft.spectral.energy import FmapProblem, FmapWeights, fmap_problem
from torch_awft.spectral.neighbours import nearest_rows
from torch_awft.spectral.operators import (
    SpectralShape,
    descriptor_operators,
    laplacian_mask,
    mass_normalize_descriptors,
    orientation_operators,
    project,
    spectral_shape,
)
from torch_awft.spectral.pointmaps import fmap_from_point_map, point_map
from torch_awft.spectral.zoomout import sample_vertices, zoomout, zoomout_energy

__all__ = [
    "FmapProblem",
    "FmapSettings",
    "FmapWeights",
    "SpectralShape",
    "descriptor_operators",
    "fmap_problem",
    "fmap_from_point_map",
    "laplacian_mask",
    "mass_normalize_descriptors",
    "match_shapes",
    "nearest_rows",
    "orientation_operators",
    "point_map",
    "project",
    "sample_vertices",
    "spectral_shape",
    "zoomout",
    "zoomout_energy",
]


#: Names removed from this module, served with a DeprecationWarning: old name → new name.
#: ``normalize_descriptors`` (the L²(M) normalisation) was renamed so that the name belongs to
#: one meaning only, the per-column normalisation of :mod:`torch_awft.eval.matching`.
_DEPRECATED = {"normalize_descriptors": "mass_normalize_descriptors"}


def __getattr__(name: str):  # PEP 562: the old public names keep working, with a warning
    new = _DEPRECATED.get(name)
    if new is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"torch_awft.spectral.fmaps.{name} is deprecated: use {new} (same "
                  f"arguments); torch_awft.eval.matching.normalize_descriptors is the "
                  f"per-column normalisation of the matching metrics", DeprecationWarning,
                  stacklevel=2)
    return globals()[new]

SETTINGS_CONSTRAINTS = {
    "k": [Interval(int, 1, None)],
    "zoomout_to": [Interval(int, 1, None)],
    "zoomout_step": [Interval(int, 1, None)],
    "zoomout_samples": [Interval(int, 1, None), None],
    "zoomout_start": [Interval(int, 1, None), None],
    "zoomout_feature_weight": [Interval(float, 0, None)],
    "method": [Options(("auto", "rows", "exact", "lbfgs"))],
    "weights": [Satisfies(lambda w: isinstance(w, FmapWeights), "an FmapWeights",
                          examples=[{"descriptor": 1.0}])],
}


#: The settings only learned pipelines read (an axiomatic pipeline warns when they are set).
LEARNED_ONLY = ("zoomout_start", "zoomout_feature_weight")


@dataclass(frozen=True)
class FmapSettings:
    """The axiomatic pipeline: a ``k × k`` map from descriptors, then optionally ZoomOut.

    Defaults follow pyFM's README example (``K=30``, ``w_descr=1, w_lap=1e-1, w_dcomm=1``,
    ZoomOut in steps of 5); ZoomOut stops at 100 (the cached bases hold 200).

    Attributes
    ----------
    k : functional map size from the descriptors
    weights : energy weights (:class:`FmapWeights`)
    zoomout_to : final ZoomOut size
    zoomout_step : ZoomOut step
    zoomout_samples : ZoomOut iterates on this many target vertices (seeded uniform samples,
        :func:`~torch_awft.spectral.zoomout.sample_vertices`) when the target has more; the
        final point map covers every vertex. None (default): every vertex, as in the paper.
        For meshes of 10⁵ vertices, where each full iteration costs minutes.
    method : solver (:meth:`FmapProblem.solve`)
    zoomout_start : learned pipelines only: ZoomOut starts from the ``zoomout_start`` square
        map fitted to the network's point map (None, default: the network's own ``k``). The
        axiomatic pipeline starts from its ``k`` (and warns when this is set). On the FAUST_r
        validation shapes a start of 50 refined the shipped model's maps better than 30
        (README, "Deep functional maps").
    zoomout_feature_weight : learned pipelines only: the weight α of the network's features
        (unit rows) in each ZoomOut point-map step (``feature_weight`` of
        :func:`~torch_awft.spectral.zoomout.zoomout`; 0, default: the bases alone, as in the
        paper).
        Chosen on the FAUST_r validation shapes: 0.75, for the AWFT and the WKS model alike
        (README, "Deep functional maps").
    """

    k: int = 30
    weights: FmapWeights = FmapWeights()
    zoomout_to: int = 100
    zoomout_step: int = 5
    method: str = "auto"
    zoomout_samples: int | None = None
    zoomout_start: int | None = None
    zoomout_feature_weight: float = 0.0

    def __post_init__(self) -> None:
        validate(vars(self), SETTINGS_CONSTRAINTS, "FmapSettings")

    def zoomout_kwargs(self) -> dict[str, Any]:
        """The ZoomOut keywords of :func:`~torch_awft.nn.fmap_net.predict_map` /
        ``predict_shapes`` (how a learned pipeline refines the network's map)."""
        return {name: getattr(self, name) for name in (
            "zoomout_to", "zoomout_step", "zoomout_samples", *LEARNED_ONLY)}


def match_shapes(
    shape_x: SpectralShape,
    shape_y: SpectralShape,
    *,
    weights: FmapWeights = FmapWeights(),  # noqa: B008 (frozen dataclass)
    zoomout_to: int | None = None,
    zoomout_step: int = 5,
    method: str = "auto",
    return_fmap: bool = False,
    zoomout_samples: int | None = None,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For every vertex of X its match on Y, by a functional map (optionally ZoomOut-refined).

    The map is solved from Y (source) to X (target), so that its point map runs X -> Y
    (the convention of :mod:`torch_awft.spectral.maps`).

    Parameters
    ----------
    shape_x, shape_y : :func:`spectral_shape` of X and Y (same descriptor channels)
    weights : energy weights
    zoomout_to : final ZoomOut size (None: no refinement); needs that many eigenfunctions
    zoomout_step : ZoomOut step
    method : solver (:meth:`FmapProblem.solve`)
    return_fmap : also return the functional map ``C_yx`` behind the point map
    zoomout_samples : ZoomOut iterates on this many vertices of X when X has more
        (:attr:`FmapSettings.zoomout_samples`)

    Returns
    -------
    ndarray of shape (N_x,), int64
    C_yx : ndarray of shape (k_x, k_y), float64 (only with ``return_fmap``): the solved map,
        or ZoomOut's last one
    """
    if shape_x.coeffs.shape[1] != shape_y.coeffs.shape[1]:
        raise ValueError(f"descriptors differ in channels: {shape_x.coeffs.shape[1]} (X) and "
                         f"{shape_y.coeffs.shape[1]} (Y)")
    c_yx = fmap_problem(shape_y, shape_x, weights).solve(method)
    if zoomout_to is None:
        p2p = point_map(c_yx, shape_y.evecs, shape_x.evecs)
    else:
        samples = sample_vertices(shape_x.evecs.shape[0], zoomout_samples)
        c_yx, p2p = zoomout(c_yx, shape_y.evecs, shape_x.evecs, shape_x.mass,
                            k_final=zoomout_to, step=zoomout_step, samples=samples)
    return (p2p, c_yx) if return_fmap else p2p


register("FmapSettings", SETTINGS_CONSTRAINTS,
         lambda name, value: FmapSettings(**{name: value}))
