"""The mesh data classes: :class:`Mesh`, :class:`MeshReport`, :class:`MeshWarning`, and the
constants of validation (spec §2).

Layer 2 (numpy only). Build a :class:`Mesh` with :func:`~torch_awft.geometry.mesh.load_mesh`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from torch_awft.geometry.mesh.topology import face_areas

__all__ = ["MIN_VERTICES", "REPAIR_HELP", "ZERO_AREA_RTOL", "Mesh", "MeshReport", "MeshWarning"]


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


def _plural(k: int, one: str, many: str) -> str:
    return f"{k} {one if k == 1 else many}"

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
        return face_areas(self.vertices, self.faces)

    @property
    def area(self) -> float:
        """Total surface area S (float)."""
        return float(self.face_areas.sum())

    def __repr__(self) -> str:
        return (
            f"Mesh(source={self.source!r}, n_vertices={self.n_vertices}, "
            f"n_faces={self.n_faces}, reoriented={self.reoriented})"
        )
