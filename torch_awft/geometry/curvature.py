"""Principal curvatures from the normal-cycle tensor, as in the authors' code (spec §4–§6).

Layer 2 (numpy/scipy only).  The estimator is Cohen-Steiner–Morvan's edge-based normal-cycle
tensor in the variant of Peyré's ``compute_curvature``: per-edge tensors
``d_e β_e ê êᵀ`` (``d_e`` the edge length relative to the mean edge length, ``β_e`` the signed
dihedral angle), averaged over the edges incident to each vertex (no area normalisation), then
smoothed by ``smoothing`` passes of 1-ring averaging and eigen-decomposed per vertex.  Curvature
*values* are therefore dimensionless (≈ curvature × mean edge length) and scale-invariant.

Two modes:

``mode="reference"``
    Reproduces the authors' numbers exactly: the positional half-edge pairing of spec §4 step 3
    (meaningful only for closed, consistently oriented meshes, reproduced literally otherwise)
    and per-vertex LAPACK ``dsyev`` on the upper triangle (spec §14.1), so the eigenvector
    *signs* equal Octave's.  The per-vertex call is the one deliberate loop of the package.
``mode="robust"``
    Correct pairing of every interior edge with its two faces (boundary edges contribute no
    bending), batched ``numpy.linalg.eigh``.  Values agree with ``"reference"`` on closed,
    consistently oriented meshes; eigenvector signs are arbitrary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import lapack

from torch_awft.geometry.mesh import manifold_cut
from torch_awft.geometry.mesh.topology import directed_edges, vertex_adjacency
from torch_awft.geometry.normals import peyre_normals

__all__ = ["PrincipalCurvature", "principal_curvature"]

CurvatureMode = Literal["reference", "robust"]


@dataclass(frozen=True, eq=False)
class PrincipalCurvature:
    """Per-vertex principal curvature values and directions.

    Attributes
    ----------
    kmin, kmax : (N,) float64
        Principal values (``kmin <= kmax``; positive = convex for outward orientation).
    umin, umax : (N, 3) float64
        Unit principal directions (signs as LAPACK returned them in ``"reference"`` mode).
    normal : (N, 3) float64
        Unit tensor normal, sign aligned with the vertex normals of the faces used.
    tensor, tensor_unsmoothed : (N, 3, 3) float64
        The smoothed (eigen-decomposed) and the raw per-vertex tensor field.
    eigenvalues : (N, 3) float64
        Tensor eigenvalues sorted by absolute value (before the ``kmin > kmax`` swap).
    swapped : (N,) bool
        Where ``kmin > kmax`` triggered the swap of spec §6.
    """

    kmin: NDArray[np.float64]
    kmax: NDArray[np.float64]
    umin: NDArray[np.float64]
    umax: NDArray[np.float64]
    normal: NDArray[np.float64]
    tensor: NDArray[np.float64]
    tensor_unsmoothed: NDArray[np.float64]
    eigenvalues: NDArray[np.float64]
    swapped: NDArray[np.bool_]

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean curvature ``(kmin + kmax) / 2``, (N,)."""
        return 0.5 * (self.kmin + self.kmax)

    @property
    def gaussian(self) -> NDArray[np.float64]:
        """Gaussian curvature ``kmin * kmax``, (N,)."""
        return self.kmin * self.kmax


def _edges_reference(faces: NDArray, n: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Positional edge/face pairing of spec §4 steps 1–3.

    Returns endpoints ``i < j`` (E,) and the two face ids (E,) of each kept edge.
    """
    hi, hj, hs = directed_edges(faces)
    # first occurrence of every directed half-edge (the code's unique(..., 'rows'))
    _, first = np.unique(hi * n + hj, return_index=True)
    hi, hj, hs = hi[first], hj[first], hs[first]
    row_major = np.lexsort((hj, hi))
    col_major = np.lexsort((hi, hj))
    r, c, h = hi[row_major], hj[row_major], hs[row_major]
    s1 = hs[col_major]
    i, j = c, r
    keep = i < j
    return i[keep], j[keep], s1[keep], h[keep]


def _edges_robust(faces: NDArray, n: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Interior edges ``i < j`` with the face on each side (face of i→j first when it exists).

    Edges with a single face (boundary) are dropped: they carry no dihedral angle.
    """
    hi, hj, hs = directed_edges(faces)
    lo, up = np.minimum(hi, hj), np.maximum(hi, hj)
    forward = hi < hj  # half-edge runs i→j
    key = lo * n + up
    order = np.lexsort((~forward, key))  # per edge: the i→j half-edge first
    key, lo, up, hs = key[order], lo[order], up[order], hs[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, key.size])
    pair = starts[counts == 2]
    return lo[pair], up[pair], hs[pair], hs[pair + 1]


def _sorted_by_abs(evals: NDArray, evecs: NDArray) -> tuple[NDArray, NDArray]:
    order = np.argsort(np.abs(evals), axis=1, kind="stable")
    return (
        np.take_along_axis(evals, order, axis=1),
        np.take_along_axis(evecs, order[:, None, :], axis=2),
    )


def _dsyev_upper(tensors: NDArray) -> tuple[NDArray, NDArray]:
    """Per-matrix LAPACK dsyev (JOBZ='V', UPLO='U'), as Octave's ``eig`` (spec §14.1).

    Deliberately one call per 3×3 matrix: batched drivers return other eigenvector signs, and
    the authors' frames depend on those signs.
    """
    n = tensors.shape[0]
    evals = np.empty((n, 3))
    evecs = np.empty((n, 3, 3))
    dsyev = lapack.dsyev
    for v in range(n):  # the one per-vertex loop: sign parity needs dsyev (spec §14.1)
        w, u, info = dsyev(tensors[v], compute_v=1, lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"dsyev failed at vertex {v} (info={info})")
        evals[v], evecs[v] = w, u
    return evals, evecs


def principal_curvature(
    vertices: NDArray,
    faces: NDArray,
    smoothing: int = 10,
    mode: CurvatureMode = "reference",
) -> PrincipalCurvature:
    """Principal curvatures of a triangle mesh (spec §4–§6).

    Parameters
    ----------
    vertices : (N, 3) float64
    faces : (F, 3) int64, 0-based, in the stored order that the caller wants used (the
        authors use the raw faces for input functions, the re-oriented ones for operators).
    smoothing : int
        Passes of combinatorial 1-ring averaging of the tensor field (authors: 10).
    mode : {"reference", "robust"}
        See the module docstring.

    On a mesh with non-manifold edges or vertices the estimate runs on
    :func:`~torch_awft.geometry.mesh.manifold_cut` (each manifold sheet separately, dihedral
    angles only between faces of one sheet) and each original vertex takes the values of its
    largest sheet; manifold meshes are computed exactly as before.

    Returns
    -------
    PrincipalCurvature
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if mode not in ("reference", "robust"):
        raise ValueError(f"mode must be 'reference' or 'robust', got {mode!r}")
    cut = manifold_cut(vertices, faces)
    if not cut.identity:
        # non-manifold edges / vertices: each manifold sheet on its own, then one value per
        # original vertex from its largest sheet (mesh.ManifoldCut)
        c = _principal_curvature(vertices[cut.parent], cut.faces, smoothing, mode)
        r = cut.representative
        return PrincipalCurvature(**{k: getattr(c, k)[r] for k in _PER_VERTEX})
    return _principal_curvature(vertices, faces, smoothing, mode)


_PER_VERTEX = ("kmin", "kmax", "umin", "umax", "normal", "tensor", "tensor_unsmoothed",
               "eigenvalues", "swapped")


def _principal_curvature(vertices: NDArray, faces: NDArray, smoothing: int,
                         mode: CurvatureMode) -> PrincipalCurvature:
    n = vertices.shape[0]
    if mode == "reference":
        i, j, f1, f2 = _edges_reference(faces, n)
    else:
        i, j, f1, f2 = _edges_robust(faces, n)

    vnormal, fnormal = peyre_normals(vertices, faces)

    e = vertices[j] - vertices[i]
    length = np.linalg.norm(e, axis=1)
    rel_length = length / length.mean()
    e_hat = e / np.where(length > 0, length, 1.0)[:, None]
    n1, n2 = fnormal[f1], fnormal[f2]
    beta = np.arccos(np.clip((n1 * n2).sum(axis=1), -1.0, 1.0))
    beta = beta * np.sign((np.cross(n1, n2) * e_hat).sum(axis=1))
    edge_t = (rel_length * beta)[:, None, None] * (e_hat[:, :, None] * e_hat[:, None, :])

    tensor = np.zeros((n, 9))
    flat = edge_t.reshape(-1, 9)
    np.add.at(tensor, i, flat)
    np.add.at(tensor, j, flat)
    degree = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    tensor /= np.maximum(degree, 1)[:, None]
    tensor_unsmoothed = tensor.reshape(n, 3, 3)

    if smoothing > 0:
        walk = vertex_adjacency(faces, n) + sp.identity(n, format="csr")
        walk = sp.diags(1.0 / np.asarray(walk.sum(axis=1)).ravel()) @ walk
        for _ in range(smoothing):
            tensor = walk @ tensor
    tensor = tensor.reshape(n, 3, 3)

    if mode == "reference":
        evals, evecs = _dsyev_upper(tensor)
    else:
        evals, evecs = np.linalg.eigh(0.5 * (tensor + tensor.transpose(0, 2, 1)))
    evals, evecs = _sorted_by_abs(evals, evecs)

    normal = evecs[:, :, 0]
    umax = evecs[:, :, 1].copy()
    umin = evecs[:, :, 2].copy()
    kmin = evals[:, 1].copy()
    kmax = evals[:, 2].copy()
    swapped = kmin > kmax
    kmin[swapped], kmax[swapped] = kmax[swapped], kmin[swapped].copy()
    umin[swapped], umax[swapped] = umax[swapped], umin[swapped].copy()
    normal = normal * np.sign((normal * vnormal).sum(axis=1))[:, None]
    return PrincipalCurvature(
        kmin=kmin, kmax=kmax, umin=umin, umax=umax, normal=normal, tensor=tensor,
        tensor_unsmoothed=tensor_unsmoothed, eigenvalues=evals, swapped=swapped,
    )
