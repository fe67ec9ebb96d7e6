"""Option values and option constraints of the consensus segmentation (protocols §1.1–§1.2)."""

from __future__ import annotations

from typing import Any

from torch_awft._validation import (
    Boolean,
    Interval,
    ListOf,
    Options,
    Satisfies,
)

__all__ = ["CONFIDENCES", "CONNECTIVITIES", "SCALINGS", "SOLVER_MODES", "WEIGHTINGS"]

SCALINGS = ("l2", "zscore", "none")
WEIGHTINGS = ("count", "area")
SOLVER_MODES = ("sequential", "batched")
CONFIDENCES = ("max", "entropy")
CONNECTIVITIES = ("keep", "split")

#: Default cap on the number of atoms (the co-association matrix is dense, n_atoms² entries).
#: 16 000² one-byte counts are 256 MB; the largest PSB mesh has 15 493 vertices.
MAX_ATOMS = 16_000

_BLOCK_ELEMENTS = 1 << 22  # rows per block in the O(n²) passes: block_rows · n ≤ 4M entries


_POSITIVE_INT = [Interval(int, 1, None)]

#: Options of :func:`prepare_features`.
FEATURE_CONSTRAINTS = {
    "scaling": [Options(SCALINGS)],
    "max_columns": [Interval(int, 1, None), None],
    "drop_constant": [Boolean()],
}

def _factor_pair(v: Any) -> bool:
    positive = ListOf(Interval(float, 0, None, closed="neither"))
    return positive.is_satisfied_by(v) and len(v) == 2 and v[0] <= v[1]


#: Options of :class:`KMeansEnsemble`.
ENSEMBLE_CONSTRAINTS = {
    "n_runs": _POSITIVE_INT,
    "subspace": [Interval(float, 0, 1, closed="right")],
    "k_factors": [Satisfies(_factor_pair, "a pair (lo, hi) with 0 < lo <= hi",
                            examples=[(2.0, 1.0), (0.0, 1.0), (1.0,), "ab"])],
    "max_iter": _POSITIVE_INT,
    "backend": [Options(("numpy", "scipy"))],
    "jobs": _POSITIVE_INT,
}

#: Options of :func:`solve_consensus`.
SOLVER_CONSTRAINTS = {
    "n_clusters": _POSITIVE_INT,
    "tol": [Interval(float, 0, None)],
    "max_iter": [Interval(int, 0, None)],  # 0: the initialisation alone
    "mode": [Options(SOLVER_MODES)],
    "batch_size": _POSITIVE_INT,
    "refresh_every": [Interval(int, 0, None)],
}

#: Options of :func:`consensus_segmentation` (and, through it, of :func:`segment_mesh`).
CONSENSUS_CONSTRAINTS = {
    **{k: c for k, c in SOLVER_CONSTRAINTS.items() if k != "n_clusters"},
    "n_segments": _POSITIVE_INT,
    "atom_weights": [Options(WEIGHTINGS)],
    "confidence": [Options(CONFIDENCES)],
    "connectivity": [Options(CONNECTIVITIES)],
    "max_atoms": _POSITIVE_INT,
    "keep_ensemble": [Boolean()],
}

#: Options of :func:`segment_mesh` beyond the features' and the consensus'.
SEGMENT_CONSTRAINTS = {
    **FEATURE_CONSTRAINTS, **CONSENSUS_CONSTRAINTS,
    "frames": [Options(("aligned", "reference"))],
    "jobs": _POSITIVE_INT,
}
