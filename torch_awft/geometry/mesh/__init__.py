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

Modules (one concern each)
--------------------------
``core`` the data classes and constants; ``topology`` edges, areas, adjacency, half-edges (the
library's one mesh-topology module); ``manifold`` the manifold cut; ``orientation`` the repair
of spec §3; ``validation`` the checks and :func:`validate_mesh`; ``readers`` the file formats;
``loader`` :func:`load_mesh`.
"""

from torch_awft.geometry.mesh.core import (
    MIN_VERTICES,
    REPAIR_HELP,
    ZERO_AREA_RTOL,
    Mesh,
    MeshReport,
    MeshWarning,
)
from torch_awft.geometry.mesh.loader import load_mesh
from torch_awft.geometry.mesh.manifold import ManifoldCut, manifold_cut
from torch_awft.geometry.mesh.orientation import orient_faces
from torch_awft.geometry.mesh.validation import validate_mesh

__all__ = [
    "MIN_VERTICES",
    "REPAIR_HELP",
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
