"""Triangle meshes: loading, validation and the authors' orientation repair (spec §2, §3).

Layer 2 (numpy / scipy / trimesh only, no torch). Everything downstream takes a :class:`Mesh`.

Entry points
------------
:func:`load_mesh`
    Read a file (OFF, PLY incl. uint16 face indices, OBJ, STL, ... through trimesh with
    ``process=False``; MATLAB ``.mat`` shapes with fields ``X, Y, Z, TRIV``), a
    ``trimesh.Trimesh`` or ``(vertices, faces)`` arrays, validate it and return a
    :class:`Mesh`.
:func:`validate_mesh`
    The validation alone, returning a :class:`MeshReport` (raises :class:`MeshError`).
:func:`orient_faces`
    The re-orientation of Peyré's ``perform_faces_reorientation`` as the authors' ``calc_ALB``
    uses it (spec §3), vectorised.

Errors and warnings
-------------------
Every problem is reported in one line that names the source (file name or ``"<array>"``) and
the cause, e.g. ``"horse.off: 3 faces have zero area (first: face 1021); pass repair=True to
remove them"``.

Errors (:class:`MeshError`): unreadable or missing file; non-triangle faces; wrong array
shapes; an empty mesh or fewer than :data:`MIN_VERTICES` vertices; non-finite coordinates;
non-integer, negative or too large face indices; faces that repeat a vertex; zero-area faces
(see :data:`ZERO_AREA_RTOL`); duplicate faces (the same vertex set in any order); vertices used
by no face; a non-orientable surface.
With ``repair=True`` the degenerate (repeated-vertex or zero-area) and duplicate faces are
removed (the first of a set of duplicates is kept), then every vertex that no face uses, and
the mesh is re-indexed; :attr:`Mesh.vertex_map` and :attr:`Mesh.face_map` give the original
ids.

Warnings (:class:`MeshWarning`, also listed in :attr:`MeshReport.warnings`): several connected
components, boundary edges, non-manifold edges (shared by more than two faces), non-manifold
vertices (several fans meeting at one vertex), inconsistent orientation (repaired).

Non-manifold meshes (as SCAPE_a and SHREC'19 ship them) are accepted: per-face operators
(Laplacians, mass, gradients) are defined on them as they are; the stages that need a manifold
neighbourhood (the curvature tensor) run on :func:`manifold_cut` and give one value per
**original** vertex, so vertex ids (ground truth) stay valid.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from torch_awft.errors import MeshError
from torch_awft.geometry.normals import peyre_normals

__all__ = [
    "MIN_VERTICES",
    "ZERO_AREA_RTOL",
    "ManifoldCut",
    "Mesh",
    "MeshReport",
    "MeshWarning",
    "load_mesh",
    "manifold_cut",
    "orient_faces",
    "validate_mesh",
]

logger = logging.getLogger(__name__)

#: A face counts as zero-area when ``2 * area <= ZERO_AREA_RTOL * longest_edge**2``, i.e. when
#: its height over its longest edge is at most this fraction of that edge (angles below about
#: 1e-10 rad). The test is per face and scale-free: a small but well-shaped face passes, a
#: collinear (or coincident) triple fails however it was rounded in float64. Real meshes are far
#: from it: the worst face of all PSB, MPI-FAUST and FAUST_r meshes has a ratio of 1.5e-3.
ZERO_AREA_RTOL = 1e-10

#: The smallest number of vertices accepted (two triangles sharing an edge).
MIN_VERTICES = 4

_ARRAY_SOURCE = "<array>"

#: Help text of the ``--repair`` option of every command that reads meshes.
REPAIR_HELP = ("remove degenerate and duplicate faces (and vertices no face uses) before "
               "anything else; non-manifold edges are accepted either way")


class MeshWarning(UserWarning):
    """A recoverable mesh issue: components, boundary, non-manifold edges or vertices,
    orientation."""


# --------------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshReport:
    """What validation found and what ``repair=True`` removed.

    All counts refer to the mesh after repair, except the ``removed_*`` fields, which count
    what was removed from the input.
    """

    source: str
    n_vertices: int
    n_faces: int
    n_edges: int
    n_boundary_edges: int
    n_components: int
    n_nonmanifold_vertices: int
    #: distinct directed half-edges that occur in two faces (spec §3 detection)
    n_duplicated_half_edges: int
    #: faces whose orientation the repair of spec §3 reverses (0 when consistent)
    n_flipped_faces: int
    removed_degenerate_faces: int = 0
    removed_duplicate_faces: int = 0
    removed_unreferenced_vertices: int = 0
    warnings: tuple[str, ...] = ()
    #: edges shared by more than two faces (accepted with a warning; see :func:`manifold_cut`)
    n_nonmanifold_edges: int = 0

    @property
    def orientation_consistent(self) -> bool:
        """True when no directed half-edge occurs twice (the faces are used as given)."""
        return self.n_duplicated_half_edges == 0

    @property
    def closed(self) -> bool:
        """True when the surface has no boundary edges."""
        return self.n_boundary_edges == 0

    @property
    def euler_characteristic(self) -> int:
        """V − E + F (2 for a closed genus-0 surface, per component)."""
        return self.n_vertices - self.n_edges + self.n_faces

    def __str__(self) -> str:
        orient = (
            "consistent"
            if self.orientation_consistent
            else f"inconsistent ({self.n_duplicated_half_edges} duplicated half-edges), "
            f"repaired by flipping {self.n_flipped_faces} faces"
        )
        lines = [
            f"MeshReport for {self.source}",
            f"  vertices: {self.n_vertices}, faces: {self.n_faces}, edges: {self.n_edges}, "
            f"Euler characteristic: {self.euler_characteristic}",
            f"  connected components: {self.n_components}",
            f"  boundary edges: {self.n_boundary_edges}",
            f"  non-manifold vertices: {self.n_nonmanifold_vertices}, "
            f"non-manifold edges: {self.n_nonmanifold_edges}",
            f"  orientation: {orient}",
            f"  removed: {self.removed_degenerate_faces} degenerate faces, "
            f"{self.removed_duplicate_faces} duplicate faces, "
            f"{self.removed_unreferenced_vertices} unreferenced vertices",
        ]
        if self.warnings:
            lines.append("  warnings:")
            lines.extend(f"    - {w}" for w in self.warnings)
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A validated triangle mesh. Build it with :func:`load_mesh`.

    The arrays are read-only (``writeable=False``); copy them to modify.

    Attributes
    ----------
    vertices : (N, 3) float64
        Vertex positions in the order of the input.
    faces : (F, 3) int64
        0-based vertex indices, the **raw** stored faces (after ``repair`` removals and
        re-indexing, if any). The authors compute the input-function curvature on these
        (spec §3).
    faces_oriented : (F, 3) int64
        The consistently oriented faces the operators use (spec §3): equal to ``faces`` when
        the orientation is consistent; otherwise ``faces`` with the flipped faces stored as
        ``(b, a, c)``. Peyré's code also cyclically rotates many unflipped faces; that rotation
        is not reproduced (it changes nothing downstream beyond rounding).
    reoriented : bool
        Whether the orientation was inconsistent and repaired.
    source : str
        The file name as given, or ``"<array>"``; used in messages.
    vertex_map : (N,) int64
        Original (input) index of each kept vertex; ``arange(N)`` when nothing was removed.
    face_map : (F,) int64
        Original (input) index of each kept face.
    report : MeshReport
        What validation found and removed.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    faces_oriented: NDArray[np.int64]
    reoriented: bool
    source: str
    vertex_map: NDArray[np.int64]
    face_map: NDArray[np.int64]
    report: MeshReport = field(repr=False)

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of faces F."""
        return int(self.faces.shape[0])

    @property
    def face_areas(self) -> NDArray[np.float64]:
        """Triangle areas ``(F,) float64``."""
        return 0.5 * _double_areas(self.vertices, self.faces)

    @property
    def area(self) -> float:
        """Total surface area S (float)."""
        return float(self.face_areas.sum())

    def __repr__(self) -> str:
        return (
            f"Mesh(source={self.source!r}, n_vertices={self.n_vertices}, "
            f"n_faces={self.n_faces}, reoriented={self.reoriented})"
        )


# --------------------------------------------------------------------------------------------
# Geometry / topology helpers (vectorised)
# --------------------------------------------------------------------------------------------


def _double_areas(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Twice the triangle areas, ``(F,) float64``."""
    v = vertices[faces]
    return np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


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


@dataclass(frozen=True)
class _Topology:
    """Half-edge / edge structure of a face list (internal).

    Half-edge h = k·F + f is the edge leaving corner k of face f: ``tail[h] = faces[f, k]``,
    ``head[h] = faces[f, (k+1) % 3]``; its tail corner is h itself and its head corner is
    ``((k+1) % 3)·F + f`` (corner c = k·F + f is vertex ``faces[f, k]``).
    """

    tail: NDArray[np.int64]  # (3F,)
    head: NDArray[np.int64]  # (3F,)
    face_of: NDArray[np.int64]  # (3F,)
    edge_of: NDArray[np.int64]  # (3F,) undirected edge id of each half-edge
    edge_count: NDArray[np.int64]  # (E,) half-edges per undirected edge
    edge_lo: NDArray[np.int64]  # (E,)
    edge_hi: NDArray[np.int64]  # (E,)
    pair_h1: NDArray[np.int64]  # (P,) the two half-edges of each interior (2-face) edge
    pair_h2: NDArray[np.int64]  # (P,)
    n_duplicated_half_edges: int


def _topology(faces: NDArray[np.int64], n_vertices: int) -> _Topology:
    nf = faces.shape[0]
    tail = faces.T.reshape(-1)
    head = faces[:, [1, 2, 0]].T.reshape(-1)
    face_of = np.tile(np.arange(nf, dtype=np.int64), 3)
    lo = np.minimum(tail, head)
    hi = np.maximum(tail, head)
    n = np.int64(n_vertices)
    ukey, edge_of, edge_count = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    edge_of = edge_of.reshape(-1)
    # directed half-edges occurring twice or more (spec §3 detection); a non-manifold edge
    # carries no orientation constraint (its faces are not paired), so it is left out
    on_manifold_edge = edge_count[edge_of] <= 2
    _, dcount = np.unique((tail * n + head)[on_manifold_edge], return_counts=True)
    n_dup = int(np.count_nonzero(dcount > 1))
    # the two half-edges of every edge shared by exactly two faces
    order = np.argsort(edge_of, kind="stable")
    starts = np.concatenate(([0], np.cumsum(edge_count)[:-1]))
    interior = np.flatnonzero(edge_count == 2)
    h1 = order[starts[interior]]
    h2 = order[starts[interior] + 1]
    return _Topology(
        tail=tail,
        head=head,
        face_of=face_of,
        edge_of=edge_of,
        edge_count=edge_count,
        edge_lo=ukey // n,
        edge_hi=ukey % n,
        pair_h1=h1,
        pair_h2=h2,
        n_duplicated_half_edges=n_dup,
    )


def _n_vertex_components(faces: NDArray[np.int64], n_vertices: int) -> int:
    """Connected components of the vertex graph of the faces."""
    i = faces.reshape(-1)
    j = faces[:, [1, 2, 0]].reshape(-1)
    adj = sp.coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n_vertices,) * 2)
    n_comp, _ = connected_components(adj.tocsr(), directed=False)
    return int(n_comp)


def _corner_fans(topo: _Topology, nf: int) -> NDArray[np.int64]:
    """``(3F,) int64``: a fan label per corner (corner c = k·F + f is vertex ``faces[f, k]``).

    Corners of one vertex are joined across every interior edge (shared by exactly two faces)
    containing it, so each label is one manifold fan: a manifold vertex has all its corners in
    one group, a bow-tie vertex or the endpoint of a non-manifold edge (more than two faces)
    has several.
    """
    h1, h2 = topo.pair_h1, topo.pair_h2
    head_corner1 = (h1 + nf) % (3 * nf)
    head_corner2 = (h2 + nf) % (3 * nf)
    same_dir = topo.tail[h1] == topo.tail[h2]
    # corner of the tail vertex of h1 in face 2, and of the head vertex of h1 in face 2
    a2 = np.where(same_dir, h2, head_corner2)
    b2 = np.where(same_dir, head_corner2, h2)
    rows = np.concatenate((h1, head_corner1))
    cols = np.concatenate((a2, b2))
    nc = 3 * nf
    g = sp.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(nc, nc))
    _, label = connected_components(g.tocsr(), directed=False)
    return label.astype(np.int64)


def _nonmanifold_vertices(topo: _Topology, n_vertices: int, nf: int) -> NDArray[np.int64]:
    """Vertices where two or more face fans meet (bow-ties, touching cones, the ends of a
    non-manifold edge), sorted."""
    label = _corner_fans(topo, nf)
    nc = np.int64(3 * nf)
    pairs = np.unique(topo.tail * nc + label)  # corner c is the tail of half-edge c
    fans = np.bincount(pairs // nc, minlength=n_vertices)
    return np.flatnonzero(fans > 1)


@dataclass(frozen=True)
class ManifoldCut:
    """A mesh cut along its non-manifold edges and vertices (:func:`manifold_cut`).

    Every vertex is split into one copy per manifold fan, so each non-manifold edge becomes
    separate sheets and each bow-tie vertex separate cones; faces keep their ids and order.
    Stages that need a manifold neighbourhood (the curvature tensor's dihedral angles, its
    1-ring smoothing) run on the cut and read their results back per **original** vertex
    through :attr:`representative`; per-face operators (Laplacians, mass) need no cut.

    Attributes
    ----------
    faces : (F, 3) int64
        The faces on the cut vertices (``faces`` itself when nothing is cut).
    parent : (N_cut,) int64
        Original vertex of each cut vertex (``arange(N)`` when nothing is cut).
    representative : (N,) int64
        For each original vertex the copy on its largest-area fan (lowest fan on ties): the
        copy whose values stand for the vertex.
    n_nonmanifold_edges, n_nonmanifold_vertices : int
        What was cut.
    """

    faces: NDArray[np.int64]
    parent: NDArray[np.int64]
    representative: NDArray[np.int64]
    n_nonmanifold_edges: int
    n_nonmanifold_vertices: int

    @property
    def identity(self) -> bool:
        """True when the mesh is manifold and nothing was cut."""
        return self.parent.size == self.representative.size


def manifold_cut(vertices: NDArray, faces: NDArray) -> ManifoldCut:
    """Split the vertices of a mesh by manifold fans (see :class:`ManifoldCut`), vectorised.

    Parameters
    ----------
    vertices : (N, 3) float64 (only the count and the fan areas are used)
    faces : (F, 3) int64, 0-based

    Returns
    -------
    ManifoldCut
        Identity (``faces`` unchanged, ``parent = representative = arange(N)``) for an edge-
        and vertex-manifold mesh, so clean meshes go through the stages bit for bit as before.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n, nf = vertices.shape[0], faces.shape[0]
    topo = _topology(faces, n)
    label = _corner_fans(topo, nf)
    nc = np.int64(3 * nf)
    key = topo.tail * nc + label  # (vertex, fan) of every corner
    ukey, corner_new = np.unique(key, return_inverse=True)
    parent = ukey // nc
    n_bad_edges = int(np.count_nonzero(topo.edge_count > 2))
    n_fans = np.bincount(parent, minlength=n)
    if parent.size == n:
        ident = np.arange(n, dtype=np.int64)
        return ManifoldCut(faces, ident, ident, n_bad_edges, 0)
    cut_faces = corner_new.reshape(-1).reshape(3, nf).T.astype(np.int64)
    area = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1)
    fan_area = np.bincount(cut_faces.reshape(-1), weights=np.repeat(area, 3),
                           minlength=parent.size)
    order = np.lexsort((np.arange(parent.size), -fan_area, parent))
    first = np.flatnonzero(np.r_[True, parent[order][1:] != parent[order][:-1]])
    representative = order[first].astype(np.int64)
    return ManifoldCut(cut_faces, parent.astype(np.int64), representative, n_bad_edges,
                       int(np.count_nonzero(n_fans > 1)))


# --------------------------------------------------------------------------------------------
# Orientation (spec §3)
# --------------------------------------------------------------------------------------------


def _flip(faces: NDArray[np.int64], mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Reverse the faces in ``mask`` by swapping their first two vertices (as Peyré does)."""
    out = faces.copy()
    out[mask, 0] = faces[mask, 1]
    out[mask, 1] = faces[mask, 0]
    return out


def _orientation_flips(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], topo: _Topology, source: str
) -> NDArray[np.bool_]:
    """``(F,) bool``: which faces the repair of spec §3 reverses relative to ``faces``.

    Reproduces the *result* of Peyré's ``perform_faces_reorientation`` (``method='slow'``):

    * Propagation (steps 2–3) runs over the graph of faces sharing an edge; within one
      edge-connected component every face ends up consistent with the component's root,
      the lowest-numbered face of the component (Peyré starts with face 1 and, whenever the
      stack runs empty, takes the lowest-numbered unvisited face). The root keeps the
      orientation of the coarse pass (step 1): reversed iff ``m_t · c_t > 0``. So with several
      components their relative orientation follows step 1, as in Peyré's code.
    * The parity of each face relative to its root is the 2-colouring of the "doubled" face
      graph (node f⁺ = face f as stored, f⁻ = face f reversed; a consistently oriented
      neighbour pair joins f⁺–g⁺ and f⁻–g⁻, an inconsistent pair joins f⁺–g⁻ and f⁻–g⁺),
      read off :func:`scipy.sparse.csgraph.connected_components`. The surface is
      non-orientable exactly when f⁺ and f⁻ fall into the same component for some f.
    * Step 4 (global sign) exactly: vertex normals from :func:`peyre_normals` on the
      re-oriented faces, ``x̄`` = vertex centroid; if more vertices have ``ν_v · x̄ < 0`` than
      ``> 0``, every face is reversed. Note that ``peyre_normals`` contains its own
      heuristic global flip, which makes ``ν_v`` (almost always) independent of the global
      orientation, so step 4 does **not** pick the outward orientation by itself: the
      result depends on steps 1 and 3, which is why the root rule above is reproduced
      literally.

    Only which faces are reversed is reproduced; Peyré's code also stores many faces in a
    cyclically rotated vertex order, which does not change any normal, frame or operator
    beyond rounding.
    """
    nf = faces.shape[0]
    h1, h2 = topo.pair_h1, topo.pair_h2
    f1, f2 = topo.face_of[h1], topo.face_of[h2]
    inconsistent = topo.tail[h1] == topo.tail[h2]  # shared edge traversed the same way
    # face graph and its doubled version
    ones = np.ones(f1.size, dtype=np.int8)
    g = sp.coo_matrix((ones, (f1, f2)), shape=(nf, nf)).tocsr()
    n_comp, comp = connected_components(g, directed=False)
    off = np.where(inconsistent, nf, 0)
    rows = np.concatenate((f1, f1 + nf))
    cols = np.concatenate((f2 + off, (f2 + nf - off)))
    g2 = sp.coo_matrix((np.concatenate((ones, ones)), (rows, cols)), shape=(2 * nf,) * 2)
    _, label = connected_components(g2.tocsr(), directed=False)
    conflict = np.flatnonzero(label[:nf] == label[nf:])
    if conflict.size:
        raise MeshError(
            f"{source}: surface is not orientable (e.g. a Möbius strip): no consistent face "
            f"orientation exists (conflict at face {int(conflict[0])})"
        )
    root = np.full(n_comp, nf, dtype=np.int64)
    np.minimum.at(root, comp, np.arange(nf, dtype=np.int64))
    relative = label[:nf] != label[root[comp]]  # parity relative to the component root
    # step 1 (coarse pass) decides the root's orientation
    v = vertices[faces[root]]
    m = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    c = v.mean(axis=1) - vertices.mean(axis=0)
    root_flip = np.einsum("ci,ci->c", m, c) > 0
    flips = relative ^ root_flip[comp]
    # step 4: global sign
    vn, _ = peyre_normals(vertices, _flip(faces, flips))
    d = vn @ vertices.mean(axis=0)
    if np.count_nonzero(d < 0) > np.count_nonzero(d > 0):
        flips = ~flips
    return flips


def orient_faces(
    vertices: NDArray, faces: NDArray, *, source: str = _ARRAY_SOURCE
) -> tuple[NDArray[np.int64], bool]:
    """Consistently orient the faces as the authors' ``calc_ALB`` does (spec §3).

    Detection: the orientation is inconsistent when a directed half-edge occurs twice or
    more; only then are faces changed (a consistent mesh is returned as given, even if it
    faces inwards). See :func:`_orientation_flips` for the repair.

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, 0-based; faces on a non-manifold edge (more than two faces) are not
        paired across it
    source : str
        Name used in error messages.

    Returns
    -------
    faces_oriented : (F, 3) int64
        ``faces`` with every reversed face stored as ``(b, a, c)``.
    reoriented : bool
        Whether the orientation was inconsistent (and repaired).

    Raises
    ------
    MeshError
        A non-orientable surface.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    topo = _topology(faces, vertices.shape[0])
    if topo.n_duplicated_half_edges == 0:
        return faces.copy(), False
    return _flip(faces, _orientation_flips(vertices, faces, topo, source)), True


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _plural(k: int, one: str, many: str) -> str:
    return f"{k} {one if k == 1 else many}"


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
    topo = _topology(f, v.shape[0])
    bad_edges = np.flatnonzero(topo.edge_count > 2)
    if topo.n_duplicated_half_edges:
        flips = _orientation_flips(v, f, topo, source)
        faces_oriented, reoriented = _flip(f, flips), True
    else:
        # consistent already (hence orientable): used as given, even if it faces inwards
        flips = np.zeros(nf, dtype=bool)
        faces_oriented, reoriented = f.copy(), False
    n_boundary = int(np.count_nonzero(topo.edge_count == 1))
    n_comp = _n_vertex_components(f, v.shape[0])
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


# --------------------------------------------------------------------------------------------
# Readers
# --------------------------------------------------------------------------------------------


def _mat_fields_loadmat(data: dict) -> dict | None:
    """Find X, Y, Z, TRIV among top-level variables or (nested) structs of a loadmat dict."""
    want = ("X", "Y", "Z", "TRIV")

    def search(obj: Any, depth: int) -> dict | None:
        if isinstance(obj, dict):
            if all(k in obj for k in want):
                return {k: obj[k] for k in want}
            items = [val for key, val in obj.items() if not str(key).startswith("__")]
        elif isinstance(obj, np.ndarray) and obj.dtype.names:
            if obj.size != 1:
                return None
            rec = obj.reshape(-1)[0]
            fields = {name: rec[name] for name in obj.dtype.names}
            return search(fields, depth)
        else:
            return None
        if depth >= 4:
            return None
        for val in items:
            found = search(val, depth + 1)
            if found is not None:
                return found
        return None

    return search(data, 0)


def _mat_fields_hdf5(path: Path, source: str) -> dict | None:
    try:
        import h5py
    except ImportError:
        raise MeshError(
            f"{source}: MATLAB v7.3 (HDF5) file needs h5py: pip install torch_awft[hdf5]"
        ) from None
    want = ("X", "Y", "Z", "TRIV")

    def search(group: Any, depth: int) -> dict | None:
        if all(k in group and isinstance(group[k], h5py.Dataset) for k in want):
            # MATLAB writes column-major: (N,1) appears as (1,N), (F,3) as (3,F)
            return {k: np.asarray(group[k][()]).T for k in want}
        if depth >= 4:
            return None
        for key in group:
            if key.startswith("#"):
                continue
            item = group[key]
            if isinstance(item, h5py.Group):
                found = search(item, depth + 1)
                if found is not None:
                    return found
        return None

    try:
        with h5py.File(path, "r") as h5:
            return search(h5, 0)
    except OSError as exc:
        raise MeshError(f"{source}: cannot read MATLAB v7.3 file ({exc})") from None


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _read_mat(path: Path, source: str) -> tuple[NDArray, NDArray]:
    """MATLAB shape ``X, Y, Z (N×1)``, ``TRIV (F×3, 1-based)`` → ``(N,3)``, ``(F,3)`` 0-based."""
    import scipy.io

    with open(path, "rb") as fh:
        head = fh.read(520)
    if _HDF5_SIGNATURE in (head[:8], head[512:520]):  # v7.3 (HDF5, 512-byte user block)
        fields = _mat_fields_hdf5(path, source)
    else:
        try:
            fields = _mat_fields_loadmat(scipy.io.loadmat(path))
        except Exception as exc:  # scipy raises ValueError/TypeError/... on garbage
            raise MeshError(
                f"{source}: cannot read MATLAB file ({type(exc).__name__}: {exc})"
            ) from None
    if fields is None:
        raise MeshError(
            f"{source}: no shape found: expected fields X, Y, Z and TRIV (top-level or in a struct)"
        )
    try:
        xyz = [np.asarray(fields[k], dtype=np.float64).reshape(-1) for k in ("X", "Y", "Z")]
        if not xyz[0].size == xyz[1].size == xyz[2].size:
            raise MeshError(
                f"{source}: X, Y, Z have different lengths "
                f"({xyz[0].size}, {xyz[1].size}, {xyz[2].size})"
            )
        triv = np.asarray(fields["TRIV"])
        if triv.dtype.kind not in "iuf":
            raise MeshError(f"{source}: TRIV is not numeric (dtype {triv.dtype})")
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{source}: X, Y, Z are not numeric ({exc})") from None
    if triv.ndim == 2 and triv.shape[1] != 3 and triv.shape[0] == 3:
        triv = triv.T
    vertices = np.stack(xyz, axis=1)
    return vertices, triv.astype(np.float64) - 1.0  # 1-based -> 0-based (ints checked later)


def _declared_counts(path: Path) -> tuple[int | None, int | None]:
    """Vertex and face counts declared by an OFF/PLY header or counted in an OBJ file."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".off":
            tokens: list[str] = []
            with open(path, "rb") as fh:
                for raw in fh:
                    line = raw.split(b"#", 1)[0].decode("ascii", "replace")
                    tokens.extend(line.split())
                    if len(tokens) >= 3 + (tokens[0].upper().endswith("OFF") if tokens else 0):
                        break
            if tokens and tokens[0].upper().endswith("OFF"):
                tokens = tokens[1:]
            return int(tokens[0]), int(tokens[1])
        if suffix == ".ply":
            counts: dict[str, int] = {}
            with open(path, "rb") as fh:
                for raw in fh:
                    parts = raw.decode("ascii", "replace").split()
                    if parts[:1] == ["element"] and len(parts) >= 3:
                        counts[parts[1]] = int(parts[2])
                    if parts[:1] == ["end_header"]:
                        break
            return counts.get("vertex"), counts.get("face")
        if suffix == ".obj":
            nv = nf = 0
            with open(path, "rb") as fh:
                for raw in fh:
                    s = raw.lstrip()
                    if s.startswith(b"v ") or s.startswith(b"v\t"):
                        nv += 1
                    elif s.startswith(b"f ") or s.startswith(b"f\t"):
                        nf += 1
            return nv, nf
    except (OSError, ValueError, IndexError):
        return None, None
    return None, None


def _read_trimesh_file(path: Path, source: str) -> tuple[NDArray, NDArray]:
    import trimesh

    kwargs: dict[str, Any] = {"process": False, "force": "mesh"}
    if path.suffix.lower() == ".obj":
        kwargs.update(maintain_order=True, skip_materials=True)  # else unused vertices vanish
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tm = trimesh.load(path, **kwargs)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise MeshError(f"{source}: cannot read mesh file ({type(exc).__name__}: {exc})") from None
    if not isinstance(tm, trimesh.Trimesh):
        raise MeshError(f"{source}: cannot read mesh file (trimesh returned {type(tm).__name__})")
    vertices = np.asarray(tm.vertices, dtype=np.float64)
    faces = np.asarray(tm.faces)
    if faces.size == 0 or vertices.size == 0:
        return vertices, faces
    nv, nf = _declared_counts(path)
    if nf is not None and nf > faces.shape[0]:
        raise MeshError(
            f"{source}: the file declares {_plural(nf, 'face', 'faces')} but only "
            f"{faces.shape[0]} triangles were read (truncated file, or faces with fewer than "
            f"3 vertices)"
        )
    if nf is not None and nf < faces.shape[0]:
        raise MeshError(
            f"{source}: non-triangle faces: the file has {_plural(nf, 'face', 'faces')}, which "
            f"trimesh turned into {faces.shape[0]} triangles; only triangle meshes are supported"
        )
    if nv is not None and nv != vertices.shape[0]:
        raise MeshError(
            f"{source}: the file has {nv} vertices but trimesh returned {vertices.shape[0]} "
            f"(vertex order would not be preserved)"
        )
    if path.suffix.lower() == ".stl":
        # STL stores a triangle soup without vertex ids: merge exactly equal positions,
        # numbered in order of first appearance.
        _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
        rank = np.empty(first.size, dtype=np.int64)
        rank[np.argsort(first)] = np.arange(first.size)
        vertices = vertices[np.sort(first)]
        faces = rank[inverse.reshape(-1)][faces]
    return vertices, faces


# --------------------------------------------------------------------------------------------
# Public loader
# --------------------------------------------------------------------------------------------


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
        (see the module docstring); ``vertex_map``/``face_map`` keep the original ids.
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
