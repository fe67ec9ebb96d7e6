"""Face and vertex normals as the authors' code computes them (Peyré's ``compute_normal``).

Layer 2 (numpy only). Used for the orientation repair (spec §3 step 4) and for the sign of the
curvature normal (spec §6).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["face_normals", "length_scale", "peyre_normals"]

_EPS = np.finfo(np.float64).eps


def length_scale(vertices: NDArray) -> float:
    """The mesh's own length unit: its bounding-box diagonal (1 for a single point), so that
    geometric tolerances scale with the mesh (a ×1e-6 copy is treated like the original)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) if len(vertices) else 0.0
    return diag if diag > 0 and np.isfinite(diag) else 1.0


def face_normals(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Unit right-hand normals of the stored vertex order, ``(F, 3) float64``.

    A cross product below ``eps · L²`` (``L`` the :func:`length_scale`) is left unnormalised
    (the authors' code tests against the absolute machine epsilon, which at ×1e-6 of a
    typical mesh's size catches every face), so degenerate faces get a zero (or tiny) normal
    instead of NaN.
    """
    v = vertices[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1)
    norm[norm < _EPS * length_scale(vertices) ** 2] = 1.0
    return n / norm[:, None]


def peyre_normals(
    vertices: NDArray, faces: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vertex and face normals of ``compute_normal`` (spec §4 step 5), with its global flip.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, 0-based

    Returns
    -------
    vertex_normals : (N, 3) float64
        Normalised sums of the incident face normals.
    face_normals : (F, 3) float64
        Unit right-hand normals of the stored order.

    Both are negated when fewer of the three "outwardness" sums σ_q are positive than
    negative, where σ_q = Σ_v (q_v − m_v) ν_{v,q} and m_v = (x_v + y_v + z_v)/3 (the original
    averages the wrong axis; reproduced on purpose).
    """
    fn = face_normals(vertices, faces)
    n = vertices.shape[0]
    vn = np.zeros((n, 3))
    for corner in range(3):  # three scatters, not a loop over faces
        np.add.at(vn, faces[:, corner], fn)
    norm = np.linalg.norm(vn, axis=1)
    norm[norm < _EPS] = 1.0
    vn = vn / norm[:, None]
    m = vertices.mean(axis=1, keepdims=True)
    s = ((vertices - m) * vn).sum(axis=0)
    if np.sum(s > 0) < np.sum(s < 0):
        vn, fn = -vn, -fn
    return vn, fn
