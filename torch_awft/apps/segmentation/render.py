"""Pictures of a segmentation, one colour per face label (through :mod:`torch_awft.apps.render`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["render_segmentation"]


def render_segmentation(
    vertices: ArrayLike,
    faces: ArrayLike,
    face_labels: ArrayLike,
    path: str | os.PathLike,
    *,
    elev: float = 20.0,
    azim: float = -60.0,
    cmap: str = "tab20",
    title: str | None = None,
    size: float = 5.0,
    dpi: int = 100,
    shade: bool = True,
) -> Path:
    """Write a PNG of a mesh with one colour per face label (matplotlib's Agg canvas).

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    face_labels : (F,) int
    path : output file (parent folders are created)
    elev, azim : view angles in degrees
    cmap : a qualitative matplotlib colour map; labels cycle through its colours
    title : optional title
    size, dpi : figure size in inches (square) and resolution
    shade : darken faces by a simple Lambert term so the shape reads in 3-D

    Returns
    -------
    Path of the written file.
    """
    import matplotlib
    from matplotlib.colors import ListedColormap

    from torch_awft.apps.render import draw_mesh, new_figure, save_figure

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lab = np.asarray(face_labels, dtype=np.int64)
    if lab.shape != (f.shape[0],):
        raise ValueError(f"face_labels must have shape ({f.shape[0]},), got {lab.shape}")
    cm = matplotlib.colormaps[cmap]
    ids = np.unique(lab, return_inverse=True)[1]
    if isinstance(cm, ListedColormap):
        colors = np.asarray(cm(ids % cm.N))
    else:
        colors = np.asarray(cm(ids / max(int(ids.max()), 1)))
    fig = new_figure(size, size, dpi)
    ax = fig.add_subplot(projection="3d")
    draw_mesh(ax, v, f, colors, elev=elev, azim=azim, shade=shade)
    if title:
        ax.set_title(title)
    return save_figure(fig, path, tight=True)
