"""Lumped mass and (anisotropic) stiffness matrices (spec §7).

Layer 2 (numpy/scipy only).  Sign convention of the authors' code: the stiffness ``W`` is
**negative semidefinite** (off-diagonals ``+½ cot`` in the isotropic case, ``W·1 = 0``); the
eigenproblem is ``W φ = μ A φ`` with ``μ ≤ 0`` and ``λ = |μ|``.

``W(α, θ)`` is minus the P1 finite-element stiffness with the gradient-space tensor
``H∇ = umax umaxᵀ / (1 + α) + umin uminᵀ`` per face, i.e. diffusion damped by ``1/(1+α)``
along the (rotated) maximum-curvature direction.  In the code's edge-space form
``H_t = umin uminᵀ / (1 + α) + umax umaxᵀ`` (spec §7, §12 item 1).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from torch_awft.geometry.frames import FaceFrames
from torch_awft.geometry.mesh.topology import face_areas
from torch_awft.geometry.normals import length_scale

__all__ = ["anisotropic_stiffness", "cotangent_stiffness", "lumped_mass"]

_EPS = np.finfo(np.float64).eps


def lumped_mass(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Lumped barycentric mass: a third of each incident triangle's area, (N,) float64."""
    third = np.repeat(face_areas(vertices, faces) / 3.0, 3)
    return np.bincount(faces.ravel(), weights=third, minlength=vertices.shape[0])


def _face_geometry(vertices: NDArray, faces: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """What W(α, θ) needs of the mesh alone, shared by all its operators: the unit edge
    opposite each corner, oriented c+1 → c+2, (F, 3, 3), and the sine and cotangent of the
    interior angles, (F, 3) each."""
    corners = vertices[faces]  # (F, 3, 3): corner, xyz
    # unit edge leaving corner c towards c+1 and towards c+2; interior angle at c
    fwd = np.roll(corners, -1, axis=1) - corners
    bwd = np.roll(corners, -2, axis=1) - corners
    tiny = _EPS * length_scale(vertices)  # a zero-length edge, relative to the mesh's size
    fwd /= np.maximum(np.linalg.norm(fwd, axis=2, keepdims=True), tiny)
    bwd /= np.maximum(np.linalg.norm(bwd, axis=2, keepdims=True), tiny)
    angle = np.arccos(np.clip((fwd * bwd).sum(axis=2), -1.0, 1.0))  # (F, 3)
    return np.roll(fwd, -1, axis=1), np.sin(angle), 1.0 / np.tan(angle)


def _dot3(a: NDArray, b: NDArray) -> NDArray:
    """Row-wise dot product of (F, 3) arrays, summed left to right exactly as numpy's
    ``(a * b).sum(axis=1)`` does, in five whole-array operations instead of a short-axis
    reduction (several times slower at this shape)."""
    return (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]


def _stiffness(vertices: NDArray, faces: NDArray, tensors: NDArray | None,
               geometry: tuple[NDArray, NDArray, NDArray] | None = None) -> sp.csr_matrix:
    """Assemble W from per-face edge-space tensors ``(F, 3, 3)`` (None: the identity);
    ``geometry`` is :func:`_face_geometry` of the mesh when the caller already has it."""
    n = vertices.shape[0]
    opposite, sin, cot = _face_geometry(vertices, faces) if geometry is None else geometry
    h_opp = opposite if tensors is None else np.einsum("fij,fcj->fci", tensors, opposite)

    rows, cols, vals = [], [], []
    for c in range(3):  # the three cyclic rotations (i1, i2, i3) of each face
        c2, c3 = (c + 1) % 3, (c + 2) % 3
        i1, i2 = faces[:, c], faces[:, c2]
        off = -0.5 * _dot3(h_opp[:, c], opposite[:, c2]) / sin[:, c3]
        diag = -0.5 * _dot3(h_opp[:, c], opposite[:, c]) * (cot[:, c2] + cot[:, c3])
        rows += [i1, i2, i1]
        cols += [i2, i1, i1]
        vals += [off, off, diag]
    w = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    return w.tocsr()


def cotangent_stiffness(vertices: NDArray, faces: NDArray) -> sp.csr_matrix:
    """Isotropic stiffness (α = 0): the cotangent matrix, (N, N) csr float64, NSD.

    ``W_ij = ½ (cot α_ij + cot β_ij)`` for an edge, ``W_ii = −Σ_j W_ij`` (up to rounding).
    """
    return _stiffness(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), None)


def anisotropic_stiffness(
    vertices: NDArray, faces: NDArray, frames: FaceFrames, alpha: float
) -> sp.csr_matrix:
    """Anisotropic stiffness ``W(α, θ)`` for rotated face frames, (N, N) csr float64, NSD.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, the faces the frames were built on
    frames : FaceFrames (already rotated by θ)
    alpha : float ≥ 0, anisotropy; ``1/(1+α)`` is the edge-space weight on ``umin``.
    """
    return _anisotropic_stiffness(vertices, faces, frames, alpha)


def _anisotropic_stiffness(vertices: NDArray, faces: NDArray, frames: FaceFrames, alpha: float,
                           geometry: tuple[NDArray, NDArray, NDArray] | None = None
                           ) -> sp.csr_matrix:
    """:func:`anisotropic_stiffness`, with the mesh's :func:`_face_geometry` if computed."""
    umin, umax = frames.umin, frames.umax
    tensors = (umin[:, :, None] * umin[:, None, :]) / (1.0 + alpha) + (
        umax[:, :, None] * umax[:, None, :]
    )
    return _stiffness(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), tensors,
                      geometry)
