"""Per-shape terms of a functional-map energy: spectral projections, the L²(M) normalisation
of descriptors, descriptor-multiplication and orientation operators, the Laplacian
commutativity mask, and :class:`SpectralShape` that bundles them for one shape.

Layer spectral (numpy only).  The energy these terms enter is described in
:mod:`torch_awft.spectral.fmaps`; :mod:`torch_awft.spectral.energy` assembles it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.spectral._arrays import f64

__all__ = [
    "SpectralShape", "descriptor_operators", "laplacian_mask", "mass_normalize_descriptors",
    "orientation_operators", "project", "spectral_shape",
]


def project(functions: ArrayLike, evecs: ArrayLike, mass: ArrayLike) -> NDArray[np.float64]:
    """Spectral coefficients ``Φᵀ M F`` of functions on a shape.

    Parameters
    ----------
    functions : ndarray of shape (N, p) (or (N,)), float
    evecs : ndarray of shape (N, k), float; M-orthonormal eigenfunctions
    mass : ndarray of shape (N,), float; the lumped mass matrix diagonal

    Returns
    -------
    ndarray of shape (k, p) (or (k,)), float64
    """
    f = np.asarray(functions, dtype=np.float64)
    phi = f64(evecs, "evecs", 2)
    m = f64(mass, "mass", 1)
    if f.shape[0] != phi.shape[0] or m.shape[0] != phi.shape[0]:
        raise ValueError(
            f"functions {f.shape}, evecs {phi.shape} and mass {m.shape} disagree on N"
        )
    return phi.T @ (m[:, None] * f if f.ndim == 2 else m * f)


def mass_normalize_descriptors(desc: ArrayLike, mass: ArrayLike) -> NDArray[np.float64]:
    """Columns divided by their L²(M) norm ``sqrt(Σ_v m_v f_v²)`` (all-zero columns kept).

    Parameters
    ----------
    desc : ndarray of shape (N, p), float
    mass : ndarray of shape (N,), float

    Returns
    -------
    ndarray of shape (N, p), float64
    """
    d = f64(desc, "desc", 2)
    m = f64(mass, "mass", 1)
    norm = np.sqrt(m @ np.square(d))
    return d / np.where(norm > 0, norm, 1.0)[None, :]


def descriptor_operators(
    desc: ArrayLike, evecs: ArrayLike, mass: ArrayLike, *, chunk: int = 16
) -> NDArray[np.float64]:
    """Multiplication operators ``D_i = Φᵀ M diag(f_i) Φ`` (Nogneng & Ovsjanikov 2017).

    Parameters
    ----------
    desc : ndarray of shape (N, p), float
    evecs : ndarray of shape (N, k), float
    mass : ndarray of shape (N,), float
    chunk : descriptors per block (memory ``N · chunk · k`` doubles)

    Returns
    -------
    ndarray of shape (p, k, k), float64; each ``D_i`` symmetric
    """
    d = f64(desc, "desc", 2)
    phi = f64(evecs, "evecs", 2)
    m = f64(mass, "mass", 1)
    n, k = phi.shape
    if d.shape[0] != n or m.shape[0] != n:
        raise ValueError(f"desc {d.shape}, evecs {phi.shape} and mass {m.shape} disagree on N")
    left = (m[:, None] * phi).T  # (k, N)
    out = np.empty((d.shape[1], k, k))
    for lo in range(0, d.shape[1], chunk):
        block = d[:, lo : lo + chunk]  # (N, c)
        weighted = (block[:, :, None] * phi[:, None, :]).reshape(n, -1)  # (N, c·k)
        out[lo : lo + chunk] = (left @ weighted).reshape(k, -1, k).transpose(1, 0, 2)
    return out


def _face_geometry(
    vertices: ArrayLike, faces: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    v = f64(vertices, "vertices", 2)
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {f.shape}")
    e1 = v[f[:, 1]] - v[f[:, 0]]
    e2 = v[f[:, 2]] - v[f[:, 0]]
    cross = np.cross(e1, e2)
    dbl = np.linalg.norm(cross, axis=1)  # twice the face areas
    if not np.all(dbl > 0):
        raise ValueError("faces with zero area: face gradients are undefined")
    normals = cross / dbl[:, None]
    return v, f, normals, dbl


def _gradient_directions(
    v: NDArray[np.float64], f: NDArray[np.int64], normals: NDArray[np.float64],
    dbl: NDArray[np.float64],
) -> NDArray[np.float64]:
    # ∇ of the hat function of corner j is n × (opposite edge) / (2 area): (F, 3 corners, 3)
    opposite = np.stack(
        [v[f[:, 2]] - v[f[:, 1]], v[f[:, 0]] - v[f[:, 2]], v[f[:, 1]] - v[f[:, 0]]], axis=1
    )
    return np.cross(normals[:, None, :], opposite) / dbl[:, None, None]


def _combine_corners(
    values: NDArray[np.float64], f: NDArray[np.int64], vectors: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Σ_j values[f[:, j]] ⊗ vectors[:, j]: (N, p) and (F, 3, 3) -> (F, p, 3).

    Three broadcast products (faster than one einsum or a batched matmul over 3-vectors)."""
    out = values[f[:, 0]][:, :, None] * vectors[:, 0, None, :]
    for j in (1, 2):
        out += values[f[:, j]][:, :, None] * vectors[:, j, None, :]
    return out


def orientation_operators(
    desc: ArrayLike,
    evecs: ArrayLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    reversing: bool = False,
    chunk: int = 8,
) -> NDArray[np.float64]:
    """Reduced orientation operators of Ren et al. 2018 (as in pyFM's ``orientation_op``).

    ``G_i = Φᵀ W_i Φ`` where ``(W_i g)(v) = (1/3) Σ_{faces t ∋ v} area_t ⟨n_t × ∇f_i, ∇g⟩_t``
    (i.e. ``Φᵀ M`` applied to the face values averaged to the vertices).  The operators of an
    orientation-preserving map commute with ``C``; ``reversing=True`` negates them (for
    orientation-reversing maps, to be used on the target side only).

    Parameters
    ----------
    desc : ndarray of shape (N, p), float
    evecs : ndarray of shape (N, k), float
    vertices : ndarray of shape (N, 3), float
    faces : ndarray of shape (F, 3), int; consistently oriented
    reversing : negate the operators
    chunk : descriptors per block (memory ``F · chunk · k`` doubles)

    Returns
    -------
    ndarray of shape (p, k, k), float64
    """
    v, f, normals, dbl = _face_geometry(vertices, faces)
    d = f64(desc, "desc", 2)
    phi = f64(evecs, "evecs", 2)
    if d.shape[0] != len(v) or phi.shape[0] != len(v):
        raise ValueError(f"desc {d.shape}, evecs {phi.shape}, vertices {v.shape} disagree on N")
    hat = _gradient_directions(v, f, normals, dbl)  # (F, 3, 3)
    grad_phi = _combine_corners(phi, f, hat)  # (F, k, 3)
    # Φᵀ M (face values -> vertices) = Σ_t (area_t / 3) (Σ_{v ∈ t} Φ_v) ⊗ value_t
    weight = (dbl / 6.0)[:, None] * (phi[f[:, 0]] + phi[f[:, 1]] + phi[f[:, 2]])  # (F, k)
    # n × ∇f_i = Σ_j f_i(v_j) (n × ∇hat_j): rotate the three hat gradients, not p gradients
    rotated = _combine_corners(d, f, np.cross(normals[:, None, :], hat))  # (F, p, 3)
    k = phi.shape[1]
    nf = len(f)
    grad_phi_t = np.ascontiguousarray(grad_phi.transpose(0, 2, 1))  # (F, 3, k)
    out = np.empty((d.shape[1], k, k))
    for lo in range(0, d.shape[1], chunk):
        vals = np.matmul(rotated[:, lo : lo + chunk], grad_phi_t)  # (F, c, k) face values
        c = vals.shape[1]
        out[lo : lo + c] = (weight.T @ vals.reshape(nf, c * k)).reshape(k, c, k).transpose(1, 0, 2)
    return -out if reversing else out


def laplacian_mask(
    evals_src: ArrayLike, evals_tgt: ArrayLike, kind: str = "resolvent", gamma: float = 0.5
) -> NDArray[np.float64]:
    """Weights ``mask_ij`` of the Laplacian commutativity term.

    ``"squared"``: ``(λ_tgt,i − λ_src,j)²``; ``"resolvent"`` (Ren et al. 2019, pyFM's default):
    ``|R(λ_tgt,i) − R(λ_src,j)|²`` with ``R(x) = 1 / (x^γ − i)`` on spectra divided by their
    common maximum, bounded in ``k``.

    Parameters
    ----------
    evals_src : ndarray of shape (k_src,), float
    evals_tgt : ndarray of shape (k_tgt,), float
    kind : "resolvent" or "squared"
    gamma : resolvent exponent in (0, 1]

    Returns
    -------
    ndarray of shape (k_tgt, k_src), float64
    """
    lam = np.abs(f64(evals_src, "evals_src", 1))
    mu = np.abs(f64(evals_tgt, "evals_tgt", 1))
    if kind == "squared":
        return np.square(lam[None, :] - mu[:, None])
    if kind != "resolvent":
        raise ValueError(f"kind must be 'resolvent' or 'squared', got {kind!r}")
    scale = max(lam.max(), mu.max())
    lg, mg = (lam / scale) ** gamma, (mu / scale) ** gamma
    re1, re2 = lg / (lg**2 + 1), mg / (mg**2 + 1)
    im1, im2 = 1 / (lg**2 + 1), 1 / (mg**2 + 1)
    return np.square(re1[None, :] - re2[:, None]) + np.square(im1[None, :] - im2[:, None])


@dataclass(frozen=True, eq=False)
class SpectralShape:
    """One shape's share of a functional-map problem (computed once, reused for every pair).

    Attributes
    ----------
    evecs : ndarray of shape (N, K), float64
        Isotropic eigenfunctions (K ≥ every size later used, e.g. ZoomOut's final k).
    evals : ndarray of shape (K,), float64
    mass : ndarray of shape (N,), float64
    k : int
        Size of the descriptor-based functional map.
    coeffs : ndarray of shape (k, p), float64
        Projected (normalised) descriptors.
    operators : ndarray of shape (p, k, k), float64, or None
        Descriptor multiplication operators (None: commutativity not used).
    orientation : ndarray of shape (p, k, k), float64, or None
        Orientation operators (None: the orientation term is not used).
    """

    evecs: NDArray[np.float64]
    evals: NDArray[np.float64]
    mass: NDArray[np.float64]
    k: int
    coeffs: NDArray[np.float64]
    operators: NDArray[np.float64] | None = None
    orientation: NDArray[np.float64] | None = None

    @property
    def area(self) -> float:
        """Total area Σ mass."""
        return float(self.mass.sum())


def spectral_shape(
    desc: ArrayLike,
    evecs: ArrayLike,
    evals: ArrayLike,
    mass: ArrayLike,
    *,
    k: int = 30,
    commutativity: bool = True,
    orientation: bool = False,
    vertices: ArrayLike | None = None,
    faces: ArrayLike | None = None,
    normalize: bool = True,
) -> SpectralShape:
    """Per-shape precomputation: project descriptors on the first ``k`` eigenfunctions.

    Parameters
    ----------
    desc : ndarray of shape (N, p), float
    evecs : ndarray of shape (N, K), float; isotropic, M-orthonormal, K ≥ k
    evals : ndarray of shape (K,), float
    mass : ndarray of shape (N,), float
    k : functional map size on this shape
    commutativity : also build the descriptor multiplication operators
    orientation : also build the orientation operators (needs ``vertices`` and ``faces``)
    vertices, faces : the mesh, (N, 3) float and (F, 3) int
    normalize : divide each descriptor column by its L²(M) norm first (pyFM does the same)

    Returns
    -------
    SpectralShape
    """
    phi = f64(evecs, "evecs", 2)
    lam = f64(evals, "evals", 1)
    m = f64(mass, "mass", 1)
    if not 1 <= k <= phi.shape[1] or lam.shape[0] != phi.shape[1]:
        raise ValueError(f"k={k} must lie in [1, {phi.shape[1]}] (evals {lam.shape})")
    d = mass_normalize_descriptors(desc, m) if normalize else f64(desc, "desc", 2)
    phik = phi[:, :k]
    ops = descriptor_operators(d, phik, m) if commutativity else None
    orient = None
    if orientation:
        if vertices is None or faces is None:
            raise ValueError("the orientation term needs the mesh (vertices and faces)")
        orient = orientation_operators(d, phik, vertices, faces)
    return SpectralShape(phi, lam, m, int(k), project(d, phik, m), ops, orient)

