"""The coarse quad body of a subject (152 vertices) with skinning weights and its mirror map."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from torch_awft.data.synthetic.skeleton import _BI, _MIRROR, BONE_MIRROR, BONES, SubjectParams
from torch_awft.spectral.neighbours import nearest_rows

__all__ = ["coarse_body"]


# Torso grid: NX cells in x (x = 0 is the grid line NX/2), NY rows in y, NZ cells in z.
_NX, _NY, _NZ = 4, 3, 1
#: torso rows j = 0..NY: (y, half-width x, half-depth z, pelvis weight); spine = 1 - pelvis
_TORSO_ROWS = (
    (0.92, 0.160, 0.100, 1.0),
    (1.08, 0.140, 0.095, 0.5),
    (1.25, 0.175, 0.105, 0.0),
    (1.42, 0.165, 0.090, 0.0),
)
#: limb rings: (distance along the axis, radius along e1, radius along e2, {bone: weight}),
#: "*" is the side (l / r); joints sit on the rings that split the weight 50/50.
_ARM_RINGS = (
    (0.04, 0.081, 0.081, {"spine": 0.5, "upperarm_*": 0.5}),  # shoulder
    (0.16, 0.068, 0.068, {"upperarm_*": 1.0}),
    (0.28, 0.057, 0.057, {"upperarm_*": 0.5, "forearm_*": 0.5}),  # elbow
    (0.40, 0.050, 0.050, {"forearm_*": 1.0}),
    (0.51, 0.041, 0.041, {"forearm_*": 0.5, "hand_*": 0.5}),  # wrist
    (0.60, 0.049, 0.022, {"hand_*": 1.0}),
)
_LEG_RINGS = (
    (0.06, 0.108, 0.115, {"pelvis": 0.5, "thigh_*": 0.5}),  # hip
    (0.24, 0.089, 0.095, {"thigh_*": 1.0}),
    (0.44, 0.065, 0.068, {"thigh_*": 0.5, "shin_*": 0.5}),  # knee
    (0.62, 0.061, 0.068, {"shin_*": 1.0}),
    (0.84, 0.043, 0.054, {"shin_*": 1.0}),
)
_HEAD_RINGS = (
    (0.05, 0.050, 0.050, {"spine": 0.3, "neck": 0.7}),  # neck joint
    (0.10, 0.075, 0.085, {"neck": 0.5, "head": 0.5}),  # head joint
    (0.20, 0.095, 0.105, {"head": 1.0}),
    (0.29, 0.065, 0.075, {"head": 1.0}),
)


@dataclass(frozen=True)
class _Limb:
    name: str
    side: str  # "l", "r" or ""
    rings: tuple
    axis: tuple[float, float, float]
    e1: tuple[float, float, float]
    e2: tuple[float, float, float]
    # torso cell to extrude from: (axis a, side index along a, cells as (u, w) pairs)
    cells: tuple[int, int, tuple[tuple[int, int], ...]]
    # joints: bone -> ring index whose centre is the bone's pivot
    joints: tuple[tuple[str, int], ...]


_LIMBS = (
    # arms: the top-row cell of the x = ±max sides (a = x, u = j (y), w = k (z))
    _Limb("arm", "l", _ARM_RINGS, (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, _NX, ((2, 0),)),
          (("upperarm_l", 0), ("forearm_l", 2), ("hand_l", 4))),
    _Limb("arm", "r", _ARM_RINGS, (-1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, ((2, 0),)),
          (("upperarm_r", 0), ("forearm_r", 2), ("hand_r", 4))),
    # legs: the outer bottom cells (a = y, u = k (z), w = i (x))
    _Limb("leg", "l", _LEG_RINGS, (0, -1, 0), (1, 0, 0), (0, 0, 1), (1, 0, ((0, _NX - 1),)),
          (("thigh_l", 0), ("shin_l", 2))),
    _Limb("leg", "r", _LEG_RINGS, (0, -1, 0), (-1, 0, 0), (0, 0, 1), (1, 0, ((0, 0),)),
          (("thigh_r", 0), ("shin_r", 2))),
    # neck and head: the two central top cells
    _Limb("head", "", _HEAD_RINGS, (0, 1, 0), (1, 0, 0), (0, 0, 1),
          (1, _NY, ((0, _NX // 2 - 1), (0, _NX // 2))), (("neck", 0), ("head", 1))),
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class _Coarse:
    """Combinatorics of the coarse body (the same for every subject)."""

    quads: NDArray[np.int64]  # (q, 4)
    weights: NDArray[np.float64]  # (n, B)
    torso_ijk: NDArray[np.int64]  # (n, 3), -1 for limb vertices
    limb: NDArray[np.int64]  # (n,), -1 for torso vertices
    ring: NDArray[np.int64]  # (n,)
    theta: NDArray[np.float64]  # (n,)
    attach: tuple[NDArray[np.int64], ...]  # per limb: the torso vertices it starts from
    perm: NDArray[np.int64]  # (n,) mirror permutation

    @property
    def n(self) -> int:
        return int(self.weights.shape[0])


def _torso_position(ijk: NDArray[np.int64], p: SubjectParams) -> NDArray[np.float64]:
    rows = np.array([r[:3] for r in _TORSO_ROWS])
    i, j, k = ijk[:, 0], ijk[:, 1], ijk[:, 2]
    x = (2.0 * i / _NX - 1.0) * rows[j, 1] * p.torso_width
    z = (2.0 * k / _NZ - 1.0) * rows[j, 2] * p.torso_depth
    return np.stack([x, rows[j, 0], z], axis=1)


def _limb_scales(limb: _Limb, p: SubjectParams) -> tuple[float, float]:
    """(length factor, radius factor) of a limb."""
    if limb.name == "arm":
        return p.arm_length, p.girth
    if limb.name == "leg":
        return p.leg_length, p.girth
    return p.neck_length * p.head_size, p.head_size


def _positions(
    c: _Coarse, p: SubjectParams
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Coarse vertex positions ``(n, 3)`` and bone pivots of subject ``p`` (T-pose)."""
    v = np.zeros((c.n, 3))
    torso = c.limb < 0
    v[torso] = _torso_position(c.torso_ijk[torso], p)
    joints: dict[str, NDArray[np.float64]] = {
        "pelvis": np.array([0.0, _TORSO_ROWS[0][0], 0.0]),
        "spine": np.array([0.0, _TORSO_ROWS[1][0], 0.0]),
    }
    for li, limb in enumerate(_LIMBS):
        axis, e1, e2 = (np.array(t, dtype=np.float64) for t in (limb.axis, limb.e1, limb.e2))
        c0 = v[c.attach[li]].mean(axis=0)  # centre of the torso cell the limb grows from
        ls, rs = _limb_scales(limb, p)
        centres = np.array([c0 + axis * (s * ls) for s, *_ in limb.rings])
        radii = np.array([(r1 * rs, r2 * rs) for _, r1, r2, _ in limb.rings])
        sel = np.flatnonzero(c.limb == li)
        t, th = c.ring[sel], c.theta[sel]
        v[sel] = (
            centres[t]
            + e1 * (radii[t, 0] * np.cos(th))[:, None]
            + e2 * (radii[t, 1] * np.sin(th))[:, None]
        )
        for bone, ring in limb.joints:
            joints[bone] = centres[ring]
    v = v * p.height
    joints = {k: x * p.height for k, x in joints.items()}
    return v, joints


def _weights_vector(w: dict[str, float], side: str) -> NDArray[np.float64]:
    out = np.zeros(len(BONES))
    for b, x in w.items():
        out[_BI[b.replace("*", side)]] += x
    return out


@lru_cache(maxsize=1)
def _coarse() -> _Coarse:
    """Build the coarse combinatorics once (quads, weights, ring descriptors, mirror map)."""
    ijk_of: dict[tuple[int, int, int], int] = {}
    ijk_list: list[tuple[int, int, int]] = []
    quads: list[list[int]] = []
    cell_quad: dict[tuple[int, int, int, int], int] = {}  # (a, side, u, w) -> quad id
    dims = (_NX, _NY, _NZ)

    def vid(idx: tuple[int, int, int]) -> int:
        if idx not in ijk_of:
            ijk_of[idx] = len(ijk_list)
            ijk_list.append(idx)
        return ijk_of[idx]

    for a in range(3):
        b, cc = (a + 1) % 3, (a + 2) % 3
        for side in (0, dims[a]):
            for u in range(dims[b]):
                for w in range(dims[cc]):
                    corners = []
                    for du, dw in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        idx = [0, 0, 0]
                        idx[a], idx[b], idx[cc] = side, u + du, w + dw
                        corners.append(vid(tuple(idx)))
                    if side == 0:  # e_b × e_c = e_a points inwards on the min side
                        corners = corners[::-1]
                    cell_quad[(a, side, u, w)] = len(quads)
                    quads.append(corners)
    n_torso = len(ijk_list)
    torso_ijk = np.array(ijk_list, dtype=np.int64)
    weights = [
        _weights_vector({"pelvis": _TORSO_ROWS[j][3], "spine": 1.0 - _TORSO_ROWS[j][3]}, "")
        for _, j, _ in ijk_list
    ]
    limb_of = [-1] * n_torso
    ring_of = [-1] * n_torso
    theta_of = [0.0] * n_torso
    canon = _torso_position(torso_ijk, SubjectParams())
    attach = []
    for li, limb in enumerate(_LIMBS):
        a, side, cells = limb.cells
        region = [cell_quad[(a, side, u, w)] for u, w in cells]
        directed = {(q[k], q[(k + 1) % 4]) for qi in region for q in [quads[qi]] for k in range(4)}
        boundary = sorted((x, y) for (x, y) in directed if (y, x) not in directed)
        bverts = sorted({x for x, _ in boundary})
        inner = {x for qi in region for x in quads[qi]} - set(bverts)
        if inner:
            raise AssertionError("limb regions must not have interior vertices")
        attach.append(np.array(bverts, dtype=np.int64))
        e1, e2 = np.array(limb.e1, float), np.array(limb.e2, float)
        rel = canon[bverts] - canon[bverts].mean(axis=0)
        ca, cb = rel @ e1, rel @ e2
        ca, cb = ca / np.abs(ca).max(), cb / np.abs(cb).max()
        theta = {x: math.atan2(y, z) for x, z, y in zip(bverts, ca, cb, strict=True)}
        prev = {x: x for x in bverts}
        for t, (_, _, _, w) in enumerate(limb.rings):
            new = {}
            for x in bverts:
                new[x] = len(weights)
                weights.append(_weights_vector(w, limb.side))
                limb_of.append(li)
                ring_of.append(t)
                theta_of.append(theta[x])
            for x, y in boundary:  # side quad (a, b, b', a') under the boundary edge a -> b
                quads.append([prev[x], prev[y], new[y], new[x]])
            prev = new
        for qi in region:  # the region becomes the cap on the last ring
            quads[qi] = [prev[x] for x in quads[qi]]
    n = len(weights)
    full_ijk = np.full((n, 3), -1, dtype=np.int64)
    full_ijk[:n_torso] = torso_ijk
    c = _Coarse(
        quads=np.array(quads, dtype=np.int64),
        weights=np.array(weights),
        torso_ijk=full_ijk,
        limb=np.array(limb_of, dtype=np.int64),
        ring=np.array(ring_of, dtype=np.int64),
        theta=np.array(theta_of),
        attach=tuple(attach),
        perm=np.arange(n, dtype=np.int64),
    )
    # the mirror permutation, read off the canonical coordinates (exactly symmetric up to
    # rounding by construction) and checked to be an involution that also mirrors the weights
    v, _ = _positions(c, SubjectParams())
    perm, dist = nearest_rows(v * _MIRROR, v, method="kdtree", return_distance=True)
    scale = np.ptp(v, axis=0).max()
    if dist.max() > 1e-9 * scale or not np.array_equal(perm[perm], np.arange(n)):
        raise AssertionError("coarse body is not mirror symmetric")
    if not np.allclose(c.weights[perm][:, BONE_MIRROR], c.weights):
        raise AssertionError("coarse skinning weights are not mirror symmetric")
    return _Coarse(**{**c.__dict__, "perm": perm.astype(np.int64)})


def coarse_body(
    params: SubjectParams | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """The coarse quad body of a subject in the T-pose.

    Returns
    -------
    vertices : (n, 3) float64
        Exactly mirror symmetric: ``vertices[perm] == vertices * (-1, 1, 1)``.
    quads : (q, 4) int64
        Outward, counter-clockwise.
    weights : (n, B) float64
        Skinning weights over :data:`BONES` (rows sum to 1).
    perm : (n,) int64
        Mirror permutation (an involution).
    """
    c = _coarse()
    v, _ = _positions(c, params or SubjectParams())
    return _symmetrize(v, c.perm), c.quads.copy(), c.weights.copy(), c.perm.copy()


def _symmetrize(v: NDArray[np.float64], perm: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(v + M v[perm]) / 2`` with M the mirror x -> -x: exactly symmetric in floating point."""
    return 0.5 * (v + v[perm] * _MIRROR)
