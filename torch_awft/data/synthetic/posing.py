"""Posing: forward kinematics and dual-quaternion skinning of the template."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from torch_awft.data.synthetic.body import _coarse, _positions, _symmetrize
from torch_awft.data.synthetic.skeleton import _BI, BONE_PARENT, BONES, PoseParams, SubjectParams
from torch_awft.data.synthetic.template import _template

__all__ = ["pose_vertices"]


def _world_transforms(
    rotvecs: NDArray[np.float64], joints: dict[str, NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World rotation ``(B, 3, 3)`` and translation ``(B, 3)`` of every bone (rest frame)."""
    nb = len(BONES)
    rot = np.zeros((nb, 3, 3))
    trans = np.zeros((nb, 3))
    local = Rotation.from_rotvec(rotvecs).as_matrix()
    for b, name in enumerate(BONES):  # parents come first in BONES
        piv = joints[name]
        r_loc, t_loc = local[b], piv - local[b] @ piv
        parent = BONE_PARENT[name]
        if parent is None:
            rot[b], trans[b] = r_loc, t_loc
        else:
            pr, pt = rot[_BI[parent]], trans[_BI[parent]]
            rot[b], trans[b] = pr @ r_loc, pr @ t_loc + pt
    return rot, trans


def _qmul(a: NDArray, b: NDArray) -> NDArray:
    """Hamilton product of quaternions ``(..., 4)`` stored (x, y, z, w)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def pose_vertices(
    vertices: NDArray[np.float64],
    weights: NDArray[np.float64],
    rotations: NDArray[np.float64],
    translations: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Dual-quaternion skinning.

    Parameters
    ----------
    vertices : (N, 3) float64
        Rest positions.
    weights : (N, B) float64
        Skinning weights (rows sum to 1).
    rotations : (B, 3, 3) float64
    translations : (B, 3) float64
        World transform of each bone: ``x -> R x + t``.

    Returns
    -------
    (N, 3) float64
    """
    qr = Rotation.from_matrix(rotations).as_quat()  # (B, 4) x, y, z, w
    qr = np.where(qr[:, 3:4] < 0, -qr, qr)  # one hemisphere (all rotations < 180°)
    tq = np.concatenate([translations, np.zeros((translations.shape[0], 1))], axis=1)
    qd = 0.5 * _qmul(tq, qr)
    br = weights @ qr  # (N, 4)
    bd = weights @ qd
    norm = np.linalg.norm(br, axis=1, keepdims=True)
    br, bd = br / norm, bd / norm
    vr, wr = br[:, :3], br[:, 3:4]
    vd, wd = bd[:, :3], bd[:, 3:4]
    t = 2.0 * (wr * vd - wd * vr + np.cross(vr, vd))
    p = vertices
    # rotate p by the unit quaternion (vr, wr)
    uv = np.cross(vr, p)
    rotated = p + 2.0 * (wr * uv + np.cross(vr, uv))
    return rotated + t


def _posed(
    subject: SubjectParams, pose: PoseParams, resolution: int
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    t = _template(resolution)
    vc, joints = _positions(_coarse(), subject)
    rest = _symmetrize(np.asarray(t.subdivision @ vc), t.perm)
    rot, trans = _world_transforms(pose.rotvecs(), joints)
    return pose_vertices(rest, t.weights, rot, trans), t.faces, t.perm
