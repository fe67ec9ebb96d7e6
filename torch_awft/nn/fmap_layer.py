"""The functional-map layer of the learned model and the point maps read from its outputs.

Layer nn (torch).  :func:`regularized_fmap` / :class:`FunctionalMapLayer`: the regularised
least squares ``C = argmin ‖C A_x − A_y‖² + λ Σ_ij M_ij C_ij²`` with a mask ``M`` of eigenvalue
differences (resolvent mask of ULRSSM, :func:`fmap_mask`), solved row by row in closed form
with one batched :func:`torch.linalg.solve` (differentiable; passes ``gradcheck`` in float64).
:func:`point_map_from_fmap` and :func:`feature_point_map` turn a functional map or per-vertex
features into a point map.  Conventions as in :mod:`torch_awft.nn.fmap_net`: ``C_xy`` has
shape ``(K_y, K_x)``, eigenvalues are divided by the larger of the two shapes' largest one.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

__all__ = ["FunctionalMapLayer", "feature_point_map", "fmap_mask", "point_map_from_fmap",
           "regularized_fmap", "spectral_coefficients"]

_MASKS = ("resolvent", "difference")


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


