"""Checks and conventions shared by the reference recipes and the general versions: the
spectrum coercion, the unit-area and the authors' ``L1`` scalings (spec §8), the MATLAB colon
range (spec §14.1).  Numpy only, float64.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

_LN10x4 = 4.0 * math.log(10.0)


def _as_spectrum(
    evals: ArrayLike, evecs: ArrayLike, mass: ArrayLike | None = None, *, min_k: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """Coerce and check ``evals (K,)``, ``evecs (N, K)`` and optionally ``mass (N,)``."""
    lam = np.asarray(evals, dtype=np.float64)
    phi = np.asarray(evecs, dtype=np.float64)
    if lam.ndim != 1:
        raise ValueError(f"evals must have shape (K,), got {lam.shape}")
    if phi.ndim != 2 or phi.shape[1] != lam.shape[0]:
        raise ValueError(
            f"evecs must have shape (N, K) with K = len(evals) = {lam.shape[0]}, got {phi.shape}"
        )
    k = lam.shape[0]
    if k < min_k:
        raise ValueError(f"need at least {min_k} eigenpairs, got {k}")
    if not np.all(np.isfinite(lam)):
        raise ValueError("evals contain NaN or inf")
    if not np.all(np.isfinite(phi)):
        raise ValueError("evecs contain NaN or inf")
    scale = max(float(np.max(np.abs(lam))), np.finfo(np.float64).tiny)
    if np.any(np.diff(lam) < -1e-10 * scale):
        raise ValueError("evals must be sorted ascending (λ₁ ≈ 0 first)")
    m = None
    if mass is not None:
        m = np.asarray(mass, dtype=np.float64)
        if m.shape != (phi.shape[0],):
            raise ValueError(f"mass must have shape (N,) = ({phi.shape[0]},), got {m.shape}")
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            raise ValueError("mass must be finite and > 0 at every vertex")
    return lam, phi, m


def _n_used(k_avail: int, n_eig: int | None) -> int:
    if n_eig is None:
        return k_avail
    n_eig = int(n_eig)
    if n_eig < 2:
        raise ValueError(f"n_eig must be >= 2, got {n_eig}")
    return min(n_eig, k_avail)


def _unit_area(
    lam: NDArray[np.float64], phi: NDArray[np.float64], mass: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit-area convention of protocols.md: λ̃ = S λ, φ̃ = √S φ (identity when mass is None)."""
    if mass is None:
        return lam, phi
    s = float(mass.sum())
    return lam * s, phi * math.sqrt(s)


def _colon(base: float, step: float, limit: float) -> NDArray[np.float64]:
    """MATLAB/Octave colon range ``base:step:limit`` (step > 0), elements ``base + m*step``.

    The count uses a 3-eps tolerance like Octave's range code, and the last element is clipped
    to ``limit`` as Octave does; spec §14.1 item 6.
    """
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"colon range needs a finite positive step, got {step}")
    q = (limit - base) / step
    n = int(math.floor(q + 3.0 * np.finfo(np.float64).eps * max(1.0, abs(q)))) + 1
    if n < 1:
        return np.empty(0, dtype=np.float64)
    out = base + np.arange(n, dtype=np.float64) * step
    out[-1] = min(out[-1], limit)
    return out


def _l1(
    lam: NDArray[np.float64], phi: NDArray[np.float64], mass: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The authors' ``L1`` struct of spec §8: (λ/S, Φ/√S, mass/S), computed as in the code."""
    tot_a = 1.0 / float(mass.sum())
    return tot_a * lam, math.sqrt(tot_a) * phi, tot_a * mass
