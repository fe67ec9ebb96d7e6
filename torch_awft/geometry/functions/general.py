"""The general (robust) input functions of protocols §3.1 and §3.4: :func:`hks` (Sun et al.
2009), :func:`wks` (Aubry et al. 2011) and :func:`geometry_vectors` (Litman & Bronstein 2014,
cubic B-splines).

Given ``mass`` they convert the eigenpairs to the unit-area convention (λ̃ = S λ, φ̃ = √S φ),
which makes explicit times/energies unit-area quantities and the default outputs
scale-invariant.  The authors'-parity recipes are in
:mod:`torch_awft.geometry.functions.reference`.  Numpy only, float64.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.geometry.functions._spectrum import _as_spectrum, _LN10x4, _n_used, _unit_area
from torch_awft.geometry.functions.reference import _wks_code_grid, _wks_from_grid

__all__ = [
    "bspline_basis",
    "cubic_bspline",
    "geometry_vectors",
    "hks",
    "hks_default_times",
    "wks",
]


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

