"""Losses of the learned functional-map model (GeomFmaps / ULRSSM style).

Layer nn (torch).  :func:`fmap_supervised_loss` (``‖C − C_gt‖²`` against
:func:`ground_truth_fmap`), :func:`fmap_unsupervised_loss` (orthogonality, Laplacian
commutativity, bijectivity) and :func:`coupling_loss` (the spatial–spectral coupling of ULRSSM
between C and the soft point map of the features).  Conventions as in
:mod:`torch_awft.nn.fmap_net`.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from torch_awft.nn.fmap_layer import _normalized_evals

__all__ = ["coupling_loss", "fmap_supervised_loss", "fmap_unsupervised_loss",
           "ground_truth_fmap"]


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


