"""Skeleton of the synthetic humans: bones, their mirror map, subject and pose parameters."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

__all__ = ["BONES", "BONE_MIRROR", "BONE_PARENT", "PoseParams", "SubjectParams"]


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
