"""The public loader :func:`load_mesh`: read (or take arrays), validate, orient, return a
:class:`~torch_awft.geometry.mesh.Mesh`.

Layer 2 (numpy / scipy / trimesh only).
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh.core import _ARRAY_SOURCE, ZERO_AREA_RTOL, Mesh
from torch_awft.geometry.mesh.readers import _read_mat, _read_trimesh_file
from torch_awft.geometry.mesh.validation import _analyse, _emit, _prepare

__all__ = ["load_mesh"]

logger = logging.getLogger("torch_awft.geometry.mesh")


def _is_trimesh(obj: Any) -> bool:
    if "trimesh" not in sys.modules:  # not imported: obj cannot be a Trimesh
        return False
    import trimesh

    return isinstance(obj, trimesh.Trimesh)


def _readonly(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def load_mesh(
    path_or_vertices: str | os.PathLike | NDArray | Any,
    faces: Any = None,
    *,
    repair: bool = False,
    source: str | None = None,
    area_rtol: float = ZERO_AREA_RTOL,
) -> Mesh:
    """Load, validate and orient a triangle mesh.

    Parameters
    ----------
    path_or_vertices : str, os.PathLike, trimesh.Trimesh or (N, 3) array_like of float
        * a path to a file trimesh reads (OFF, PLY incl. uint16 face indices, OBJ, STL, ...),
          loaded with ``process=False`` so the vertex and face order are those of the file
          (STL, which has no vertex ids, gets exactly coincident vertices merged in order of
          first appearance); or a MATLAB ``.mat`` file with fields ``X, Y, Z`` (N×1) and
          ``TRIV`` (F×3, 1-based), top-level or in a struct, v5/v7 via scipy, v7.3 via h5py;
        * a ``trimesh.Trimesh`` (its arrays are used as they are);
        * the vertex array, with ``faces`` given, or a ``(vertices, faces)`` pair;
        * a :class:`Mesh` (returned as it is: it was validated when it was made).
        These are what :func:`~torch_awft.precompute` and the apps accept as a mesh.
    faces : (F, 3) array_like of int, optional
        0-based vertex indices; only with a vertex array.
    repair : bool
        Remove degenerate and duplicate faces and unreferenced vertices instead of raising
        (see :mod:`torch_awft.geometry.mesh`); ``vertex_map``/``face_map`` keep the original ids.
    source : str, optional
        Name for messages; default the path as given, or ``"<array>"``.
    area_rtol : float
        Zero-area threshold, see :data:`ZERO_AREA_RTOL`.

    Returns
    -------
    Mesh

    Raises
    ------
    MeshError
        Unreadable file or broken mesh; the one-line message names the source and cause.

    Warns
    -----
    MeshWarning
        Several components, boundary edges, non-manifold vertices, repaired orientation.
    """
    if isinstance(path_or_vertices, Mesh) and faces is None:
        return path_or_vertices
    if faces is None and isinstance(path_or_vertices, (tuple, list)) and len(path_or_vertices) == 2:
        path_or_vertices, faces = path_or_vertices
    if isinstance(path_or_vertices, (str, os.PathLike)):
        if faces is not None:
            raise TypeError("load_mesh: faces must not be given together with a file path")
        path = Path(path_or_vertices)
        src = source if source is not None else str(path_or_vertices)
        if not path.is_file():
            what = "is a directory, not a mesh file" if path.is_dir() else "file not found"
            raise MeshError(f"{src}: {what}")
        if path.suffix.lower() == ".mat":
            vertices, faces = _read_mat(path, src)
        else:
            vertices, faces = _read_trimesh_file(path, src)
    elif _is_trimesh(path_or_vertices):
        if faces is not None:
            raise TypeError("load_mesh: faces must not be given together with a Trimesh")
        tm = path_or_vertices
        src = source if source is not None else str(tm.metadata.get("file_name", _ARRAY_SOURCE))
        vertices, faces = np.asarray(tm.vertices), np.asarray(tm.faces)
    else:
        if faces is None:
            raise TypeError("load_mesh: faces are required when vertices are given as an array")
        src = source if source is not None else _ARRAY_SOURCE
        vertices = path_or_vertices
    v, f, vertex_map, face_map, removed = _prepare(vertices, faces, src, repair, area_rtol)
    report, faces_oriented, reoriented = _analyse(v, f, src, removed)
    _emit(report)
    logger.debug("%s: loaded %d vertices, %d faces", src, v.shape[0], f.shape[0])
    return Mesh(
        vertices=_readonly(v),
        faces=_readonly(f),
        faces_oriented=_readonly(faces_oriented),
        reoriented=reoriented,
        source=src,
        vertex_map=_readonly(vertex_map),
        face_map=_readonly(face_map),
        report=report,
    )
