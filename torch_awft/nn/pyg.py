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

__all__ = ["from_pyg", "from_pyg_batch"]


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
        Missing attributes, wrong shapes, non-integer or out-of-range face indices,
        non-finite positions, or a PyG ``Batch`` of several graphs (one merged mesh would be
        wrong: use :func:`from_pyg_batch`, ``batch[i]`` or ``batch.to_data_list()``).
    """
    n_graphs = _n_graphs(data)
    if n_graphs > 1:
        raise MeshError(f"{source}: a batch of {n_graphs} graphs, not one mesh; use "
                        f"from_pyg_batch(batch) for a list of meshes, or batch[i]")
    return _mesh_arrays(data, source)


def _n_graphs(data: Any) -> int:
    """Graphs in a PyG ``Batch`` (``num_graphs`` or ``batch.max() + 1``); 1 for a ``Data``."""
    n = getattr(data, "num_graphs", None)
    if n is None:
        b = getattr(data, "batch", None)
        n = int(_to_numpy(b).max()) + 1 if b is not None and len(b) else 1
    return int(n)


def from_pyg_batch(
    batch: Any, source: str = "<pyg Batch>"
) -> list[tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """One ``(vertices (N_i, 3) float64, faces (F_i, 3) int64)`` pair per graph of a PyG
    ``Batch`` (``.batch`` (N,) graph ids, faces offset into the merged vertices, as PyG
    collates them); a plain ``Data`` gives a list of one.

    Raises
    ------
    MeshError
        As :func:`from_pyg`, or a face whose corners lie in different graphs.
    """
    v, f = _mesh_arrays(batch, source)
    b = getattr(batch, "batch", None)
    if b is None:
        return [(v, f)]
    graph = _to_numpy(b).astype(np.int64).reshape(-1)
    if graph.shape[0] != v.shape[0]:
        raise MeshError(f"{source}: batch has {graph.shape[0]} entries for {v.shape[0]} vertices")
    n = max(_n_graphs(batch), int(graph.max()) + 1 if graph.size else 1)
    face_graph = graph[f]  # (F, 3)
    if np.any(face_graph != face_graph[:, :1]):
        raise MeshError(f"{source}: some faces join vertices of different graphs")
    # vertices grouped by graph (stable: each graph keeps its vertex order), renumbered from 0
    order = np.argsort(graph, kind="stable")
    v_counts = np.bincount(graph, minlength=n)
    local = np.empty_like(order)
    local[order] = np.arange(order.size) - np.repeat(np.cumsum(v_counts) - v_counts, v_counts)
    f_order = np.argsort(face_graph[:, 0], kind="stable")
    v_parts = np.split(v[order], np.cumsum(v_counts)[:-1])
    f_parts = np.split(local[f[f_order]], np.cumsum(np.bincount(face_graph[:, 0],
                                                                minlength=n))[:-1])
    return [(np.ascontiguousarray(a), np.ascontiguousarray(c))
            for a, c in zip(v_parts, f_parts, strict=True)]


def _mesh_arrays(
    data: Any, source: str
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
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
