"""Spectral bases as torch tensors: the one conversion, and padded batches of several shapes.

Layer nn (torch). :func:`bases_tensors` is the package's one conversion of a
:class:`~torch_awft.geometry.bases.SpectralBases` (numpy) into tensors; every torch consumer
(the layer, :func:`collate_bases`, the saliency maps) goes through it.  :func:`collate_bases`
stacks the bases of several shapes into a :class:`BatchedBases` of padded tensors (padded
vertices have zero mass, zero eigenvector rows and ``mask = False``; they contribute nothing
and come out as zeros); :func:`collate_functions` and :func:`split_batch` pad and unpad the
per-vertex functions the same way.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from torch_awft._validation import invalid
from torch_awft.geometry.bases import (
    OperatorConfig,
    SpectralBases,
    canonical_config,
    find_operator,
)

__all__ = ["BatchedBases", "bases_tensors", "collate_bases", "collate_functions", "split_batch"]

OperatorLike = OperatorConfig | tuple[float, float]


def _canon(op: Any) -> OperatorConfig:
    if isinstance(op, OperatorConfig):
        return canonical_config(op.alpha, op.theta)
    try:
        alpha, theta = op
    except (TypeError, ValueError):
        raise invalid("AWFTLayer", "operators", "a list of OperatorConfig or (alpha, theta) "
                      "pairs (theta in radians)", op) from None
    return canonical_config(alpha, theta)


def _find_operators(
    configs: Sequence[OperatorConfig], wanted: Sequence[OperatorConfig]
) -> list[int]:
    return [find_operator(configs, w.alpha, w.theta) for w in wanted]


def _unique(items: Sequence[Any]) -> list[Any]:
    """``items`` without repeats, in order of first appearance."""
    return list(dict.fromkeys(items))


def _read_tensor(x: Any, **kw: Any) -> Tensor:
    """``torch.as_tensor(x, **kw)`` for an input the library only reads: a read-only numpy
    array (the library's meshes, bases and functions are read-only) is shared without
    torch's "not writable" warning, since nothing writes through the tensor."""
    if isinstance(x, np.ndarray) and not x.flags.writeable:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
            return torch.as_tensor(x, **kw)
    return torch.as_tensor(x, **kw)


def bases_tensors(
    bases: SpectralBases,
    operators: Sequence[int] | None = None,
    n_eig: int | None = None,
    *,
    dtype: torch.dtype = torch.float32,
    device: Any = None,
    evals_dtype: torch.dtype = torch.float64,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The arrays of one shape's bases as tensors: ``(evecs, evals, mass, area)``.

    Parameters
    ----------
    bases : SpectralBases
    operators : sequence of int, optional
        Positions of the operators to keep, in order (repeats allowed; default all).  An
        ascending run of positions is taken as a view of ``bases.evecs``, not a copy.
    n_eig : int, optional
        Keep the first ``n_eig`` eigenpairs (default all).
    dtype : torch.dtype
        Working dtype of ``evecs`` and ``mass``.
    device :
        Where the tensors go.
    evals_dtype : torch.dtype
        dtype of ``evals`` (float64 by default: the window is computed in float64, spec §14.2).

    Returns
    -------
    evecs : Tensor of shape (O', N, K'), ``dtype``
    evals : Tensor of shape (O', K'), ``evals_dtype``
    mass : Tensor of shape (N,), ``dtype``
    area : Tensor of shape (), float64
    """
    k = bases.k if n_eig is None else int(n_eig)
    if k > bases.k:
        raise ValueError(f"requested {k} eigenpairs, only {bases.k} available")
    idx = list(range(bases.n_operators)) if operators is None else [int(i) for i in operators]
    if idx and idx == list(range(idx[0], idx[-1] + 1)):  # a view, no copy of the (O, N, K) array
        evecs, evals = bases.evecs[idx[0] : idx[-1] + 1], bases.evals[idx[0] : idx[-1] + 1]
    else:
        evecs, evals = bases.evecs[idx], bases.evals[idx]
    return (
        _read_tensor(np.ascontiguousarray(evecs[:, :, :k]), dtype=dtype, device=device),
        _read_tensor(np.ascontiguousarray(evals[:, :k]), dtype=evals_dtype, device=device),
        _read_tensor(np.ascontiguousarray(bases.mass), dtype=dtype, device=device),
        torch.as_tensor(float(bases.area), dtype=torch.float64, device=device),
    )


# ---------------------------------------------------------------------------------------------
# Batching
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BatchedBases:
    """Spectral bases of B shapes, padded to a common vertex count N = max N_b.

    Attributes
    ----------
    evecs : Tensor of shape (B, O, N, K), working dtype
        Eigenvectors; rows of padded vertices are 0.
    evals : Tensor of shape (B, O, K), float64
        Eigenvalues (kept in float64 for the window, spec §14.2).
    mass : Tensor of shape (B, N), working dtype
        Lumped mass; 0 on padded vertices.
    area : Tensor of shape (B,), float64
        Total area of each shape.
    mask : Tensor of shape (B, N), bool
        True on real vertices.
    n_vertices : list of int, length B
        N_b of each shape (its vertices are rows ``0 .. N_b - 1``).
    configs : list of OperatorConfig, length O
        The operators, the same for every shape.
    """

    evecs: Tensor
    evals: Tensor
    mass: Tensor
    area: Tensor
    mask: Tensor
    n_vertices: list[int]
    configs: list[OperatorConfig]

    def __len__(self) -> int:
        return int(self.evecs.shape[0])

    @property
    def k(self) -> int:
        return int(self.evecs.shape[-1])

    @property
    def n_operators(self) -> int:
        return int(self.evecs.shape[1])

    @property
    def device(self) -> torch.device:
        return self.evecs.device

    @property
    def dtype(self) -> torch.dtype:
        return self.evecs.dtype

    def to(self, device: Any = None, dtype: torch.dtype | None = None) -> BatchedBases:
        """Move to ``device``; ``dtype`` applies to ``evecs`` and ``mass`` (evals, area stay
        float64). Returns ``self`` when nothing changes."""
        evecs = self.evecs.to(device=device, dtype=dtype)
        if evecs is self.evecs and (device is None or self.mask.device == evecs.device):
            return self
        return replace(
            self,
            evecs=evecs,
            mass=self.mass.to(device=device, dtype=dtype),
            evals=self.evals.to(device=device),
            area=self.area.to(device=device),
            mask=self.mask.to(device=device),
        )

    def select(self, operators: Sequence[OperatorLike]) -> BatchedBases:
        """Only the given operators, in the given order (repeats allowed)."""
        idx = _find_operators(self.configs, [_canon(o) for o in operators])
        if _is_run(idx):  # a contiguous run (the common "all, in order"): views, no copy
            o0, n_sel = idx[0], len(idx)
            return replace(self, evecs=self.evecs.narrow(1, o0, n_sel),
                           evals=self.evals.narrow(1, o0, n_sel),
                           configs=list(self.configs[o0:o0 + n_sel]))
        it = torch.as_tensor(idx, device=self.evecs.device)
        return replace(
            self,
            evecs=self.evecs.index_select(1, it),
            evals=self.evals.index_select(1, it),
            configs=[self.configs[i] for i in idx],
        )

    def truncate(self, k: int) -> BatchedBases:
        """The first ``k`` eigenpairs of every operator."""
        if k > self.k:
            raise ValueError(f"requested {k} eigenpairs, only {self.k} available")
        return replace(self, evecs=self.evecs[..., :k], evals=self.evals[..., :k])


def _is_run(idx: Sequence[int]) -> bool:
    """Whether ``idx`` is ``i, i+1, ..., i+n-1`` (n ≥ 1), i.e. selectable by a view."""
    return len(idx) > 0 and list(idx) == list(range(idx[0], idx[0] + len(idx)))


def collate_bases(
    bases: Sequence[SpectralBases],
    operators: Sequence[OperatorLike] | None = None,
    n_eig: int | None = None,
    device: Any = None,
    dtype: torch.dtype = torch.float32,
    n_max: int | None = None,
) -> BatchedBases:
    """Stack the bases of several shapes into padded tensors.

    Parameters
    ----------
    bases : sequence of SpectralBases, length B
    operators : sequence of OperatorConfig or (alpha, theta), optional
        Operators to keep, in order (default: all, and then every shape must list the same
        operators in the same order).
    n_eig : int, optional
        Keep the first ``n_eig`` eigenpairs (default: all; every shape must then have the same K).
    device, dtype :
        Where and in which precision ``evecs``/``mass`` go (evals and area are float64).
    n_max : int, optional
        Pad to this many vertices (default: the largest N).

    Returns
    -------
    BatchedBases
    """
    if len(bases) == 0:
        raise ValueError("collate_bases needs at least one SpectralBases")
    if operators is not None:
        ops = [_canon(o) for o in operators]
        idx = [[b.index(o.alpha, o.theta) for o in ops] for b in bases]
    else:
        idx = [list(range(b.n_operators)) for b in bases]
    held = [[b.configs[j] for j in ix] for b, ix in zip(bases, idx, strict=True)]
    configs = [canonical_config(c.alpha, c.theta) for c in held[0]]
    for i, cfgs in enumerate(held[1:], 1):
        other = [canonical_config(c.alpha, c.theta) for c in cfgs]
        if len(other) != len(configs) or any(
            a.alpha != c.alpha or abs(a.theta - c.theta) > 1e-9
            for a, c in zip(other, configs, strict=False)
        ):
            raise ValueError(
                f"shape {i} has operators {cfgs}, shape 0 has {held[0]}; "
                "pass operators=... to select common ones"
            )
    ks = [b.k for b in bases]
    if n_eig is None:
        if len(set(ks)) != 1:
            raise ValueError(f"shapes have different numbers of eigenpairs {ks}; pass n_eig")
        n_eig = ks[0]
    if n_eig > min(ks):
        raise ValueError(f"n_eig={n_eig} but a shape has only {min(ks)} eigenpairs")
    ns = [b.n_vertices for b in bases]
    n = max(ns) if n_max is None else int(n_max)
    if n < max(ns):
        raise ValueError(f"n_max={n} is smaller than the largest shape ({max(ns)} vertices)")
    bsz, o = len(bases), len(configs)
    dtype = torch.float64 if dtype is None else dtype
    evecs = torch.zeros(bsz, o, n, n_eig, dtype=dtype, device=device)
    evals = torch.zeros(bsz, o, n_eig, dtype=torch.float64, device=device)
    mass = torch.zeros(bsz, n, dtype=dtype, device=device)
    area = torch.zeros(bsz, dtype=torch.float64, device=device)
    mask = torch.zeros(bsz, n, dtype=torch.bool, device=device)
    for i, (b, ix) in enumerate(zip(bases, idx, strict=True)):
        evecs[i, :, : ns[i]], evals[i], mass[i, : ns[i]], area[i] = bases_tensors(
            b, ix, n_eig, dtype=dtype, device=device
        )
        mask[i, : ns[i]] = True
    return BatchedBases(
        evecs=evecs,
        evals=evals,
        mass=mass,
        area=area,
        mask=mask,
        n_vertices=ns,
        configs=configs,
    )


def collate_functions(
    functions: Sequence[Any],
    n_max: int | None = None,
    device: Any = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Stack per-shape functions ``(N_b, F)`` (arrays or tensors) into zero-padded ``(B, N, F)``."""
    ts = [_read_tensor(x) for x in functions]
    ts = [t[:, None] if t.ndim == 1 else t for t in ts]
    nf = {t.shape[1] for t in ts}
    if len(nf) != 1:
        raise ValueError(f"functions have different numbers of columns {sorted(nf)}")
    n = max(t.shape[0] for t in ts) if n_max is None else int(n_max)
    dtype = dtype or (ts[0].dtype if ts[0].is_floating_point() else torch.get_default_dtype())
    out = torch.zeros(len(ts), n, nf.pop(), dtype=dtype, device=device)
    for i, t in enumerate(ts):
        out[i, : t.shape[0]] = t.to(device=device, dtype=dtype)
    return out


def split_batch(x: Tensor, n_vertices: Sequence[int]) -> list[Tensor]:
    """Undo the padding: ``x (B, N, C)`` → list of ``(N_b, C)`` views."""
    return [x[i, :n] for i, n in enumerate(n_vertices)]

