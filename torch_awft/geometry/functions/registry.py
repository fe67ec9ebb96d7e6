"""The registry of named input functions: :data:`FUNCTION_NAMES` and :func:`input_functions`,
which stacks the functions named as in the authors' demo (spec §1) into f (N, Q).

The spectral names (``geovecJ``, ``HKS``, ``WKS``, ``hks:i``, ``wks:i``, ``Fiedler``) are the
authors' recipes of :mod:`~torch_awft.geometry.functions.reference` (that is what the names
mean in the authors' code); ``parity=`` is the one switch for the remaining difference (see
:mod:`torch_awft.geometry.functions`).  Numpy only, float64.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.errors import ConfigError
from torch_awft.geometry.functions._spectrum import _as_spectrum
from torch_awft.geometry.functions.pointwise import (
    _as_curvatures,
    coordinates,
    gaussian_curvature,
    mean_curvature,
    normal_components,
    shape_index,
)
from torch_awft.geometry.functions.reference import (
    fiedler,
    geometry_vectors_reference,
    hks_reference,
    wks_reference,
)

__all__ = ["FUNCTION_NAMES", "input_functions"]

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
