"""The :class:`SyntheticHumans` dataset (subjects × poses, exact ground truth)."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.data.base import ShapeDataset, ShapeSample
from torch_awft.data.synthetic.posing import _posed
from torch_awft.data.synthetic.skeleton import PoseParams, SubjectParams
from torch_awft.data.synthetic.template import _check_resolution, _template, synthetic_template
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = ["SyntheticHumans"]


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
