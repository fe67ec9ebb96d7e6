"""Synthetic FAUST-style humans: no files, exact ground truth, exact left-right symmetry.

Layer 4 (:class:`SyntheticHumans` is a :class:`torch.utils.data.Dataset`); the geometry is
numpy / scipy, float64.  It is the default data of the demo and of most tests, so the defaults
are small (2,402 vertices per shape, generated in about 15 ms).

Construction
------------
1. **Coarse body** (a quad mesh of 152 vertices, :func:`coarse_body`): a box-grid torso
   (4 × 3 × 1 cells, the plane x = 0 a grid line) from which two arms, two legs and a neck/head
   are extruded ring by ring (each ring placed on an ellipse around the limb axis).  The
   subject's proportions (:class:`SubjectParams`) move the rings; the connectivity never
   changes.  Every coarse vertex gets skinning weights over the bones of :data:`BONES`
   (joint rings are split 50/50 between the two bones).
2. **Mirror permutation**: the coarse vertex set is symmetric about x = 0 by construction
   (right limbs are built with mirrored frames); the permutation is read off the coordinates
   and the coordinates are then symmetrised *exactly* (``v[perm] == v * (-1, 1, 1)`` bit for
   bit).  Quads never straddle the plane and are triangulated by a mirror-invariant diagonal
   rule, so the triangle mesh is symmetric too.
3. **Loop subdivision** (``resolution`` levels, the sparse operator ``S`` is kept): positions
   and skinning weights are both mapped by ``S``; the permutation is carried over the edges
   (edge (a, b) -> edge (perm a, perm b)), and the subdivided positions are symmetrised again.
   The result is a closed, consistently (outward) oriented, single-component manifold of genus
   0 whose mirror map is an exact involution.
4. **Posing** (:class:`PoseParams`, :func:`pose_vertices`): dual-quaternion skinning (no
   candy-wrapper collapse, so near-isometric) of a forward-kinematics skeleton: shoulders,
   elbows, wrists, hips, knees, spine, neck and head.  Poses are drawn asymmetrically (one arm
   raised, the other lowered; the legs bent differently; the head turned) so that left and
   right must be told apart.  Pose ``p`` has the same joint angles for every subject, as in
   FAUST.

Frame: y up, the body faces +z, its left side is +x (the FAUST convention); units ≈ metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from torch_awft.data.base import ShapeDataset, ShapeSample
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = [
    "BONES",
    "BONE_MIRROR",
    "PoseParams",
    "SubjectParams",
    "SyntheticHumans",
    "coarse_body",
    "loop_subdivision",
    "pose_vertices",
    "synthetic_template",
]

# --------------------------------------------------------------------------------------------
# Skeleton
# --------------------------------------------------------------------------------------------

#: Bone names; the parent of each is given in :data:`BONE_PARENT`.
BONES: tuple[str, ...] = (
    "pelvis",
    "spine",
    "neck",
    "head",
    "upperarm_l",
    "forearm_l",
    "hand_l",
    "upperarm_r",
    "forearm_r",
    "hand_r",
    "thigh_l",
    "shin_l",
    "thigh_r",
    "shin_r",
)
BONE_PARENT: dict[str, str | None] = {
    "pelvis": None,
    "spine": "pelvis",
    "neck": "spine",
    "head": "neck",
    "upperarm_l": "spine",
    "forearm_l": "upperarm_l",
    "hand_l": "forearm_l",
    "upperarm_r": "spine",
    "forearm_r": "upperarm_r",
    "hand_r": "forearm_r",
    "thigh_l": "pelvis",
    "shin_l": "thigh_l",
    "thigh_r": "pelvis",
    "shin_r": "thigh_r",
}
_BI = {b: i for i, b in enumerate(BONES)}


def _mirror_name(b: str) -> str:
    if b.endswith("_l"):
        return b[:-2] + "_r"
    if b.endswith("_r"):
        return b[:-2] + "_l"
    return b


#: ``BONE_MIRROR[b]`` is the index of the mirror bone of bone ``b`` (left <-> right).
BONE_MIRROR: NDArray[np.int64] = np.array([_BI[_mirror_name(b)] for b in BONES], dtype=np.int64)

_MIRROR = np.array([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class SubjectParams:
    """Body proportions of a subject (1.0 = the canonical template).

    Attributes
    ----------
    height : overall scale
    torso_width, torso_depth : torso half-width (x) and half-depth (z) factors
    arm_length, leg_length, neck_length : limb length factors
    girth : limb radius factor
    head_size : head scale factor
    """

    height: float = 1.0
    torso_width: float = 1.0
    torso_depth: float = 1.0
    arm_length: float = 1.0
    leg_length: float = 1.0
    neck_length: float = 1.0
    girth: float = 1.0
    head_size: float = 1.0

    @classmethod
    def random(cls, rng: np.random.Generator, spread: float = 0.15) -> SubjectParams:
        """Factors drawn uniformly in ``[1 - spread, 1 + spread]`` (height: half that)."""
        vals = {}
        for f in fields(cls):
            s = spread * (0.5 if f.name == "height" else 1.0)
            vals[f.name] = float(rng.uniform(1.0 - s, 1.0 + s))
        return cls(**vals)


@dataclass(frozen=True)
class PoseParams:
    """Joint angles in degrees (0 everywhere = the T-pose of the template).

    Side-specific angles are pairs ``(left, right)`` with the same anatomical meaning on both
    sides (so equal pairs give a symmetric pose).

    Attributes
    ----------
    arm_down : shoulder adduction, + lowers the arm from horizontal, − raises it
    arm_forward : shoulder flexion, + swings the arm forward (+z)
    elbow : elbow flexion (forearm forward), ≥ 0
    wrist : wrist flexion
    hip_flex : hip flexion, + swings the thigh forward
    hip_abduct : + spreads the leg outward
    knee : knee flexion (shin backward), ≥ 0
    spine_bend, spine_twist, spine_side : torso bend forward, twist about y, bend sideways
    head_turn, head_nod : head rotation about y and nod forward
    """

    arm_down: tuple[float, float] = (0.0, 0.0)
    arm_forward: tuple[float, float] = (0.0, 0.0)
    elbow: tuple[float, float] = (0.0, 0.0)
    wrist: tuple[float, float] = (0.0, 0.0)
    hip_flex: tuple[float, float] = (0.0, 0.0)
    hip_abduct: tuple[float, float] = (0.0, 0.0)
    knee: tuple[float, float] = (0.0, 0.0)
    spine_bend: float = 0.0
    spine_twist: float = 0.0
    spine_side: float = 0.0
    head_turn: float = 0.0
    head_nod: float = 0.0

    @classmethod
    def random(cls, rng: np.random.Generator, scale: float = 1.0) -> PoseParams:
        """An asymmetric pose: one arm raised and the other lowered, legs bent differently.

        ``scale`` multiplies every angle (0 = T-pose).
        """
        up = rng.uniform(-35.0, 10.0)  # the raised arm
        down = rng.uniform(35.0, 60.0)  # the lowered arm
        arm_down = (up, down) if rng.random() < 0.5 else (down, up)
        flex_a = rng.uniform(-15.0, 45.0)
        flex_b = flex_a + rng.choice([-1.0, 1.0]) * rng.uniform(15.0, 30.0)
        knee_a, knee_b = rng.uniform(0.0, 25.0), rng.uniform(30.0, 70.0)
        knees = (knee_a, knee_b) if rng.random() < 0.5 else (knee_b, knee_a)

        def pair(lo: float, hi: float) -> tuple[float, float]:
            return (float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi)))

        p = cls(
            arm_down=(float(arm_down[0]), float(arm_down[1])),
            arm_forward=pair(-20.0, 45.0),
            elbow=pair(0.0, 90.0),
            wrist=pair(-20.0, 20.0),
            hip_flex=(float(flex_a), float(flex_b)),
            hip_abduct=pair(0.0, 12.0),
            knee=(float(knees[0]), float(knees[1])),
            spine_bend=float(rng.uniform(-5.0, 15.0)),
            spine_twist=float(rng.uniform(-20.0, 20.0)),
            spine_side=float(rng.uniform(-8.0, 8.0)),
            head_turn=float(rng.uniform(-40.0, 40.0)),
            head_nod=float(rng.uniform(-15.0, 20.0)),
        )
        return p.scaled(scale)

    def scaled(self, s: float) -> PoseParams:
        vals = {}
        for k, v in asdict(self).items():
            vals[k] = tuple(s * x for x in v) if isinstance(v, tuple) else s * v
        return PoseParams(**vals)

    def rotvecs(self) -> NDArray[np.float64]:
        """Local rotation of each bone about its joint, ``(B, 3)`` rotation vectors (radians).

        Left-side formulas; the right side uses the mirrored rotation (ω_x, −ω_y, −ω_z).
        """
        r = np.radians
        out = np.zeros((len(BONES), 3))

        def put(bone: str, rot: Rotation) -> None:
            out[_BI[bone]] = rot.as_rotvec()

        for k, side in enumerate(("l", "r")):
            # arm along +x (left): lower = about -z, forward = about -y, elbow/wrist likewise
            arm = Rotation.from_rotvec([0.0, -r(self.arm_forward[k]), 0.0]) * (
                Rotation.from_rotvec([0.0, 0.0, -r(self.arm_down[k])])
            )
            elbow = Rotation.from_rotvec([0.0, -r(self.elbow[k]), 0.0])
            wrist = Rotation.from_rotvec([0.0, 0.0, -r(self.wrist[k])])
            # leg along -y: flexion (forward) = about -x, abduction (outward, +x) = about +z
            hip = Rotation.from_rotvec([0.0, 0.0, r(self.hip_abduct[k])]) * (
                Rotation.from_rotvec([-r(self.hip_flex[k]), 0.0, 0.0])
            )
            knee = Rotation.from_rotvec([r(self.knee[k]), 0.0, 0.0])
            for bone, rot in (
                ("upperarm", arm),
                ("forearm", elbow),
                ("hand", wrist),
                ("thigh", hip),
                ("shin", knee),
            ):
                rv = rot.as_rotvec()
                if side == "r":
                    rv = rv * np.array([1.0, -1.0, -1.0])
                out[_BI[f"{bone}_{side}"]] = rv
        spine = (
            Rotation.from_rotvec([0.0, r(self.spine_twist), 0.0])
            * Rotation.from_rotvec([0.0, 0.0, r(self.spine_side)])
            * Rotation.from_rotvec([r(self.spine_bend), 0.0, 0.0])
        )
        put("spine", spine)
        put(
            "neck",
            Rotation.from_rotvec([0.0, 0.4 * r(self.head_turn), 0.0])
            * Rotation.from_rotvec([0.4 * r(self.head_nod), 0.0, 0.0]),
        )
        put(
            "head",
            Rotation.from_rotvec([0.0, 0.6 * r(self.head_turn), 0.0])
            * Rotation.from_rotvec([0.6 * r(self.head_nod), 0.0, 0.0]),
        )
        return out


# --------------------------------------------------------------------------------------------
# Coarse body
# --------------------------------------------------------------------------------------------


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
    dist, perm = cKDTree(v).query(v * _MIRROR)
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


# --------------------------------------------------------------------------------------------
# Triangulation and Loop subdivision
# --------------------------------------------------------------------------------------------


def _triangulate(quads: NDArray[np.int64], perm: NDArray[np.int64]) -> NDArray[np.int64]:
    """Split each quad along the diagonal through its corner of smallest ``min(v, perm[v])``.

    The rule is mirror invariant, so mirrored quads get mirrored diagonals.
    """
    canon = np.minimum(np.arange(perm.size), perm)[quads]  # (q, 4)
    if np.any(np.sort(canon, axis=1)[:, 1:] == np.sort(canon, axis=1)[:, :-1]):
        raise AssertionError("a quad straddles the symmetry plane")
    k = canon.argmin(axis=1) % 2  # 0: diagonal a-c, 1: diagonal b-d
    a, b, c, d = quads.T
    t0 = np.where(k[:, None] == 0, np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    t1 = np.where(k[:, None] == 0, np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    return np.concatenate([t0, t1]).astype(np.int64)


def loop_subdivision(
    faces: NDArray[np.int64], n_vertices: int
) -> tuple[sp.csr_matrix, NDArray[np.int64], NDArray[np.int64]]:
    """One level of Loop subdivision of a closed triangle mesh.

    Parameters
    ----------
    faces : (F, 3) int64
        Closed manifold, consistently oriented.
    n_vertices : int

    Returns
    -------
    S : (n + E, n) csr
        New vertex positions are ``S @ old`` (old vertices first, then one per edge); rows
        sum to 1, so ``S`` also maps per-vertex weights.
    new_faces : (4F, 3) int64
        Orientation preserved.
    edges : (E, 2) int64
        The sorted old-vertex pair of each new edge vertex (vertex ``n + e``).
    """
    f = np.asarray(faces, dtype=np.int64)
    n = int(n_vertices)
    tail = f.reshape(-1)
    head = f[:, [1, 2, 0]].reshape(-1)
    opp = f[:, [2, 0, 1]].reshape(-1)
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    keys, edge_of, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    edge_of = edge_of.reshape(-1)
    if np.any(counts != 2):
        raise ValueError("loop_subdivision needs a closed manifold mesh (2 faces per edge)")
    ne = keys.size
    edges = np.stack([keys // n, keys % n], axis=1)
    # edge vertices: 3/8 (a + b) + 1/8 (c + d)
    rows = [n + np.repeat(np.arange(ne), 2), n + edge_of]
    cols = [edges.reshape(-1), opp]
    vals = [np.full(2 * ne, 3.0 / 8.0), np.full(opp.size, 1.0 / 8.0)]
    # old vertices: (1 - k beta) v + beta sum(neighbours) (Loop's weights)
    nb_i = np.concatenate([edges[:, 0], edges[:, 1]])
    nb_j = np.concatenate([edges[:, 1], edges[:, 0]])
    val = np.bincount(nb_i, minlength=n).astype(np.float64)
    beta = (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2.0 * np.pi / val)) ** 2) / val
    rows += [nb_i, np.arange(n)]
    cols += [nb_j, np.arange(n)]
    vals += [beta[nb_i], 1.0 - val * beta]
    s = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n + ne, n)
    ).tocsr()
    m = (n + edge_of).reshape(f.shape[0], 3)  # edge vertex of (a,b), (b,c), (c,a)
    a, b, c = f.T
    mab, mbc, mca = m.T
    new_faces = np.concatenate(
        [
            np.stack([a, mab, mca], 1),
            np.stack([b, mbc, mab], 1),
            np.stack([c, mca, mbc], 1),
            np.stack([mab, mbc, mca], 1),
        ]
    )
    return s, new_faces.astype(np.int64), edges


def _subdivided_perm(
    perm: NDArray[np.int64], edges: NDArray[np.int64], n: int
) -> NDArray[np.int64]:
    """Mirror permutation after one subdivision: edge (a, b) -> edge (perm a, perm b)."""
    keys = edges[:, 0] * n + edges[:, 1]
    pa, pb = perm[edges[:, 0]], perm[edges[:, 1]]
    mkeys = np.minimum(pa, pb) * n + np.maximum(pa, pb)
    pos = np.searchsorted(keys, mkeys)
    if np.any(pos >= keys.size) or np.any(keys[np.minimum(pos, keys.size - 1)] != mkeys):
        raise AssertionError("the mirror of an edge is not an edge")
    return np.concatenate([perm, n + pos]).astype(np.int64)


@dataclass(frozen=True, eq=False)
class _Template:
    """Subdivided combinatorics: faces, the coarse -> fine operator, weights, mirror map."""

    faces: NDArray[np.int64]
    subdivision: sp.csr_matrix  # (N, n)
    weights: NDArray[np.float64]  # (N, B)
    perm: NDArray[np.int64]  # (N,)


@lru_cache(maxsize=4)
def _template(resolution: int) -> _Template:
    c = _coarse()
    faces = _triangulate(c.quads, c.perm)
    s_total = sp.identity(c.n, format="csr")
    perm = c.perm
    n = c.n
    for _ in range(resolution):
        s, faces, edges = loop_subdivision(faces, n)
        perm = _subdivided_perm(perm, edges, n)
        s_total = (s @ s_total).tocsr()
        n = s.shape[0]
    w = np.asarray(s_total @ c.weights)
    for a in (faces, perm, w):
        a.setflags(write=False)
    return _Template(faces, s_total, w, perm)


def synthetic_template(
    params: SubjectParams | None = None, resolution: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """The T-pose body of a subject after ``resolution`` Loop subdivisions.

    Returns
    -------
    vertices : (N, 3) float64
        Exactly symmetric: ``vertices[sym] == vertices * (-1, 1, 1)``.
    faces : (F, 3) int64
        Outward oriented; the same for every subject at a given resolution.
    sym : (N,) int64
        The mirror permutation (an exact involution).
    """
    t = _template(_check_resolution(resolution))
    v, _ = _positions(_coarse(), params or SubjectParams())
    v = _symmetrize(np.asarray(t.subdivision @ v), t.perm)
    return v, t.faces.copy(), t.perm.copy()


def _check_resolution(resolution: int) -> int:
    if not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 4:
        raise ValueError(f"resolution must be an integer in [0, 4], got {resolution!r}")
    return int(resolution)


# --------------------------------------------------------------------------------------------
# Posing: forward kinematics and dual-quaternion skinning
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------


class SyntheticHumans(ShapeDataset):
    """Synthetic articulated humans: subjects × poses, identical connectivity, exact ground truth.

    Shape ``k`` is subject ``k // n_poses`` in pose ``k % n_poses`` (as in FAUST, pose ``p``
    has the same joint angles for every subject).

    Parameters
    ----------
    n_subjects : int
        Number of body shapes (non-isometric proportion changes: height, limb lengths, girth,
        torso width and depth, head size, each within ±15%).
    n_poses : int
        Number of poses per subject (asymmetric, see :meth:`PoseParams.random`).
    resolution : int
        Loop subdivision levels of the coarse body (0–4): 0 → 152 vertices, 1 → 602,
        2 → 2,402 (default), 3 → 9,602.
    seed : int
        Everything is a deterministic function of the seed.
    pose_scale : float
        Multiplies every joint angle (0 gives T-poses).
    transform, cache, precompute_config
        As in the other datasets.

    Samples
    -------
    ``name`` ``"synth_s{subject}_p{pose}"``; ``gt = vts = arange(N)``; ``sym = vts_sym`` the
    exact mirror permutation (N,) int64; ``subject``, ``pose``; ``extras`` holds the
    ``SubjectParams`` and ``PoseParams``.
    """

    def __init__(
        self,
        n_subjects: int = 3,
        n_poses: int = 4,
        resolution: int = 2,
        seed: int = 0,
        transform: Callable[[ShapeSample], Any] | None = None,
        cache: BasesCache | str | os.PathLike | None = None,
        precompute_config: PrecomputeConfig | None = None,
        *,
        pose_scale: float = 1.0,
    ) -> None:
        super().__init__(transform, cache, precompute_config)
        for name, val in (("n_subjects", n_subjects), ("n_poses", n_poses)):
            if not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"SyntheticHumans: {name} must be an integer >= 1, got {val!r}")
        self.n_subjects, self.n_poses = int(n_subjects), int(n_poses)
        self.resolution = _check_resolution(resolution)
        self.seed = int(seed)
        self.pose_scale = float(pose_scale)
        self.subjects = [
            SubjectParams.random(np.random.default_rng([self.seed, 1, s]))
            for s in range(self.n_subjects)
        ]
        self.poses = [
            PoseParams.random(np.random.default_rng([self.seed, 2, q]), self.pose_scale)
            for q in range(self.n_poses)
        ]
        self._names = [
            f"synth_s{s:02d}_p{q:02d}" for s in range(self.n_subjects) for q in range(self.n_poses)
        ]
        self._subject_ids = [s for s in range(self.n_subjects) for _ in range(self.n_poses)]

    @property
    def faces(self) -> NDArray[np.int64]:
        """The shared connectivity ``(F, 3) int64``."""
        return _template(self.resolution).faces.copy()

    @property
    def skinning_weights(self) -> NDArray[np.float64]:
        """Skinning weights ``(N, B)`` over :data:`BONES`."""
        return _template(self.resolution).weights.copy()

    def symmetry_map(self) -> NDArray[np.int64]:
        """The exact mirror permutation ``(N,) int64`` (an involution)."""
        return _template(self.resolution).perm.copy()

    def template(self, subject: int | None = None) -> ShapeSample:
        """The unposed (T-pose) shape of ``subject``, or of the canonical proportions."""
        params = SubjectParams() if subject is None else self.subjects[subject]
        v, f, perm = synthetic_template(params, self.resolution)
        name = "synth_template" if subject is None else f"synth_s{subject:02d}_rest"
        return self._sample(name, v, f, perm, subject, None, -1, {"subject_params": params})

    def _sample(self, name, v, f, perm, subject, pose, idx, extras) -> ShapeSample:
        mesh = load_mesh(v, f, source=name)
        ident = np.arange(v.shape[0], dtype=np.int64)
        return ShapeSample(
            name=name,
            mesh=mesh,
            gt=ident,
            sym=perm,
            vts=ident,
            vts_sym=perm,
            subject=subject,
            pose=pose,
            index=idx,
            source=f"SyntheticHumans(seed={self.seed}, resolution={self.resolution})",
            extras=extras,
            _bases_fn=self._bases_fn(),
        )

    def get(self, idx: int) -> ShapeSample:
        """The untransformed sample ``idx``."""
        s, q = divmod(idx, self.n_poses)
        v, f, perm = _posed(self.subjects[s], self.poses[q], self.resolution)
        extras = {"subject_params": self.subjects[s], "pose_params": self.poses[q]}
        return self._sample(self._names[idx], v, f, perm.copy(), s, q, idx, extras)

    def __repr__(self) -> str:
        return (
            f"SyntheticHumans({len(self)}, n_subjects={self.n_subjects}, n_poses={self.n_poses}, "
            f"resolution={self.resolution}, seed={self.seed})"
        )
