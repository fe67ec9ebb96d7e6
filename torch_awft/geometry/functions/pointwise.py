"""Curvature-based and trivial input functions: shape index, mean / Gaussian / log curvature,
constant, coordinates, normal components (spec §9.4, protocols §2.1).  Numpy only, float64.

They take plain per-vertex arrays (principal curvatures ``kmin, kmax (N,)``, vertices, normals)
and need no spectrum.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LOG_OFFSETS",
    "constant",
    "coordinates",
    "gaussian_curvature",
    "log_curvature",
    "mean_curvature",
    "normal_components",
    "shape_index",
]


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

