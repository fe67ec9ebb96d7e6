"""The paper's constants and the option constraints of the saliency detectors (protocols §2.1)."""

from __future__ import annotations

import math
import os
from typing import Literal

from numpy.typing import NDArray

from torch_awft._validation import Boolean, Interval, ListOf, Options
from torch_awft.geometry.functions import LOG_OFFSETS
from torch_awft.geometry.mesh import Mesh

__all__ = ["BASELINES", "PAPER_ALPHA", "PAPER_TAUS", "PAPER_THETAS", "SETTINGS"]

PAPER_ALPHA = 300.0
PAPER_THETAS: tuple[float, ...] = tuple(i * math.pi / 12 for i in range(12))
PAPER_TAUS: tuple[float, ...] = (0.0002, 0.0007, 0.001, 0.0015, 0.0055)
#: NMS radius (fraction of the geodesic diameter) of each setting (protocols §2.1 open choice).
SETTINGS: dict[str, float] = {"awft": 0.03, "awft2": 0.06}
METHODS = ("awft", "wft")
BASELINES = ("mean_curvature", "hks", "mesh_saliency")

MeshLike = Mesh | str | os.PathLike | tuple[NDArray, NDArray]
Reading = Literal["support", "argmax"]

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
    "eigen_method": [Options(("auto", "eigsh", "dense", "fast", "fast-v1"))],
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
