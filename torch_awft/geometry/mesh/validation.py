"""Mesh validation and repair: the checks of spec §2 and what :func:`validate_mesh` reports.

Layer 2 (numpy / scipy only). Every problem is one line naming the source and the cause (see
the package docstring of :mod:`torch_awft.geometry.mesh`).
"""

from __future__ import annotations

import logging
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh.core import (
    _ARRAY_SOURCE,
    MIN_VERTICES,
    ZERO_AREA_RTOL,
    MeshReport,
    MeshWarning,
    _plural,
)
from torch_awft.geometry.mesh.manifold import _nonmanifold_vertices
from torch_awft.geometry.mesh.orientation import _flip, _orientation_flips
from torch_awft.geometry.mesh.topology import half_edges, n_components

__all__ = ["validate_mesh"]

logger = logging.getLogger("torch_awft.geometry.mesh")


def _zero_area_mask(vertices: NDArray, faces: NDArray, rtol: float) -> NDArray[np.bool_]:
    """``(F,) bool``: ``2 * area <= rtol * longest_edge**2`` (see :data:`ZERO_AREA_RTOL`)."""
    v = vertices[faces]
    e = v[:, [1, 2, 0]] - v  # (F, 3, 3): the three edge vectors
    l2max = np.einsum("fki,fki->fk", e, e).max(axis=1)
    a2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
    return a2 <= rtol * l2max


def _duplicate_faces(faces: NDArray) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Faces with the same vertex set as an earlier face.

    Returns
    -------
    dup : (F,) bool
        True for every face but the first of each set of duplicates.
    first : (F,) int64
        For each face, the lowest index of a face with the same vertex set.
    """
    nf = faces.shape[0]
    s = np.sort(faces, axis=1)
    order = np.lexsort((s[:, 2], s[:, 1], s[:, 0]))  # stable: equal rows in input order
    ss = s[order]
    new_group = np.ones(nf, dtype=bool)
    new_group[1:] = np.any(ss[1:] != ss[:-1], axis=1)
    group_start = np.maximum.accumulate(np.where(new_group, np.arange(nf), 0))
    first = np.empty(nf, dtype=np.int64)
    first[order] = order[group_start]
    dup = np.empty(nf, dtype=bool)
    dup[order] = ~new_group
    return dup, first



def _coerce_arrays(
    vertices: Any, faces: Any, source: str
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Shapes and dtypes: ``(N, 3) float64`` and ``(F, 3) int64`` (raises :class:`MeshError`)."""
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{source}: vertices are not numeric ({exc})") from None
    try:
        f = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{source}: faces are not a regular array ({exc})") from None
    if v.size == 0 or f.size == 0:
        raise MeshError(
            f"{source}: empty mesh ({v.shape[0] if v.ndim else 0} vertices, "
            f"{f.shape[0] if f.ndim else 0} faces)"
        )
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{source}: vertices must have shape (N, 3), got {v.shape}")
    if f.dtype == object or f.ndim != 2:
        raise MeshError(
            f"{source}: faces must be a (F, 3) array of triangles, got shape {f.shape} "
            f"(polygons of mixed size?)"
        )
    if f.shape[1] != 3:
        raise MeshError(
            f"{source}: non-triangle faces: faces have {f.shape[1]} vertices each, "
            f"only triangles are supported"
        )
    if f.dtype == bool or not (
        np.issubdtype(f.dtype, np.integer) or np.issubdtype(f.dtype, np.floating)
    ):
        raise MeshError(f"{source}: face indices must be integers, got dtype {f.dtype}")
    if np.issubdtype(f.dtype, np.floating):
        bad = ~np.isfinite(f) | (f != np.round(f))
        if bad.any():
            i = int(np.flatnonzero(bad.any(axis=1))[0])
            raise MeshError(
                f"{source}: face indices must be integers (first: face {i} = {f[i].tolist()})"
            )
    return v, f.astype(np.int64)


def _check_basic(v: NDArray[np.float64], f: NDArray[np.int64], source: str) -> None:
    """Finite coordinates and face indices in range."""
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        idx = np.flatnonzero(bad)
        raise MeshError(
            f"{source}: {_plural(idx.size, 'vertex has', 'vertices have')} non-finite "
            f"coordinates (NaN or inf) (first: vertex {int(idx[0])})"
        )
    n = v.shape[0]
    neg = (f < 0).any(axis=1)
    if neg.any():
        idx = np.flatnonzero(neg)
        raise MeshError(
            f"{source}: {_plural(idx.size, 'face has', 'faces have')} a negative vertex "
            f"index (first: face {int(idx[0])} = {f[idx[0]].tolist()})"
        )
    big = (f >= n).any(axis=1)
    if big.any():
        idx = np.flatnonzero(big)
        raise MeshError(
            f"{source}: {_plural(idx.size, 'face has', 'faces have')} a vertex index out of "
            f"range (>= {n} vertices) (first: face {int(idx[0])} = {f[idx[0]].tolist()})"
        )


def _degenerate(
    v: NDArray[np.float64], f: NDArray[np.int64], rtol: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(F,) bool`` masks: faces repeating a vertex, and other faces with zero area."""
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    zero = _zero_area_mask(v, f, rtol) & ~repeated
    return repeated, zero


_REPAIR_HINT = "; pass repair=True (--repair) to remove them"


def _prepare(
    vertices: Any, faces: Any, source: str, repair: bool, area_rtol: float
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], dict]:
    """Coerce, check and (optionally) repair. Returns v, f, vertex_map, face_map, removed."""
    v, f = _coerce_arrays(vertices, faces, source)
    _check_basic(v, f, source)
    repeated, zero = _degenerate(v, f, area_rtol)
    degenerate = repeated | zero
    dup, first = _duplicate_faces(f)
    dup &= ~degenerate  # a degenerate face is reported (and removed) as degenerate
    face_map = np.arange(f.shape[0], dtype=np.int64)
    vertex_map = np.arange(v.shape[0], dtype=np.int64)
    removed = {"degenerate": 0, "duplicate": 0, "unreferenced": 0}
    if not repair:
        if repeated.any():
            idx = np.flatnonzero(repeated)
            raise MeshError(
                f"{source}: {_plural(idx.size, 'face repeats', 'faces repeat')} a vertex "
                f"(first: face {int(idx[0])} = {f[idx[0]].tolist()}){_REPAIR_HINT}"
            )
        if zero.any():
            idx = np.flatnonzero(zero)
            raise MeshError(
                f"{source}: {_plural(idx.size, 'face has', 'faces have')} zero area "
                f"(first: face {int(idx[0])}){_REPAIR_HINT}"
            )
        if dup.any():
            idx = np.flatnonzero(dup)
            raise MeshError(
                f"{source}: {_plural(idx.size, 'duplicate face', 'duplicate faces')} (same "
                f"vertices as an earlier face; first: face {int(idx[0])} duplicates face "
                f"{int(first[idx[0]])}){_REPAIR_HINT}"
            )
        used = np.bincount(f.reshape(-1), minlength=v.shape[0]) > 0
        if not used.all():
            idx = np.flatnonzero(~used)
            raise MeshError(
                f"{source}: {_plural(idx.size, 'vertex is', 'vertices are')} not used by any "
                f"face (first: vertex {int(idx[0])}){_REPAIR_HINT}"
            )
    else:
        keep = ~(degenerate | dup)
        removed["degenerate"] = int(np.count_nonzero(degenerate))
        removed["duplicate"] = int(np.count_nonzero(dup))
        f = f[keep]
        face_map = face_map[keep]
        if f.shape[0] == 0:
            raise MeshError(f"{source}: empty mesh after repair (every face was degenerate)")
        used = np.bincount(f.reshape(-1), minlength=v.shape[0]) > 0
        removed["unreferenced"] = int(np.count_nonzero(~used))
        if removed["unreferenced"]:
            new_id = np.cumsum(used) - 1
            f = new_id[f]
            v = v[used]
            vertex_map = vertex_map[used]
        if any(removed.values()):
            logger.info(
                "%s: repair removed %d degenerate faces, %d duplicate faces, "
                "%d unreferenced vertices",
                source,
                removed["degenerate"],
                removed["duplicate"],
                removed["unreferenced"],
            )
    if v.shape[0] < MIN_VERTICES:
        raise MeshError(
            f"{source}: too few vertices ({v.shape[0]}); a surface needs at least {MIN_VERTICES}"
        )
    return v, f, vertex_map, face_map, removed


def _analyse(
    v: NDArray[np.float64], f: NDArray[np.int64], source: str, removed: dict
) -> tuple[MeshReport, NDArray[np.int64], bool]:
    """Topological checks on prepared arrays: report, oriented faces, reoriented flag."""
    nf = f.shape[0]
    topo = half_edges(f, v.shape[0])
    bad_edges = np.flatnonzero(topo.edge_count > 2)
    if topo.n_duplicated_half_edges:
        flips = _orientation_flips(v, f, topo, source)
        faces_oriented, reoriented = _flip(f, flips), True
    else:
        # consistent already (hence orientable): used as given, even if it faces inwards
        flips = np.zeros(nf, dtype=bool)
        faces_oriented, reoriented = f.copy(), False
    n_boundary = int(np.count_nonzero(topo.edge_count == 1))
    n_comp = n_components(f, v.shape[0])
    nonmanifold = _nonmanifold_vertices(topo, v.shape[0], nf)
    msgs = []
    if n_comp > 1:
        msgs.append(f"{source}: mesh has {n_comp} connected components")
    if n_boundary:
        edges = _plural(n_boundary, "boundary edge", "boundary edges")
        msgs.append(
            f"{source}: mesh is not closed: {edges} (the authors' curvature code mispairs "
            f"edges at a boundary, spec §3)"
        )
    if bad_edges.size:
        e = int(bad_edges[0])
        msgs.append(
            f"{source}: {_plural(bad_edges.size, 'non-manifold edge', 'non-manifold edges')} "
            f"(shared by more than 2 faces; first: edge ({int(topo.edge_lo[e])}, "
            f"{int(topo.edge_hi[e])}) in {int(topo.edge_count[e])} faces): curvature is "
            f"computed on each manifold sheet separately (see manifold_cut)"
        )
    if nonmanifold.size:
        verts = _plural(nonmanifold.size, "non-manifold vertex", "non-manifold vertices")
        msgs.append(
            f"{source}: {verts} where separate face fans meet (first: vertex {int(nonmanifold[0])})"
        )
    if reoriented:
        msgs.append(
            f"{source}: inconsistent face orientation "
            f"({topo.n_duplicated_half_edges} duplicated half-edges): repaired as the authors' "
            f"calc_ALB does, {_plural(int(flips.sum()), 'face', 'faces')} flipped "
            f"(Mesh.faces keeps the raw faces, Mesh.faces_oriented has the repaired ones)"
        )
    report = MeshReport(
        source=source,
        n_vertices=int(v.shape[0]),
        n_faces=int(nf),
        n_edges=int(topo.edge_count.size),
        n_boundary_edges=n_boundary,
        n_components=n_comp,
        n_nonmanifold_vertices=int(nonmanifold.size),
        n_nonmanifold_edges=int(bad_edges.size),
        n_duplicated_half_edges=topo.n_duplicated_half_edges,
        n_flipped_faces=int(flips.sum()),
        removed_degenerate_faces=removed["degenerate"],
        removed_duplicate_faces=removed["duplicate"],
        removed_unreferenced_vertices=removed["unreferenced"],
        warnings=tuple(msgs),
    )
    return report, faces_oriented, reoriented


def _emit(report: MeshReport) -> None:
    for msg in report.warnings:
        warnings.warn(msg, MeshWarning, stacklevel=3)


def validate_mesh(
    vertices: Any,
    faces: Any,
    source: str = _ARRAY_SOURCE,
    *,
    repair: bool = False,
    area_rtol: float = ZERO_AREA_RTOL,
    warn: bool = True,
) -> MeshReport:
    """Check a mesh and report what was found; raise :class:`MeshError` on an error.

    Parameters
    ----------
    vertices : (N, 3) array_like of float
    faces : (F, 3) array_like of int (or integral floats), 0-based
    source : str
        Name used in messages (a file name, or ``"<array>"``).
    repair : bool
        Count the degenerate/duplicate faces and unreferenced vertices that
        :func:`load_mesh` would remove instead of raising (the report then describes the
        repaired mesh).
    area_rtol : float
        Zero-area threshold, see :data:`ZERO_AREA_RTOL`.
    warn : bool
        Issue the report's warnings as :class:`MeshWarning`.

    Returns
    -------
    MeshReport
    """
    v, f, _, _, removed = _prepare(vertices, faces, source, repair, area_rtol)
    report, _, _ = _analyse(v, f, source, removed)
    if warn:
        _emit(report)
    return report
