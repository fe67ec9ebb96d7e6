"""The learned functional-map model: DiffusionNet features → regularised functional maps
(GeomFmaps / ULRSSM style), with selectable input channels.

Layer 4 (torch).  For a pair of shapes X (N_x vertices) and Y (N_y vertices)::

    input (N, C) ─standardise─▶ DiffusionNet ─▶ feat (N, D) ──Φᵀ M──▶ A (K, D)
    A_x, A_y, λ_x, λ_y ──FunctionalMapLayer──▶ C_xy (K, K)  (and C_yx: bidirectional)
    feat_x, feat_y ──softmax(⟨f̂_y, f̂_x⟩ / T)──▶ soft point map Π_yx (coupled to C_xy)
    test time: point map X → Y by nearest features (optionally refined by ZoomOut)

* :func:`regularized_fmap` / :class:`FunctionalMapLayer`: the regularised least squares
  ``C = argmin ‖C A_x − A_y‖² + λ Σ_ij M_ij C_ij²`` with a mask ``M`` of eigenvalue
  differences (resolvent mask of ULRSSM), solved row by row in closed form with one batched
  :func:`torch.linalg.solve` (differentiable; passes ``gradcheck`` in float64).
* :class:`FmapNet`: input stage (per-channel standardisation, log for positive signatures)
  and :class:`~torch_awft.nn.diffusion_net.DiffusionNet` (width 128, 4 blocks, output 256 by
  default, as in ULRSSM), then the functional-map layer.
* Inputs (:data:`INPUTS`): ``xyz`` (coordinates, random rotations in training), ``wks``
  (128 energies), ``hks`` (16 times), ``awft`` (the untrained ``paper-awft80``), ``awft-eq``
  (the same by the paper's formula, no window normalisation), ``awft+wks`` and ``awft-learn``
  (the AWFT computed inside the model by :class:`~torch_awft.nn.layer.AWFTLayer` with learnable
  τ, trained end to end).  All are computed from the cached bases of the ``paper-awft``
  operators (:func:`input_precompute_config`).
* Losses: :func:`fmap_supervised_loss` (``‖C − C_gt‖²``), :func:`fmap_unsupervised_loss`
  (orthogonality, Laplacian commutativity, bijectivity) and :func:`coupling_loss` (the
  spatial–spectral coupling of ULRSSM between C and the soft point map).
* Inference: :func:`load_fmap_checkpoint` (a file or the name of a shipped model such as
  ``"faust_r"``) and :func:`predict_map` (meshes in, point map and functional map out).

Conventions: ``C_xy`` has shape ``(K_y, K_x)`` and maps the spectral coefficients of a function
on X to those of its transport on Y (``Φ_y C_xy a ≈ f∘T`` for ``f = Φ_x a``).  Eigenvalues are
divided by the larger of the two shapes' largest eigenvalue before building masks or
commutativity terms, so that ``lam`` does not depend on the shapes' scale.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from torch_awft.errors import TorchAWFTError
from torch_awft.nn._checkpoint import load_weights
from torch_awft.nn.heads import DescriptorHead
from torch_awft.nn.diffusion_net import DiffusionNet, SurfaceOperators

__all__ = [
    "CHECKPOINT_FORMAT",
    "INPUTS",
    "FmapNet",
    "FmapShape",
    "FunctionalMapLayer",
    "coupling_loss",
    "feature_point_map",
    "fmap_mask",
    "fmap_supervised_loss",
    "fmap_unsupervised_loss",
    "ground_truth_fmap",
    "input_precompute_config",
    "load_fmap_checkpoint",
    "make_shape",
    "point_map_from_fmap",
    "predict_map",
    "regularized_fmap",
    "shape_arrays",
    "spectral_coefficients",
]

log = logging.getLogger(__name__)

#: Version of the checkpoint dictionary written by :mod:`torch_awft.training.fmap`
#: (2: DiffusionNet features; format 1 was the two-block "lite" network, no longer loadable).
CHECKPOINT_FORMAT = 2
_MASKS = ("resolvent", "difference")

#: Input channel sets of :class:`FmapNet` → the descriptor presets behind them
#: (:mod:`torch_awft.nn.descriptors`); ``xyz`` and ``awft-learn`` are computed here.
INPUTS: dict[str, tuple[str, ...]] = {
    "xyz": (),
    "wks": ("wks128",),
    "hks": ("hks16",),
    "awft": ("paper-awft80",),
    "awft-eq": ("paper-awft80-eq",),
    "awft+wks": ("paper-awft80", "wks128"),
    "awft-learn": ("paper-awft80",),
}

# ---------------------------------------------------------------------------------------------
# The functional-map layer
# ---------------------------------------------------------------------------------------------


def spectral_coefficients(feat: Tensor, evecs: Tensor, mass: Tensor) -> Tensor:
    """Coefficients ``Φᵀ M F`` of per-vertex functions in an A-orthonormal basis.

    Parameters
    ----------
    feat : (..., N, D) float tensor
    evecs : (..., N, K) float tensor, ``evecsᵀ diag(mass) evecs = I``
    mass : (..., N) float tensor, the lumped mass diagonal

    Returns
    -------
    (..., K, D) tensor
    """
    return evecs.transpose(-1, -2) @ (mass.unsqueeze(-1) * feat)


def _normalized_evals(evals_x: Tensor, evals_y: Tensor) -> tuple[Tensor, Tensor]:
    """Both spectra divided by their common largest eigenvalue (scale-free masks)."""
    scale = torch.maximum(evals_x.amax(-1, keepdim=True), evals_y.amax(-1, keepdim=True))
    scale = scale.clamp_min(torch.finfo(scale.dtype).tiny)
    return evals_x / scale, evals_y / scale


def fmap_mask(evals_x: Tensor, evals_y: Tensor, kind: str = "resolvent",
              gamma: float = 0.5) -> Tensor:
    """Laplacian-commutativity mask ``M (..., K_y, K_x)`` for :func:`regularized_fmap`.

    Parameters
    ----------
    evals_x : (..., K_x) eigenvalues of X, ascending, ≥ 0
    evals_y : (..., K_y) eigenvalues of Y
    kind : ``"resolvent"`` (Ren et al. 2019, used by ULRSSM): ``M_ij = |r(λ^y_i) − r(λ^x_j)|²``
        with the resolvent ``r(λ) = 1 / (λ^γ − i)`` written as real and imaginary parts;
        ``"difference"`` (GeomFmaps): ``M_ij = (λ^y_i − λ^x_j)²``.  Both use the normalised
        eigenvalues (see the module docstring) and vanish where ``λ^y_i = λ^x_j``.
    gamma : exponent γ of the resolvent mask

    Returns
    -------
    (..., K_y, K_x) tensor, ≥ 0
    """
    if kind not in _MASKS:
        raise ValueError(f"fmap mask must be one of {_MASKS}, got {kind!r}")
    ex, ey = _normalized_evals(evals_x, evals_y)
    if kind == "difference":
        return (ey.unsqueeze(-1) - ex.unsqueeze(-2)).square()
    gx = ex.clamp_min(0).pow(gamma).unsqueeze(-2)  # (..., 1, K_x)
    gy = ey.clamp_min(0).pow(gamma).unsqueeze(-1)  # (..., K_y, 1)
    re = gy / (gy.square() + 1) - gx / (gx.square() + 1)
    im = 1 / (gy.square() + 1) - 1 / (gx.square() + 1)
    return re.square() + im.square()


def regularized_fmap(a_x: Tensor, a_y: Tensor, mask: Tensor, lam: float) -> Tensor:
    """Closed-form ``C = argmin_C ‖C A_x − A_y‖²_F + lam · Σ_ij M_ij C_ij²``.

    Row ``i`` of ``C`` solves ``(A_x A_xᵀ + lam · diag(M_i)) c_i = A_x (A_y)_iᵀ``; all rows (and
    all batch entries) go through one :func:`torch.linalg.solve` on ``(..., K_y, K_x, K_x)``.

    Parameters
    ----------
    a_x : (..., K_x, D) spectral coefficients of the features of X
    a_y : (..., K_y, D) spectral coefficients of the features of Y
    mask : (..., K_y, K_x) non-negative mask (:func:`fmap_mask`)
    lam : regularisation weight ≥ 0 (with ``lam = 0`` ``A_x A_xᵀ`` must be invertible,
        i.e. D ≥ K_x independent feature columns)

    Returns
    -------
    (..., K_y, K_x) tensor C_xy, differentiable w.r.t. ``a_x``, ``a_y`` (and ``mask``)
    """
    gram = a_x @ a_x.transpose(-1, -2)  # (..., K_x, K_x)
    rhs = a_y @ a_x.transpose(-1, -2)  # (..., K_y, K_x); row i = A_x (A_y)_iᵀ
    lhs = gram.unsqueeze(-3) + lam * torch.diag_embed(mask)  # (..., K_y, K_x, K_x)
    return torch.linalg.solve(lhs, rhs.unsqueeze(-1)).squeeze(-1)


class FunctionalMapLayer(nn.Module):
    """Differentiable regularised functional map from per-vertex features (no parameters).

    ``C_xy = argmin ‖C A_x − A_y‖² + lam · Σ M_ij C_ij²`` with ``A = Φᵀ M F`` (GeomFmaps'
    / ULRSSM's ``RegularizedFMNet``), batched and solved with :func:`torch.linalg.solve`.

    Parameters
    ----------
    lam : float
        Weight of the Laplacian-commutativity term (default 100 with the resolvent mask, as in
        ULRSSM; GeomFmaps uses 1e-3 with unnormalised eigenvalue differences).
    mask : {"resolvent", "difference"}
    gamma : float
        Resolvent exponent.

    Shapes
    ------
    feat_x (…, N_x, D), feat_y (…, N_y, D), evecs_x (…, N_x, K_x), evecs_y (…, N_y, K_y),
    mass_x (…, N_x), mass_y (…, N_y), evals_x (…, K_x), evals_y (…, K_y) → C_xy (…, K_y, K_x)
    """

    def __init__(self, lam: float = 100.0, mask: str = "resolvent", gamma: float = 0.5) -> None:
        super().__init__()
        if mask not in _MASKS:
            raise ValueError(f"FunctionalMapLayer: mask must be one of {_MASKS}, got {mask!r}")
        if not lam >= 0:
            raise ValueError(f"FunctionalMapLayer: lam must be >= 0, got {lam}")
        self.lam, self.mask, self.gamma = float(lam), mask, float(gamma)

    def forward(self, feat_x: Tensor, feat_y: Tensor, evecs_x: Tensor, evecs_y: Tensor,
                mass_x: Tensor, mass_y: Tensor, evals_x: Tensor, evals_y: Tensor) -> Tensor:
        if feat_x.shape[-1] != feat_y.shape[-1]:
            raise ValueError(f"FunctionalMapLayer: feature sizes differ, {feat_x.shape[-1]} "
                             f"on X vs {feat_y.shape[-1]} on Y")
        a_x = spectral_coefficients(feat_x, evecs_x, mass_x)
        a_y = spectral_coefficients(feat_y, evecs_y, mass_y)
        m = fmap_mask(evals_x, evals_y, self.mask, self.gamma)
        return regularized_fmap(a_x, a_y, m, self.lam)

    def extra_repr(self) -> str:
        return f"lam={self.lam:g}, mask={self.mask!r}, gamma={self.gamma:g}"


# ---------------------------------------------------------------------------------------------
# Ground truth and losses
# ---------------------------------------------------------------------------------------------


def ground_truth_fmap(evecs_x: Tensor, evecs_y: Tensor, mass_y: Tensor, rows_x: Tensor,
                      rows_y: Tensor) -> Tensor:
    """Ground-truth ``C_xy = Φ_y⁺ Π Φ_x`` from corresponding vertex rows.

    ``Π`` transports functions from X to Y along the ground truth: vertex ``rows_y[r]`` of Y
    takes the value at ``rows_x[r]`` of X.  ``C`` is the mass-weighted least-squares solution
    of ``Φ_y[rows_y] C ≈ Φ_x[rows_x]`` (weights ``mass_y[rows_y]``); when ``rows_y`` lists
    every vertex of Y once this is exactly ``Φ_yᵀ M_y Π Φ_x``.

    Parameters
    ----------
    evecs_x : (N_x, K_x) float tensor
    evecs_y : (N_y, K_y) float tensor
    mass_y : (N_y,) float tensor
    rows_x, rows_y : (R,) int64 tensors of corresponding vertices (e.g. FAUST_r ``vts`` rows)

    Returns
    -------
    (K_y, K_x) tensor, in the dtype of ``evecs_y``
    """
    phi_y = evecs_y[rows_y]
    w = mass_y[rows_y].unsqueeze(-1)
    gram = phi_y.transpose(0, 1) @ (w * phi_y)
    rhs = phi_y.transpose(0, 1) @ (w * evecs_x[rows_x].to(phi_y.dtype))
    return torch.linalg.solve(gram, rhs)


def fmap_supervised_loss(c: Tensor, c_gt: Tensor) -> Tensor:
    """Mean over the batch of ``‖C − C_gt‖²_F``; inputs (…, K_y, K_x)."""
    return (c - c_gt).square().sum((-1, -2)).mean()


def fmap_unsupervised_loss(
    c_xy: Tensor,
    evals_x: Tensor,
    evals_y: Tensor,
    c_yx: Tensor | None = None,
    *,
    w_orth: float = 1.0,
    w_lap: float = 1e-3,
    w_bij: float = 1.0,
) -> tuple[Tensor, dict[str, float]]:
    """Unsupervised functional-map loss (ULRSSM / Deep Shells style).

    ``w_orth·‖C_xyᵀ C_xy − I‖² + w_lap·‖C_xy Λ_x − Λ_y C_xy‖² + w_bij·‖C_yx C_xy − I‖²``
    (each direction's orthogonality and commutativity terms are averaged when ``c_yx`` is
    given; bijectivity needs both directions).  Eigenvalues are normalised as in
    :func:`fmap_mask`.

    Parameters
    ----------
    c_xy : (…, K_y, K_x)
    evals_x : (…, K_x), evals_y : (…, K_y)
    c_yx : (…, K_x, K_y), optional

    Returns
    -------
    (loss (0-d tensor), parts {"orth", "lap", "bij"} as floats)
    """
    ex, ey = _normalized_evals(evals_x, evals_y)

    def orth(c: Tensor) -> Tensor:
        eye = torch.eye(c.shape[-1], dtype=c.dtype, device=c.device)
        return (c.transpose(-1, -2) @ c - eye).square().sum((-1, -2)).mean()

    def lap(c: Tensor, e_src: Tensor, e_dst: Tensor) -> Tensor:
        return (c * e_src.unsqueeze(-2) - e_dst.unsqueeze(-1) * c).square().sum((-1, -2)).mean()

    if c_yx is None:
        o, lp = orth(c_xy), lap(c_xy, ex, ey)
        b = c_xy.new_zeros(())
    else:
        o = 0.5 * (orth(c_xy) + orth(c_yx))
        lp = 0.5 * (lap(c_xy, ex, ey) + lap(c_yx, ey, ex))
        eye = torch.eye(c_xy.shape[-1], dtype=c_xy.dtype, device=c_xy.device)
        eye_y = torch.eye(c_xy.shape[-2], dtype=c_xy.dtype, device=c_xy.device)
        b = 0.5 * ((c_yx @ c_xy - eye).square().sum((-1, -2)).mean()
                   + (c_xy @ c_yx - eye_y).square().sum((-1, -2)).mean())
    loss = w_orth * o + w_lap * lp + w_bij * b
    return loss, {"orth": float(o.detach()), "lap": float(lp.detach()), "bij": float(b.detach())}


def point_map_from_fmap(c_yx: NDArray | Tensor, evecs_x: NDArray | Tensor,
                        evecs_y: NDArray | Tensor, chunk: int = 2048) -> NDArray[np.int64]:
    """Point map X → Y from a functional map Y → X by nearest neighbours.

    For each vertex x the match is the vertex y whose aligned embedding ``(Φ_y C_yxᵀ)[y]`` is
    nearest to ``Φ_x[x]`` (pyFM's ``FM_to_p2p``): exact search with :func:`torch.cdist` in
    chunks of ``chunk`` query rows (a k-d tree is slow in 30 dimensions), float64.

    Parameters
    ----------
    c_yx : (K_x, K_y) functional map from Y to X
    evecs_x : (N_x, ≥K_x), evecs_y : (N_y, ≥K_y)

    Returns
    -------
    (N_x,) int64 numpy array of vertices of Y (the lowest index among exact ties)
    """
    c = torch.as_tensor(c_yx).detach().to("cpu", torch.float64)
    kx, ky = c.shape
    ex = torch.as_tensor(evecs_x).to(torch.float64)[:, :kx]
    ey = torch.as_tensor(evecs_y).to(torch.float64)[:, :ky] @ c.T
    out = torch.empty(ex.shape[0], dtype=torch.int64)
    for lo in range(0, ex.shape[0], chunk):
        out[lo : lo + chunk] = torch.cdist(ex[lo : lo + chunk], ey).argmin(dim=1)
    return out.numpy()


# ---------------------------------------------------------------------------------------------
# Soft point map, coupling loss, point map from features
# ---------------------------------------------------------------------------------------------


def coupling_loss(feat_x: Tensor, feat_y: Tensor, c_xy: Tensor, evecs_x: Tensor,
                  evecs_y: Tensor, mass_y: Tensor, *, temperature: float = 0.07,
                  rows: Tensor | None = None) -> Tensor:
    """ULRSSM's spatial–spectral coupling ``‖Φ_y C_xy − Π_yx Φ_x‖²_{M_y}``.

    ``Π_yx = softmax_x(⟨f̂_y, f̂_x⟩ / T)`` (L2-normalised features, one row per vertex of Y) is
    the soft point map that transports functions from X to Y pointwise; ``C_xy`` transports
    them spectrally; the loss makes the two agree, so that the features themselves become a
    good point map.  ``rows`` restricts the sum to a subset of Y's vertices (a fresh random
    subset per step keeps the N_y × N_x softmax affordable on a CPU); the sum is rescaled by
    ``Σ M_y / Σ M_y[rows]`` so that it estimates the full one.

    Parameters
    ----------
    feat_x : (N_x, D), feat_y : (N_y, D)
    c_xy : (K_y, K_x)
    evecs_x : (N_x, ≥K_x), evecs_y : (N_y, ≥K_y), mass_y : (N_y,)
    temperature : softmax temperature T
    rows : (R,) int64 vertices of Y, optional

    Returns
    -------
    0-d tensor
    """
    k_y, k_x = c_xy.shape[-2:]
    fx = nn.functional.normalize(feat_x, dim=-1)
    fy = nn.functional.normalize(feat_y, dim=-1)
    phi_y, m = evecs_y[:, :k_y], mass_y
    if rows is not None:
        fy, phi_y, m = fy[rows], phi_y[rows], m[rows]
    pi = torch.softmax(fy @ fx.transpose(0, 1) / temperature, dim=-1)  # (R, N_x)
    resid = phi_y @ c_xy - pi @ evecs_x[:, :k_x]
    scale = mass_y.sum() / m.sum().clamp_min(torch.finfo(m.dtype).tiny)
    return scale * (m.unsqueeze(-1) * resid.square()).sum()


@torch.no_grad()
def feature_point_map(feat_x: Tensor, feat_y: Tensor, chunk: int = 2048) -> NDArray[np.int64]:
    """For every vertex of X the vertex of Y with the most similar feature (cosine).

    The hard version of the soft map of :func:`coupling_loss` (its ``T → 0`` limit).

    Parameters
    ----------
    feat_x : (N_x, D), feat_y : (N_y, D)

    Returns
    -------
    (N_x,) int64 numpy array
    """
    fx = nn.functional.normalize(feat_x.detach(), dim=-1)
    fy = nn.functional.normalize(feat_y.detach(), dim=-1).transpose(0, 1)
    out = torch.empty(fx.shape[0], dtype=torch.int64)
    for lo in range(0, fx.shape[0], chunk):
        out[lo : lo + chunk] = (fx[lo : lo + chunk] @ fy).argmax(dim=1).cpu()
    return out.numpy()


# ---------------------------------------------------------------------------------------------
# Per-shape inputs
# ---------------------------------------------------------------------------------------------


def _check_input(name: str) -> None:
    if name not in INPUTS:
        raise TorchAWFTError(f"unknown functional-map input {name!r}; choose from "
                             f"{sorted(INPUTS)}")


def input_precompute_config(name: str, frames: str = "aligned"):
    """The :class:`~torch_awft.geometry.config.PrecomputeConfig` whose bases serve input ``name``.

    ``xyz``, ``wks``, ``hks`` need the isotropic operator only (K = 200); the AWFT inputs the
    nine operators of ``paper-awft``.  Bases with more operators serve any input (training
    uses the ``paper-awft`` bases for all of them).
    """
    from torch_awft.nn.descriptors import preset_config

    _check_input(name)
    return preset_config("paper-awft" if name.startswith("awft") else "wks128", frames)


@dataclass(eq=False)
class FmapShape:
    """One shape as :class:`FmapNet` consumes it.

    Attributes
    ----------
    name : shape name
    ops : :class:`~torch_awft.nn.diffusion_net.SurfaceOperators` (isotropic eigenpairs,
        mass, tangent gradients)
    desc : (N, C) float tensor, the input channels; for ``awft-learn`` the AWFT input
        functions (N, F) that the model's :class:`~torch_awft.nn.layer.AWFTLayer` transforms
    bases : the shape's :class:`~torch_awft.geometry.bases.SpectralBases` (``awft-learn`` only)
    vertices : (N, 3) float64, optional (validation)
    vts : (R,) int64 correspondence rows, optional (ground truth)
    area : total area
    """

    name: str
    ops: SurfaceOperators
    desc: Tensor
    bases: Any = None
    vertices: NDArray[np.float64] | None = None
    vts: Tensor | None = None
    area: float = 1.0


def shape_arrays(mesh: Any, name: str, bases: Any, *, k_diffusion: int = 128,
                 frames: str = "aligned") -> dict[str, NDArray]:
    """Everything :class:`FmapNet` needs of one mesh, as numpy arrays (to cache on disk).

    Parameters
    ----------
    mesh : :class:`~torch_awft.geometry.mesh.Mesh`
    name : an input of :data:`INPUTS`
    bases : :class:`~torch_awft.geometry.bases.SpectralBases` of :func:`input_precompute_config`
        (or a superset), with ≥ ``k_diffusion`` isotropic eigenpairs
    k_diffusion : isotropic eigenpairs kept
    frames : frames mode of the AWFT descriptors

    Returns
    -------
    dict with ``desc`` (N, C) float32, ``evecs`` (N, k_diffusion) float32, ``evals``
    (k_diffusion,) float32, ``mass`` (N,) float32, ``grad_rows``, ``grad_cols`` (E,) int64 and
    ``grad_vals`` (E,) float32 (the (2N × N) stacked tangent gradient, COO), ``area`` () float64
    """
    from torch_awft.nn.descriptors import compute_descriptor, preset_functions
    from torch_awft.geometry.gradients import gradient_operator

    _check_input(name)
    evals, evecs = bases.basis(0.0, 0.0)
    if evecs.shape[1] < k_diffusion:
        raise TorchAWFTError(f"{mesh.source if hasattr(mesh, 'source') else 'mesh'}: "
                             f"{evecs.shape[1]} eigenpairs, the model needs {k_diffusion}")
    mass = np.asarray(bases.mass, np.float64)
    v = np.asarray(mesh.vertices, np.float64)
    if name == "xyz":
        # centred on the centre of mass, unit area: rotations are left to the augmentation
        desc = (v - (mass[:, None] * v).sum(0) / mass.sum()) / math.sqrt(mass.sum())
    elif name == "awft-learn":
        desc = preset_functions("paper-awft80", mesh, bases, frames)
    else:
        desc = np.concatenate([compute_descriptor(mesh, p, frames=frames, bases=bases)[0]
                               for p in INPUTS[name]], axis=1)
    gx, gy, _ = gradient_operator(v, mesh.faces_oriented)
    gx, gy = gx.tocoo(), gy.tocoo()
    n = v.shape[0]
    return {
        "desc": np.asarray(desc, np.float32),
        "evecs": np.array(evecs[:, :k_diffusion], np.float32),
        "evals": np.asarray(evals[:k_diffusion], np.float32),
        "mass": mass.astype(np.float32),
        "grad_rows": np.concatenate([gx.row, gy.row + n]).astype(np.int64),
        "grad_cols": np.concatenate([gx.col, gy.col]).astype(np.int64),
        "grad_vals": np.concatenate([gx.data, gy.data]).astype(np.float32),
        "area": np.asarray(float(mass.sum())),
    }


def make_shape(arrays: Mapping[str, NDArray], *, name: str = "", bases: Any = None,
               vertices: NDArray | None = None, vts: NDArray | None = None,
               dtype: torch.dtype = torch.float32) -> FmapShape:
    """A :class:`FmapShape` from the arrays of :func:`shape_arrays`."""
    n = arrays["evecs"].shape[0]
    idx = torch.as_tensor(np.stack([arrays["grad_rows"], arrays["grad_cols"]]))
    grad = torch.sparse_coo_tensor(idx, torch.as_tensor(arrays["grad_vals"]), (2 * n, n),
                                   dtype=dtype, check_invariants=False).coalesce()
    ops = SurfaceOperators(torch.as_tensor(arrays["evecs"], dtype=dtype),
                           torch.as_tensor(arrays["evals"], dtype=dtype),
                           torch.as_tensor(arrays["mass"], dtype=dtype), grad)
    return FmapShape(name=name, ops=ops, desc=torch.as_tensor(arrays["desc"], dtype=dtype),
                     bases=bases, vertices=None if vertices is None else np.asarray(vertices),
                     vts=None if vts is None else torch.as_tensor(np.asarray(vts, np.int64)),
                     area=float(arrays["area"]))


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------


class FmapNet(nn.Module):
    """Deep functional maps on DiffusionNet features, for one of the :data:`INPUTS`.

    Parameters
    ----------
    in_channels : C, channels of the input (80 for ``awft``, 128 for ``wks``, 3 for ``xyz``;
        for ``awft-learn`` the number of channels the AWFT layer outputs, 80)
    input : name of the input (:data:`INPUTS`)
    out_channels : D, the feature size (256, ULRSSM)
    width, n_blocks, dropout : DiffusionNet width (128), blocks (4), MLP dropout
    k : eigenpairs of the functional map (30)
    k_diffusion : isotropic eigenpairs of the diffusion (128, DiffusionNet's default)
    lam, mask, gamma : :class:`FunctionalMapLayer` settings
    temperature : of the soft point map (:func:`coupling_loss`)
    frames : frames mode of the AWFT inputs ("aligned")

    Shapes
    ------
    ``features(shape)`` → (N, D); ``fmap(feat_x, feat_y, x, y)`` → C_xy (k, k).
    The input stage standardises every channel with statistics frozen from training shapes
    (:meth:`fit_normalization`), after ``log`` for the positive signatures (all but ``xyz``).
    """

    def __init__(self, in_channels: int, *, input: str = "awft", out_channels: int = 256,
                 width: int = 128, n_blocks: int = 4, k: int = 30, k_diffusion: int = 128,
                 lam: float = 100.0, mask: str = "resolvent", gamma: float = 0.5,
                 dropout: float = 0.0, temperature: float = 0.07,
                 frames: str = "aligned") -> None:
        super().__init__()
        _check_input(input)
        if k_diffusion < k:
            raise ValueError(f"FmapNet: k_diffusion ({k_diffusion}) must be >= k ({k})")
        self.input_name, self.frames = str(input), str(frames)
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.k, self.k_diffusion = int(k), int(k_diffusion)
        self.temperature = float(temperature)
        self.awft = None
        if input == "awft-learn":
            from torch_awft.nn.descriptors import preset_layer

            self.awft = preset_layer("paper-awft80", learn_tau=True)
        self.input = DescriptorHead(in_channels, width, hidden=(), log_input=input != "xyz",
                                    normalize_output=False)
        self.net = DiffusionNet(width, out_channels, width, n_blocks, dropout=dropout,
                                k_eig=k_diffusion)
        self.fmap_layer = FunctionalMapLayer(lam=lam, mask=mask, gamma=gamma)

    @property
    def method(self) -> str:
        """The input name (what the evaluation reports the model as)."""
        return self.input_name

    def _dtype(self) -> torch.dtype:
        return self.input.mlp[0].weight.dtype

    def input_channels(self, shape: FmapShape, desc: Tensor | None = None) -> Tensor:
        """The (N, C) input channels of a shape (``desc`` overrides ``shape.desc``, e.g. a
        rotated copy of the coordinates)."""
        d = shape.desc if desc is None else desc
        if self.awft is not None:
            if shape.bases is None:
                raise ValueError(f"{shape.name}: input awft-learn needs the shape's bases")
            return self.awft(d.to(self._dtype()), shape.bases)
        return d.to(self._dtype())

    @torch.no_grad()
    def fit_normalization(self, shapes: Sequence[FmapShape]) -> FmapNet:
        """Freeze the input standardisation from training shapes."""
        self.input.fit_normalization([self.input_channels(s) for s in shapes])
        return self

    def features(self, shape: FmapShape, desc: Tensor | None = None) -> Tensor:
        """Per-vertex features (N, D)."""
        return self.net(self.input(self.input_channels(shape, desc)), shape.ops)

    def fmap(self, feat_x: Tensor, feat_y: Tensor, x: FmapShape, y: FmapShape) -> Tensor:
        """C_xy (k, k) from the features of X and Y (first ``k`` eigenpairs)."""
        dt, k = self._dtype(), self.k
        return self.fmap_layer(feat_x, feat_y, x.ops.evecs[:, :k].to(dt),
                               y.ops.evecs[:, :k].to(dt), x.ops.mass.to(dt), y.ops.mass.to(dt),
                               x.ops.evals[:k].to(dt), y.ops.evals[:k].to(dt))

    def config(self) -> dict[str, Any]:
        """Constructor arguments; ``FmapNet(**net.config())`` rebuilds the same layout."""
        return {
            "in_channels": self.in_channels, "input": self.input_name,
            "out_channels": self.out_channels, "width": self.net.width,
            "n_blocks": self.net.n_blocks, "k": self.k, "k_diffusion": self.k_diffusion,
            "lam": self.fmap_layer.lam, "mask": self.fmap_layer.mask,
            "gamma": self.fmap_layer.gamma, "dropout": self.net.dropout,
            "temperature": self.temperature, "frames": self.frames,
        }


# ---------------------------------------------------------------------------------------------
# Inference interface
# ---------------------------------------------------------------------------------------------


def _pretrained_dir() -> Path:
    from importlib import resources

    return Path(str(resources.files("torch_awft") / "pretrained"))


def _resolve_checkpoint(path_or_name: str | os.PathLike) -> Path:
    p = Path(path_or_name)
    if p.is_file():
        return p
    s = str(path_or_name)
    if "/" not in s and os.sep not in s and not s.endswith(".pt"):
        cand = _pretrained_dir() / f"{s}.pt"
        if cand.is_file():
            return cand
        shipped = sorted(q.stem for q in _pretrained_dir().glob("*.pt"))
        raise TorchAWFTError(f"{s}: no such checkpoint file and no shipped model of that name "
                             f"(shipped: {', '.join(shipped) or 'none'})")
    raise TorchAWFTError(f"{p}: functional-map checkpoint not found")


def load_fmap_checkpoint(path_or_name: str | os.PathLike) -> FmapNet:
    """The :class:`FmapNet` of a checkpoint, in eval mode on CPU.

    Parameters
    ----------
    path_or_name : a checkpoint file (written by :mod:`torch_awft.training.fmap`), or the name
        of a model shipped with the package (``"faust_r"``: AWFT input, ``"faust_r_wks"``:
        WKS input; files ``torch_awft/pretrained/<name>.pt``)

    Raises
    ------
    TorchAWFTError
        Missing, unreadable or corrupt file, or not a checkpoint of this model (one line,
        naming the file).
    """
    path = _resolve_checkpoint(path_or_name)
    state = load_weights(path, "functional-map checkpoint")
    if not isinstance(state, Mapping) or state.get("kind") != "fmap_net":
        raise TorchAWFTError(f"{path}: not a functional-map checkpoint (written by "
                             "torch_awft.training.fmap)")
    if state.get("format") != CHECKPOINT_FORMAT:
        raise TorchAWFTError(f"{path}: checkpoint format {state.get('format')!r}, this version "
                             f"reads format {CHECKPOINT_FORMAT} (retrain or update torch_awft)")
    try:
        model = FmapNet(**state["model_config"])
        model.load_state_dict(state["model_state"])
    except (KeyError, TypeError, ValueError, RuntimeError, TorchAWFTError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TorchAWFTError(f"{path}: functional-map checkpoint does not match this model "
                             f"({msg[:200]})") from None
    return model.float().eval()


def shape_for_mesh(model: FmapNet, mesh: Any, *, cache: Any = None, name: str = "",
                   bases: Any = None) -> FmapShape:
    """The :class:`FmapShape` of a mesh for ``model``: bases (through the precompute
    ``cache``, unless ``bases`` are given), input channels and operators."""
    if bases is None:
        from torch_awft.geometry.precompute import precompute

        bases = precompute(mesh, config=input_precompute_config(model.input_name, model.frames),
                           cache=cache)
    arrays = shape_arrays(mesh, model.input_name, bases, k_diffusion=model.k_diffusion,
                          frames=model.frames)
    return make_shape(arrays, name=name, bases=bases if model.awft is not None else None)


@torch.no_grad()
def predict_shapes(model: FmapNet, x: FmapShape, y: FmapShape, *, zoomout: bool = False,
                   zoomout_to: int = 100, zoomout_step: int = 5, feat_x: Tensor | None = None,
                   feat_y: Tensor | None = None
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """:func:`predict_map` on prepared shapes (:func:`shape_for_mesh`); ``feat_x`` /
    ``feat_y`` are the shapes' features when already computed (``model.features``, eval
    mode), so that many pairs share them."""
    was = model.training
    model.eval()
    try:
        fx = model.features(x) if feat_x is None else feat_x
        fy = model.features(y) if feat_y is None else feat_y
        c_xy = model.fmap(fx, fy, x, y).double().numpy()
        p2p = feature_point_map(fx, fy)
    finally:
        model.train(was)
    if zoomout:
        from torch_awft.spectral import fmaps

        k0 = model.k
        kmax = min(x.ops.evecs.shape[1], y.ops.evecs.shape[1])
        k1 = k0 + max(0, (min(zoomout_to, kmax) - k0) // zoomout_step) * zoomout_step
        phi_x = x.ops.evecs.double().numpy()
        phi_y = y.ops.evecs.double().numpy()
        mass_x = x.ops.mass.double().numpy()
        c_yx = fmaps.fmap_from_point_map(p2p, phi_y[:, :k0], phi_x[:, :k0], mass_x)
        if k1 > k0:
            c_yx, p2p = fmaps.zoomout(c_yx, phi_y, phi_x, mass_x, k_final=k1, step=zoomout_step)
        c_xy = np.ascontiguousarray(c_yx.T)  # adjoint: C is orthogonal for an isometry
    return np.asarray(p2p, np.int64), c_xy


def predict_map(model: FmapNet, mesh_x: Any, mesh_y: Any, *, cache: Any = None,
                zoomout: bool = False) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Match two meshes with a trained model; computes the bases and inputs it needs.

    Parameters
    ----------
    model : :class:`FmapNet` (:func:`load_fmap_checkpoint`)
    mesh_x, mesh_y : :class:`~torch_awft.geometry.mesh.Mesh`
    cache : bases cache folder or :class:`~torch_awft.geometry.cache.BasesCache` (None: none)
    zoomout : refine the map from the features by ZoomOut (k → 100 in steps of 5)

    Returns
    -------
    map_xy : (N_x,) int64, ``map_xy[i]`` = the vertex of Y matched to vertex i of X (nearest
        features, or ZoomOut's map)
    C_xy : (K_y, K_x) float64 functional map X → Y: the network's (k × k) without ZoomOut;
        with it, the adjoint of ZoomOut's final map (100 × 100)
    """
    x = shape_for_mesh(model, mesh_x, cache=cache, name="x")
    y = shape_for_mesh(model, mesh_y, cache=cache, name="y")
    return predict_shapes(model, x, y, zoomout=zoomout)
