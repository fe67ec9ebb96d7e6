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

Modules: :mod:`._options` (constants, option constraints), :mod:`.maps` (input function and
maps), :mod:`.maxima` (windows, local maxima, NMS, ``N(·)``), :mod:`.pipeline` (the pipeline
and final detection), :mod:`.baselines`, :mod:`.render`; the command line is
:mod:`torch_awft.cli.saliency`.
"""

from __future__ import annotations

from torch_awft.apps.saliency._options import (
    BASELINES,
    PAPER_ALPHA,
    PAPER_TAUS,
    PAPER_THETAS,
    SETTINGS,
)
from torch_awft.apps.saliency.baselines import (
    classical_saliency,
    detect_baseline,
    mesh_saliency_lee,
)
from torch_awft.apps.saliency.maps import MapSpec, map_specs, saliency_function, saliency_maps
from torch_awft.apps.saliency.maxima import (
    non_maximum_suppression,
    normalize_map,
    window_local_maxima,
    window_spectrum,
)
from torch_awft.apps.saliency.pipeline import (
    SaliencyPipeline,
    SaliencyResult,
    detect_salient_points,
)
from torch_awft.apps.saliency.render import render_saliency

__all__ = [
    "BASELINES",
    "PAPER_ALPHA",
    "PAPER_TAUS",
    "PAPER_THETAS",
    "SETTINGS",
    "MapSpec",
    "SaliencyPipeline",
    "SaliencyResult",
    "classical_saliency",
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
