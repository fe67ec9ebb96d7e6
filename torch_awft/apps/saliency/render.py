"""Pictures of a saliency map with its detected points (through :mod:`torch_awft.apps.render`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["render_saliency"]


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
