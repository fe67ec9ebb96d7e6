"""Input function ``f = log(1 + |H|/ε)`` and the total-weighted-power maps ``P_{αθτ}``.

Steps 1–2 of :mod:`torch_awft.apps.saliency`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import phase
from torch_awft._validation import register, validate
from torch_awft.apps.saliency._options import (
    FUNCTION_CONSTRAINTS,
    METHODS,
    PAPER_ALPHA,
    PAPER_TAUS,
    PAPER_THETAS,
    MeshLike,
)
from torch_awft.geometry.bases import SpectralBases, operator_label
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.functions import log_curvature
from torch_awft.geometry.mesh import load_mesh

__all__ = ["MapSpec", "map_specs", "saliency_function", "saliency_maps"]


def saliency_function(
    mesh: MeshLike,
    *,
    smoothing: int = 10,
    log_eps: float = 1e-3,
    negative: Literal["abs", "clip"] = "abs",
    offset: Literal["eps", "none"] = "eps",
    curvature_mode: Literal["robust", "reference"] = "robust",
) -> NDArray[np.float64]:
    """The input function ``f = log(1 + |H|/ε)`` of protocols §2.1, ``(N,) float64``.

    Parameters
    ----------
    mesh : Mesh, path or ``(vertices, faces)``
    smoothing : int
        Curvature-tensor smoothing passes (the authors' 10).
    log_eps : float
        ``ε = log_eps · mean|H|`` (0 is allowed only if no H vanishes).
    negative : {"abs", "clip"}
        How ``H ≤ 0`` is handled: ``|H|`` (default) or ``max(H, 0)``.
    offset : {"eps", "none"}
        ``"eps"`` (default, protocols §2.1's decision): ``log(1 + |H|/ε) ≥ 0``. ``"none"``: the
        literal ``log(|H| + ε)``, which is negative wherever ``|H| + ε < 1`` — on every PSB
        mesh, since the curvature is relative to the mean edge length. The TWP of a locally
        constant f is ∝ f², so with ``"none"`` the flattest regions (most negative f) get the
        highest power, with ``"eps"`` the most curved ones (see the module docstring).
    curvature_mode : {"robust", "reference"}
        Passed to :func:`~torch_awft.geometry.curvature.principal_curvature` (oriented faces).
    """
    validate({"smoothing": smoothing, "log_eps": log_eps, "negative": negative,
              "offset": offset, "curvature_mode": curvature_mode}, FUNCTION_CONSTRAINTS,
             "saliency_function")
    m = load_mesh(mesh)
    h = principal_curvature(m.vertices, m.faces_oriented, smoothing, curvature_mode).mean
    x = np.abs(h) if negative == "abs" else np.maximum(h, 0.0)
    return log_curvature(x, offset=offset, eps=log_eps * float(np.mean(np.abs(h))))


class MapSpec(NamedTuple):
    """One saliency map: operator ``(alpha, theta)`` (θ radians), its index in the bases, τ."""

    alpha: float
    theta: float
    operator: int
    tau: float

    @property
    def label(self) -> str:
        return f"tau{self.tau:g}/{operator_label(self.alpha, self.theta)}"


def map_specs(
    bases: SpectralBases,
    *,
    method: Literal["awft", "wft"] = "awft",
    alphas: Sequence[float] = (PAPER_ALPHA,),
    thetas: Sequence[float] = PAPER_THETAS,
    taus: Sequence[float] = PAPER_TAUS,
    include_isotropic_map: bool = False,
) -> list[MapSpec]:
    """The maps of a method, in the transform's channel order (τ-major, then operator).

    ``method="awft"``: every ``(α, θ)`` (θ mod π, distinct), plus the isotropic operator first
    when ``include_isotropic_map``; ``method="wft"``: the isotropic operator alone.
    Raises ``KeyError`` naming the operator missing from ``bases``.
    """
    if method == "wft":
        ops = [(0.0, 0.0)]
    elif method == "awft":
        ops = [(0.0, 0.0)] if include_isotropic_map else []
        ops += [(a, t) for t in thetas for a in alphas]
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    idx: list[int] = []
    for a, t in ops:
        i = bases.index(a, t)
        if i not in idx:
            idx.append(i)
    return [
        MapSpec(bases.configs[i].alpha, bases.configs[i].theta, i, float(tau))
        for tau in taus
        for i in idx
    ]


def saliency_maps(
    mesh: MeshLike,
    bases: SpectralBases,
    *,
    f: ArrayLike | None = None,
    specs: Sequence[MapSpec] | None = None,
    method: Literal["awft", "wft"] = "awft",
    alphas: Sequence[float] = (PAPER_ALPHA,),
    thetas: Sequence[float] = PAPER_THETAS,
    taus: Sequence[float] = PAPER_TAUS,
    include_isotropic_map: bool = False,
    k: int | None = None,
    **function_kw: Any,
) -> NDArray[np.float64]:
    """The TWP maps ``P_{αθτ}`` (protocols §2.1), ``(N, M) float64``, each of unit L2 norm.

    Column order is that of :func:`map_specs` (τ-major, then operator); with the paper's
    settings M = 60. Computed with :func:`torch_awft.nn.transform.total_weighted_power` in the
    dtype of ``bases.evecs`` (vertex-chunked: no N×N temporary).

    Parameters
    ----------
    mesh : Mesh, path or ``(vertices, faces)``
    bases : SpectralBases holding every operator of the maps
    f : (N,) float64, optional
        Input function (default :func:`saliency_function` with ``function_kw``).
    specs : sequence of MapSpec, optional
        The maps; default ``map_specs(bases, method=…, alphas=…, thetas=…, taus=…)``.
    k : int, optional
        Use the first k eigenpairs (default all).
    """
    import torch

    from torch_awft.nn.batching import bases_tensors
    from torch_awft.nn.transform import total_weighted_power

    m = load_mesh(mesh)
    if bases.n_vertices != m.n_vertices:
        raise ValueError(f"bases have {bases.n_vertices} vertices, mesh has {m.n_vertices}")
    if specs is None:
        specs = map_specs(
            bases,
            method=method,
            alphas=alphas,
            thetas=thetas,
            taus=taus,
            include_isotropic_map=include_isotropic_map,
        )
    fx = saliency_function(m, **function_kw) if f is None else np.asarray(f, np.float64)
    if fx.shape != (m.n_vertices,):
        raise ValueError(f"f has shape {fx.shape}, expected ({m.n_vertices},)")
    kk = bases.k if k is None else int(k)
    ops = sorted({s.operator for s in specs})
    tau_list = sorted({s.tau for s in specs})
    dtype = torch.float64 if bases.evecs.dtype == np.float64 else torch.float32
    # the eigenvalues in the working dtype too (as the maps were always computed)
    evecs, evals, mass, _ = bases_tensors(bases, ops, kk, dtype=dtype, evals_dtype=dtype)
    phase("%s: %d saliency maps (%d operators x %d scales, K=%d)", m.source, len(specs),
          len(ops), len(tau_list), kk)
    with torch.no_grad():
        p = total_weighted_power(
            evecs,
            evals,
            mass,
            torch.as_tensor(fx, dtype=dtype)[:, None],
            torch.as_tensor(tau_list, dtype=torch.float64),
            area=float(bases.area),
        )  # (N, T*O) channel (t*O + o)
    p = p.to(torch.float64).numpy()
    cols = [tau_list.index(s.tau) * len(ops) + ops.index(s.operator) for s in specs]
    return np.ascontiguousarray(p[:, cols])


register("saliency_function", FUNCTION_CONSTRAINTS,
         lambda name, value: saliency_function(None, **{name: value}))
