"""Learned heads on AWFT channels, and the metric-learning losses to train them.

Layer 4 (torch).  A head maps per-vertex descriptor channels ``(B, N, C)`` (or ``(N, C)``) to
an embedding ``(B, N, D)``; correspondence is nearest neighbour in the embedding.

TWP channels are positive and heavy-tailed (unit L2 norm over ~7k vertices puts typical
values near 1e-2 with long tails), so :class:`DescriptorHead` first takes
``log(x + eps)`` and standardises every channel with statistics frozen from training data
(:meth:`DescriptorHead.fit_normalization`), then runs a per-point MLP.  Rows are L2-normalised
at the end so that the triplet margin is scale-free.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from torch_awft.nn.layer import AWFTLayer

__all__ = [
    "DescriptorHead",
    "LearnedAWFT",
    "contrastive_loss",
    "triplet_loss",
]


class DescriptorHead(nn.Module):
    """Per-point MLP ``C → hidden → … → D`` with a log-standardising input stage.

    Parameters
    ----------
    in_channels : C
    out_channels : D (embedding size)
    hidden : sizes of the hidden layers
    log_input : apply ``log(x + eps)`` first (for positive TWP features)
    eps : offset of the log
    dropout : dropout after each hidden layer
    normalize_output : L2-normalise each embedding row

    Shapes
    ------
    x : (N, C) or (B, N, C) → (N, D) or (B, N, D)
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int = 32,
        hidden: Sequence[int] = (128, 128),
        *,
        log_input: bool = True,
        eps: float = 1e-6,
        dropout: float = 0.0,
        normalize_output: bool = True,
    ) -> None:
        super().__init__()
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.log_input, self.eps, self.normalize_output = log_input, float(eps), normalize_output
        self.dropout = float(dropout)
        self.register_buffer("shift", torch.zeros(in_channels))
        self.register_buffer("scale", torch.ones(in_channels))
        layers: list[nn.Module] = []
        width = in_channels
        for h in hidden:
            layers += [nn.Linear(width, h), nn.GELU()]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
            width = h
        layers.append(nn.Linear(width, out_channels))
        self.mlp = nn.Sequential(*layers)

    def _pre(self, x: Tensor) -> Tensor:
        if x.shape[-1] != self.in_channels:
            raise ValueError(
                f"DescriptorHead expects {self.in_channels} channels, got {x.shape[-1]}"
            )
        if self.log_input:
            x = torch.log(x.clamp_min(0) + self.eps)
        return x

    @torch.no_grad()
    def fit_normalization(self, x: Tensor | Sequence[Tensor]) -> DescriptorHead:
        """Freeze per-channel mean/std of the (log-)inputs from training descriptors."""
        xs = [x] if torch.is_tensor(x) else list(x)
        flat = torch.cat([self._pre(t.to(self.shift)).reshape(-1, self.in_channels) for t in xs])
        self.shift.copy_(flat.mean(0))
        self.scale.copy_(flat.std(0).clamp_min(1e-6))
        return self

    def forward(self, x: Tensor) -> Tensor:
        z = self.mlp((self._pre(x) - self.shift) / self.scale)
        return F.normalize(z, dim=-1) if self.normalize_output else z

    def config(self) -> dict[str, Any]:
        """Constructor arguments, to save beside a checkpoint.

        ``DescriptorHead(**head.config())`` rebuilds the same module layout (``dropout`` is
        included because its modules shift the indices of the ``mlp`` state-dict keys).
        """
        hidden = [m.out_features for m in self.mlp if isinstance(m, nn.Linear)][:-1]
        return {
            "in_channels": self.in_channels, "out_channels": self.out_channels,
            "hidden": hidden, "log_input": self.log_input, "eps": self.eps,
            "dropout": self.dropout, "normalize_output": self.normalize_output,
        }


class LearnedAWFT(nn.Module):
    """An :class:`~torch_awft.nn.layer.AWFTLayer` with a learnable window, then a head.

    ``forward(f, bases)`` takes the input functions ``(B, N, F)`` and the bases; the window
    scales (``learn_tau``) and optionally an RBF spectral modulation are trained together with
    the head.
    """

    def __init__(self, layer: AWFTLayer, head: DescriptorHead) -> None:
        super().__init__()
        self.layer, self.head = layer, head

    def forward(self, f: Tensor, bases: Any, mask: Tensor | None = None) -> Tensor:
        return self.head(self.layer(f, bases, mask))


def triplet_loss(anchor: Tensor, positive: Tensor, negative: Tensor, margin: float = 0.2) -> Tensor:
    """Mean triplet margin loss ``max(0, ‖a − p‖ − ‖a − n‖ + margin)``; inputs (T, D)."""
    return F.triplet_margin_loss(anchor, positive, negative, margin=margin)


def contrastive_loss(
    anchor: Tensor, positive: Tensor, negative: Tensor, margin: float = 0.5
) -> Tensor:
    """Contrastive loss: ``‖a − p‖² + max(0, margin − ‖a − n‖)²``, averaged; inputs (T, D)."""
    pos = (anchor - positive).pow(2).sum(-1)
    neg = F.relu(margin - (anchor - negative).norm(dim=-1)).pow(2)
    return (pos + neg).mean()
