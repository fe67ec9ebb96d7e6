"""DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov, "DiffusionNet: Discretization Agnostic
Learning on Surfaces", ACM TOG 2022), written from the paper on the project's own operators.

Layer 4 (torch).  A network of residual blocks acting on per-vertex features ``h (N, W)``:

1. **Learned diffusion** (§3.2, spectral acceleration): every channel c is diffused for its own
   learned time ``t_c ≥ 0`` with the isotropic heat operator in a truncated eigenbasis,
   ``h_t = Φ diag(exp(−λ t_c)) Φᵀ M h``.
2. **Spatial gradient features** (§3.3): the tangent gradient of every diffused channel,
   ``w = (G_x + i G_y) h_t`` (complex, :func:`torch_awft.geometry.gradients.gradient_operator`),
   a learned complex-linear map across channels ``b = A w`` (``A = A_re + i A_im``: rotation and
   scaling of gradients), and the inner-product nonlinearity ``g = tanh(Re(conj(w) ⊙ b))``.
   The result does not depend on the tangent basis chosen at each vertex, only on the side of
   the normal (so it can tell orientation, unlike a function of the spectrum alone).
3. **Per-vertex MLP** on ``[h, h_t, g]`` (3W → hidden → W, ReLU, optional dropout) and a
   residual connection ``h ← h + MLP(...)``.

A first linear layer lifts the input channels to the width W and a last one maps to the
output size.  Defaults (width 128, 4 blocks, output set by the caller) are the paper's and
ULRSSM's.  Shapes are unbatched (one shape at a time, N vertices); any float dtype and device.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

__all__ = ["DiffusionNet", "DiffusionNetBlock", "SpatialGradientFeatures", "SurfaceOperators",
           "spectral_diffusion"]


@dataclass(frozen=True, eq=False)
class SurfaceOperators:
    """What DiffusionNet needs of one shape.

    Attributes
    ----------
    evecs : (N, K) tensor, mass-orthonormal isotropic eigenvectors
    evals : (K,) tensor, ascending eigenvalues
    mass : (N,) tensor, lumped mass
    grad : sparse COO tensor (2N, N): rows ``0..N-1`` are ``G_x``, rows ``N..2N-1`` ``G_y``
    """

    evecs: Tensor
    evals: Tensor
    mass: Tensor
    grad: Tensor

    @property
    def n_vertices(self) -> int:
        return int(self.evecs.shape[0])

    @classmethod
    def from_numpy(cls, evecs: Any, evals: Any, mass: Any, grad_x: Any, grad_y: Any, *,
                   dtype: torch.dtype = torch.float32, device: Any = None) -> SurfaceOperators:
        """From arrays and the two scipy sparse gradient matrices (N × N)."""
        import scipy.sparse as sp

        g = sp.vstack([sp.coo_matrix(grad_x), sp.coo_matrix(grad_y)]).tocoo()
        return cls.from_coo(evecs, evals, mass, g.row, g.col, g.data, dtype=dtype,
                            device=device)

    @classmethod
    def from_coo(cls, evecs: Any, evals: Any, mass: Any, rows: Any, cols: Any, vals: Any, *,
                 dtype: torch.dtype = torch.float32, device: Any = None) -> SurfaceOperators:
        """From arrays ``evecs (N, K)``, ``evals (K,)``, ``mass (N,)`` and the stacked
        ``(2N × N)`` tangent gradient ``[G_x; G_y]`` as COO ``rows, cols, vals (E,)``."""
        n = int(np.shape(evecs)[0])
        idx = torch.as_tensor(np.stack([rows, cols]).astype(np.int64))
        grad = torch.sparse_coo_tensor(idx, torch.as_tensor(vals), (2 * n, n), dtype=dtype,
                                       device=device, check_invariants=False).coalesce()
        return cls(torch.as_tensor(np.asarray(evecs), dtype=dtype, device=device),
                   torch.as_tensor(np.asarray(evals), dtype=dtype, device=device),
                   torch.as_tensor(np.asarray(mass), dtype=dtype, device=device), grad)

    def to(self, device: Any = None, dtype: torch.dtype | None = None) -> SurfaceOperators:
        return SurfaceOperators(*(t.to(device=device, dtype=dtype)
                                  for t in (self.evecs, self.evals, self.mass, self.grad)))


def spectral_diffusion(h: Tensor, times: Tensor, evecs: Tensor, evals: Tensor,
                       mass: Tensor) -> Tensor:
    """``Φ diag(exp(−λ t_c)) Φᵀ M h`` for every channel c.

    Parameters
    ----------
    h : (N, W); times : (W,) ≥ 0; evecs : (N, K); evals : (K,); mass : (N,)

    Returns
    -------
    (N, W)
    """
    coef = evecs.transpose(0, 1) @ (mass.unsqueeze(-1) * h)  # (K, W)
    return evecs @ (torch.exp(-evals.unsqueeze(-1) * times.unsqueeze(0)) * coef)


class SpatialGradientFeatures(nn.Module):
    """``tanh(Re(conj(w) ⊙ A w))`` for per-vertex complex gradients ``w`` of W channels.

    ``A`` is complex-linear across channels (``A_re``, ``A_im``: W × W); with
    ``with_rotation=False`` it is real (scaling/mixing only, no rotation).

    Shapes: ``w_re, w_im (N, W) → (N, W)``.
    """

    def __init__(self, width: int, with_rotation: bool = True) -> None:
        super().__init__()
        self.width, self.with_rotation = int(width), bool(with_rotation)
        self.a_re = nn.Linear(width, width, bias=False)
        self.a_im = nn.Linear(width, width, bias=False) if with_rotation else None

    def forward(self, w_re: Tensor, w_im: Tensor) -> Tensor:
        if self.a_im is None:
            b_re, b_im = self.a_re(w_re), self.a_re(w_im)
        else:
            b_re = self.a_re(w_re) - self.a_im(w_im)
            b_im = self.a_re(w_im) + self.a_im(w_re)
        return torch.tanh(w_re * b_re + w_im * b_im)


class DiffusionNetBlock(nn.Module):
    """One DiffusionNet block: learned diffusion, gradient features, MLP, residual.

    Parameters
    ----------
    width : W
    mlp_hidden : hidden sizes of the per-vertex MLP (default ``(W, W)``)
    dropout : dropout after each hidden layer of the MLP
    with_gradient_features, with_gradient_rotation : the §3.3 features and their rotation

    Shapes: ``h (N, W)``, :class:`SurfaceOperators` of the shape → (N, W).
    """

    def __init__(self, width: int, mlp_hidden: Sequence[int] | None = None, dropout: float = 0.0,
                 with_gradient_features: bool = True,
                 with_gradient_rotation: bool = True) -> None:
        super().__init__()
        self.width = int(width)
        # t = |t_raw|: starts at 0 (the diffusion starts as the projection onto the basis)
        self.diffusion_time = nn.Parameter(torch.zeros(self.width))
        self.gradient_features = (SpatialGradientFeatures(width, with_gradient_rotation)
                                  if with_gradient_features else None)
        sizes = [(3 if with_gradient_features else 2) * self.width,
                 *(mlp_hidden if mlp_hidden is not None else (self.width, self.width))]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(a, b), nn.ReLU()]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
        layers.append(nn.Linear(sizes[-1], self.width))
        self.mlp = nn.Sequential(*layers)

    def times(self) -> Tensor:
        """The diffusion times t_c ≥ 0, (W,)."""
        return self.diffusion_time.abs()

    def forward(self, h: Tensor, ops: SurfaceOperators) -> Tensor:
        ht = spectral_diffusion(h, self.times(), ops.evecs, ops.evals, ops.mass)
        parts = [h, ht]
        if self.gradient_features is not None:
            n = h.shape[0]
            w = torch.sparse.mm(ops.grad, ht)  # (2N, W)
            parts.append(self.gradient_features(w[:n], w[n:]))
        return h + self.mlp(torch.cat(parts, dim=-1))


class DiffusionNet(nn.Module):
    """DiffusionNet: linear lift, ``n_blocks`` :class:`DiffusionNetBlock`, linear output.

    Parameters
    ----------
    in_channels : C_in
    out_channels : C_out (256 in ULRSSM)
    width : W (128)
    n_blocks : number of blocks (4)
    mlp_hidden, dropout, with_gradient_features, with_gradient_rotation : block options
    k_eig : eigenpairs used by the diffusion (the first ``k_eig`` of the operators; None: all)

    Shapes
    ------
    ``forward(x (N, C_in), ops: SurfaceOperators) → (N, C_out)`` in the module's dtype
    (inputs and operators are cast to it).
    """

    def __init__(self, in_channels: int, out_channels: int = 256, width: int = 128,
                 n_blocks: int = 4, *, mlp_hidden: Sequence[int] | None = None,
                 dropout: float = 0.0, with_gradient_features: bool = True,
                 with_gradient_rotation: bool = True, k_eig: int | None = 128) -> None:
        super().__init__()
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.width, self.n_blocks = int(width), int(n_blocks)
        self.mlp_hidden = None if mlp_hidden is None else [int(x) for x in mlp_hidden]
        self.dropout = float(dropout)
        self.with_gradient_features = bool(with_gradient_features)
        self.with_gradient_rotation = bool(with_gradient_rotation)
        self.k_eig = None if k_eig is None else int(k_eig)
        self.first = nn.Linear(self.in_channels, self.width)
        self.blocks = nn.ModuleList(
            DiffusionNetBlock(self.width, self.mlp_hidden, self.dropout,
                              self.with_gradient_features, self.with_gradient_rotation)
            for _ in range(self.n_blocks))
        self.last = nn.Linear(self.width, self.out_channels)

    def config(self) -> dict[str, Any]:
        """Constructor arguments: ``DiffusionNet(**net.config())`` rebuilds the layout."""
        return {"in_channels": self.in_channels, "out_channels": self.out_channels,
                "width": self.width, "n_blocks": self.n_blocks, "mlp_hidden": self.mlp_hidden,
                "dropout": self.dropout, "with_gradient_features": self.with_gradient_features,
                "with_gradient_rotation": self.with_gradient_rotation, "k_eig": self.k_eig}

    def forward(self, x: Tensor, ops: SurfaceOperators) -> Tensor:
        dt, dev = self.first.weight.dtype, self.first.weight.device
        k = ops.evecs.shape[-1] if self.k_eig is None else self.k_eig
        if ops.evecs.shape[-1] < k:
            raise ValueError(f"DiffusionNet needs {k} eigenpairs, the operators hold "
                             f"{ops.evecs.shape[-1]}")
        if x.shape[0] != ops.n_vertices:
            raise ValueError(f"DiffusionNet: {x.shape[0]} input rows for a shape of "
                             f"{ops.n_vertices} vertices")
        ops = SurfaceOperators(ops.evecs[:, :k].to(dev, dt), ops.evals[:k].to(dev, dt),
                               ops.mass.to(dev, dt), ops.grad.to(dev, dt))
        h = self.first(x.to(dev, dt))
        for block in self.blocks:
            h = block(h, ops)
        return self.last(h)
