"""The Princeton Segmentation Benchmark's files and rules: ``.seg`` label files and the number
of segments an algorithm is given (protocols §1.2 step 7).

Layer eval (numpy).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PSB_BY_CATEGORY", "PSB_BY_DATASET", "read_seg", "target_n_segments"]

#: PSB "ByCategory" segment counts of the eight AWFT categories (protocols §1.2 step 7).
PSB_BY_CATEGORY: dict[str, int] = {
    "airplane": 6, "ant": 11, "octopus": 9, "teddy": 8,
    "hand": 6, "plier": 5, "fish": 8, "bird": 5,
}
#: PSB "ByDataset" segment count.
PSB_BY_DATASET = 7


def read_seg(path: str | os.PathLike, n_faces: int | None = None) -> NDArray[np.int64]:
    """Read a PSB ``.seg`` file: one integer label per line, in face order; ``(F,) int64``.

    Raises ``ValueError`` naming the file when it is unreadable or (with ``n_faces``) has the
    wrong number of lines.
    """
    p = Path(path)
    try:
        lab = np.loadtxt(p, dtype=np.int64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p}: cannot read segmentation ({exc})") from None
    if n_faces is not None and lab.size != n_faces:
        raise ValueError(f"{p}: {lab.size} labels for a mesh with {n_faces} faces")
    return lab


def target_n_segments(
    humans: Sequence[ArrayLike], rule: str = "by_model", category: str | None = None
) -> int:
    """The number of segments the PSB gives an algorithm (protocols §1.2 step 7).

    * ``"by_model"`` (default): the most common segment count among the model's human
      segmentations; ties go to the count closest to their median (then to the smaller);
    * ``"by_category"``: :data:`PSB_BY_CATEGORY` of ``category``;
    * ``"by_dataset"``: 7.

    (The benchmark's "BySegmentation" rule — one run per human count — is handled by the
    caller, e.g. ``benchmarks/segmentation_psb.py``.)
    """
    if rule == "by_dataset":
        return PSB_BY_DATASET
    if rule == "by_category":
        if category not in PSB_BY_CATEGORY:
            raise ValueError(f"no ByCategory count for category {category!r}")
        return PSB_BY_CATEGORY[category]
    if rule != "by_model":
        raise ValueError(f"rule must be 'by_model', 'by_category' or 'by_dataset', got {rule!r}")
    counts = [int(np.unique(np.asarray(h)).size) for h in humans]
    if not counts:
        raise ValueError("no human segmentations given")
    freq = Counter(counts)
    top = max(freq.values())
    modes = sorted(c for c, k in freq.items() if k == top)
    med = float(np.median(counts))
    return min(modes, key=lambda c: (abs(c - med), c))
