"""The AWFT saliency pipeline and its final detection (steps 3–6 of the package docstring).

:class:`SaliencyPipeline` computes the maps and their local maxima once per mesh;
:func:`final_detection` and :func:`detect_salient_points` give the points of one setting.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import steps
from torch_awft._validation import register, validate
from torch_awft.apps.saliency._options import (
    DETECT_CONSTRAINTS,
    FUNCTION_CONSTRAINTS,
    PAPER_ALPHA,
    PAPER_TAUS,
    PAPER_THETAS,
    PIPELINE_CONSTRAINTS,
    SETTINGS,
    MeshLike,
    Reading,
)
from torch_awft.apps.saliency.maps import MapSpec, map_specs, saliency_maps
from torch_awft.apps.saliency.maxima import (
    non_maximum_suppression,
    normalize_map,
    window_local_maxima,
    window_spectrum,
)
from torch_awft.eval.saliency import MeshGeodesics
from torch_awft.geometry.bases import SpectralBases
from torch_awft.geometry.mesh import Mesh, load_mesh
from torch_awft.geometry.mesh.topology import unique_edges as _edges

__all__ = ["SaliencyPipeline", "SaliencyResult", "detect_salient_points", "final_detection"]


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


register("SaliencyPipeline", PIPELINE_CONSTRAINTS,
         lambda name, value: SaliencyPipeline(None, None, **{name: value}))
register("detect_salient_points", {**DETECT_CONSTRAINTS, **PIPELINE_CONSTRAINTS},
         lambda name, value: detect_salient_points(None, **{name: value}))
