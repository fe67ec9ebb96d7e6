"""Salient points from the AWFT (Melzi et al. 2016 §5.2; protocols §2.1), and classical baselines.

Layer 5: numpy/scipy for the detection, torch only inside :func:`saliency_maps` (through
:func:`torch_awft.nn.transform.total_weighted_power`), matplotlib only inside
:func:`render_saliency`.

Pipeline (defaults first; every "open choice" of protocols §2.1 is a keyword):

1. Input function ``f = log(1 + |H|/ε)`` (``offset="eps"``, the default of protocols §2.1),
   ``H`` the mean curvature of :func:`~torch_awft.geometry.curvature.principal_curvature`
   (smoothing 10), ``ε = 1e-3·mean|H|`` (``log_eps``). ``negative="abs"`` takes ``|H|``
   (default, so concave points are as salient as convex ones); ``negative="clip"`` uses
   ``max(H, 0)``. Why not the literal ``log(|H| + ε)`` (``offset="none"``, kept as an
   option): the TWP of a locally constant f is ∝ f², and ``log(|H| + ε) < 0`` on real meshes
   (H is relative to the mean edge length), so those maps peak where f is most negative, i.e.
   on the *flattest* regions; ``log(1 + |H|/ε) = log(|H| + ε) − log ε ≥ 0`` peaks at the most
   curved points (tips), which the paper detects.
2. One total-weighted-power map per ``(α, θ, τ)``: α = 300, θ = lπ/12 (l = 0..11),
   τ ∈ {0.0002, 0.0007, 0.001, 0.0015, 0.0055}, K = 200 → 60 maps, each of unit L2 norm.
   ``include_isotropic_map=True`` adds the isotropic operator (5 more maps; default off). The
   "WFT" method is the same pipeline with the isotropic operator alone (5 maps).
3. Per map, local maxima with the point's own window as neighbourhood:
   ``W(ξ) = {y : |g_ξ(y)| ≥ level·max_z |g_ξ(z)|}``, ``g_ξ(y) = Σ_k ĝ_k φ_k(ξ) φ_k(y)``,
   ``ĝ_k = exp(−τ S |λ_k − λ_1|)`` (the transform's window), ``level = 0.5`` (half maximum);
   ξ is a maximum when ``P(ξ) ≥ P(y)`` on ``W(ξ)`` (ties: lowest index). ``reading="argmax"``
   is the alternative reading (the arg-max of P over every W(ξ); O(N²K) time). Then
   non-maximum suppression per map (``map_nms=True``, same radius as the final one).
4. ``N(·)`` of Itti et al. 1998: ``s̃ = M0 (P − min)/(max − min)``, ``m̄`` the mean of the
   other local maxima above ``threshold·M0``; ``N(P) = s̃ (M0 − m̄)²`` (``M0²`` if none).
   Defaults ``M0 = 1``, ``threshold = 0.1``, global maximum excluded
   (``include_global_max=True`` is the SaliencyToolbox variant, with ``M0 = 10`` there).
5. ``S = Σ N(P)``; its local maxima use the isotropic window at the smallest τ, keep those whose
   rescaled value exceeds ``final_threshold = 0.1`` (our choice, the same 10 % rule as N(·);
   0 keeps all), then greedy non-maximum suppression at ``r_nms·D_M`` (geodesic):
   ``setting="awft"`` → ``r_nms = 0.03``, ``setting="awft2"`` → ``0.06``.
6. Geodesics: Dijkstra on the edge graph (``geodesic="dijkstra"``), or ``"heat"``.

The per-point windows are never formed as an N×N matrix: a vertex can only be a local maximum
if it beats every 1-ring neighbour that is *certainly* in its window (Cauchy–Schwarz bound
``|g_ξ(y)| ≤ (g_ξ(ξ) max_z g_z(z))^{1/2}``), and only those candidates (above the map's
threshold) get their full window row, in bounded chunks. The result is exact.

Baselines (same final detection, neighbourhoods and NMS):

* ``"mean_curvature"``: the map ``|H|`` (smoothed curvature of step 1);
* ``"hks"``: the heat kernel signature ``k_t(x, x)`` (Sun et al. 2009) at the unit-area time
  ``t = max τ = 0.0055`` (our choice: the heat time of the widest window);
* ``"mesh_saliency"``: Lee, Varshney, Jacobs 2005 — ``Σ_i N(|G(H, σ_i) − G(H, 2σ_i)|)`` with
  Gaussian-weighted signed mean curvature ``G`` over Euclidean balls of radius 2σ,
  ``σ_i ∈ {2, 3, 4, 5, 6}·ε``, ``ε = 0.3 %`` of the bounding-box diagonal.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import phase, steps
from torch_awft._validation import Boolean, Interval, ListOf, Options, register, validate
from torch_awft.eval.saliency import MeshGeodesics
from torch_awft.geometry.bases import SpectralBases
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.functions import LOG_OFFSETS, log_curvature
from torch_awft.geometry.mesh import REPAIR_HELP, Mesh, load_mesh
from torch_awft.geometry.mesh.topology import unique_edges as _edges

__all__ = [
    "BASELINES",
    "PAPER_ALPHA",
    "PAPER_TAUS",
    "PAPER_THETAS",
    "SETTINGS",
    "MapSpec",
    "SaliencyPipeline",
    "SaliencyResult",
    "add_cli_arguments",
    "classical_saliency",
    "cli_command",
    "detect_baseline",
    "detect_salient_points",
    "map_specs",
    "mesh_saliency_lee",
    "non_maximum_suppression",
    "normalize_map",
    "render_saliency",
    "saliency_function",
    "saliency_maps",
    "window_local_maxima",
    "window_spectrum",
]

log = logging.getLogger(__name__)

PAPER_ALPHA = 300.0
PAPER_THETAS: tuple[float, ...] = tuple(i * math.pi / 12 for i in range(12))
PAPER_TAUS: tuple[float, ...] = (0.0002, 0.0007, 0.001, 0.0015, 0.0055)
#: NMS radius (fraction of the geodesic diameter) of each setting (protocols §2.1 open choice).
SETTINGS: dict[str, float] = {"awft": 0.03, "awft2": 0.06}
METHODS = ("awft", "wft")
BASELINES = ("mean_curvature", "hks", "mesh_saliency")

MeshLike = Mesh | str | os.PathLike | tuple[NDArray, NDArray]
Reading = Literal["support", "argmax"]
_CHUNK_ELEMENTS = 2**22  # elements of the largest (rows × N) window block (32 MB in float64)


# --------------------------------------------------------------------------------------------
# Input function and maps
# --------------------------------------------------------------------------------------------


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
        op = "iso" if self.alpha == 0 else f"a{self.alpha:g}_t{math.degrees(self.theta):g}"
        return f"tau{self.tau:g}/{op}"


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
    if ops == list(range(ops[0], ops[-1] + 1)):  # a view, no copy of the (O, N, K) array
        ev = bases.evecs[ops[0] : ops[-1] + 1, :, :kk]
    else:
        ev = bases.evecs[ops, :, :kk]
    evecs = torch.as_tensor(np.ascontiguousarray(ev), dtype=dtype)
    evals = torch.as_tensor(bases.evals[ops, :kk], dtype=dtype)
    mass = torch.as_tensor(bases.mass, dtype=dtype)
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


# --------------------------------------------------------------------------------------------
# Window neighbourhoods and local maxima
# --------------------------------------------------------------------------------------------


def window_spectrum(evals: ArrayLike, area: float, tau: float | ArrayLike) -> NDArray[np.float64]:
    """``ĝ_k = exp(−τ S |λ_k − λ_1|)``: ``(K,)`` for a scalar τ, ``(K, T)`` for T values."""
    lam = np.asarray(evals, dtype=np.float64)
    d = np.abs(lam - lam[0])
    t = np.asarray(tau, dtype=np.float64)
    if t.ndim == 0:
        return np.exp(-float(t) * area * d)
    return np.exp(-np.outer(d, t) * area)


def window_local_maxima(
    values: ArrayLike,
    evecs: ArrayLike,
    window: ArrayLike,
    edges: ArrayLike,
    *,
    level: float = 0.5,
    min_value: float | None = None,
    reading: Reading = "support",
    chunk_elements: int = _CHUNK_ELEMENTS,
    operator_cache: dict[str, Any] | None = None,
) -> NDArray[np.int64]:
    """Local maxima of a map with each vertex's own translated window as neighbourhood.

    ``W(ξ) = {y : |g_ξ(y)| ≥ level·max_z |g_ξ(z)|}``, ``g_ξ(y) = Σ_k ĝ_k φ_k(ξ) φ_k(y)``.

    Parameters
    ----------
    values : (N,) float64
        The map P.
    evecs : (N, K) float32 or float64
        Eigenvectors φ of the map's operator.
    window : (K,) float64
        The spectral window ĝ (:func:`window_spectrum`).
    edges : (E, 2) int
        Undirected mesh edges (for the exact 1-ring pre-filter).
    level : float
        Fraction of the window maximum that bounds the neighbourhood (0.5 = half maximum).
    min_value : float, optional
        Only maxima with ``P > min_value`` are returned (and searched for).
    reading : {"support", "argmax"}
        ``"support"`` (default): ξ is a maximum when it beats every y ∈ W(ξ) (ties: lowest
        index). ``"argmax"``: the set of arg-maxes of P over W(ξ) for every ξ (costs O(N² K);
        every vertex's window row is formed, in chunks).
    chunk_elements : int
        Bound on the elements of one block of window rows (memory).
    operator_cache : dict, optional
        Reused across calls with the same ``evecs`` and ``edges`` (several τ of one operator):
        holds ``φ²`` (N, K) and the edge products ``φ_i φ_j`` (E, K) in the dtype of evecs.

    Returns
    -------
    (L,) int64
        Vertex ids, sorted by decreasing value (ties: lower index first).
    """
    v = np.asarray(values, dtype=np.float64)
    phi = np.asarray(evecs)
    gh = np.asarray(window, dtype=np.float64)
    n = v.shape[0]
    if phi.shape[0] != n or gh.shape != (phi.shape[1],):
        raise ValueError(f"evecs {phi.shape}, window {gh.shape} and values {v.shape} disagree")
    if not 0.0 < level <= 1.0:
        raise ValueError(f"level must be in (0, 1], got {level}")
    lo = -np.inf if min_value is None else float(min_value)
    phi_g = phi * gh.astype(phi.dtype)[None, :]  # rows of the translated windows (unnormalised)
    # rank 0 = highest value (ties: lower index first); window columns in rank order, so the
    # first column of a row's neighbourhood is its best vertex
    order = np.lexsort((np.arange(n), -v))
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    phi_t = np.ascontiguousarray(phi[order].T)  # (K, N), columns by rank
    rows_per = max(1, int(chunk_elements) // max(1, n))

    def best_in_window(c: NDArray[np.int64]) -> NDArray[np.int64]:
        """Rank of the best vertex of W(ξ) for each ξ in ``c``."""
        a = phi_g[c] @ phi_t  # (n_c, N)
        np.abs(a, out=a)
        mask = a >= (level * a.max(axis=1, keepdims=True))
        return np.argmax(mask, axis=1)

    if reading == "argmax":
        won = np.zeros(n, dtype=bool)
        for s in range(0, n, rows_per):
            won[order[best_in_window(np.arange(s, min(n, s + rows_per)))]] = True
        out = np.nonzero(won & (v > lo))[0]
        return out[np.argsort(rank[out])].astype(np.int64)
    if reading != "support":
        raise ValueError(f"reading must be 'support' or 'argmax', got {reading!r}")

    # Stage 1: exact pre-filter on the 1-ring. g is a PSD kernel, so
    # |g_ξ(z)| ≤ sqrt(g_ξ(ξ) g_z(z)) = sqrt(D(ξ) D(z)), hence
    # M(ξ) := max_z |g_ξ(z)| ≤ sqrt(D(ξ) max D) =: U(ξ); a neighbour y with
    # |g_ξ(y)| ≥ level·U(ξ) is certainly in W(ξ) and kills ξ when it ranks higher.
    # Stage 1b tightens U for the survivors: with H the 10 % of vertices of largest D and
    # t = max D outside H, M(ξ) ≤ max(sqrt(D(ξ) t), max_{z∈H} |g_ξ(z)|).
    cand = v > lo
    e = np.asarray(edges, dtype=np.int64)
    if e.size:
        cache = operator_cache if operator_cache is not None else {}
        if "phi_sq" not in cache:  # in the dtype of evecs, like the window rows of stage 2
            cache["phi_sq"] = phi * phi
            cache["edge_prod"] = phi[e[:, 0]] * phi[e[:, 1]]
        ghw = gh.astype(phi.dtype)
        diag = np.maximum(cache["phi_sq"] @ ghw, 0.0).astype(np.float64)  # D = g_ξ(ξ) ≥ 0
        u = np.sqrt(diag * float(diag.max()))
        gij = np.abs(cache["edge_prod"] @ ghw).astype(np.float64)  # (E,) g_i(j) = g_j(i)

        def prune(bound: NDArray[np.float64]) -> None:
            for a, b in ((e[:, 0], e[:, 1]), (e[:, 1], e[:, 0])):
                kill = (gij >= level * bound[a]) & (rank[b] < rank[a])
                cand[a[kill]] = False

        prune(u)
        ids = np.nonzero(cand)[0]
        if ids.size > 64 and n > 64:
            hi_set = np.argsort(diag)[-max(1, n // 10) :]
            t_out = float(np.delete(diag, hi_set).max()) if hi_set.size < n else 0.0
            phi_h = np.ascontiguousarray(phi[hi_set].T)  # (K, |H|)
            rows_h = max(1, int(chunk_elements) // max(1, hi_set.size))
            u2 = u.copy()
            for s in range(0, ids.size, rows_h):
                c = ids[s : s + rows_h]
                mh = np.abs(phi_g[c] @ phi_h).max(axis=1)
                u2[c] = np.minimum(u[c], np.maximum(np.sqrt(diag[c] * t_out), mh))
            prune(u2)
    ids = np.nonzero(cand)[0]
    # Stage 2: full window rows of the remaining candidates only.
    keep = np.zeros(ids.size, dtype=bool)
    for s in range(0, ids.size, rows_per):
        c = ids[s : s + rows_per]
        keep[s : s + c.size] = best_in_window(c) >= rank[c]
    out = ids[keep]
    log.debug("window maxima: %d candidates after the 1-ring filter, %d maxima", ids.size, out.size)
    return out[np.argsort(rank[out])].astype(np.int64)


def non_maximum_suppression(
    candidates: ArrayLike,
    scores: ArrayLike,
    geodesics: MeshGeodesics,
    radius: float,
) -> NDArray[np.int64]:
    """Greedy geodesic non-maximum suppression (protocols §2.1).

    Candidates are visited by decreasing score (ties: lower vertex id); one is accepted when
    its geodesic distance to every accepted point is more than ``radius`` (absolute).

    Parameters
    ----------
    candidates : (C,) int
        Vertex ids.
    scores : (N,) float64
        Score of every vertex (indexed by the candidate ids).
    geodesics : MeshGeodesics
    radius : float

    Returns
    -------
    (P,) int64, accepted ids, strongest first
    """
    c = np.unique(np.asarray(candidates, dtype=np.int64))
    sc = np.asarray(scores, dtype=np.float64)
    if c.size == 0:
        return c
    c = c[np.lexsort((c, -sc[c]))]
    if radius <= 0:
        return c
    alive = np.ones(c.size, dtype=bool)
    out = []
    for i in range(c.size):
        if not alive[i]:
            continue
        out.append(c[i])
        d = geodesics.distances([c[i]], limit=radius)[0]
        alive &= ~(d[c] <= radius)
    return np.asarray(out, dtype=np.int64)


def normalize_map(
    values: ArrayLike,
    maxima: ArrayLike,
    *,
    m0: float = 1.0,
    threshold: float = 0.1,
    include_global_max: bool = False,
) -> tuple[NDArray[np.float64], float]:
    """The map normalisation ``N(·)`` of Itti, Koch, Niebur 1998 (protocols §2.1).

    Parameters
    ----------
    values : (N,) float64
        The map s.
    maxima : (L,) int
        Its local maxima (vertex ids), e.g. from :func:`window_local_maxima`.
    m0 : float
        Target range ``[0, M0]``.
    threshold : float
        Local maxima count only above ``threshold·M0``.
    include_global_max : bool
        Include the global maximum in the mean ``m̄`` (SaliencyToolbox) instead of excluding
        it (Itti, Lee; default).

    Returns
    -------
    normalised : (N,) float64
        ``s̃ (M0 − m̄)²`` (factor ``M0²`` when there is no other local maximum; all zeros for a
        constant map).
    factor : float
        The factor ``(M0 − m̄)²`` applied.
    """
    s = np.asarray(values, dtype=np.float64)
    lo, hi = float(s.min()), float(s.max())
    if not hi > lo:
        return np.zeros_like(s), 0.0
    st = m0 * (s - lo) / (hi - lo)
    mx = np.unique(np.asarray(maxima, dtype=np.int64))
    mx = mx[st[mx] > threshold * m0]
    g = int(np.argmax(st))
    others = mx[mx != g]
    if others.size == 0:
        factor = m0**2
    else:
        pool = np.r_[st[others], st[g]] if include_global_max else st[others]
        factor = (m0 - float(pool.mean())) ** 2
    return st * factor, float(factor)


# --------------------------------------------------------------------------------------------
# The pipeline
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SaliencyResult:
    """Output of a salient-point detector on one mesh.

    Attributes
    ----------
    saliency : (N,) float64
        The summed (or baseline) saliency map S.
    points : (P,) int64
        Detected vertex ids, strongest first.
    scores : (P,) float64
        ``saliency[points]``.
    candidates : (C,) int64
        Local maxima of S above the final threshold, before NMS.
    diameter : float
        Geodesic diameter estimate D_M used for the NMS radius.
    nms_radius : float
        NMS radius as a fraction of D_M.
    method, setting : str
        E.g. ``"awft"`` / ``"awft2"``.
    maps : (N, M) float64 or None
        The individual maps (TWP maps, or the baseline's scale maps).
    map_specs : list of MapSpec
    map_maxima : list of (L_m,) int64
        Per-map local maxima used by N(·) (after per-map NMS).
    map_factors : (M,) float64
        The N(·) factors ``(M0 − m̄)²``.
    params : dict
        Every option used.
    timings : dict
        Seconds per stage.
    """

    saliency: NDArray[np.float64]
    points: NDArray[np.int64]
    scores: NDArray[np.float64]
    candidates: NDArray[np.int64]
    diameter: float
    nms_radius: float
    method: str
    setting: str
    maps: NDArray[np.float64] | None = None
    map_specs: list[MapSpec] = field(default_factory=list)
    map_maxima: list[NDArray[np.int64]] = field(default_factory=list)
    map_factors: NDArray[np.float64] | None = None
    params: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


def _nms_radius(setting: str, nms_radius: float | None) -> float:
    validate({"setting": setting, "nms_radius": nms_radius}, DETECT_CONSTRAINTS, "saliency")
    return SETTINGS[setting] if nms_radius is None else float(nms_radius)


_FRACTION = [Interval(float, 0, 1, closed="left")]

#: Options of :class:`SaliencyPipeline` (and of :func:`detect_salient_points`).
PIPELINE_CONSTRAINTS = {
    "method": [Options(METHODS)],
    "include_isotropic_map": [Boolean()],
    "k": [Interval(int, 1, None), None],
    "level": [Interval(float, 0, 1, closed="right")],
    "reading": [Options(("support", "argmax"))],
    "m0": [Interval(float, 0, None, closed="neither")],
    "threshold": _FRACTION,
    "include_global_max": [Boolean()],
    "map_nms": [Boolean()],
    "final_threshold": _FRACTION,
    "geodesic": [Options(("dijkstra", "heat"))],
    "taus": [ListOf(Interval(float, 0, None, closed="neither"), min_len=1)],
    "alphas": [ListOf(Interval(float, 0, None))],
    "thetas": [ListOf(Interval(float, None, None))],
}

#: Options of :func:`detect_salient_points` and :func:`detect_baseline` beyond the pipeline's.
DETECT_CONSTRAINTS = {
    "setting": [Options(tuple(SETTINGS))],
    "nms_radius": [Interval(float, 0, None, closed="neither"), None],
    "jobs": [Interval(int, 1, None)],
    "frames": [Options(("aligned", "reference"))],
    "eigen_method": [Options(("auto", "eigsh", "dense", "fast"))],
}

#: Options of :func:`detect_baseline`.
BASELINE_CONSTRAINTS = {
    **{k: PIPELINE_CONSTRAINTS[k] for k in ("k", "level", "reading", "final_threshold",
                                            "geodesic")},
    **{k: DETECT_CONSTRAINTS[k] for k in ("setting", "nms_radius", "eigen_method")},
    "method": [Options(BASELINES)],
    "tau": [Interval(float, 0, None, closed="neither")],
}

#: Options of :func:`saliency_function` (``function_kw``).
FUNCTION_CONSTRAINTS = {
    "smoothing": [Interval(int, 0, None)],
    "log_eps": [Interval(float, 0, None)],
    "negative": [Options(("abs", "clip"))],
    "offset": [Options(LOG_OFFSETS)],
    "curvature_mode": [Options(("robust", "reference"))],
}


class SaliencyPipeline:
    """Maps and setting-independent local maxima of one mesh, then :meth:`detect` per setting.

    Computing the 60 maps and their window maxima once and detecting with both settings
    (``"awft"``, ``"awft2"``) is what the benchmark does.

    Parameters
    ----------
    mesh : Mesh, path or ``(vertices, faces)``
    bases : SpectralBases
        Must contain the maps' operators and the isotropic one (for the summed-map
        neighbourhood).
    method : {"awft", "wft"}
    alphas, thetas, taus, include_isotropic_map : see :func:`map_specs`
    k : int, optional
        Eigenpairs used (default all of ``bases``).
    level, reading : see :func:`window_local_maxima`
    m0, threshold, include_global_max : see :func:`normalize_map`
    map_nms : bool
        Non-maximum suppression of each map's maxima before N(·) (default on).
    final_threshold : float
        Local maxima of S must exceed this fraction of its range (default 0.1).
    geodesic : {"dijkstra", "heat"}, or ``geodesics`` a ready :class:`MeshGeodesics`
    maps : (N, M) float64, optional
        Precomputed maps for ``specs`` (skips the transform).
    function_kw : passed to :func:`saliency_function`
    """

    def __init__(
        self,
        mesh: MeshLike,
        bases: SpectralBases,
        *,
        method: Literal["awft", "wft"] = "awft",
        alphas: Sequence[float] = (PAPER_ALPHA,),
        thetas: Sequence[float] = PAPER_THETAS,
        taus: Sequence[float] = PAPER_TAUS,
        include_isotropic_map: bool = False,
        k: int | None = None,
        level: float = 0.5,
        reading: Reading = "support",
        m0: float = 1.0,
        threshold: float = 0.1,
        include_global_max: bool = False,
        map_nms: bool = True,
        final_threshold: float = 0.1,
        geodesic: Literal["dijkstra", "heat"] = "dijkstra",
        geodesics: MeshGeodesics | None = None,
        maps: ArrayLike | None = None,
        specs: Sequence[MapSpec] | None = None,
        function_kw: dict[str, Any] | None = None,
    ) -> None:
        validate({"method": method, "alphas": alphas, "thetas": thetas, "taus": taus,
                  "include_isotropic_map": include_isotropic_map, "k": k, "level": level,
                  "reading": reading, "m0": m0, "threshold": threshold,
                  "include_global_max": include_global_max, "map_nms": map_nms,
                  "final_threshold": final_threshold, "geodesic": geodesic},
                 PIPELINE_CONSTRAINTS, "SaliencyPipeline")
        validate(function_kw or {}, FUNCTION_CONSTRAINTS, "saliency_function")
        self.mesh = load_mesh(mesh)
        if bases.n_vertices != self.mesh.n_vertices:
            raise ValueError(
                f"{self.mesh.source}: bases have {bases.n_vertices} vertices, "
                f"mesh has {self.mesh.n_vertices}"
            )
        self.bases = bases if k is None else bases.truncate(int(k))
        self.method = method
        self.taus = tuple(float(t) for t in taus)
        self.level, self.reading = float(level), reading
        self.m0, self.threshold = float(m0), float(threshold)
        self.include_global_max, self.map_nms = include_global_max, map_nms
        self.final_threshold = float(final_threshold)
        self.function_kw = dict(function_kw or {})
        self.geodesics = geodesics or MeshGeodesics(
            self.mesh.vertices, self.mesh.faces_oriented, geodesic
        )
        self.edges = _edges(self.mesh.faces)
        self.specs = (
            list(specs)
            if specs is not None
            else map_specs(
                self.bases,
                method=method,
                alphas=alphas,
                thetas=thetas,
                taus=self.taus,
                include_isotropic_map=include_isotropic_map,
            )
        )
        try:
            self.iso = self.bases.index(0.0, 0.0)
        except KeyError as exc:
            raise ValueError(
                "the bases lack the isotropic operator, needed for the summed map's "
                "neighbourhood (precompute with include_isotropic=True)"
            ) from exc
        self.timings: dict[str, float] = {}
        t = time.perf_counter()
        if maps is None:
            self.maps = saliency_maps(self.mesh, self.bases, specs=self.specs, **self.function_kw)
            self.timings["maps"] = time.perf_counter() - t
        else:
            self.maps = np.asarray(maps, dtype=np.float64)
            if self.maps.shape != (self.mesh.n_vertices, len(self.specs)):
                raise ValueError(
                    f"maps have shape {self.maps.shape}, expected "
                    f"({self.mesh.n_vertices}, {len(self.specs)})"
                )
        self._maxima: list[NDArray[np.int64]] | None = None

    @property
    def diameter(self) -> float:
        return self.geodesics.diameter()

    def _window(self, operator: int, tau: float) -> tuple[NDArray, NDArray]:
        return self.bases.evecs[operator], window_spectrum(
            self.bases.evals[operator], self.bases.area, tau
        )

    def maxima(
        self,
        values: NDArray,
        operator: int,
        tau: float,
        rel: float,
        cache: dict[str, Any] | None = None,
    ) -> NDArray[np.int64]:
        """Window local maxima of ``values`` above ``rel`` of its range."""
        lo, hi = float(values.min()), float(values.max())
        phi, gh = self._window(operator, tau)
        return window_local_maxima(
            values,
            phi,
            gh,
            self.edges,
            level=self.level,
            min_value=lo + rel * (hi - lo),
            reading=self.reading,
            operator_cache=cache,
        )

    def map_maxima(self) -> list[NDArray[np.int64]]:
        """Per-map window local maxima above ``threshold`` (before per-map NMS), cached."""
        if self._maxima is None:
            t = time.perf_counter()
            out: list[Any] = [None] * len(self.specs)
            operators = sorted({s.operator for s in self.specs})
            for op in steps(operators, desc=f"{self.mesh.source}: window local maxima",
                            unit="operator"):  # one operator cache at a time
                cache: dict[str, Any] = {}
                for i, s in enumerate(self.specs):
                    if s.operator == op:
                        out[i] = self.maxima(self.maps[:, i], op, s.tau, self.threshold, cache)
            self._maxima = out
            self.timings["map_maxima"] = time.perf_counter() - t
        return self._maxima

    def summed(self, nms_radius: float) -> tuple[NDArray, list[NDArray], NDArray]:
        """``(S (N,), per-map maxima after NMS, N(·) factors (M,))`` at one NMS radius."""
        rad = nms_radius * self.diameter
        total = np.zeros(self.mesh.n_vertices)
        kept, factors = [], []
        for i, mx in enumerate(self.map_maxima()):
            p = self.maps[:, i]
            if self.map_nms:
                mx = non_maximum_suppression(mx, p, self.geodesics, rad)
            nm, fac = normalize_map(
                p,
                mx,
                m0=self.m0,
                threshold=self.threshold,
                include_global_max=self.include_global_max,
            )
            total += nm
            kept.append(mx)
            factors.append(fac)
        return total, kept, np.asarray(factors)

    def detect(
        self, setting: str = "awft", *, nms_radius: float | None = None, keep_maps: bool = True
    ) -> SaliencyResult:
        """Salient points at one setting (``"awft"``: NMS 0.03 D_M, ``"awft2"``: 0.06 D_M)."""
        r = _nms_radius(setting, nms_radius)
        self.map_maxima()  # cached; timed separately
        t = time.perf_counter()
        s, kept, factors = self.summed(r)
        t1 = time.perf_counter()
        cand, pts = final_detection(
            s,
            self.bases,
            self.iso,
            min(self.taus),
            self.edges,
            self.geodesics,
            r,
            level=self.level,
            reading=self.reading,
            final_threshold=self.final_threshold,
        )
        timings = dict(self.timings, normalise=t1 - t, final=time.perf_counter() - t1)
        params = {
            "method": self.method,
            "setting": setting,
            "nms_radius": r,
            "taus": list(self.taus),
            "n_maps": len(self.specs),
            "k": self.bases.k,
            "level": self.level,
            "reading": self.reading,
            "m0": self.m0,
            "threshold": self.threshold,
            "include_global_max": self.include_global_max,
            "map_nms": self.map_nms,
            "final_threshold": self.final_threshold,
            "geodesic": self.geodesics.method,
            **self.function_kw,
        }
        return SaliencyResult(
            saliency=s,
            points=pts,
            scores=s[pts],
            candidates=cand,
            diameter=self.diameter,
            nms_radius=r,
            method=self.method,
            setting=setting,
            maps=self.maps if keep_maps else None,
            map_specs=list(self.specs),
            map_maxima=kept,
            map_factors=factors,
            params=params,
            timings=timings,
        )


def final_detection(
    saliency: NDArray,
    bases: SpectralBases,
    operator: int,
    tau: float,
    edges: NDArray,
    geodesics: MeshGeodesics,
    nms_radius: float,
    *,
    level: float = 0.5,
    reading: Reading = "support",
    final_threshold: float = 0.1,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Local maxima of a saliency map (window of ``operator`` at ``tau``), then NMS.

    Returns ``(candidates, points)``; ``nms_radius`` is a fraction of the geodesic diameter.
    """
    lo, hi = float(saliency.min()), float(saliency.max())
    if not hi > lo:
        e = np.zeros(0, np.int64)
        return e, e
    gh = window_spectrum(bases.evals[operator], bases.area, tau)
    cand = window_local_maxima(
        saliency,
        bases.evecs[operator],
        gh,
        edges,
        level=level,
        min_value=lo + final_threshold * (hi - lo),
        reading=reading,
    )
    pts = non_maximum_suppression(cand, saliency, geodesics, nms_radius * geodesics.diameter())
    return cand, pts


def _bases_for(
    mesh: Mesh,
    method: str,
    *,
    alphas: Sequence[float],
    thetas: Sequence[float],
    k: int,
    cache: Any,
    jobs: int,
    eigen_method: str,
    frames: str,
) -> SpectralBases:
    from torch_awft.geometry.precompute import precompute

    if method == "awft":
        return precompute(
            mesh,
            alphas=alphas,
            thetas=thetas,
            k=k,
            frames=frames,
            include_isotropic=True,
            cache=cache,
            jobs=jobs,
            eigen_method=eigen_method,
        )
    return precompute(
        mesh,
        alphas=(),
        thetas=(),
        k=k,
        include_isotropic=True,
        cache=cache,
        jobs=jobs,
        eigen_method=eigen_method,
    )


def detect_salient_points(
    mesh: MeshLike,
    bases: SpectralBases | None = None,
    *,
    setting: str = "awft",
    method: Literal["awft", "wft"] = "awft",
    cache: Any = None,
    k: int = 200,
    alphas: Sequence[float] = (PAPER_ALPHA,),
    thetas: Sequence[float] = PAPER_THETAS,
    taus: Sequence[float] = PAPER_TAUS,
    nms_radius: float | None = None,
    jobs: int = 1,
    eigen_method: str = "auto",
    frames: str = "aligned",
    **options: Any,
) -> SaliencyResult:
    """Salient points of a mesh by the AWFT (or isotropic WFT) saliency of protocols §2.1.

    Parameters
    ----------
    mesh : Mesh, path or ``(vertices (N,3), faces (F,3))``
    bases : SpectralBases, optional
        Precomputed bases with the isotropic operator and every ``(α, θ)``; computed with
        :func:`~torch_awft.geometry.precompute.precompute` (``k``, ``cache``, ``jobs``,
        ``eigen_method``, ``frames``) when omitted.
    setting : {"awft", "awft2"}
        NMS radius 0.03 or 0.06 of the geodesic diameter (``nms_radius`` overrides it).
    method : {"awft", "wft"}
        The anisotropic maps (60 with the defaults) or the isotropic operator alone (5 maps).
    alphas, thetas, taus : the paper's α = 300, θ = lπ/12, five τ by default (θ radians)
    options : keywords of :class:`SaliencyPipeline` (``level``, ``reading``, ``m0``,
        ``threshold``, ``include_global_max``, ``map_nms``, ``final_threshold``,
        ``include_isotropic_map``, ``geodesic``, ``function_kw``, …)

    Returns
    -------
    SaliencyResult
    """
    validate({"setting": setting, "nms_radius": nms_radius, "jobs": jobs, "frames": frames,
              "eigen_method": eigen_method}, DETECT_CONSTRAINTS, "detect_salient_points")
    validate({"method": method, "k": k, "alphas": alphas, "thetas": thetas, "taus": taus,
              **options}, PIPELINE_CONSTRAINTS, "detect_salient_points")
    m = load_mesh(mesh)
    t = time.perf_counter()
    if bases is None:
        bases = _bases_for(
            m,
            method,
            alphas=alphas,
            thetas=thetas,
            k=k,
            cache=cache,
            jobs=jobs,
            eigen_method=eigen_method,
            frames=frames,
        )
    t_bases = time.perf_counter() - t
    pipe = SaliencyPipeline(
        m, bases, method=method, alphas=alphas, thetas=thetas, taus=taus, **options
    )
    res = pipe.detect(setting, nms_radius=nms_radius)
    res.timings["bases"] = t_bases
    return res


# --------------------------------------------------------------------------------------------
# Baselines
# --------------------------------------------------------------------------------------------


def _gaussian_means(
    vertices: NDArray, values: NDArray, sigmas: Sequence[float], chunk: int = 2048
) -> NDArray[np.float64]:
    """``G(values, σ)`` of Lee et al. for every σ: Gaussian-weighted means over balls of 2σ.

    Returns ``(N, len(sigmas))``; neighbour lists are built per chunk of query vertices, so the
    memory is bounded by ``chunk × (neighbours within 2·max σ)``.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(vertices)
    sig = np.asarray(sigmas, dtype=np.float64)
    n = vertices.shape[0]
    out = np.zeros((n, sig.size))
    rmax = 2.0 * float(sig.max())
    for s in range(0, n, chunk):
        q = np.arange(s, min(n, s + chunk))
        nb = tree.query_ball_point(vertices[q], rmax)
        cnt = np.fromiter((len(x) for x in nb), dtype=np.int64, count=q.size)
        rows = np.repeat(np.arange(q.size), cnt)
        cols = np.fromiter((j for x in nb for j in x), dtype=np.int64, count=int(cnt.sum()))
        d2 = np.sum((vertices[q][rows] - vertices[cols]) ** 2, axis=1)
        for i, sg in enumerate(sig):
            w = np.exp(-d2 / (2.0 * sg * sg)) * (d2 < (2.0 * sg) ** 2)
            num = np.bincount(rows, w * values[cols], minlength=q.size)
            den = np.bincount(rows, w, minlength=q.size)
            out[q, i] = num / np.where(den > 0, den, 1.0)
    return out


def mesh_saliency_lee(
    mesh: MeshLike,
    *,
    scales: Sequence[float] = (2.0, 3.0, 4.0, 5.0, 6.0),
    eps_fraction: float = 0.003,
    curvature: ArrayLike | None = None,
    smoothing: int = 10,
) -> NDArray[np.float64]:
    """The scale maps ``|G(H, σ_i) − G(H, 2σ_i)|`` of Lee, Varshney, Jacobs 2005, ``(N, I)``.

    ``σ_i = scales[i]·ε`` with ``ε = eps_fraction ×`` bounding-box diagonal; ``H`` is the
    signed mean curvature (``curvature`` or computed, oriented faces). Combine the columns with
    :func:`normalize_map` (done by :func:`classical_saliency`).
    """
    m = load_mesh(mesh)
    v = m.vertices
    h = (
        principal_curvature(v, m.faces_oriented, smoothing, "robust").mean
        if curvature is None
        else np.asarray(curvature, np.float64)
    )
    eps = eps_fraction * float(np.linalg.norm(v.max(0) - v.min(0)))
    sig = np.asarray(scales, dtype=np.float64) * eps
    g = _gaussian_means(v, h, np.r_[sig, 2.0 * sig])
    i = sig.size
    return np.abs(g[:, :i] - g[:, i:])


def classical_saliency(
    mesh: MeshLike,
    bases: SpectralBases,
    method: str = "mesh_saliency",
    *,
    hks_time: float = max(PAPER_TAUS),
    tau: float = min(PAPER_TAUS),
    level: float = 0.5,
    m0: float = 1.0,
    threshold: float = 0.1,
    smoothing: int = 10,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """A baseline saliency map ``(S (N,), scale maps (N, I) or None)``.

    ``"mean_curvature"``: ``|H|``; ``"hks"``: the HKS ``k_t(x, x)`` at unit-area time
    ``hks_time`` (isotropic eigenpairs of ``bases``); ``"mesh_saliency"``: Lee et al. 2005, the
    scale maps combined with :func:`normalize_map`, whose local maxima use the isotropic window
    at ``tau`` (the same neighbourhood as the AWFT summed map).
    """
    m = load_mesh(mesh)
    iso = bases.index(0.0, 0.0)
    if method == "mean_curvature":
        h = principal_curvature(m.vertices, m.faces_oriented, smoothing, "robust").mean
        return np.abs(h), None
    if method == "hks":
        from torch_awft.geometry.functions import hks

        s = hks(bases.evals[iso], bases.evecs[iso], [hks_time], mass=bases.mass, n_eig=None)
        return s[:, 0], None
    if method == "mesh_saliency":
        maps = mesh_saliency_lee(m, smoothing=smoothing)
        edges = _edges(m.faces)
        phi = bases.evecs[iso]
        gh = window_spectrum(bases.evals[iso], bases.area, tau)
        total = np.zeros(m.n_vertices)
        for i in range(maps.shape[1]):
            p = maps[:, i]
            lo, hi = float(p.min()), float(p.max())
            mx = window_local_maxima(
                p, phi, gh, edges, level=level, min_value=lo + threshold * (hi - lo)
            )
            total += normalize_map(p, mx, m0=m0, threshold=threshold)[0]
        return total, maps
    raise ValueError(f"baseline must be one of {BASELINES}, got {method!r}")


def detect_baseline(
    mesh: MeshLike,
    bases: SpectralBases | None = None,
    method: str = "mesh_saliency",
    *,
    setting: str = "awft",
    nms_radius: float | None = None,
    cache: Any = None,
    k: int = 200,
    tau: float = min(PAPER_TAUS),
    level: float = 0.5,
    reading: Reading = "support",
    final_threshold: float = 0.1,
    geodesic: Literal["dijkstra", "heat"] = "dijkstra",
    geodesics: MeshGeodesics | None = None,
    eigen_method: str = "auto",
    **kw: Any,
) -> SaliencyResult:
    """Salient points of a classical baseline through the same final detection as the AWFT.

    ``method`` in :data:`BASELINES`; local maxima of the map with the isotropic window at
    ``tau`` as neighbourhood, above ``final_threshold`` of its range, then NMS at the
    setting's radius. ``bases`` needs the isotropic operator (computed when omitted).
    """
    validate({"method": method, "setting": setting, "nms_radius": nms_radius, "k": k,
              "tau": tau, "level": level, "reading": reading, "final_threshold": final_threshold,
              "geodesic": geodesic, "eigen_method": eigen_method}, BASELINE_CONSTRAINTS,
             "detect_baseline")
    m = load_mesh(mesh)
    r = _nms_radius(setting, nms_radius)
    t = time.perf_counter()
    if bases is None:
        bases = _bases_for(
            m,
            "wft",
            alphas=(),
            thetas=(),
            k=k,
            cache=cache,
            jobs=1,
            eigen_method=eigen_method,
            frames="aligned",
        )
    t1 = time.perf_counter()
    s, maps = classical_saliency(m, bases, method, tau=tau, level=level, **kw)
    geo = geodesics or MeshGeodesics(m.vertices, m.faces_oriented, geodesic)
    t2 = time.perf_counter()
    cand, pts = final_detection(
        s,
        bases,
        bases.index(0.0, 0.0),
        tau,
        _edges(m.faces),
        geo,
        r,
        level=level,
        reading=reading,
        final_threshold=final_threshold,
    )
    return SaliencyResult(
        saliency=s,
        points=pts,
        scores=s[pts],
        candidates=cand,
        diameter=geo.diameter(),
        nms_radius=r,
        method=method,
        setting=setting,
        maps=maps,
        params={
            "method": method,
            "setting": setting,
            "nms_radius": r,
            "tau": tau,
            "level": level,
            "final_threshold": final_threshold,
            "geodesic": geo.method,
            **kw,
        },
        timings={"bases": t1 - t, "map": t2 - t1, "final": time.perf_counter() - t2},
    )


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def render_saliency(
    vertices: ArrayLike,
    faces: ArrayLike,
    saliency: ArrayLike,
    points: ArrayLike,
    path: str | os.PathLike,
    *,
    gt_points: ArrayLike | None = None,
    title: str | None = None,
    views: Sequence[tuple[float, float]] = ((20.0, -60.0), (20.0, 120.0)),
    cmap: str = "viridis",
    dpi: int = 110,
    panel_size: float = 4.0,
) -> Path:
    """Write a PNG of the mesh coloured by saliency, detected points in red.

    Parameters
    ----------
    vertices : (N, 3) float, faces : (F, 3) int
    saliency : (N,) float
        Face colours are the mean of their vertices' values (min–max scaled).
    points : (P,) int
        Detected vertex ids (red dots).
    path : output file (``.png``); parent folders are created.
    gt_points : (G,) int, optional
        Ground-truth ids, drawn as white crosses.
    views : sequence of ``(elevation, azimuth)`` in degrees, one panel each.

    Returns
    -------
    Path of the written file. matplotlib (Agg, no display) is imported here only.
    """
    import matplotlib

    from torch_awft.apps.render import draw_mesh, new_figure, panel_grid

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    s = np.asarray(saliency, dtype=np.float64)
    p = np.atleast_1d(np.asarray(points, dtype=np.int64))
    if s.shape != (v.shape[0],):
        raise ValueError(f"saliency has shape {s.shape}, expected ({v.shape[0]},)")
    lo, hi = float(np.nanmin(s)), float(np.nanmax(s))
    fs = s[f].mean(axis=1)
    fs = (fs - lo) / (hi - lo) if hi > lo else np.zeros_like(fs)
    colors = matplotlib.colormaps[cmap](fs)
    fig = new_figure(panel_size * len(views), panel_size, dpi)
    for ax, (elev, azim) in zip(panel_grid(fig, 1, len(views)), views, strict=True):
        draw_mesh(ax, v, f, colors, elev=elev, azim=azim)
        if gt_points is not None:
            g = np.atleast_1d(np.asarray(gt_points, dtype=np.int64))
            ax.scatter(
                *v[g].T,
                c="white",
                marker="X",
                s=30,
                depthshade=False,
                edgecolors="k",
                linewidths=0.5,
                zorder=3,
            )
        if p.size:  # drawn on top of the surface (also the points on the far side)
            ax.scatter(
                *v[p].T, c="red", s=14, depthshade=False, edgecolors="k", linewidths=0.3, zorder=4
            )
    if title:
        fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92 if title else 1, wspace=0)
    from torch_awft.apps.render import save_figure

    return save_figure(fig, path)


# --------------------------------------------------------------------------------------------
# CLI body (wired into torch_awft.cli.main by its owner)
# --------------------------------------------------------------------------------------------


def add_cli_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``torch-awft saliency`` (add to a subparser)."""
    p.add_argument("meshes", nargs="+", help="mesh files")
    p.add_argument("--method", default="awft", choices=[*METHODS, *BASELINES],
                   help="awft (default), wft (isotropic) or a classical baseline")
    p.add_argument("--setting", default="awft", choices=sorted(SETTINGS),
                   help="NMS radius: awft = 0.03, awft2 = 0.06 of the geodesic diameter")
    p.add_argument("--nms-radius", type=float, help="NMS radius / geodesic diameter (override)")
    p.add_argument("--k", type=int, default=200, help="eigenpairs per operator (default 200)")
    p.add_argument("--cache", help="precompute cache folder")
    p.add_argument("--jobs", type=int, default=1, help="worker processes for the eigensolves")
    p.add_argument("--geodesic", default="dijkstra", choices=["dijkstra", "heat"],
                   help="geodesic distances for the NMS (default dijkstra)")
    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)
    p.add_argument("--reading", default="support", choices=["support", "argmax"],
                   help="local-maximum rule over the point's window (default support)")
    p.add_argument("--final-threshold", type=float, default=0.1,
                   help="keep local maxima above this fraction of the saliency range "
                        "(default 0.1)")
    p.add_argument("--offset", default="eps", choices=list(LOG_OFFSETS),
                   help="input function: eps = log(1 + |H|/eps) (default, finds tips), "
                        "none = the literal log(|H| + eps) of protocols 2.1")
    p.add_argument("--out", "--output", "-o", dest="output", default=".",
                   help="output folder (default: .)")
    p.add_argument("--render", action="store_true", help="also write <stem>_saliency.png")


def cli_command(args: argparse.Namespace) -> int:
    """Body of ``torch-awft saliency``: per mesh, write ``<stem>_points.txt`` (0-based ids,
    strongest first) and ``<stem>_saliency.npy`` (N,), optionally a PNG; print one line each.
    ``--out``/``--cache`` are checked and output names planned before anything is computed
    (:mod:`torch_awft._outputs`); a mesh that fails (bad file, unwritable output) is one line
    on stderr and the others go on (exit 1).
    """
    from torch_awft._outputs import failure_line, plan_outputs
    from torch_awft.errors import TorchAWFTError

    stems = plan_outputs(args.meshes, args.output, args.cache)  # before computing anything
    failed = 0
    for path, stem in stems.items():
        try:
            line = _saliency_one(args, path, stem)
        except (TorchAWFTError, OSError) as exc:  # a bad mesh, an unwritable output: go on
            failed += 1
            print(failure_line(exc, stem), file=sys.stderr)
            continue
        print(line, file=sys.stdout)
    if failed:
        print(f"{failed} of {len(stems)} meshes failed", file=sys.stderr)
    return 1 if failed else 0


def _saliency_one(args: argparse.Namespace, path: str, stem: Path) -> str:
    """One mesh of ``torch-awft saliency``: detect, write ``<stem>_*`` files, summary line."""
    from torch_awft._outputs import output_file

    t = time.perf_counter()
    m = load_mesh(path, repair=getattr(args, "repair", False))
    if args.method in METHODS:
        res = detect_salient_points(
            m,
            setting=args.setting,
            method=args.method,
            cache=args.cache,
            k=args.k,
            jobs=args.jobs,
            nms_radius=args.nms_radius,
            geodesic=args.geodesic,
            reading=args.reading,
            final_threshold=args.final_threshold,
            function_kw={"offset": args.offset},
        )
    else:
        res = detect_baseline(
            m,
            method=args.method,
            setting=args.setting,
            nms_radius=args.nms_radius,
            cache=args.cache,
            k=args.k,
            geodesic=args.geodesic,
            reading=args.reading,
            final_threshold=args.final_threshold,
        )
    with output_file(f"{stem}_points.txt") as fh:
        np.savetxt(fh, res.points, fmt="%d")
    with output_file(f"{stem}_saliency.npy") as fh:
        np.save(fh, res.saliency)
    if args.render:
        render_saliency(m.vertices, m.faces, res.saliency, res.points,
                        f"{stem}_saliency.png", title=f"{stem.name} {args.method}")
    stages = ", ".join(f"{name} {sec:.1f}" for name, sec in res.timings.items())
    return (f"{path}: {res.points.size} points ({args.method}, {args.setting}), "
            f"N={m.n_vertices}, {time.perf_counter() - t:.2f} s ({stages})")


register("SaliencyPipeline", PIPELINE_CONSTRAINTS,
         lambda name, value: SaliencyPipeline(None, None, **{name: value}))
register("detect_salient_points", {**DETECT_CONSTRAINTS, **PIPELINE_CONSTRAINTS},
         lambda name, value: detect_salient_points(None, **{name: value}))
register("detect_baseline", BASELINE_CONSTRAINTS,
         lambda name, value: detect_baseline(None, **{name: value}))
register("saliency_function", FUNCTION_CONSTRAINTS,
         lambda name, value: saliency_function(None, **{name: value}))
