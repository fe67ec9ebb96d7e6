"""The authors' orientation repair (spec §3): Peyré's ``perform_faces_reorientation`` as
``calc_ALB`` uses it, vectorised.

Layer 2 (numpy / scipy only).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh.core import _ARRAY_SOURCE
from torch_awft.geometry.mesh.topology import HalfEdges, half_edges
from torch_awft.geometry.normals import peyre_normals

__all__ = ["orient_faces"]


def _flip(faces: NDArray[np.int64], mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Reverse the faces in ``mask`` by swapping their first two vertices (as Peyré does)."""
    out = faces.copy()
    out[mask, 0] = faces[mask, 1]
    out[mask, 1] = faces[mask, 0]
    return out


def _orientation_flips(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], topo: HalfEdges, source: str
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
    topo = half_edges(faces, vertices.shape[0])
    if topo.n_duplicated_half_edges == 0:
        return faces.copy(), False
    return _flip(faces, _orientation_flips(vertices, faces, topo, source)), True
