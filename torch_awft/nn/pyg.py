"""Adapter for PyTorch Geometric ``Data`` objects, without depending on PyG.

Duck-typed: anything with a ``pos`` of shape (N, 3) and a ``face`` of shape (3, F) (PyG's
convention, tensors or arrays) is turned into the numpy ``(vertices, faces)`` pair that the
geometry core takes (layer 2 inputs: float64 vertices, int64 0-based faces of shape (F, 3)).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.errors import MeshError

__all__ = ["from_pyg"]


def _to_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):  # torch.Tensor without importing torch
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def from_pyg(
    data: Any, source: str = "<pyg Data>"
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``(vertices (N, 3) float64, faces (F, 3) int64)`` of a PyG-style mesh object.

    Parameters
    ----------
    data : object
        Has ``.pos`` (N, 3) and ``.face`` (3, F) (torch tensors or array-likes), e.g.
        ``torch_geometric.data.Data`` from the FAUST dataset.
    source : str
        Name used in error messages.

    Raises
    ------
    MeshError
        Missing attributes, wrong shapes, non-integer or out-of-range face indices, or
        non-finite positions.
    """
    pos = getattr(data, "pos", None)
    face = getattr(data, "face", None)
    if pos is None or face is None:
        raise MeshError(
            f"{source}: needs .pos (N, 3) and .face (3, F); got pos={pos is not None}, "
            f"face={face is not None}"
        )
    v = _to_numpy(pos)
    f = _to_numpy(face)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{source}: pos must have shape (N, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[0] != 3:
        hint = (
            " (looks like (F, 3): PyG stores faces as (3, F))"
            if f.ndim == 2 and f.shape[1] == 3
            else ""
        )
        raise MeshError(f"{source}: face must have shape (3, F), got {f.shape}{hint}")
    if not np.issubdtype(f.dtype, np.integer):
        raise MeshError(f"{source}: face must hold integer indices, got dtype {f.dtype}")
    v = v.astype(np.float64)
    if not np.all(np.isfinite(v)):
        raise MeshError(
            f"{source}: pos has {int((~np.isfinite(v)).any(1).sum())} non-finite vertices"
        )
    faces = np.ascontiguousarray(f.T.astype(np.int64))
    if faces.size and (faces.min() < 0 or faces.max() >= v.shape[0]):
        raise MeshError(
            f"{source}: face indices must lie in [0, {v.shape[0] - 1}], got range "
            f"[{faces.min()}, {faces.max()}]"
        )
    return np.ascontiguousarray(v), faces
