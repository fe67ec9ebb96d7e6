"""Per-face anisotropy frames: the principal directions moved to faces and rotated by θ.

Layer 2 (numpy only).  Spec §6 ("per face").  Two ways to move the per-vertex maximum
curvature direction to a face:

``frames="reference"``
    The authors' recipe: flip ``umax`` where ``(umin × umax)·normal < 0``, average the three
    vertex vectors *as vectors* and normalise.  Principal directions are lines (their sign is
    whatever LAPACK returned), so when the three signs disagree the average points in a
    different direction, not just the opposite one: on FAUST 36% of faces have a pair of
    vertex vectors with negative dot product.  Reproduces the authors' operators exactly
    (given :func:`~torch_awft.geometry.curvature.principal_curvature` in ``"reference"`` mode).
``frames="aligned"``
    Sign-robust: each vertex direction is projected onto the face plane and treated as a line;
    the face direction is the mean line (the principal axis of the three unit projections,
    computed with doubled angles in the face's own 2D basis).  Independent of eigenvector
    signs, hence of the LAPACK driver, and invariant under vertex permutation.

Both then build the same orthonormal face frame (spec §6 steps 4–6): ``N = −n_t`` from the
stored vertex order, ``umax`` the face direction projected to the plane, ``umin = N × umax``,
both rotated by ``+θ`` about the right-hand normal ``n_t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from torch_awft.geometry.curvature import PrincipalCurvature

__all__ = ["FaceFrames", "face_directions", "face_frames", "FramesMode"]

FramesMode = Literal["reference", "aligned"]


@dataclass(frozen=True, eq=False)
class FaceFrames:
    """Orthonormal in-plane frame per face.

    Attributes
    ----------
    umin, umax : (F, 3) float64
        Rotated minimum/maximum curvature directions (unit, in the face plane).
    normal : (F, 3) float64
        ``N = −n_t``, minus the right-hand normal of the stored vertex order (as in the code).
    """

    umin: NDArray[np.float64]
    umax: NDArray[np.float64]
    normal: NDArray[np.float64]


def _unit(x: NDArray) -> NDArray:
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.where(norm > 0, norm, 1.0)


def _face_basis(vertices: NDArray, faces: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """``t1, t2, N`` per face (spec §6 step 4), each (F, 3)."""
    va, vb, vc = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    t1 = _unit(vb - va)
    e2 = _unit(vc - va)
    t2 = _unit(e2 - (e2 * t1).sum(axis=1, keepdims=True) * t1)
    return t1, t2, _unit(np.cross(t2, t1))


def face_directions(
    vertices: NDArray, faces: NDArray, curvature: PrincipalCurvature, frames: FramesMode
) -> NDArray[np.float64]:
    """Unnormalised-in-plane maximum-curvature direction per face, (F, 3) float64."""
    if frames == "reference":
        u2 = curvature.umax
        flip = (np.cross(curvature.umin, u2) * curvature.normal).sum(axis=1) < 0
        u2 = np.where(flip[:, None], -u2, u2)
        return _unit(u2[faces].sum(axis=1) / 3.0)
    if frames == "aligned":
        t1, t2, _ = _face_basis(vertices, faces)
        u = curvature.umax[faces]  # (F, 3 corners, 3)
        x = np.einsum("fcd,fd->fc", u, t1)
        y = np.einsum("fcd,fd->fc", u, t2)
        # Mean of lines = principal axis of the 2D structure tensor Σ p pᵀ of the in-plane
        # projections p = (x, y): doubled-angle average weighted by |p|², so a direction
        # nearly normal to the face counts for little.
        half = 0.5 * np.arctan2((2 * x * y).sum(1), (x * x - y * y).sum(1))
        return np.cos(half)[:, None] * t1 + np.sin(half)[:, None] * t2
    raise ValueError(f"frames must be 'reference' or 'aligned', got {frames!r}")


def rotate_about(u: NDArray, axis: NDArray, theta: float) -> NDArray:
    """The authors' row-vector Rodrigues rotation ``u R(N, θ)`` (spec §6 step 6), (F, 3).

    Equals a rotation by ``−θ`` about ``axis`` (= ``+θ`` about the right-hand normal).
    """
    c, s = np.cos(theta), np.sin(theta)
    return c * u + s * np.cross(u, axis) + (1 - c) * (u * axis).sum(1, keepdims=True) * axis


def face_frames(
    vertices: NDArray,
    faces: NDArray,
    curvature: PrincipalCurvature,
    theta: float = 0.0,
    frames: FramesMode = "aligned",
    directions: NDArray | None = None,
) -> FaceFrames:
    """Per-face frames rotated by ``theta`` radians (spec §6).

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, the (consistently oriented) faces of the operator
    curvature : PrincipalCurvature computed on the same faces
    theta : float, radians
    frames : {"aligned", "reference"}, see the module docstring
    directions : (F, 3) float64, optional
        Output of :func:`face_directions`, to reuse it across several θ.
    """
    if directions is None:
        directions = face_directions(vertices, faces, curvature, frames)
    _, _, normal = _face_basis(vertices, faces)
    umax = _unit(directions - (directions * normal).sum(1, keepdims=True) * normal)
    umin = _unit(np.cross(normal, umax))
    if theta != 0.0:
        umin = rotate_about(umin, normal, theta)
        umax = rotate_about(umax, normal, theta)
    return FaceFrames(umin=umin, umax=umax, normal=normal)
