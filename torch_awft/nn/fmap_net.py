"""A learned functional-map network on AWFT channels (GeomFmaps / ULRSSM style).

Layer 4 (torch).  Pipeline for a pair of shapes X (N_x vertices) and Y (N_y vertices)::

    desc (N, C) ──FmapNet.features──▶ feat (N, D) ──Φᵀ M──▶ A (K, D)
    A_x, A_y, λ_x, λ_y ──FunctionalMapLayer──▶ C_xy (K, K)   (maps functions on X to Y)
    C_yx, Φ_x, Φ_y ──nearest neighbour──▶ point map X → Y

* :func:`regularized_fmap` / :class:`FunctionalMapLayer`: the regularised least squares
  ``C = argmin ‖C A_x − A_y‖² + λ Σ_ij M_ij C_ij²`` with a mask ``M`` of eigenvalue
  differences, solved row by row in closed form with one batched :func:`torch.linalg.solve`
  (differentiable; passes ``gradcheck`` in float64).
* :class:`FmapNet`: the feature network.  AWFT channels are already intrinsic multi-scale
  descriptors, so the network only has to re-weight them and add spatial context: a
  log-standardising :class:`~torch_awft.nn.heads.DescriptorHead` input stage, then a few
  *DiffusionNet-lite* blocks (spectral heat diffusion with a learned time per channel in the
  isotropic basis, followed by a per-point MLP on ``[h, diffused h]``, residual).  There are no
  spatial-gradient features (DiffusionNet's ``build_grad``), which keeps every block at
  O(N·K·W) with the bases the precompute cache already holds.  ``n_blocks=0`` gives a plain
  per-point MLP.
* Losses: :func:`fmap_supervised_loss` (``‖C − C_gt‖²`` with :func:`ground_truth_fmap`) and
  :func:`fmap_unsupervised_loss` (orthogonality, Laplacian commutativity, bijectivity).
* :func:`load_fmap_checkpoint`, :func:`learned_point_map`: the inference interface used by the
  correspondence evaluation.

Conventions: ``C_xy`` has shape ``(K_y, K_x)`` and maps the spectral coefficients of a function
on X to those of its transport on Y (``Φ_y C_xy a ≈ f∘T`` for ``f = Φ_x a``).  Eigenvalues are
divided by the larger of the two shapes' largest eigenvalue before building masks or
commutativity terms, so that ``lam`` does not depend on the shapes' scale.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from torch_awft.errors import TorchAWFTError
from torch_awft.nn._checkpoint import load_weights
from torch_awft.nn.heads import DescriptorHead

__all__ = [
    "CHECKPOINT_FORMAT",
    "FmapNet",
    "FunctionalMapLayer",
    "SpectralDiffusionBlock",
    "fmap_mask",
    "fmap_supervised_loss",
    "fmap_unsupervised_loss",
    "ground_truth_fmap",
    "learned_point_map",
    "load_fmap_checkpoint",
    "point_map_from_fmap",
    "regularized_fmap",
    "spectral_coefficients",
]

log = logging.getLogger(__name__)

#: Version of the checkpoint dictionary written by ``training/train_fmap.py``.
CHECKPOINT_FORMAT = 1
_MASKS = ("resolvent", "difference")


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


# ---------------------------------------------------------------------------------------------
# The feature network
# ---------------------------------------------------------------------------------------------


class SpectralDiffusionBlock(nn.Module):
    """DiffusionNet-lite block: spectral heat diffusion (learned time per channel) + MLP.

    ``h ← h + MLP([h, Φ exp(−λ t) Φᵀ M h])``.  Times are clamped to ≥ 0 and start at 0 (the
    diffusion starts as the identity, as in DiffusionNet).

    Shapes
    ------
    h (N, W), evecs (N, K), evals (K,), mass (N,) → (N, W)
    """

    def __init__(self, width: int, hidden: int | None = None, dropout: float = 0.0) -> None:
        super().__init__()
        hidden = int(hidden or width)
        self.width = int(width)
        self.diffusion_time = nn.Parameter(torch.zeros(width))
        layers: list[nn.Module] = [nn.Linear(2 * width, hidden), nn.GELU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        layers.append(nn.Linear(hidden, width))
        self.mlp = nn.Sequential(*layers)

    def diffuse(self, h: Tensor, evecs: Tensor, evals: Tensor, mass: Tensor) -> Tensor:
        """``Φ diag(exp(−λ t_c)) Φᵀ M h`` per channel c; (N, W) → (N, W)."""
        t = self.diffusion_time.clamp_min(0)
        coef = spectral_coefficients(h, evecs, mass)  # (K, W)
        return evecs @ (torch.exp(-evals.unsqueeze(-1) * t) * coef)

    def forward(self, h: Tensor, evecs: Tensor, evals: Tensor, mass: Tensor) -> Tensor:
        return h + self.mlp(torch.cat([h, self.diffuse(h, evecs, evals, mass)], dim=-1))


class FmapNet(nn.Module):
    """Per-point features on AWFT channels for the functional-map layer.

    Parameters
    ----------
    in_channels : C (e.g. 80 for the ``awft`` method, preset ``paper-awft80``)
    out_channels : D, the feature size fed to the functional-map layer (≥ ``k``)
    width : W, the width of the diffusion blocks
    n_blocks : number of :class:`SpectralDiffusionBlock` (0: a per-point MLP only)
    k : eigenpairs of the functional map (30)
    k_diffusion : eigenpairs used by the diffusion blocks (≥ k)
    lam, mask, gamma : :class:`FunctionalMapLayer` settings
    method : name of the input descriptor method (:mod:`torch_awft.apps.correspondence`), stored
        so that a checkpoint says which descriptors it expects
    log_input, eps, dropout : input stage and MLP options (see
        :class:`~torch_awft.nn.heads.DescriptorHead`)

    Shapes
    ------
    ``features(desc (N, C), evecs (N, ≥k_diffusion), evals (≥k_diffusion,), mass (N,))``
    → (N, D); ``fmap(...)`` for a pair → C_xy (k, k).  Inputs are cast to the module's dtype.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int = 64,
        width: int = 64,
        n_blocks: int = 2,
        *,
        k: int = 30,
        k_diffusion: int = 128,
        lam: float = 100.0,
        mask: str = "resolvent",
        gamma: float = 0.5,
        method: str = "awft",
        log_input: bool = True,
        eps: float = 1e-6,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if k_diffusion < k:
            raise ValueError(f"FmapNet: k_diffusion ({k_diffusion}) must be >= k ({k})")
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.width, self.n_blocks = int(width), int(n_blocks)
        self.k, self.k_diffusion = int(k), int(k_diffusion)
        self.method, self.dropout = str(method), float(dropout)
        self.frames = "aligned"  # frames mode of the input descriptors (set from checkpoints)
        # log-standardise the heavy-tailed TWP channels, then one linear map to the width
        self.input = DescriptorHead(in_channels, width, hidden=(), log_input=log_input,
                                    eps=eps, normalize_output=False)
        self.blocks = nn.ModuleList(
            SpectralDiffusionBlock(width, dropout=dropout) for _ in range(n_blocks)
        )
        self.output = nn.Linear(width, out_channels)
        self.fmap_layer = FunctionalMapLayer(lam=lam, mask=mask, gamma=gamma)

    def fit_normalization(self, descs: Tensor | Sequence[Tensor]) -> FmapNet:
        """Freeze the input standardisation from training descriptors (list of (N, C))."""
        self.input.fit_normalization(descs)
        return self

    def _dtype(self) -> torch.dtype:
        return self.output.weight.dtype

    def features(self, desc: Tensor, evecs: Tensor, evals: Tensor, mass: Tensor) -> Tensor:
        """Per-vertex features (N, D) from descriptors (N, C) and the isotropic basis."""
        dt = self._dtype()
        kd = self.k_diffusion
        if evecs.shape[-1] < kd:
            raise ValueError(f"FmapNet needs {kd} eigenpairs for diffusion, got "
                             f"{evecs.shape[-1]}")
        evecs, evals, mass = evecs[..., :kd].to(dt), evals[..., :kd].to(dt), mass.to(dt)
        h = self.input(desc.to(dt))
        for block in self.blocks:
            h = block(h, evecs, evals, mass)
        return self.output(h)

    def fmap(self, feat_x: Tensor, feat_y: Tensor, evecs_x: Tensor, evecs_y: Tensor,
             mass_x: Tensor, mass_y: Tensor, evals_x: Tensor, evals_y: Tensor) -> Tensor:
        """C_xy (k, k) from the features of X and Y (first ``k`` eigenpairs used)."""
        dt, k = self._dtype(), self.k
        return self.fmap_layer(feat_x, feat_y, evecs_x[..., :k].to(dt), evecs_y[..., :k].to(dt),
                               mass_x.to(dt), mass_y.to(dt), evals_x[..., :k].to(dt),
                               evals_y[..., :k].to(dt))

    def config(self) -> dict[str, Any]:
        """Constructor arguments; ``FmapNet(**net.config())`` rebuilds the same layout."""
        return {
            "in_channels": self.in_channels, "out_channels": self.out_channels,
            "width": self.width, "n_blocks": self.n_blocks, "k": self.k,
            "k_diffusion": self.k_diffusion, "lam": self.fmap_layer.lam,
            "mask": self.fmap_layer.mask, "gamma": self.fmap_layer.gamma,
            "method": self.method, "log_input": self.input.log_input, "eps": self.input.eps,
            "dropout": self.dropout,
        }


# ---------------------------------------------------------------------------------------------
# Inference interface
# ---------------------------------------------------------------------------------------------


def load_fmap_checkpoint(path: str | os.PathLike) -> FmapNet:
    """The :class:`FmapNet` of a ``training/train_fmap.py`` checkpoint, in eval mode on CPU.

    ``model.method`` names the descriptor method it expects (e.g. ``"awft"``) and
    ``model.frames`` the frames mode of its training descriptors (``"aligned"`` when the
    checkpoint does not say).

    Raises
    ------
    TorchAWFTError
        Unreadable file, or not a functional-map checkpoint (the message names the file).
    """
    path = Path(path)
    state = load_weights(path, "functional-map checkpoint")
    if not isinstance(state, Mapping) or state.get("kind") != "fmap_net":
        raise TorchAWFTError(f"{path}: not a functional-map checkpoint (written by "
                             "training/train_fmap.py)")
    if state.get("format") != CHECKPOINT_FORMAT:
        raise TorchAWFTError(f"{path}: unknown checkpoint format {state.get('format')!r}")
    model = FmapNet(**state["model_config"])
    model.load_state_dict(state["model_state"])
    config = state.get("config")
    model.frames = str(config.get("frames", "aligned")) if isinstance(config, Mapping) \
        else "aligned"
    return model.eval()


def _isotropic(bases: Any) -> tuple[NDArray, NDArray, NDArray]:
    """(evecs (N, K), evals (K,), mass (N,)) of the isotropic operator (index 0)."""
    cfg = getattr(bases, "configs", None)
    if cfg is not None and cfg and not cfg[0].isotropic:
        raise ValueError(f"bases: operator 0 is {cfg[0]}, expected the isotropic one")
    return np.asarray(bases.evecs[0]), np.asarray(bases.evals[0]), np.asarray(bases.mass)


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
def learned_point_map(model: FmapNet, desc_x: NDArray, desc_y: NDArray, bases_x: Any,
                      bases_y: Any) -> NDArray[np.int64]:
    """For every vertex of X its match on Y, from the learned functional map ``C_yx``.

    Parameters
    ----------
    model : a trained :class:`FmapNet` (:func:`load_fmap_checkpoint`)
    desc_x : (N_x, C) float array of ``model.method``'s descriptors of X
        (as from :func:`torch_awft.apps.correspondence.describe_samples`)
    desc_y : (N_y, C) float array, the same for Y
    bases_x, bases_y : :class:`~torch_awft.geometry.bases.SpectralBases`; the isotropic operator
        (index 0) with at least ``model.k_diffusion`` eigenpairs is used

    Returns
    -------
    (N_x,) int64 numpy array: vertex of Y matched to each vertex of X
    """
    was = model.training
    model.eval()
    try:
        evecs_x, evals_x, mass_x = (torch.as_tensor(a) for a in _isotropic(bases_x))
        evecs_y, evals_y, mass_y = (torch.as_tensor(a) for a in _isotropic(bases_y))
        fx = model.features(torch.as_tensor(desc_x), evecs_x, evals_x, mass_x)
        fy = model.features(torch.as_tensor(desc_y), evecs_y, evals_y, mass_y)
        c_yx = model.fmap(fy, fx, evecs_y, evecs_x, mass_y, mass_x, evals_y, evals_x)
    finally:
        model.train(was)
    return point_map_from_fmap(c_yx, evecs_x, evecs_y)
