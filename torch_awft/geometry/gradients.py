"""Per-vertex tangent-plane gradient operators (DiffusionNet's spatial gradients).

Layer 2 (numpy/scipy only).  Sharp et al. (DiffusionNet, TOG 2022, §3.3) represent the
gradient of a scalar function at vertex i as a tangent vector, written as a complex number in
a per-vertex tangent basis (e1_i, e2_i = n_i × e1_i).  The gradient is the least-squares fit
of a linear function in the tangent plane to the differences along the 1-ring:

    g_i = argmin_g  Σ_{j ∈ N(i)} (⟨g, u_ij⟩ − (f_j − f_i))²,   u_ij = P_i (x_j − x_i) ∈ R²,

with ``P_i`` the projection onto (e1_i, e2_i).  So ``g_i = A_i⁻¹ Σ_j u_ij (f_j − f_i)`` with
``A_i = Σ_j u_ij u_ijᵀ`` (plus a tiny ridge for degenerate rings), which is a sparse linear
operator ``G = G_x + i·G_y`` (N × N) applied to f.  Everything is vectorised over edges.

Why it is safe to pick e1 arbitrarily: the network only uses gradients through
``Re(conj(w) · A w)`` with a complex-linear ``A``, which is invariant to a per-vertex rotation of
the basis; only the side of the normal matters (it fixes the sense of rotation, i.e. the
orientation the features can see).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from torch_awft.geometry.mesh.topology import double_areas
from torch_awft.geometry.normals import face_normals

__all__ = ["gradient_operator", "tangent_frames", "vertex_normals"]


def vertex_normals(vertices: NDArray, faces: NDArray) -> NDArray[np.float64]:
    """Area-weighted unit vertex normals of the stored (right-hand) face order, (N, 3).

    No global flip heuristic: the side follows the face orientation only, so it does not
    change with the pose.  Isolated vertices get the +z axis.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = face_normals(v, f) * double_areas(v, f)[:, None]
    vn = np.zeros_like(v)
    for corner in range(3):  # three scatters, not a loop over faces
        np.add.at(vn, f[:, corner], fn)
    norm = np.linalg.norm(vn, axis=1)
    bad = norm <= np.finfo(np.float64).tiny
    vn[bad] = (0.0, 0.0, 1.0)
    norm[bad] = 1.0
    return vn / norm[:, None]


def tangent_frames(normals: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An orthonormal tangent basis (e1, e2) per vertex, (N, 3) each, with e1 × e2 = n.

    e1 is the projection of the coordinate axis least aligned with n (never degenerate).
    """
    n = np.asarray(normals, np.float64)
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
    e1 = axis - (axis * n).sum(1, keepdims=True) * n
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(n, e1)


def gradient_operator(
    vertices: NDArray, faces: NDArray, *, ridge: float = 1e-8
) -> tuple[sp.csr_matrix, sp.csr_matrix, NDArray[np.float64]]:
    """Tangent gradient operators ``G_x, G_y`` (N × N, float64 CSR) and the normals.

    ``(G_x f)_i + i (G_y f)_i`` is the gradient of the vertex function f at vertex i in the
    basis :func:`tangent_frames` of :func:`vertex_normals`.

    Parameters
    ----------
    vertices : (N, 3) float array
    faces : (F, 3) int array, consistently oriented (e.g. ``Mesh.faces_oriented``)
    ridge : relative ridge added to each 2 × 2 normal matrix (degenerate 1-rings)

    Returns
    -------
    grad_x, grad_y : scipy.sparse.csr_matrix (N, N) float64; each row sums to 0
    normals : (N, 3) float64, the normals the frames were built on
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n_v = v.shape[0]
    normals = vertex_normals(v, f)
    e1, e2 = tangent_frames(normals)
    # directed 1-ring edges i -> j, each once
    und = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    und = np.unique(und, axis=0)
    src = np.concatenate([und[:, 0], und[:, 1]])
    dst = np.concatenate([und[:, 1], und[:, 0]])
    d = v[dst] - v[src]
    u = np.stack([(d * e1[src]).sum(1), (d * e2[src]).sum(1)], axis=1)  # (E, 2)
    # per-vertex A_i = Σ u uᵀ (symmetric 2 × 2: a, b, c)
    a = np.bincount(src, u[:, 0] * u[:, 0], minlength=n_v)
    b = np.bincount(src, u[:, 0] * u[:, 1], minlength=n_v)
    c = np.bincount(src, u[:, 1] * u[:, 1], minlength=n_v)
    reg = ridge * np.maximum(a + c, np.finfo(np.float64).tiny)
    a, c = a + reg, c + reg
    det = a * c - b * b
    det = np.where(det > 0, det, 1.0)
    # coefficient of (f_j − f_i) in g_i: A_i⁻¹ u_ij
    cx = (c[src] * u[:, 0] - b[src] * u[:, 1]) / det[src]
    cy = (a[src] * u[:, 1] - b[src] * u[:, 0]) / det[src]
    rows = np.concatenate([src, src])
    cols = np.concatenate([dst, src])
    gx = sp.csr_matrix((np.concatenate([cx, -cx]), (rows, cols)), shape=(n_v, n_v))
    gy = sp.csr_matrix((np.concatenate([cy, -cy]), (rows, cols)), shape=(n_v, n_v))
    return gx, gy, normals
