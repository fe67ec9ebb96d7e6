"""Input functions f (N, Q) for the WFT/AWFT descriptors (spec §9, protocols §3.1, §3.4).

Layer 2 of the package: numpy only, float64 throughout, no torch.

Two families live here.

*Reference recipes* reproduce the authors' MATLAB release to ~1e-13 (spec §14.4). They take the
**raw** isotropic eigenpairs ``evals (K,)`` (λ ≥ 0 ascending, λ₁ ≈ 0), ``evecs (N, K)``
(A-orthonormal, ``evecs.T @ (mass[:, None] * evecs) ≈ I``) and the lumped ``mass (N,)``, and
apply internally the authors' ``L1`` scaling of spec §8::

    S = mass.sum();   L1.evals = λ / S;   L1.evecs = Φ / √S;   L1.A = mass / S

(not the unit-area rescaling: it divides where a rescale multiplies).  They are
:func:`geometry_vectors_reference` (Gaussian bumps, §9.1), :func:`hks_reference` (§9.2),
:func:`wks_reference` (§9.3), :func:`fiedler` (§9.5) and the column-80 input functions
:func:`hks_input_function`, :func:`wks_input_function`.  Because of the ``L1`` scaling, they
are *not* scale-invariant: scaling a shape by ``s`` multiplies the reference HKS and geovec by
``s**-4`` (all times/centres follow the eigenvalues), and changes the WKS in a non-trivial way
(the 1e-6 floor and the division of a log by 1.02, spec §9.3).

*General versions* follow the standard definitions with the defaults of protocols §3.1/§3.4:
:func:`hks` (Sun et al. 2009), :func:`wks` (Aubry et al. 2011) and :func:`geometry_vectors`
(Litman & Bronstein 2014, cubic B-splines).  Given ``mass`` they first convert the eigenpairs to
the unit-area convention (λ̃ = S λ, φ̃ = √S φ), which makes explicit times/energies unit-area
quantities and the default outputs scale-invariant.

Curvature-based functions (:func:`shape_index`, :func:`mean_curvature`,
:func:`gaussian_curvature`) take plain principal-curvature arrays; the trivial ones
(:func:`constant`, :func:`coordinates`, :func:`normal_components`) take the arrays they return.
:func:`input_functions` assembles a (N, Q) matrix from the names used by the authors' demo
(spec §1), e.g. ``["geovec1", "geovec3", "Constant", "Fiedler", "ShapeIndex", "HKS", "WKS"]``.
"""

from __future__ import annotations

import logging
import math
import re
import warnings
from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.errors import ConfigError

__all__ = [
    "FUNCTION_NAMES",
    "WKSGrid",
    "bspline_basis",
    "constant",
    "coordinates",
    "cubic_bspline",
    "fiedler",
    "gaussian_curvature",
    "geometry_vectors",
    "geometry_vectors_reference",
    "hks",
    "hks_default_times",
    "hks_input_function",
    "hks_reference",
    "hks_reference_times",
    "input_functions",
    "log_curvature",
    "mean_curvature",
    "normal_components",
    "shape_index",
    "wks",
    "wks_input_function",
    "wks_reference",
    "wks_reference_grid",
]

logger = logging.getLogger(__name__)

_LN10x4 = 4.0 * math.log(10.0)
_WKS_FLOOR = 1e-6  # floor on L1.evals before the log in the authors' calc_WKS (spec §9.3)


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# reference recipes (authors' code, spec §8-§9)
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# general versions (protocols §3.1, §3.4)
# --------------------------------------------------------------------------------------------


def _first_positive(lam: NDArray[np.float64], start: int = 1, rtol: float = 1e-10) -> int:
    """Index of the first eigenvalue (from ``start``) above ``rtol · λ_max``."""
    thr = rtol * float(lam[-1])
    idx = np.nonzero(lam[start:] > thr)[0]
    if idx.size == 0:
        raise ValueError("no positive eigenvalue besides the first: cannot build the time grid")
    return start + int(idx[0])


def hks_default_times(
    evals: ArrayLike,
    *,
    mass: ArrayLike | None = None,
    n_times: int = 100,
    n_eig: int | None = 300,
) -> NDArray[np.float64]:
    """Default HKS times of Sun et al. (protocols §3.4).

    ``n_times`` log-spaced times on [4 ln10 / λ_max, 4 ln10 / λ₂], with λ_max the largest of the
    first ``min(n_eig, K)`` eigenvalues and λ₂ the first one above 1e-10·λ_max after λ₁.  With
    ``mass`` the eigenvalues are taken in unit-area units (λ̃ = S λ).

    Returns
    -------
    (n_times,) float64
    """
    lam = np.asarray(evals, dtype=np.float64)
    if lam.ndim != 1 or lam.shape[0] < 2:
        raise ValueError(f"evals must have shape (K,) with K >= 2, got {lam.shape}")
    lam = lam[: _n_used(lam.shape[0], n_eig)]
    if mass is not None:
        lam = lam * float(np.sum(mass))
    if int(n_times) < 1:
        raise ValueError(f"n_times must be >= 1, got {n_times}")
    lo = float(lam[_first_positive(lam)])
    hi = float(lam[-1])
    return np.exp(np.linspace(math.log(_LN10x4 / hi), math.log(_LN10x4 / lo), int(n_times)))


def hks(
    evals: ArrayLike,
    evecs: ArrayLike,
    times: ArrayLike | None = None,
    *,
    mass: ArrayLike | None = None,
    n_times: int = 100,
    n_eig: int | None = 300,
    drop_first: bool = True,
    normalize: Literal["heat_trace", "none"] = "heat_trace",
) -> NDArray[np.float64]:
    """Heat kernel signature ``h(x, t) = Σ_k exp(-λ_k t) φ_k(x)²`` (Sun et al. 2009).

    Defaults (protocols §3.4, open choice): ``K = min(300, computed)`` eigenpairs, the constant
    eigenpair dropped, 100 log-spaced times of :func:`hks_default_times`, heat-trace
    normalisation ``h(x, t) / Σ_k exp(-λ_k t)`` (same k as the numerator) on.

    Scale behaviour: with ``mass`` given, the eigenpairs are first converted to unit area
    (λ̃ = S λ, φ̃ = √S φ); then explicit ``times`` are unit-area times and the result with the
    default times is invariant to a global scaling of the shape (with or without the heat-trace
    normalisation).  Without ``mass`` the eigenpairs are used as given, and the default-time
    result scales as 1/area.

    Parameters
    ----------
    evals : (K,) float64
        Eigenvalues λ ≥ 0, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors (w.r.t. ``mass`` if given).
    times : (T,) float64, optional
        Diffusion times (unit-area units when ``mass`` is given); default: see above.
    mass : (N,) float64, optional
        Lumped mass; switches on the unit-area convention.
    n_times : int
        Number of default times.
    n_eig : int or None
        Use the first ``min(n_eig, K)`` eigenpairs (None: all).
    drop_first : bool
        Skip the first (constant) eigenpair.
    normalize : {"heat_trace", "none"}
        Heat-trace (scaled HKS) normalisation or none.

    Returns
    -------
    (N, T) float64
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    if normalize not in ("heat_trace", "none"):
        raise ValueError(f"normalize must be 'heat_trace' or 'none', got {normalize!r}")
    k = _n_used(lam.shape[0], n_eig)
    lam, phi = _unit_area(lam[:k], phi[:, :k], m)
    if times is None:
        t = hks_default_times(lam, n_times=n_times, n_eig=None)
    else:
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("times must be a 1-D array of finite values >= 0")
    if drop_first:
        lam, phi = lam[1:], phi[:, 1:]
    if normalize == "heat_trace":
        # shift by λ_min: numerator and denominator share the factor, so no underflow to 0/0
        e = np.exp(-np.outer(lam - lam.min(), t))  # (K, T)
        return (phi**2 @ e) / e.sum(axis=0)[None, :]
    return phi**2 @ np.exp(-np.outer(lam, t))


def wks(
    evals: ArrayLike,
    evecs: ArrayLike,
    energies: ArrayLike | None = None,
    *,
    mass: ArrayLike | None = None,
    n_energies: int = 100,
    variance: float | None = None,
    sigma: float | None = None,
    mode: Literal["paper", "aubry_code"] = "paper",
    n_eig: int | None = 300,
) -> NDArray[np.float64]:
    """Wave kernel signature (Aubry, Schlickewei, Cremers 2011), protocols §3.4.

    ``WKS(x, e) = Σ_k φ_k(x)² G_e(λ_k) / Σ_k G_e(λ_k)``,
    ``G_e(λ) = exp(-(e − log λ)² / (2σ²))``.

    ``mode="paper"`` (default, open choice of protocols §3.4): sum over k ≥ 2 with λ_k > 0;
    δ = (log λ_max − log λ₂)/M, σ = 7δ (``variance`` = 7), M = ``n_energies`` energies uniform
    from log λ₂ + 2σ to log λ_max − 2σ (needs M > 4·variance).
    ``mode="aubry_code"``: Aubry's public code, the recipe of the authors' ``calc_WKS``: all K
    eigenpairs with ℓ_k = log max(λ_k, 1e-6), e = linspace(ℓ₂, max ℓ / 1.02, M), σ = 6× the
    spacing of e (``variance`` = 6).

    Explicit ``energies`` only change where the WKS is evaluated: σ is still the one of the
    default M-point grid, unless ``sigma`` (absolute, in log-energy) is given.

    With ``mass`` the eigenpairs are converted to unit area first (λ̃ = S λ, φ̃ = √S φ): the
    energies are then unit-area log-energies, the output with the default grid is
    scale-invariant (both modes), and every column integrates to 1 against the unit-area mass
    ``mass / S``.

    Parameters
    ----------
    evals : (K,) float64
        Eigenvalues, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    energies : (E,) float64, optional
        Log-energies e at which to evaluate; default: the recipe's M-point grid.
    mass : (N,) float64, optional
        Lumped mass; switches on the unit-area convention.
    n_energies : int
        Number M of grid energies.
    variance : float, optional
        σ in units of δ (paper, default 7) or of the grid spacing (aubry_code, default 6).
    sigma : float, optional
        Absolute Gaussian width; overrides ``variance``.
    mode : {"paper", "aubry_code"}
        Recipe, see above.
    n_eig : int or None
        Use the first ``min(n_eig, K)`` eigenpairs (None: all).

    Returns
    -------
    (N, E) float64, E = M for the default grid
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    k = _n_used(lam.shape[0], n_eig)
    lam, phi = _unit_area(lam[:k], phi[:, :k], m)
    n_e = int(n_energies)
    if mode == "paper":
        var = 7.0 if variance is None else float(variance)
        if n_e < 1:
            raise ValueError(f"n_energies must be >= 1, got {n_energies}")
        keep = np.zeros(lam.shape[0], dtype=bool)
        keep[1:] = lam[1:] > 0
        if not keep.any():
            raise ValueError("WKS needs at least one positive eigenvalue besides λ₁")
        lam, phi = lam[keep], phi[:, keep]
        log_e = np.log(lam)
        lo, hi = float(log_e[0]), float(log_e[-1])
        width = var * (hi - lo) / n_e
        grid_e = None
        if energies is None:
            a, b = lo + 2.0 * width, hi - 2.0 * width
            if not a < b:
                raise ValueError(
                    f"paper WKS recipe needs n_energies > 4*variance ({4 * var:g}) and "
                    f"λ_max > λ₂; got n_energies = {n_e}"
                )
            grid_e = np.linspace(a, b, n_e)
    elif mode == "aubry_code":
        var = 6.0 if variance is None else float(variance)
        grid = _wks_code_grid(lam, n_e, var)
        log_e, grid_e, width = grid.log_evals, grid.energies, grid.sigma
    else:
        raise ValueError(f"mode must be 'paper' or 'aubry_code', got {mode!r}")
    if energies is None:
        e = grid_e
    else:
        e = np.atleast_1d(np.asarray(energies, dtype=np.float64))
        if e.ndim != 1 or not np.all(np.isfinite(e)):
            raise ValueError("energies must be a 1-D array of finite values")
    if sigma is not None:
        width = float(sigma)
    if not (width > 0 and math.isfinite(width)):
        raise ValueError(f"WKS width sigma must be finite and > 0, got {width}")
    return _wks_from_grid(phi**2, log_e, e, width, stable=True)


def cubic_bspline(t: ArrayLike) -> NDArray[np.float64]:
    """Standard centred uniform cubic B-spline β(t) (support (−2, 2), β(0) = 2/3).

    β(t) = (4 − 6t² + 3|t|³)/6 for |t| < 1, (2 − |t|)³/6 for 1 ≤ |t| < 2, 0 otherwise.
    Integer translates sum to 1: Σ_m β(t − m) = 1 for every t.

    Returns
    -------
    float64 array of the shape of ``t``
    """
    a = np.abs(np.asarray(t, dtype=np.float64))
    out = np.zeros_like(a)
    inner = a < 1.0
    outer = (a >= 1.0) & (a < 2.0)
    out[inner] = (4.0 - 6.0 * a[inner] ** 2 + 3.0 * a[inner] ** 3) / 6.0
    out[outer] = (2.0 - a[outer]) ** 3 / 6.0
    return out


def bspline_basis(
    lam: ArrayLike, n: int = 150, lam_max: float | None = None
) -> NDArray[np.float64]:
    """Litman–Bronstein spectral basis β_m(λ) = β((λ − λ^{(m)})/Δ) (protocols §3.1).

    Centres λ^{(m)} = m Δ, m = 0..n−1, Δ = λ_max/(n − 1) (base + m·step).  The basis is a
    partition of unity on [Δ, λ_max − Δ]; towards 0 and λ_max the missing outer splines make the
    sum drop (to 2/3 at the two ends).

    Parameters
    ----------
    lam : (K,) float64
        Eigenvalues.
    n : int
        Number of basis functions M (≥ 2).
    lam_max : float, optional
        Right end of the centre grid; default ``max(lam)``.

    Returns
    -------
    (K, n) float64
    """
    lam = np.asarray(lam, dtype=np.float64)
    n = int(n)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    top = float(np.max(lam)) if lam_max is None else float(lam_max)
    if not top > 0:
        raise ValueError("lam_max must be > 0")
    delta = top / (n - 1)
    centres = np.arange(n, dtype=np.float64) * delta
    return cubic_bspline((lam[:, None] - centres[None, :]) / delta)


def geometry_vectors(
    evals: ArrayLike,
    evecs: ArrayLike,
    mass: ArrayLike,
    n: int = 150,
    *,
    method: Literal["bspline", "gaussian"] = "bspline",
    n_eig: int | None = None,
    normalize: bool = False,
) -> NDArray[np.float64]:
    """Geometry vectors ``p_m(x) = Σ_k β_m(λ_k) φ_k(x)²`` on unit-area eigenpairs.

    ``method="bspline"`` (default): Litman & Bronstein (PAMI 2014), cubic B-splines of
    :func:`bspline_basis` on [0, λ_K] (protocols §3.1); label it "GEOVEC (Litman–Bronstein)".
    ``method="gaussian"``: the authors' Gaussian bumps exp(−(λ − c_m)²/(2Δ²)) with the same
    centres (spec §9.1), but on unit-area eigenpairs: equals
    ``S**2 * geometry_vectors_reference(...)``.  Never mix the two under one label.

    Defaults (protocols §3.1 open choice): M = 150 bases, K = all eigenpairs given (record it),
    no per-vertex normalisation (``normalize=True`` divides each row by its ℓ2 norm, the
    descriptor-matching baseline).  Eigenvalues enter as |λ| (λ₁ may be −1e-13).  The result
    is invariant to a global scaling of the shape.

    Parameters
    ----------
    evals : (K,) float64
        Eigenvalues, ascending.
    evecs : (N, K) float32 or float64
        A-orthonormal eigenvectors.
    mass : (N,) float64
        Lumped mass (for the unit-area conversion).
    n : int
        Number of basis functions M.
    method : {"bspline", "gaussian"}
        Spectral basis.
    n_eig : int or None
        Use the first ``min(n_eig, K)`` eigenpairs (None: all).
    normalize : bool
        Per-vertex ℓ2 normalisation.

    Returns
    -------
    (N, n) float64
    """
    lam, phi, m = _as_spectrum(evals, evecs, mass)
    k = _n_used(lam.shape[0], n_eig)
    lam, phi = _unit_area(np.abs(lam[:k]), phi[:, :k], m)
    n = int(n)
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    top = float(lam[-1])
    if method == "bspline":
        basis = bspline_basis(lam, n, top)
    elif method == "gaussian":
        if not top > 0:
            raise ValueError("the largest eigenvalue must be > 0")
        delta = top / (n - 1)
        centres = np.arange(n, dtype=np.float64) * delta
        basis = np.exp(-((lam[:, None] - centres[None, :]) ** 2) / (2.0 * delta**2))
    else:
        raise ValueError(f"method must be 'bspline' or 'gaussian', got {method!r}")
    p = phi**2 @ basis
    if normalize:
        norms = np.linalg.norm(p, axis=1, keepdims=True)
        p = p / np.where(norms > 0, norms, 1.0)
    return p


# --------------------------------------------------------------------------------------------
# curvature-based and trivial functions
# --------------------------------------------------------------------------------------------


def _as_curvatures(
    kmin: ArrayLike, kmax: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a = np.asarray(kmin, dtype=np.float64)
    b = np.asarray(kmax, dtype=np.float64)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"kmin and kmax must both have shape (N,), got {a.shape} and {b.shape}")
    return a, b


def shape_index(kmin: ArrayLike, kmax: ArrayLike, *, parity: bool = False) -> NDArray[np.float64]:
    """Shape index with the authors' sign (spec §9.4).

    ``SI = −(2/π) atan((κ_max + κ_min)/(κ_max − κ_min))`` in [−1, 1], computed from
    ``κ_min = minimum(kmin, kmax)``, ``κ_max = maximum(kmin, kmax)`` (so the argument order does
    not matter).  With the code's curvature sign (positive = convex for outward orientation) it
    is −1 on convex caps (κ_min, κ_max > 0), +1 on concave cups, 0 on symmetric saddles.

    Umbilics κ_max = κ_min ≠ 0 give ∓1 (the ratio is ±inf), as in the code.  Flat points
    (both exactly 0) are 0/0: the authors' code gives NaN; here they are 0 (the saddle/flat
    mid value) with a :class:`UserWarning` giving their count, unless ``parity=True``, which
    reproduces the NaN silently.  NaN inputs propagate.

    Parameters
    ----------
    kmin, kmax : (N,) float64
        Principal curvatures.
    parity : bool
        Reproduce the authors' NaN at flat points.

    Returns
    -------
    (N,) float64
    """
    a, b = _as_curvatures(kmin, kmax)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    num, den = hi + lo, hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        si = -(2.0 / np.pi) * np.arctan(num / den)
    if not parity:
        flat = (num == 0) & (den == 0)
        n_flat = int(flat.sum())
        if n_flat:
            warnings.warn(
                f"shape_index: {n_flat} flat point(s) with kmin = kmax = 0 (first: vertex "
                f"{int(np.argmax(flat))}) set to 0 (the authors' code gives NaN; parity=True "
                "reproduces it)",
                UserWarning,
                stacklevel=2,
            )
            si[flat] = 0.0
    return si


def mean_curvature(kmin: ArrayLike, kmax: ArrayLike) -> NDArray[np.float64]:
    """Mean curvature ``(kmin + kmax)/2`` (the authors' ``Cmean``). Returns (N,) float64."""
    a, b = _as_curvatures(kmin, kmax)
    return (a + b) / 2.0


#: ``offset`` of :func:`log_curvature`: "eps" (default) ``log(1 + x/ε)``, "none" the literal
#: ``log(x + ε)`` of protocols §2.1.
LOG_OFFSETS = ("eps", "none")


def log_curvature(
    x: ArrayLike, log_eps: float = 1e-3, offset: str = "eps", *, eps: float | None = None
) -> NDArray[np.float64]:
    """The saliency input function of a non-negative curvature ``x`` (e.g. ``|H|``), (N,) float64.

    ``ε = log_eps · mean(x)`` unless ``eps`` gives it.  ``offset="eps"`` (default, protocols
    §2.1's decision): ``log(1 + x/ε) ≥ 0``, largest at the most curved points (tips),
    scale-invariant.  ``offset="none"``: the literal ``log(x + ε)``, negative wherever
    ``x + ε < 1`` — on every PSB mesh — so that the TWP (∝ f² for a locally constant f) peaks
    on the flattest regions; kept for comparison.

    Raises
    ------
    ValueError
        ``ε = 0`` while some ``x`` vanishes (a log of zero).
    """
    x = np.asarray(x, dtype=np.float64)
    eps = log_eps * float(np.mean(x)) if eps is None else float(eps)
    if eps <= 0 and np.any(x <= 0):
        raise ValueError("log of a zero curvature: use log_eps > 0")
    if offset == "none":
        return np.log(x + eps)
    if offset == "eps":
        return np.log1p(x / eps)
    raise ValueError(f"offset must be one of {LOG_OFFSETS}, got {offset!r}")


def gaussian_curvature(kmin: ArrayLike, kmax: ArrayLike) -> NDArray[np.float64]:
    """Gaussian curvature ``kmin · kmax`` (the authors' ``Cgauss``). Returns (N,) float64."""
    a, b = _as_curvatures(kmin, kmax)
    return a * b


def constant(n: int) -> NDArray[np.float64]:
    """The ``Constant`` input function: ones, shape (n,) float64."""
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    return np.ones(n, dtype=np.float64)


def coordinates(vertices: ArrayLike) -> NDArray[np.float64]:
    """Vertex coordinates as input functions ``x, y, z``: (N, 3) float64 (a checked copy)."""
    v = np.array(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
    return v


def normal_components(normals: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    """Vertex normals as input functions ``normal1..3``: (N, 3) float64.

    Accepts (N, 3) or the authors' (3, N) layout (``curvature.npz['Normal']``, transposed);
    ``n``, if given, is the expected N.
    """
    nv = np.array(normals, dtype=np.float64)
    if nv.ndim == 2 and nv.shape[1] != 3 and nv.shape[0] == 3:
        nv = nv.T
    elif nv.ndim == 2 and n is not None and nv.shape == (3, n) and n != 3:
        nv = nv.T
    if nv.ndim != 2 or nv.shape[1] != 3 or (n is not None and nv.shape[0] != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"normals must have shape {want} or (3, N), got {np.shape(normals)}")
    return np.ascontiguousarray(nv)


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

_N_GEOVEC = 150
_N_HKS = 100
_N_WKS = 100

#: Fixed (non-indexed) names of :func:`input_functions`, in the authors' spelling.
FUNCTION_NAMES: tuple[str, ...] = (
    "Constant",
    "Fiedler",
    "ShapeIndex",
    "HKS",
    "WKS",
    "Cmean",
    "Cgauss",
    "normal1",
    "normal2",
    "normal3",
    "x",
    "y",
    "z",
)

_ALIASES: dict[str, str] = {n.lower(): n for n in FUNCTION_NAMES}
_ALIASES.update(
    {
        "shape_index": "ShapeIndex",
        "mean_curvature": "Cmean",
        "gaussian_curvature": "Cgauss",
    }
)

_INDEXED = re.compile(r"^(geovec|hks:|wks:)\s*(\d+)$")


def _valid_names_message() -> str:
    return (
        f"geovec1..geovec{_N_GEOVEC}, "
        + ", ".join(FUNCTION_NAMES)
        + f", hks:1..hks:{_N_HKS}, wks:1..wks:{_N_WKS} (case-insensitive; aliases "
        "shape_index, mean_curvature, gaussian_curvature)"
    )


def _parse_name(name: object) -> tuple[str, int]:
    """Canonical (kind, 1-based index) of one function name; index 0 for fixed names."""
    if not isinstance(name, str):
        raise ConfigError(f"input function names must be strings, got {name!r}")
    key = name.strip().lower()
    if key in _ALIASES:
        return _ALIASES[key], 0
    match = _INDEXED.match(key)
    if match:
        kind, idx = match.group(1), int(match.group(2))
        limit = {"geovec": _N_GEOVEC, "hks:": _N_HKS, "wks:": _N_WKS}[kind]
        if 1 <= idx <= limit:
            return kind, idx
    raise ConfigError(f"unknown input function {name!r}; valid names: {_valid_names_message()}")


def input_functions(
    names: Sequence[str],
    *,
    evals: ArrayLike | None = None,
    evecs: ArrayLike | None = None,
    mass: ArrayLike | None = None,
    kmin: ArrayLike | None = None,
    kmax: ArrayLike | None = None,
    normals: ArrayLike | None = None,
    vertices: ArrayLike | None = None,
    parity: bool = False,
) -> NDArray[np.float64]:
    """Stack the named input functions into f (N, Q), as the authors' descriptor code does.

    Names (spec §1, §9; matched case-insensitively):

    - ``geovecJ``, J = 1..150: column J of :func:`geometry_vectors_reference`;
    - ``Constant``: ones; ``Fiedler``: :func:`fiedler` (sign fixed);
    - ``ShapeIndex``: :func:`shape_index`; ``Cmean``, ``Cgauss``: mean and Gaussian curvature
      (aliases ``shape_index``, ``mean_curvature``, ``gaussian_curvature``);
    - ``HKS`` / ``WKS``: column 80 of :func:`hks_reference` / :func:`wks_reference`;
      ``hks:i`` / ``wks:i``: column i (1-based) of the same matrices (``HKS`` = ``hks:80``);
    - ``normal1..3``: components of ``normals``; ``x``, ``y``, ``z``: coordinates.

    Unlike the authors' code (which leaves a zero column), an unknown name raises
    :class:`~torch_awft.errors.ConfigError` listing the valid names.  Each expensive matrix
    (geovec, HKS, WKS) is computed at most once per call.

    Parameters
    ----------
    names : sequence of str, length Q
        Function names, in output column order.
    evals : (K,) float64, optional
        Raw isotropic eigenvalues (needed by geovec, Fiedler, HKS, WKS).
    evecs : (N, K) float32 or float64, optional
        A-orthonormal isotropic eigenvectors (same).
    mass : (N,) float64, optional
        Lumped mass (same).
    kmin, kmax : (N,) float64, optional
        Principal curvatures (ShapeIndex, Cmean, Cgauss).
    normals : (N, 3) or (3, N) float64, optional
        Vertex normals (normal1..3).
    vertices : (N, 3) float64, optional
        Coordinates (x, y, z).
    parity : bool
        Passed to :func:`shape_index` (NaN at flat points as in the authors' code).

    Returns
    -------
    (N, Q) float64

    Raises
    ------
    ConfigError
        Unknown name, non-string name or empty ``names``.
    ValueError
        A required input is missing or has inconsistent shape.
    """
    if isinstance(names, str):
        names = [names]
    parsed = [_parse_name(nm) for nm in names]
    if not parsed:
        raise ConfigError(f"no input functions requested; valid names: {_valid_names_message()}")

    spectral = {"geovec", "hks:", "wks:", "Fiedler", "HKS", "WKS"}
    curv = {"ShapeIndex", "Cmean", "Cgauss"}
    coords = {"x", "y", "z"}
    normal = {"normal1", "normal2", "normal3"}

    def need(what: str, kind: str, *values: object) -> None:
        if any(v is None for v in values):
            raise ValueError(f"input function {kind!r} needs {what}")

    sizes: dict[str, int] = {}
    spec = None
    if any(k in spectral for k, _ in parsed):
        need(
            "evals, evecs and mass", next(k for k, _ in parsed if k in spectral), evals, evecs, mass
        )
    if evals is not None and evecs is not None and mass is not None:
        spec = _as_spectrum(evals, evecs, mass)
        sizes["evecs/mass"] = spec[1].shape[0]
    cur = None
    if any(k in curv for k, _ in parsed):
        need("kmin and kmax", next(k for k, _ in parsed if k in curv), kmin, kmax)
    if kmin is not None and kmax is not None:
        cur = _as_curvatures(kmin, kmax)
        sizes["kmin/kmax"] = cur[0].shape[0]
    verts = None
    if any(k in coords for k, _ in parsed):
        need("vertices", next(k for k, _ in parsed if k in coords), vertices)
    if vertices is not None:
        verts = coordinates(vertices)
        sizes["vertices"] = verts.shape[0]
    nrm = None
    if any(k in normal for k, _ in parsed):
        need("normals", next(k for k, _ in parsed if k in normal), normals)
    if normals is not None:
        nrm = normal_components(normals, next(iter(sizes.values()), None))
        sizes["normals"] = nrm.shape[0]
    if not sizes:
        raise ValueError(
            "input_functions needs at least one of evecs/mass, kmin/kmax, vertices, normals"
        )
    if len(set(sizes.values())) > 1:
        raise ValueError(f"inconsistent numbers of vertices: {sizes}")
    n = next(iter(sizes.values()))

    cache: dict[str, NDArray[np.float64]] = {}

    def full(kind: str) -> NDArray[np.float64]:
        if kind not in cache:
            lam, phi, m = spec  # type: ignore[misc]
            if kind == "geovec":
                cache[kind] = geometry_vectors_reference(lam, phi, m, _N_GEOVEC)
            elif kind == "hks:":
                cache[kind] = hks_reference(lam, phi, m, n_times=_N_HKS)
            else:
                cache[kind] = wks_reference(lam, phi, m, _N_WKS, 6.0)
        return cache[kind]

    out = np.empty((n, len(parsed)), dtype=np.float64)
    for q, (kind, idx) in enumerate(parsed):
        if kind in ("geovec", "hks:", "wks:"):
            out[:, q] = full(kind)[:, idx - 1]
        elif kind == "HKS":
            out[:, q] = full("hks:")[:, 79]
        elif kind == "WKS":
            out[:, q] = full("wks:")[:, 79]
        elif kind == "Constant":
            out[:, q] = 1.0
        elif kind == "Fiedler":
            out[:, q] = fiedler(*spec)  # type: ignore[misc]
        elif kind == "ShapeIndex":
            out[:, q] = shape_index(*cur, parity=parity)  # type: ignore[misc]
        elif kind == "Cmean":
            out[:, q] = mean_curvature(*cur)  # type: ignore[misc]
        elif kind == "Cgauss":
            out[:, q] = gaussian_curvature(*cur)  # type: ignore[misc]
        elif kind in normal:
            out[:, q] = nrm[:, int(kind[-1]) - 1]  # type: ignore[index]
        else:  # x, y, z
            out[:, q] = verts[:, "xyz".index(kind)]  # type: ignore[index]
    return out
