"""Input checks shared by the geodesic modules: mesh arrays and vertex-index arrays."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _mesh_arrays(vertices: ArrayLike, faces: ArrayLike) -> tuple[NDArray, NDArray]:
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an ndarray of shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must be an ndarray of shape (f, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        if not np.array_equal(f, np.round(f)):
            raise ValueError("faces must hold integer vertex indices")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(
            f"face indices must lie in [0, {len(v)}), got range [{f.min()}, {f.max()}]"
        )
    if not np.isfinite(v).all():
        raise ValueError("vertices contain non-finite coordinates")
    return v, f


def _indices(idx: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    a = np.asarray(idx)
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be integer vertex indices, got dtype {a.dtype}")
    a = a.astype(np.int64, copy=False)
    if a.size and (a.min() < 0 or a.max() >= n):
        raise ValueError(f"{name} must lie in [0, {n}), got range [{a.min()}, {a.max()}]")
    return a
