"""The authors'-parity recipes (spec §8–§9): geometry vectors, HKS, WKS and Fiedler exactly as
the authors' MATLAB release computes them (to ~1e-13, spec §14.4), including its quirks.

They take the **raw** isotropic eigenpairs ``evals (K,)``, ``evecs (N, K)`` (A-orthonormal) and
the lumped ``mass (N,)`` and apply the authors' ``L1`` scaling (λ/S, Φ/√S, mass/S) internally,
so they are *not* scale-invariant.  The robust, standard definitions are in
:mod:`torch_awft.geometry.functions.general`; see :mod:`torch_awft.geometry.functions` for
how the two are selected.  Numpy only, float64.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.geometry.functions._spectrum import _as_spectrum, _colon, _l1, _LN10x4

__all__ = [
    "WKSGrid",
    "fiedler",
    "geometry_vectors_reference",
    "hks_input_function",
    "hks_reference",
    "hks_reference_times",
    "wks_input_function",
    "wks_reference",
    "wks_reference_grid",
]

_WKS_FLOOR = 1e-6  # floor on L1.evals before the log in the authors' calc_WKS (spec §9.3)


def geometry_vectors_reference(
    evals: ArrayLike, evecs: ArrayLike, mass: ArrayLike, n_bumps: int = 150
) -> NDArray[np.float64]:
    """Authors' geometry vectors (``compute_geovec`` on ``L1``, Gaussian bumps, spec §9.1).

    With ρ₂ = Σ L1.A (= 1 up to rounding), Λ_k = ρ₂ |L1.λ_k| for all K eigenpairs, centres
    ``c_m = m δ`` (m = 0..n_bumps-1, δ = Λ_K / (n_bumps - 1), generated as base + m·step like the
    MATLAB colon range) and width σ = δ::

        g = (ρ₂ L1.evecs**2) @ exp(-(Λ_k - c_m)**2 / (2 δ**2))

    No normalisation. ``geovecJ`` of the demo is column J-1 of the result.

    Parameters
    ----------
    evals : (K,) float64
        Raw isotropic eigenvalues λ ≥ 0, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    mass : (N,) float64
        Lumped mass (vertex areas).
    n_bumps : int
        Number of Gaussian bumps (150 in the authors' code).

    Returns
    -------
    (N, n_bumps) float64
        Scales as area**-2 (i.e. ``s**-4`` for a shape scaled by ``s``), because of ``L1``.
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    if int(n_bumps) < 2:
        raise ValueError(f"n_bumps must be >= 2, got {n_bumps}")
    l1_lam, l1_phi, l1_a = _l1(lam, phi, m)
    rho2 = float(l1_a.sum())
    big_lam = rho2 * np.abs(l1_lam)  # (K,)
    lam_max = float(big_lam[-1])
    if not lam_max > 0:
        raise ValueError("the largest eigenvalue must be > 0")
    delta = lam_max / (int(n_bumps) - 1)
    centres = _colon(0.0, delta, lam_max)  # (n_bumps,)
    basis = np.exp(-((big_lam[:, None] - centres[None, :]) ** 2) / 2.0 / delta**2)  # (K, M)
    return (rho2 * l1_phi**2) @ basis


def hks_reference_times(
    evals: ArrayLike, mass: ArrayLike | float, n_times: int = 100
) -> NDArray[np.float64]:
    """Times of the authors' ``calc_HKS(L1)`` (spec §9.2), in ``L1`` units (1/λ · area⁻¹).

    t_min = |4 ln10 / L1.λ_K|, t_max = |4 ln10 / L1.λ₂|, and ``n_times`` points
    ``exp(log t_min + i s)``, s = (log t_max − log t_min)/(n_times − 1), from the colon range.

    Parameters
    ----------
    evals : (K,) float64
        Raw eigenvalues, ascending; K ≥ 2.
    mass : (N,) float64 or float
        Lumped mass, or directly the total area S.
    n_times : int
        Number of times (100 in the code).

    Returns
    -------
    (n_times,) float64
    """
    lam = np.asarray(evals, dtype=np.float64)
    if lam.ndim != 1 or lam.shape[0] < 2:
        raise ValueError(f"evals must have shape (K,) with K >= 2, got {lam.shape}")
    s = float(np.sum(mass)) if np.ndim(mass) else float(mass)
    if not s > 0:
        raise ValueError("total area must be > 0")
    l1_lam = (1.0 / s) * lam
    if l1_lam[1] == 0 or l1_lam[-1] == 0:
        raise ValueError("HKS times need λ₂ ≠ 0 and λ_K ≠ 0")
    n_times = int(n_times)
    if n_times < 2:
        raise ValueError(f"n_times must be >= 2, got {n_times}")
    tmin = abs(_LN10x4 / l1_lam[-1])
    tmax = abs(_LN10x4 / l1_lam[1])
    step = (math.log(tmax) - math.log(tmin)) / (n_times - 1)
    if step <= 0:
        raise ValueError("HKS times need λ_K > λ₂")
    return np.exp(_colon(math.log(tmin), step, math.log(tmax)))


def hks_reference(
    evals: ArrayLike, evecs: ArrayLike, mass: ArrayLike, *, n_times: int = 100
) -> NDArray[np.float64]:
    """Authors' heat kernel signature ``calc_HKS(L1)`` (spec §9.2).

    ``HKS[v, i] = Σ_{k=2..K} L1.evecs[v, k]**2 · exp(-t_i L1.λ_k)`` with the times of
    :func:`hks_reference_times`; the first eigenpair is skipped and there is no heat-trace
    normalisation.

    Parameters
    ----------
    evals : (K,) float64
        Raw isotropic eigenvalues, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    mass : (N,) float64
        Lumped mass.
    n_times : int
        Number of times (100 in the code).

    Returns
    -------
    (N, n_times) float64
        Scales as ``s**-4`` for a shape scaled by ``s`` (the products t·λ are invariant).
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    t = hks_reference_times(lam, m, n_times)
    l1_lam, l1_phi, _ = _l1(lam, phi, m)
    return (l1_phi[:, 1:] ** 2) @ np.exp(-np.outer(l1_lam[1:], t))


def hks_input_function(
    evals: ArrayLike, evecs: ArrayLike, mass: ArrayLike, *, column: int = 80
) -> NDArray[np.float64]:
    """The demo's ``HKS`` input function: column ``column`` (1-based) of :func:`hks_reference`.

    Returns
    -------
    (N,) float64
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    t = hks_reference_times(lam, m, 100)
    if not 1 <= column <= t.shape[0]:
        raise ValueError(f"column must be in 1..{t.shape[0]}, got {column}")
    l1_lam, l1_phi, _ = _l1(lam, phi, m)
    return (l1_phi[:, 1:] ** 2) @ np.exp(-t[column - 1] * l1_lam[1:])


class WKSGrid(NamedTuple):
    """Log-eigenvalues, energies and width of a WKS evaluation.

    Attributes
    ----------
    log_evals : (K,) float64
        ℓ_k, the log-eigenvalue of every eigenpair used.
    energies : (M,) float64
        Log-energies e_i.
    sigma : float
        Gaussian width in log-energy.
    """

    log_evals: NDArray[np.float64]
    energies: NDArray[np.float64]
    sigma: float


def _wks_code_grid(lam: NDArray[np.float64], n_energies: int, variance: float) -> WKSGrid:
    """Aubry's ``compute_WKS`` / the authors' 3-argument ``calc_WKS`` grid on eigenvalues ``lam``.

    ℓ_k = log max(λ_k, 1e-6) for every k, e = linspace(ℓ₂, max ℓ / 1.02, M), σ = variance·(e₂−e₁).
    """
    n_energies = int(n_energies)
    if n_energies < 2:
        raise ValueError(f"n_energies must be >= 2, got {n_energies}")
    log_e = np.log(np.maximum(lam, _WKS_FLOOR))
    e = np.linspace(log_e[1], np.max(log_e) / 1.02, n_energies)
    sigma = float(e[1] - e[0]) * float(variance)
    return WKSGrid(log_e, e, sigma)


def wks_reference_grid(
    evals: ArrayLike, mass: ArrayLike | float, n_energies: int = 100, variance: float = 6.0
) -> WKSGrid:
    """Grid of the authors' ``calc_WKS(L1, n_energies, variance)`` (spec §9.3).

    ℓ_k = log max(L1.λ_k, 1e-6) (all K eigenpairs), e = linspace(ℓ₂, max_k ℓ_k / 1.02, M),
    σ = variance · (e₂ − e₁).  On a shape whose ``L1`` eigenvalues all lie below 1e-6 (the
    horse, area 7e4) every ℓ_k is equal and the WKS degenerates (spec §9.3); this is reproduced.

    Parameters
    ----------
    evals : (K,) float64
        Raw eigenvalues, ascending.
    mass : (N,) float64 or float
        Lumped mass, or the total area S.

    Returns
    -------
    WKSGrid
        ``log_evals (K,)``, ``energies (n_energies,)``, ``sigma``.
    """
    lam = np.asarray(evals, dtype=np.float64)
    if lam.ndim != 1 or lam.shape[0] < 2:
        raise ValueError(f"evals must have shape (K,) with K >= 2, got {lam.shape}")
    s = float(np.sum(mass)) if np.ndim(mass) else float(mass)
    if not s > 0:
        raise ValueError("total area must be > 0")
    grid = _wks_code_grid((1.0 / s) * lam, n_energies, variance)
    if grid.sigma == 0:
        raise ValueError("WKS energies are all equal (sigma = 0)")
    return grid


def _wks_from_grid(
    phi2: NDArray[np.float64],
    log_e: NDArray[np.float64],
    energies: NDArray[np.float64],
    sigma: float,
    *,
    stable: bool,
) -> NDArray[np.float64]:
    """``Σ_k φ²_vk G_ik / Σ_k G_ik`` with ``G_ik = exp(-(e_i − ℓ_k)² / (2σ²))``; (N, M)."""
    d2 = (energies[:, None] - log_e[None, :]) ** 2  # (M, K)
    if stable:
        d2 = d2 - d2.min(axis=1, keepdims=True)  # ratio unchanged, no 0/0 far from all ℓ_k
    g = np.exp(-d2 / (2.0 * sigma**2))  # (M, K)
    return (phi2 @ g.T) / g.sum(axis=1)[None, :]


def wks_reference(
    evals: ArrayLike,
    evecs: ArrayLike,
    mass: ArrayLike,
    n_energies: int = 100,
    variance: float = 6.0,
) -> NDArray[np.float64]:
    """Authors' wave kernel signature ``calc_WKS(L1, 100, 6.0)`` (spec §9.3).

    ``WKS[v, i] = Σ_k L1.evecs[v, k]**2 G_ik / Σ_k G_ik`` over **all** K eigenpairs, with the
    grid of :func:`wks_reference_grid`.  Every column integrates to 1/S
    (``mass @ WKS == 1/S``), because L1.evecs are Φ/√S.

    Parameters
    ----------
    evals : (K,) float64
        Raw isotropic eigenvalues, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    mass : (N,) float64
        Lumped mass.
    n_energies : int
        Number of energies (100 in the demo).
    variance : float
        σ in units of the energy spacing (6.0 in the demo).

    Returns
    -------
    (N, n_energies) float64
        Not scale-invariant (1e-6 floor, log divided by 1.02).
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    grid = wks_reference_grid(lam, m, n_energies, variance)
    _, l1_phi, _ = _l1(lam, phi, m)
    return _wks_from_grid(l1_phi**2, grid.log_evals, grid.energies, grid.sigma, stable=False)


def wks_input_function(
    evals: ArrayLike,
    evecs: ArrayLike,
    mass: ArrayLike,
    *,
    column: int = 80,
    n_energies: int = 100,
    variance: float = 6.0,
) -> NDArray[np.float64]:
    """The demo's ``WKS`` input function: column ``column`` (1-based) of :func:`wks_reference`.

    Returns
    -------
    (N,) float64
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    grid = wks_reference_grid(lam, m, n_energies, variance)
    if not 1 <= column <= grid.energies.shape[0]:
        raise ValueError(f"column must be in 1..{grid.energies.shape[0]}, got {column}")
    _, l1_phi, _ = _l1(lam, phi, m)
    e = grid.energies[column - 1 : column]
    return _wks_from_grid(l1_phi**2, grid.log_evals, e, grid.sigma, stable=False)[:, 0]


def fiedler(
    evals: ArrayLike, evecs: ArrayLike, mass: ArrayLike, *, fix_sign: bool = True
) -> NDArray[np.float64]:
    """Fiedler vector as the authors use it: ``L1.evecs[:, 1] = φ₂ / √S`` (spec §9.5).

    The authors keep the eigensolver's arbitrary sign.  With ``fix_sign=True`` (default) the
    sign is made deterministic: the entry of largest absolute value is positive (the first such
    entry on exact ties).  Descriptors do not depend on this sign (spec §9.5).  When λ₂ is
    (nearly) repeated, φ₂ itself is solver-dependent; a :class:`UserWarning` says so.

    Parameters
    ----------
    evals : (K,) float64
        Raw eigenvalues, ascending (K ≥ 2).
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    mass : (N,) float64
        Lumped mass.
    fix_sign : bool
        Apply the sign convention above.

    Returns
    -------
    (N,) float64
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    if lam.shape[0] >= 3 and (lam[2] - lam[1]) <= 1e-8 * abs(lam[1]):
        warnings.warn(
            f"λ₂ = {lam[1]:.6g} is (nearly) repeated (λ₃ = {lam[2]:.6g}): the Fiedler vector is "
            "not unique and depends on the eigensolver",
            UserWarning,
            stacklevel=2,
        )
    f = math.sqrt(1.0 / float(m.sum())) * phi[:, 1]
    if fix_sign:
        i = int(np.argmax(np.abs(f)))
        if f[i] < 0:
            f = -f
    return f

