"""Spectral bases of a shape: the first K eigenpairs of several (an)isotropic Laplacians.

This is layer 2 (numpy only). :class:`SpectralBases` is the contract between the precompute
stage, the cache, the transform and users' code.
"""

from __future__ import annotations

import decimal
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from torch_awft.errors import ConfigError

__all__ = ["MissingOperatorError", "OperatorConfig", "SpectralBases", "canonical_config",
           "find_operator", "operator_label", "parse_operator_label"]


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
        """Short name, ``"iso"`` or ``"a<alpha>_t<theta in degrees>"`` (:func:`operator_label`)."""
        return operator_label(self.alpha, self.theta)


#: Short operator labels: ``iso`` or ``a<alpha>_t<theta in degrees>`` (numbers as ``%g``).
_LABEL = re.compile(r"a(?P<alpha>[0-9.eE+-]+)_t(?P<deg>[0-9.eE+-]+)")


def operator_label(alpha: float, theta: float) -> str:
    """The package's one short label of operator (α, θ), θ in radians: ``"iso"`` for α = 0,
    else ``f"a{α:g}_t{degrees(θ):g}"`` (``"a100_t45"``).  Channel names, cache provenance,
    saliency maps and messages all use it; :func:`parse_operator_label` reads it back."""
    if float(alpha) == 0.0:
        return "iso"
    return f"a{float(alpha):g}_t{math.degrees(float(theta)):g}"


def parse_operator_label(label: str) -> OperatorConfig:
    """The :class:`OperatorConfig` of an :func:`operator_label` (θ back in radians, canonical).

    Raises
    ------
    ValueError
        ``label`` is neither ``"iso"`` nor ``"a<alpha>_t<degrees>"``.
    """
    text = str(label).strip()
    if text == "iso":
        return OperatorConfig(0.0, 0.0)
    m = _LABEL.fullmatch(text)
    try:
        if m is None:
            raise ValueError
        return canonical_config(float(m["alpha"]), math.radians(float(m["deg"])))
    except ValueError:
        raise ValueError(f"operator label {label!r}: expected 'iso' or 'a<alpha>_t<degrees>' "
                         "(e.g. 'a100_t45')") from None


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


class MissingOperatorError(ConfigError, KeyError):
    """The bases lack an operator that was asked for (the message names the nearest one)."""

    __str__ = Exception.__str__  # not KeyError's quoted repr


def _typed_tolerance(theta: float) -> float:
    """Half a unit in the last decimal of ``repr(theta)`` (0.785 → 5e-4), at least 1e-9: an
    angle typed as ``0.785`` means π/4 to the precision it was written with."""
    exponent = decimal.Decimal(repr(float(theta))).as_tuple().exponent
    return max(1e-9, 0.5 * 10.0 ** exponent) if isinstance(exponent, int) else 1e-9


def find_operator(configs: Sequence[OperatorConfig], alpha: float, theta: float) -> int:
    """Position of operator (α, θ) in ``configs`` (θ in radians, modulo π; α = 0 isotropic).

    θ matches within 1e-9 rad, or within the precision either angle was written with, so that
    bases precomputed with ``thetas=[0, 0.785, 1.571, 2.356]`` serve the presets' exact π/4
    multiples; the nearest such operator is taken.

    Raises
    ------
    MissingOperatorError
        No operator matches; the message names the nearest one and what the bases hold.
    """
    want = canonical_config(alpha, theta)
    best, best_d, near, near_d = -1, math.inf, -1, math.inf
    for i, c in enumerate(configs):
        c = canonical_config(c.alpha, c.theta)
        d = abs(c.theta - want.theta)
        d = min(d, math.pi - d)
        if c.alpha == want.alpha and d <= max(_typed_tolerance(c.theta),
                                              _typed_tolerance(want.theta)) and d < best_d:
            best, best_d = i, d
        score = d + abs(math.log1p(c.alpha) - math.log1p(want.alpha))
        if score < near_d:
            near, near_d = i, score
    if best >= 0:
        return best
    nearest = f"; nearest: {_describe(configs[near])}" if near >= 0 else ""
    raise MissingOperatorError(
        f"operator {_describe(want)} not in the bases{nearest}; they hold "
        f"{[c.label for c in configs]} (theta in radians: degrees * pi / 180)")


def _describe(c: OperatorConfig) -> str:
    if c.isotropic:
        return "iso (alpha=0)"
    return f"(alpha={c.alpha:g}, theta={c.theta:.6g} rad = {math.degrees(c.theta):.4g} deg)"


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
        """Position of operator (α, θ) in :attr:`configs` (see :func:`find_operator`)."""
        return find_operator(self.configs, alpha, theta)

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
