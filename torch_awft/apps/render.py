"""Shaded triangle-mesh pictures on matplotlib's Agg canvas, shared by the apps.

Layer 6 (numpy; matplotlib imported inside the functions only, ``pip install
'torch_awft[plot]'``).  One renderer for the saliency, segmentation and correspondence
pictures: faces coloured by the caller, darkened by a two-sided Lambert term lit from the
viewer, the mesh's bounding box at equal aspect, no axes, no pyplot (no global backend state).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from torch_awft._atomic import atomic_write

__all__ = ["draw_mesh", "new_figure", "panel_grid", "save_figure", "view_direction"]


def new_figure(width: float, height: float, dpi: int = 100) -> Any:
    """A ``matplotlib.figure.Figure`` of ``width × height`` inches on an Agg canvas."""
    # imported here, not at the top: matplotlib (a required dependency) costs ~0.3 s to import
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def view_direction(elev: float, azim: float) -> np.ndarray:
    """Unit vector (3,) towards the viewer of matplotlib's ``view_init(elev, azim)`` (degrees)."""
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def draw_mesh(
    ax: Any,
    vertices: ArrayLike,
    faces: ArrayLike,
    face_colors: ArrayLike,
    *,
    elev: float = 20.0,
    azim: float = -60.0,
    shade: bool = True,
    zorder: int = 1,
) -> None:
    """Draw a mesh into a 3-D axes (``projection="3d"``) and set its view.

    Parameters
    ----------
    ax : a matplotlib 3-D axes
    vertices : (N, 3) float
    faces : (F, 3) int
    face_colors : (F, 4) or (F, 3) float RGB(A) in [0, 1]
    elev, azim : view angles in degrees
    shade : darken faces by ``0.45 + 0.55 |n · eye|`` so the shape reads in 3-D
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    colors = np.array(face_colors, dtype=np.float64)
    if colors.shape[0] != f.shape[0]:
        raise ValueError(f"face_colors has {colors.shape[0]} rows, the mesh {f.shape[0]} faces")
    tri = v[f]
    if shade:
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        colors[:, :3] *= (0.45 + 0.55 * np.abs(nrm @ view_direction(elev, azim)))[:, None]
    ax.add_collection3d(
        Poly3DCollection(tri, facecolors=colors, edgecolors="none", linewidths=0, zorder=zorder)
    )
    c = 0.5 * (v.max(0) + v.min(0))
    ext = np.maximum(0.5 * (v.max(0) - v.min(0)), 1e-12 + 1e-3 * float(np.ptp(v, axis=0).max()))
    for setlim, ci, ei in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), c, ext, strict=True):
        setlim(ci - ei, ci + ei)
    ax.set_box_aspect(tuple(ext), zoom=1.0)
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def save_figure(fig: Any, path: str | os.PathLike, *, tight: bool = False) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (parent folders created); returns the path."""
    out = Path(path)
    with atomic_write(out) as fh:
        fig.savefig(fh, format="png", **({"bbox_inches": "tight"} if tight else {}))
    return out


def panel_grid(fig: Any, rows: int, cols: int) -> Sequence[Any]:
    """``rows × cols`` 3-D axes of ``fig``, row-major (``computed_zorder=False``)."""
    return [fig.add_subplot(rows, cols, i + 1, projection="3d", computed_zorder=False)
            for i in range(rows * cols)]
