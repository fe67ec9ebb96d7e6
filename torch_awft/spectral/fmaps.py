"""Functional maps between two shapes' isotropic Laplacian bases, ZoomOut refinement, point maps.

Layer 3 (numpy / scipy only, no torch): plain arrays in, plain arrays out, so the evaluation
package, the CLI and the learned pipeline all share these formulas.

Conventions (those of pyFM, Magnet et al., so that results can be compared one to one)
------------------------------------------------------------------------------------
A functional map ``C`` of shape ``(k_tgt, k_src)`` transfers functions from the *source*
shape to the *target*: the coefficients ``a`` of ``f = Φ_src a`` become ``C a`` on the target.
A point map goes the other way: :func:`point_map` returns, for every *target* vertex, the
source vertex it corresponds to (``p2p_ts``), because a vertex map ``T: target -> source``
induces ``C = Φ_tgt⁺ Π_T Φ_src`` (pull-back ``f ∘ T``).  To match every vertex of X to Y (the
direction of :mod:`torch_awft.eval.matching`), solve the map with ``source = Y`` and
``target = X``; :func:`match_shapes` does exactly that.

Energy (Ovsjanikov et al. 2012; Nogneng & Ovsjanikov 2017; Ren et al. 2018)
--------------------------------------------------------------------------
For descriptor coefficients ``A = Φ_srcᵀ M_src F_src`` (k_src, p) and ``B`` (k_tgt, p)::

    E(C) = ½ μ_d ‖C A − B‖²                           descriptor preservation
         + ½ μ_l Σ_ij mask_ij C_ij²                    Laplacian commutativity (diagonal)
         + ½ μ_c Σ_i ‖C D_i^src − D_i^tgt C‖²          descriptor commutativity
         + ½ μ_o Σ_i ‖C G_i^src − G_i^tgt C‖²          orientation preservation

``D_i = Φᵀ M diag(f_i) Φ`` (pointwise multiplication by descriptor ``i``) and ``G_i`` the
reduced operator of ``g ↦ ⟨n × ∇f_i, ∇g⟩`` (per face, averaged to the vertices).  ``E`` is a
quadratic in ``C``; with only the first two terms it separates per row of ``C`` and
:meth:`FmapProblem.solve` uses the per-row closed form, with the commutativity terms it
solves the ``(k_tgt k_src)²`` normal equations exactly (``k ≤ 50``) or runs L-BFGS.  The first
column of ``C`` (constant functions go to constants, scaled by √(area_tgt / area_src)) is
fixed, as in pyFM.

ZoomOut (Melzi et al. 2019)
---------------------------
:func:`zoomout` alternates point map ↔ functional map while growing ``k``;
:func:`zoomout_energy` is the paper's objective Σ_k (1/k) ‖C_kᵀ C_k − I_k‖², evaluated on the
point map for every size ``k`` of a schedule.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from torch_awft._validation import Interval, Options, Satisfies, register, validate

__all__ = [
    "FmapProblem",
    "FmapSettings",
    "FmapWeights",
    "SpectralShape",
    "descriptor_operators",
    "fmap_problem",
    "fmap_from_point_map",
    "laplacian_mask",
    "match_shapes",
    "nearest_rows",
    "normalize_descriptors",
    "orientation_operators",
    "point_map",
    "project",
    "spectral_shape",
    "zoomout",
    "zoomout_energy",
]

log = logging.getLogger(__name__)

#: Largest ``k_tgt · k_src`` for which :meth:`FmapProblem.solve` forms the dense normal
#: equations (2500 unknowns: a 50 MB matrix, about a second to factor).
EXACT_MAX_UNKNOWNS = 2500

# Rows of the query block in the brute-force nearest-neighbour search (about 10 MB of float32
# distances per block against 5k reference rows; larger blocks were slower, out of cache).
_NN_BLOCK = 512


# --------------------------------------------------------------------------------------------
# Per-shape quantities
# --------------------------------------------------------------------------------------------


def _f64(a: ArrayLike, name: str, ndim: int) -> NDArray[np.float64]:
    x = np.asarray(a, dtype=np.float64)
    if x.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {x.shape}")
    return x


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
    phi = _f64(evecs, "evecs", 2)
    m = _f64(mass, "mass", 1)
    if f.shape[0] != phi.shape[0] or m.shape[0] != phi.shape[0]:
        raise ValueError(
            f"functions {f.shape}, evecs {phi.shape} and mass {m.shape} disagree on N"
        )
    return phi.T @ (m[:, None] * f if f.ndim == 2 else m * f)


def normalize_descriptors(desc: ArrayLike, mass: ArrayLike) -> NDArray[np.float64]:
    """Columns divided by their L²(M) norm ``sqrt(Σ_v m_v f_v²)`` (all-zero columns kept).

    Parameters
    ----------
    desc : ndarray of shape (N, p), float
    mass : ndarray of shape (N,), float

    Returns
    -------
    ndarray of shape (N, p), float64
    """
    d = _f64(desc, "desc", 2)
    m = _f64(mass, "mass", 1)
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
    d = _f64(desc, "desc", 2)
    phi = _f64(evecs, "evecs", 2)
    m = _f64(mass, "mass", 1)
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
    v = _f64(vertices, "vertices", 2)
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
    d = _f64(desc, "desc", 2)
    phi = _f64(evecs, "evecs", 2)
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
    lam = np.abs(_f64(evals_src, "evals_src", 1))
    mu = np.abs(_f64(evals_tgt, "evals_tgt", 1))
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
    phi = _f64(evecs, "evecs", 2)
    lam = _f64(evals, "evals", 1)
    m = _f64(mass, "mass", 1)
    if not 1 <= k <= phi.shape[1] or lam.shape[0] != phi.shape[1]:
        raise ValueError(f"k={k} must lie in [1, {phi.shape[1]}] (evals {lam.shape})")
    d = normalize_descriptors(desc, m) if normalize else _f64(desc, "desc", 2)
    phik = phi[:, :k]
    ops = descriptor_operators(d, phik, m) if commutativity else None
    orient = None
    if orientation:
        if vertices is None or faces is None:
            raise ValueError("the orientation term needs the mesh (vertices and faces)")
        orient = orientation_operators(d, phik, vertices, faces)
    return SpectralShape(phi, lam, m, int(k), project(d, phik, m), ops, orient)


# --------------------------------------------------------------------------------------------
# The energy and its minimiser
# --------------------------------------------------------------------------------------------


_WEIGHT = [Interval(float, 0, None)]
WEIGHTS_CONSTRAINTS = {
    "descriptor": _WEIGHT, "laplacian": _WEIGHT, "commutativity": _WEIGHT,
    "orientation": _WEIGHT, "mask": [Options(("resolvent", "squared"))],
    "gamma": [Interval(float, 0, None, closed="neither")],
}


@dataclass(frozen=True)
class FmapWeights:
    """Relative weights of the energy terms, scaled as pyFM's ``fit(normalize_weights=False)``.

    ``μ_d = descriptor / W``, ``μ_l = laplacian / (W · Σ mask)``, ``μ_c = commutativity / W``
    with ``W = descriptor + laplacian + commutativity + orientation / s`` and the orientation
    term rescaled by ``s = E_others(I) / E_orient(I)`` (its energy at the identity matched to
    the other terms'), ``μ_o = orientation · s / W``.  Defaults: pyFM's README example
    (``w_descr=1, w_lap=1e-1, w_dcomm=1``) without the orientation term.
    """

    descriptor: float = 1.0
    laplacian: float = 1e-1
    commutativity: float = 1.0
    orientation: float = 0.0
    mask: str = "resolvent"
    gamma: float = 0.5

    def __post_init__(self) -> None:
        validate(vars(self), WEIGHTS_CONSTRAINTS, "FmapWeights")


@dataclass(frozen=True, eq=False)
class FmapProblem:
    """A quadratic functional-map energy (see the module docstring) with the first column fixed.

    Attributes
    ----------
    coeffs_src : ndarray of shape (k_src, p)
    coeffs_tgt : ndarray of shape (k_tgt, p)
    mask : ndarray of shape (k_tgt, k_src)
        Laplacian commutativity weights.
    mu : tuple of 4 floats
        ``(μ_d, μ_l, μ_c, μ_o)``.
    ops_src, ops_tgt : ndarrays of shape (q, k_src, k_src) and (q, k_tgt, k_tgt), optional
        Descriptor commutativity operators.
    orient_src, orient_tgt : ndarrays of shape (r, k_src, k_src) and (r, k_tgt, k_tgt), optional
        Orientation operators.
    first_column : ndarray of shape (k_tgt,), optional
        The fixed ``C[:, 0]`` (None: free).
    """

    coeffs_src: NDArray[np.float64]
    coeffs_tgt: NDArray[np.float64]
    mask: NDArray[np.float64]
    mu: tuple[float, float, float, float]
    ops_src: NDArray[np.float64] | None = None
    ops_tgt: NDArray[np.float64] | None = None
    orient_src: NDArray[np.float64] | None = None
    orient_tgt: NDArray[np.float64] | None = None
    first_column: NDArray[np.float64] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(k_tgt, k_src)``."""
        return self.mask.shape

    def _pairs(self) -> list[tuple[float, NDArray, NDArray]]:
        out = []
        if self.mu[2] > 0 and self.ops_src is not None:
            out.append((self.mu[2], self.ops_src, self.ops_tgt))
        if self.mu[3] > 0 and self.orient_src is not None:
            out.append((self.mu[3], self.orient_src, self.orient_tgt))
        return out

    def energy_and_gradient(self, c: ArrayLike) -> tuple[float, NDArray[np.float64]]:
        """``E(C)`` and ``∂E/∂C`` (k_tgt, k_src) for ``C`` of shape (k_tgt, k_src)."""
        c = np.asarray(c, dtype=np.float64).reshape(self.shape)
        mu_d, mu_l = self.mu[0], self.mu[1]
        r = c @ self.coeffs_src - self.coeffs_tgt
        e = 0.5 * mu_d * np.sum(r * r) + 0.5 * mu_l * np.sum(self.mask * c * c)
        g = mu_d * r @ self.coeffs_src.T + mu_l * self.mask * c
        for mu, a, b in self._pairs():
            diff = np.matmul(c, a) - np.matmul(b, c)  # (q, k_tgt, k_src)
            e += 0.5 * mu * np.sum(diff * diff)
            g += mu * (np.einsum("qij,qkj->ik", diff, a) - np.einsum("qji,qjk->ik", b, diff))
        return float(e), g

    def energy(self, c: ArrayLike) -> float:
        """``E(C)`` for ``C`` of shape (k_tgt, k_src)."""
        return self.energy_and_gradient(c)[0]

    def solve(self, method: str = "auto", *, maxiter: int = 200) -> NDArray[np.float64]:
        """The minimiser ``C`` (k_tgt, k_src).

        ``"rows"``: per-row closed form (descriptor + Laplacian terms only); ``"exact"``: the
        dense normal equations of the whole quadratic; ``"lbfgs"``: scipy's L-BFGS-B from the
        per-row solution, ``maxiter`` iterations; ``"auto"``: rows when no commutativity or
        orientation term is active, else exact up to :data:`EXACT_MAX_UNKNOWNS` unknowns,
        else L-BFGS.
        """
        k2, k1 = self.shape
        if method == "auto":
            if not self._pairs():
                method = "rows"
            else:
                method = "exact" if k1 * k2 <= EXACT_MAX_UNKNOWNS else "lbfgs"
        if method == "rows":
            if self._pairs():
                raise ValueError("the per-row closed form ignores the commutativity terms; "
                                 "use method='exact' or 'lbfgs'")
            return self._solve_rows()
        if method == "exact":
            return self._solve_exact()
        if method == "lbfgs":
            return self._solve_lbfgs(maxiter)
        raise ValueError(f"method must be auto, rows, exact or lbfgs, got {method!r}")

    def _free(self) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Mask of free entries of C (k_tgt, k_src) and C with the fixed entries set."""
        free = np.ones(self.shape, dtype=bool)
        c = np.zeros(self.shape)
        if self.first_column is not None:
            free[:, 0] = False
            c[:, 0] = self.first_column
        return free, c

    def _solve_rows(self) -> NDArray[np.float64]:
        # Row i: (μ_d A Aᵀ + μ_l diag(mask_i)) c_i = μ_d A b_i, restricted to the free columns.
        mu_d, mu_l = self.mu[0], self.mu[1]
        a, b = self.coeffs_src, self.coeffs_tgt
        free, c = self._free()
        cols = free[0]
        af = a[cols]  # (k_f, p)
        rhs = mu_d * (b - c[:, ~cols] @ a[~cols]) @ af.T  # (k_tgt, k_f)
        lhs = np.broadcast_to(mu_d * af @ af.T, (len(b), len(af), len(af))).copy()
        idx = np.arange(len(af))
        lhs[:, idx, idx] += mu_l * self.mask[:, cols]
        c[:, cols] = np.linalg.solve(lhs, rhs[:, :, None])[:, :, 0]
        return c

    def hessian(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(H, g)`` with ``E(C) = ½ xᵀ H x − gᵀ x + const`` for ``x = C.ravel()`` (row-major).

        Returns
        -------
        H : ndarray of shape (k_tgt·k_src, k_tgt·k_src), float64
        g : ndarray of shape (k_tgt·k_src,), float64
        """
        k2, k1 = self.shape
        mu_d, mu_l = self.mu[0], self.mu[1]
        a, b = self.coeffs_src, self.coeffs_tgt
        h = mu_d * np.kron(np.eye(k2), a @ a.T)
        h[np.diag_indices_from(h)] += mu_l * self.mask.ravel()
        for mu, s, t in self._pairs():
            # ‖C S − T C‖² = xᵀ [I ⊗ S Sᵀ + (Σ TᵀT) ⊗ I − K − Kᵀ] x with K = Σ T ⊗ S
            kron = np.einsum("qab,qcd->acbd", t, s).reshape(k2 * k1, k2 * k1)
            h += mu * (np.kron(np.eye(k2), np.einsum("qij,qkj->ik", s, s))
                       + np.kron(np.einsum("qji,qjk->ik", t, t), np.eye(k1))
                       - kron - kron.T)
        return h, mu_d * (b @ a.T).ravel()

    def _solve_exact(self) -> NDArray[np.float64]:
        h, g = self.hessian()
        free, c = self._free()
        f = free.ravel()
        x = c.ravel()
        rhs = g[f] - h[np.ix_(f, ~f)] @ x[~f]
        x[f] = np.linalg.solve(h[np.ix_(f, f)], rhs)
        return x.reshape(self.shape)

    def _solve_lbfgs(self, maxiter: int) -> NDArray[np.float64]:
        free, c0 = self._free()
        start = self._solve_rows_ignoring_pairs()

        def fun(xf: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
            c = c0.copy()
            c[free] = xf
            e, g = self.energy_and_gradient(c)
            return e, g[free]

        from scipy.optimize import minimize  # only here: its import costs ~0.1 s

        res = minimize(fun, start[free], jac=True, method="L-BFGS-B",
                       options={"maxiter": maxiter, "ftol": 1e-14, "gtol": 1e-10})
        c = c0.copy()
        c[free] = res.x
        return c

    def _solve_rows_ignoring_pairs(self) -> NDArray[np.float64]:
        return replace(self, mu=(self.mu[0], self.mu[1], 0.0, 0.0))._solve_rows()


def _first_column(src: SpectralShape, tgt: SpectralShape, k_tgt: int) -> NDArray[np.float64]:
    # The constant function 1 has coefficient ±sqrt(area) on φ_0; mapping 1 to 1 fixes C[:, 0].
    col = np.zeros(k_tgt)
    sign = np.sign(src.evecs[0, 0] * tgt.evecs[0, 0]) or 1.0
    col[0] = sign * np.sqrt(tgt.area / src.area)
    return col


def fmap_problem(
    src: SpectralShape, tgt: SpectralShape, weights: FmapWeights = FmapWeights()
) -> FmapProblem:
    """The energy of the map ``src -> tgt`` (``C`` of shape ``(tgt.k, src.k)``)."""
    mask = laplacian_mask(src.evals[: src.k], tgt.evals[: tgt.k], weights.mask, weights.gamma)
    use_c = weights.commutativity > 0 and src.operators is not None and tgt.operators is not None
    use_o = (weights.orientation > 0 and src.orientation is not None
             and tgt.orientation is not None)
    w_c = weights.commutativity if use_c else 0.0
    w_o = weights.orientation if use_o else 0.0
    col = _first_column(src, tgt, tgt.k)
    base = FmapProblem(src.coeffs, tgt.coeffs, mask, (0.0, 0.0, 0.0, 0.0),
                       src.operators if use_c else None, tgt.operators if use_c else None,
                       src.orientation if use_o else None, tgt.orientation if use_o else None,
                       first_column=col)
    scale = 1.0
    if w_o > 0:
        eye = np.eye(tgt.k, src.k)
        others = weights.descriptor + weights.laplacian + w_c
        others = others if others > 0 else 1.0
        mu_others = (weights.descriptor / others, weights.laplacian / (others * mask.sum()),
                     w_c / others, 0.0)
        e_native = replace(base, mu=mu_others).energy(eye)
        e_orient = replace(base, mu=(0.0, 0.0, 0.0, 1.0)).energy(eye)
        if e_orient > 0:
            scale = e_native / e_orient
    total = weights.descriptor + weights.laplacian + w_c + w_o * scale
    if total <= 0:
        raise ValueError("at least one energy weight must be positive")
    mu = (weights.descriptor / total, weights.laplacian / (total * mask.sum()), w_c / total,
          w_o * scale / total)
    return replace(base, mu=mu)


# --------------------------------------------------------------------------------------------
# Point maps and ZoomOut
# --------------------------------------------------------------------------------------------


def nearest_rows(
    query: ArrayLike, reference: ArrayLike, *, method: str = "auto",
    dtype: type = np.float32,
) -> NDArray[np.int64]:
    """Index of the nearest ``reference`` row (Euclidean) for every ``query`` row.

    Parameters
    ----------
    query : ndarray of shape (q, d), float
    reference : ndarray of shape (n, d), float
    method : "kdtree" (scipy cKDTree), "brute" (blocked ‖x‖² − 2xy + ‖y‖²) or "auto" (the
        tree up to d = 8, where it is faster; brute force beyond, where a k-d tree visits
        most of its leaves)
    dtype : working precision of the brute-force distances (float32 by default: 3–5× faster
        than float64 on 5k × 5k points; only near-ties can resolve differently)

    Returns
    -------
    ndarray of shape (q,), int64
    """
    x = _f64(query, "query", 2)
    y = _f64(reference, "reference", 2)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"query {x.shape} and reference {y.shape} differ in dimension")
    if method == "auto":
        method = "kdtree" if x.shape[1] <= 8 else "brute"
    if method == "kdtree":
        return cKDTree(y).query(x, k=1)[1].astype(np.int64)
    if method != "brute":
        raise ValueError(f"method must be auto, kdtree or brute, got {method!r}")
    x, y = x.astype(dtype, copy=False), y.astype(dtype, copy=False)
    ysq = np.einsum("ij,ij->i", y, y)
    out = np.empty(len(x), dtype=np.int64)
    for lo in range(0, len(x), _NN_BLOCK):
        d = x[lo : lo + _NN_BLOCK] @ y.T
        d *= -2.0
        d += ysq[None, :]  # ‖x‖² is constant per row and does not change the argmin
        out[lo : lo + _NN_BLOCK] = np.argmin(d, axis=1)
    return out


def point_map(
    c: ArrayLike, evecs_src: ArrayLike, evecs_tgt: ArrayLike, *, adjoint: bool = False,
    method: str = "auto", dtype: type = np.float32,
) -> NDArray[np.int64]:
    """Vertex map ``target -> source`` from a functional map ``C`` (k_tgt, k_src).

    Nearest neighbours between the rows of ``Φ_tgt`` and of ``Φ_src Cᵀ`` (pyFM's default:
    both spectral embeddings aligned by ``C``, exact for an orthogonal ``C``), or with
    ``adjoint=True`` between ``Φ_tgt C`` and ``Φ_src`` (the pull-back ``Φ_tgt C ≈ Π Φ_src``).

    Parameters
    ----------
    c : ndarray of shape (k_tgt, k_src), float
    evecs_src : ndarray of shape (N_src, K_src ≥ k_src), float
    evecs_tgt : ndarray of shape (N_tgt, K_tgt ≥ k_tgt), float
    adjoint : see above
    method, dtype : nearest-neighbour backend and precision (:func:`nearest_rows`)

    Returns
    -------
    ndarray of shape (N_tgt,), int64: for every target vertex its source vertex
    """
    cm = _f64(c, "C", 2)
    k2, k1 = cm.shape
    ps = _f64(evecs_src, "evecs_src", 2)
    pt = _f64(evecs_tgt, "evecs_tgt", 2)
    if ps.shape[1] < k1 or pt.shape[1] < k2:
        raise ValueError(f"C {cm.shape} needs at least ({k2}, {k1}) eigenfunctions, "
                         f"got {pt.shape[1]} (target) and {ps.shape[1]} (source)")
    if adjoint:
        return nearest_rows(pt[:, :k2] @ cm, ps[:, :k1], method=method, dtype=dtype)
    return nearest_rows(pt[:, :k2], ps[:, :k1] @ cm.T, method=method, dtype=dtype)


def fmap_from_point_map(
    p2p_ts: ArrayLike, evecs_src: ArrayLike, evecs_tgt: ArrayLike, mass_tgt: ArrayLike
) -> NDArray[np.float64]:
    """``C = Φ_tgtᵀ M_tgt Π Φ_src`` (k_tgt, k_src) of a vertex map ``target -> source``.

    Parameters
    ----------
    p2p_ts : ndarray of shape (N_tgt,), int; source vertex of every target vertex
    evecs_src : ndarray of shape (N_src, k_src), float
    evecs_tgt : ndarray of shape (N_tgt, k_tgt), float; M_tgt-orthonormal
    mass_tgt : ndarray of shape (N_tgt,), float

    Returns
    -------
    ndarray of shape (k_tgt, k_src), float64
    """
    p = np.asarray(p2p_ts, dtype=np.int64)
    ps = _f64(evecs_src, "evecs_src", 2)
    pt = _f64(evecs_tgt, "evecs_tgt", 2)
    if p.shape != (pt.shape[0],):
        raise ValueError(f"p2p_ts must have shape ({pt.shape[0]},), got {p.shape}")
    return project(ps[p], pt, mass_tgt)


def zoomout(
    c: ArrayLike,
    evecs_src: ArrayLike,
    evecs_tgt: ArrayLike,
    mass_tgt: ArrayLike,
    *,
    k_final: int,
    step: int = 1,
    adjoint: bool = False,
    dtype: type = np.float32,
    return_history: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.int64]] | tuple[
    NDArray[np.float64], NDArray[np.int64], list[NDArray[np.int64]]
]:
    """ZoomOut (Melzi et al. 2019): from ``C`` (k0, k0) up to (k_final, k_final) by ``step``.

    Each iteration converts the current ``C`` to a point map (:func:`point_map`) and that map
    back to a functional map ``step`` larger (:func:`fmap_from_point_map`); the returned point
    map is the one of the final ``C`` (as pyFM's ``zoomout_refine(..., return_p2p=True)``).

    Parameters
    ----------
    c : ndarray of shape (k0_tgt, k0_src), float; the initial map ``source -> target``
    evecs_src : ndarray of shape (N_src, K ≥ k_final), float
    evecs_tgt : ndarray of shape (N_tgt, K ≥ k_final), float
    mass_tgt : ndarray of shape (N_tgt,), float
    k_final : final size (``k_final − k0`` a multiple of ``step``)
    step : size increase per iteration
    adjoint, dtype : point-map variant and nearest-neighbour precision (:func:`point_map`)
    return_history : also return the point map of every iteration (the initial map first)

    Returns
    -------
    C : ndarray of shape (k_final, k_final), float64
    p2p_ts : ndarray of shape (N_tgt,), int64
    history : list of ndarrays of shape (N_tgt,), int64 (only with ``return_history``)
    """
    cm = _f64(c, "C", 2)
    ps = _f64(evecs_src, "evecs_src", 2)
    pt = _f64(evecs_tgt, "evecs_tgt", 2)
    k2, k1 = cm.shape
    if step < 1 or (k_final - k1) % step or (k_final - k2) % step or k_final < max(k1, k2):
        raise ValueError(f"cannot grow C {cm.shape} to {k_final} in steps of {step}")
    if min(ps.shape[1], pt.shape[1]) < k_final:
        raise ValueError(f"k_final={k_final} exceeds the eigenfunctions given "
                         f"({ps.shape[1]} source, {pt.shape[1]} target)")
    history = []
    n_iter = (k_final - k1) // step
    for _ in range(n_iter):
        p2p = point_map(cm, ps, pt, adjoint=adjoint, dtype=dtype)
        history.append(p2p)
        k1, k2 = k1 + step, k2 + step
        cm = fmap_from_point_map(p2p, ps[:, :k1], pt[:, :k2], mass_tgt)
    p2p = point_map(cm, ps, pt, adjoint=adjoint, dtype=dtype)
    history.append(p2p)
    if return_history:
        return cm, p2p, history
    return cm, p2p


def zoomout_energy(
    p2p_ts: ArrayLike,
    evecs_src: ArrayLike,
    evecs_tgt: ArrayLike,
    mass_tgt: ArrayLike,
    ks: Sequence[int],
) -> float:
    """ZoomOut's objective Σ_{k ∈ ks} (1/k) ‖C_kᵀ C_k − I_k‖²_F of a point map.

    ``C_k = Φ_tgt[:, :k]ᵀ M_tgt Π Φ_src[:, :k]``: the map's functional map at size ``k``,
    orthogonal for an area-preserving map (Melzi et al. 2019, §4).

    Parameters
    ----------
    p2p_ts : ndarray of shape (N_tgt,), int
    evecs_src, evecs_tgt : ndarrays of shape (N_src, K), (N_tgt, K), float; K ≥ max(ks)
    mass_tgt : ndarray of shape (N_tgt,), float
    ks : sizes to sum over

    Returns
    -------
    float
    """
    kmax = max(ks)
    c = fmap_from_point_map(p2p_ts, _f64(evecs_src, "evecs_src", 2)[:, :kmax],
                            _f64(evecs_tgt, "evecs_tgt", 2)[:, :kmax], mass_tgt)
    total = 0.0
    for k in ks:
        ck = c[:k, :k]
        total += float(np.sum(np.square(ck.T @ ck - np.eye(k)))) / k
    return total


# --------------------------------------------------------------------------------------------
# One call: descriptors of X and Y -> vertex map X -> Y
# --------------------------------------------------------------------------------------------


SETTINGS_CONSTRAINTS = {
    "k": [Interval(int, 1, None)],
    "zoomout_to": [Interval(int, 1, None)],
    "zoomout_step": [Interval(int, 1, None)],
    "method": [Options(("auto", "rows", "exact", "lbfgs"))],
    "weights": [Satisfies(lambda w: isinstance(w, FmapWeights), "an FmapWeights",
                          examples=[{"descriptor": 1.0}])],
}


@dataclass(frozen=True)
class FmapSettings:
    """The axiomatic pipeline: a ``k × k`` map from descriptors, then optionally ZoomOut.

    Defaults follow pyFM's README example (``K=30``, ``w_descr=1, w_lap=1e-1, w_dcomm=1``,
    ZoomOut in steps of 5); ZoomOut stops at 100 (the cached bases hold 200).

    Attributes
    ----------
    k : functional map size from the descriptors
    weights : energy weights (:class:`FmapWeights`)
    zoomout_to : final ZoomOut size
    zoomout_step : ZoomOut step
    method : solver (:meth:`FmapProblem.solve`)
    """

    k: int = 30
    weights: FmapWeights = FmapWeights()
    zoomout_to: int = 100
    zoomout_step: int = 5
    method: str = "auto"

    def __post_init__(self) -> None:
        validate(vars(self), SETTINGS_CONSTRAINTS, "FmapSettings")


def match_shapes(
    shape_x: SpectralShape,
    shape_y: SpectralShape,
    *,
    weights: FmapWeights = FmapWeights(),
    zoomout_to: int | None = None,
    zoomout_step: int = 5,
    method: str = "auto",
    return_fmap: bool = False,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For every vertex of X its match on Y, by a functional map (optionally ZoomOut-refined).

    The map is solved from Y (source) to X (target), so that its point map runs X -> Y
    (the convention of :mod:`torch_awft.spectral.maps`).

    Parameters
    ----------
    shape_x, shape_y : :func:`spectral_shape` of X and Y (same descriptor channels)
    weights : energy weights
    zoomout_to : final ZoomOut size (None: no refinement); needs that many eigenfunctions
    zoomout_step : ZoomOut step
    method : solver (:meth:`FmapProblem.solve`)
    return_fmap : also return the functional map ``C_yx`` behind the point map

    Returns
    -------
    ndarray of shape (N_x,), int64
    C_yx : ndarray of shape (k_x, k_y), float64 (only with ``return_fmap``): the solved map,
        or ZoomOut's last one
    """
    if shape_x.coeffs.shape[1] != shape_y.coeffs.shape[1]:
        raise ValueError(f"descriptors differ in channels: {shape_x.coeffs.shape[1]} (X) and "
                         f"{shape_y.coeffs.shape[1]} (Y)")
    c_yx = fmap_problem(shape_y, shape_x, weights).solve(method)
    if zoomout_to is None:
        p2p = point_map(c_yx, shape_y.evecs, shape_x.evecs)
    else:
        c_yx, p2p = zoomout(c_yx, shape_y.evecs, shape_x.evecs, shape_x.mass,
                            k_final=zoomout_to, step=zoomout_step)
    return (p2p, c_yx) if return_fmap else p2p


register("FmapWeights", WEIGHTS_CONSTRAINTS, lambda name, value: FmapWeights(**{name: value}))
register("FmapSettings", SETTINGS_CONSTRAINTS,
         lambda name, value: FmapSettings(**{name: value}))
