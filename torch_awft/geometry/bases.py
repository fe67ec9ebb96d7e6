"""Spectral bases of a shape: the first K eigenpairs of several (an)isotropic Laplacians.

This is layer 2 (numpy only). :class:`SpectralBases` is the contract between the precompute
stage, the cache, the transform and users' code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["OperatorConfig", "SpectralBases", "canonical_config"]


class OperatorConfig(NamedTuple):
    """One Laplacian: anisotropy ``alpha`` (0 = isotropic) and frame angle ``theta`` (radians).

    The isotropic operator is ``OperatorConfig(0.0, 0.0)``.
    """

    alpha: float
    theta: float

    @property
    def isotropic(self) -> bool:
        return self.alpha == 0.0

    @property
    def label(self) -> str:
        if self.isotropic:
            return "iso"
        return f"a{self.alpha:g}_t{math.degrees(self.theta):g}"


def canonical_config(alpha: float, theta: float) -> OperatorConfig:
    """Canonical form of an operator: θ is taken modulo π (θ and θ+π give the same tensor);
    α = 0 is the isotropic operator whatever θ.  θ values within 1e-12 of π map to 0.
    """
    alpha = float(alpha)
    if not math.isfinite(alpha) or alpha < 0:
        raise ValueError(f"alpha must be finite and >= 0, got {alpha}")
    if alpha == 0.0:
        return OperatorConfig(0.0, 0.0)
    theta = float(theta) % math.pi
    if abs(theta - math.pi) < 1e-12 or abs(theta) < 1e-12:
        theta = 0.0
    return OperatorConfig(alpha, theta)


@dataclass(frozen=True, eq=False)
class SpectralBases:
    """Eigenpairs of O Laplacians of one shape, all sharing the lumped mass matrix.

    Attributes
    ----------
    mass : ndarray of shape (N,), float64
        Diagonal of the lumped barycentric mass matrix A.
    area : float
        Total surface area S = mass.sum().
    configs : list of OperatorConfig, length O
        The (α, θ) of each operator, θ in radians, (0, 0) for the isotropic one.
    evals : ndarray of shape (O, K), float64
        Eigenvalues λ ≥ 0, ascending per operator (λ = |μ| of W φ = μ A φ, spec §7).
    evecs : ndarray of shape (O, N, K), float32 or float64
        A-orthonormal eigenvectors: ``evecs[o].T @ (mass[:, None] * evecs[o]) ≈ I``.
    meta : dict
        Free-form provenance (source file, frames mode, cache key, timings); ``"mesh_key"``
        is the content key of the mesh (:func:`~torch_awft.geometry.cache.mesh_key`).
    """

    mass: NDArray[np.float64]
    area: float
    configs: list[OperatorConfig]
    evals: NDArray[np.float64]
    evecs: NDArray[np.floating]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.mass.shape[0]
        o, k = self.evals.shape
        if self.evecs.shape != (o, n, k):
            raise ValueError(
                f"evecs has shape {self.evecs.shape}, expected (O, N, K) = ({o}, {n}, {k})"
            )
        if len(self.configs) != o:
            raise ValueError(f"{len(self.configs)} configs for {o} operators")

    @property
    def mesh_key(self) -> str | None:
        """SHA-256 of the mesh these bases belong to (None when built without a mesh)."""
        return self.meta.get("mesh_key")

    @property
    def n_vertices(self) -> int:
        return int(self.mass.shape[0])

    @property
    def k(self) -> int:
        return int(self.evals.shape[1])

    @property
    def n_operators(self) -> int:
        return int(self.evals.shape[0])

    def index(self, alpha: float, theta: float = 0.0) -> int:
        """Position of operator (α, θ) in :attr:`configs` (θ modulo π, α = 0 isotropic)."""
        want = canonical_config(alpha, theta)
        for i, c in enumerate(self.configs):
            if c.alpha == want.alpha and abs(c.theta - want.theta) < 1e-9:
                return i
        raise KeyError(f"operator (alpha={alpha}, theta={theta}) not in {self.configs}")

    def basis(self, alpha: float, theta: float = 0.0) -> tuple[NDArray, NDArray]:
        """``(evals (K,), evecs (N, K))`` of one operator."""
        i = self.index(alpha, theta)
        return self.evals[i], self.evecs[i]

    def truncate(self, k: int) -> SpectralBases:
        """The first ``k`` eigenpairs of every operator."""
        if k > self.k:
            raise ValueError(f"requested {k} eigenpairs, only {self.k} available")
        return SpectralBases(
            self.mass, self.area, list(self.configs), self.evals[:, :k],
            self.evecs[:, :, :k], dict(self.meta),
        )

    def select(self, configs: list[tuple[float, float]]) -> SpectralBases:
        """A SpectralBases holding only the given operators, in the given order."""
        idx = [self.index(a, t) for a, t in configs]
        return SpectralBases(
            self.mass, self.area, [self.configs[i] for i in idx], self.evals[idx],
            self.evecs[idx], dict(self.meta),
        )

    def to_torch(self, device: Any = None, dtype: Any = None) -> dict[str, Any]:
        """Tensors ``mass (N,)``, ``evals (O, K)``, ``evecs (O, N, K)`` and ``area`` (0-d).

        The only place in the geometry core that touches torch (imported lazily).
        """
        import torch

        dtype = dtype or torch.float32
        return {
            "mass": torch.as_tensor(self.mass, dtype=dtype, device=device),
            "area": torch.as_tensor(self.area, dtype=dtype, device=device),
            "evals": torch.as_tensor(self.evals, dtype=dtype, device=device),
            "evecs": torch.as_tensor(np.ascontiguousarray(self.evecs), dtype=dtype,
                                     device=device),
        }
