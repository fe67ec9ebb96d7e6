"""Classical saliency baselines (mean curvature, HKS, Lee et al. 2005 mesh saliency).

They go through the same final detection, neighbourhoods and NMS as the AWFT.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import register, validate
from torch_awft.apps.saliency._options import (
    BASELINE_CONSTRAINTS,
    BASELINES,
    PAPER_TAUS,
    MeshLike,
    Reading,
)
from torch_awft.apps.saliency.maxima import (
    normalize_map,
    window_local_maxima,
    window_spectrum,
)
from torch_awft.apps.saliency.pipeline import (
    SaliencyResult,
    _bases_for,
    _nms_radius,
    final_detection,
)
from torch_awft.eval.saliency import MeshGeodesics
from torch_awft.geometry.bases import SpectralBases
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.mesh.topology import unique_edges as _edges

__all__ = ["classical_saliency", "detect_baseline", "mesh_saliency_lee"]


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


register("detect_baseline", BASELINE_CONSTRAINTS,
         lambda name, value: detect_baseline(None, **{name: value}))
