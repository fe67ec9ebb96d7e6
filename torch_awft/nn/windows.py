"""The spectral window of the transform and what is derived from it (spec §10 steps 1–3, §11).

Layer nn (torch). :func:`heat_window` is the window ĝ (optionally modulated by the learnable
log-domain bumps of :func:`rbf_log_modulation`); :func:`translated_windows` and
:func:`vertex_scales` are the windows translated to each vertex and their norms ``c_j``;
:func:`twp_weights` are the weights of the total weighted power. Everything here is float64
whatever the working dtype (spec §14.2). The transform itself is
:mod:`torch_awft.nn.transform`.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["heat_window", "rbf_log_modulation", "translated_windows", "twp_weights",
           "vertex_scales"]


def _safe_sqrt(x: Tensor) -> tuple[Tensor, Tensor]:
    """``(sqrt(x) where x > 0 else 1, x > 0)`` with finite gradients at x = 0."""
    pos = x > 0
    return torch.sqrt(torch.where(pos, x, torch.ones_like(x))), pos


def heat_window(
    evals: Tensor,
    area: Tensor,
    taus: Tensor,
    freq0: int = 0,
    log_modulation: Tensor | None = None,
) -> Tensor:
    """Spectral window ĝ of spec §10 step 1 / §11, in float64.

    Parameters
    ----------
    evals : Tensor of shape (B, O, K)
        Eigenvalues λ of each operator (the window uses the operator's own eigenvalues).
    area : Tensor of shape (B,)
        Total area S (τ^abs = τ·S, all operators share the mass matrix).
    taus : Tensor of shape (T,)
        Relative window scales τ.
    freq0 : int
        0-based index of the centre frequency λ_{f0} (the authors' ``freqs0 = 1`` is 0 here).
    log_modulation : Tensor broadcastable to (B, O, T, K), optional
        Added to the exponent: ĝ = exp(−τ S |λ − λ_{f0}| + log_modulation) (learnable windows).

    Returns
    -------
    Tensor of shape (B, O, T, K), float64
        ``exp(-taus[t] * area[b] * |evals[b, o, :] - evals[b, o, freq0]|)``.
    """
    lam = evals.to(torch.float64)
    k = lam.shape[-1]
    if not -k <= freq0 < k:
        raise ValueError(f"freq0={freq0} out of range for K={k} eigenpairs")
    dlam = (lam - lam[..., freq0 : freq0 + 1]).abs()  # (B, O, K)
    tau_abs = taus.to(torch.float64)[None, :] * area.to(torch.float64)[:, None]  # (B, T)
    expo = -tau_abs[:, None, :, None] * dlam[:, :, None, :]  # (B, O, T, K)
    if log_modulation is not None:
        expo = expo + log_modulation.to(torch.float64)
    return torch.exp(expo)


def rbf_log_modulation(
    evals: Tensor,
    area: Tensor,
    weights: Tensor,
    freq0: int = 0,
    width: float | None = None,
) -> Tensor:
    """Log-domain modulation of a learnable window: a sum of Gaussian bumps in eigenvalue.

    ``log_mod[b,o,t,k] = Σ_j weights[t,j] · exp(−(x_k − μ_j)² / (2σ²))`` with the
    Weyl-normalised eigenvalue ``x_k = S·|λ_k − λ_{f0}| / (4π K)`` (≈ k/K on any surface, so the
    same weights mean the same thing on shapes of any size), centres ``μ_j = j/(J−1)`` on [0, 1]
    and width ``σ = 1/(J−1)`` (or ``width``). ``weights = 0`` gives the plain heat window.

    Parameters
    ----------
    evals : Tensor of shape (B, O, K)
    area : Tensor of shape (B,)
    weights : Tensor of shape (T, J)
        One row of J bump weights per window scale.

    Returns
    -------
    Tensor of shape (B, O, T, K), float64
    """
    lam = evals.to(torch.float64)
    k = lam.shape[-1]
    j = weights.shape[-1]
    x = area.to(torch.float64)[:, None, None] * (lam - lam[..., freq0 : freq0 + 1]).abs()
    x = x / (4.0 * math.pi * k)  # (B, O, K)
    mu = torch.linspace(0.0, 1.0, j, dtype=torch.float64, device=lam.device)
    sigma = width if width is not None else 1.0 / max(1, j - 1)
    basis = torch.exp(-((x[..., None] - mu) ** 2) / (2.0 * sigma**2))  # (B, O, K, J)
    w = weights.to(torch.float64)
    return torch.einsum("bokj,tj->botk", basis, w)


def twp_weights(evals: Tensor) -> Tensor:
    """TWP weights ``w_k = λ_k² / Σ_m λ_m²`` over the given K pairs, float64, (..., K)."""
    lam2 = evals.to(torch.float64) ** 2
    tot = lam2.sum(-1, keepdim=True)
    return lam2 / torch.where(tot > 0, tot, torch.ones_like(tot))


def translated_windows(evecs: Tensor, window: Tensor, rho: Tensor | None = None) -> Tensor:
    """Rows of the normalised translated windows ``ρ · diag(1/c) Φ diag(ĝ)``, in float64.

    Row j is the spectral representation of the window translated to vertex j, divided by its
    A-norm ``c_j = (Σ_k ĝ_k² Φ_jk²)^{1/2}``. Rows with ``c_j = 0`` (padded vertices) are 0.

    Parameters
    ----------
    evecs : Tensor of shape (B, O, n, K)
    window : Tensor of shape (B, O, T, K)
    rho : Tensor of shape (B,), optional
        Global factor ρ = √S (omitted when None).

    Returns
    -------
    Tensor of shape (B, O, T, n, K), float64
    """
    g = evecs.to(torch.float64)[:, :, None, :, :] * window.to(torch.float64)[:, :, :, None, :]
    c, pos = _safe_sqrt((g * g).sum(-1, keepdim=True))  # (B, O, T, n, 1)
    scale = torch.where(pos, 1.0 / c, torch.zeros_like(c))
    if rho is not None:
        scale = scale * rho.to(torch.float64)[:, None, None, None, None]
    return g * scale


def vertex_scales(evecs: Tensor, window: Tensor, rho: Tensor | None = None,
                  window_norm: bool = True) -> Tensor:
    """``ρ / c_j`` with ``c_j = (Σ_k ĝ_k² Φ_jk²)^{1/2}`` (0 where c_j = 0), in float64.

    Parameters
    ----------
    evecs : Tensor of shape (B, O, n, K)
    window : Tensor of shape (B, O, T, K)
    rho : Tensor of shape (B,), optional
    window_norm : divide by ``c_j`` (the authors' code, spec §10 step 3); ``False`` gives
        the paper's Eq. (10), ``ρ`` alone (still 0 where ``c_j = 0``, i.e. padded vertices)

    Returns
    -------
    Tensor of shape (B, O, n, T), float64
    """
    phi2 = evecs.to(torch.float64).square()
    c2 = phi2 @ window.to(torch.float64).square().transpose(-1, -2)  # (B, O, n, T)
    c, pos = _safe_sqrt(c2)
    num = torch.ones_like(c) if rho is None else rho.to(torch.float64)[:, None, None, None]
    if not window_norm:
        return torch.where(pos, num.expand_as(c), torch.zeros_like(c))
    return torch.where(pos, num / c, torch.zeros_like(c))

