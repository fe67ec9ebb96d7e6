"""The quadratic functional-map energy and its minimisers (closed form per row, dense normal
equations, L-BFGS), with the weights of its terms.

Layer spectral (numpy / scipy).  The energy is written out in :mod:`torch_awft.spectral.fmaps`;
its per-shape terms come from :mod:`torch_awft.spectral.operators`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._validation import Interval, Options, register, validate
from torch_awft.spectral.operators import SpectralShape, laplacian_mask

__all__ = [
    "EXACT_MAX_UNKNOWNS", "WEIGHTS_CONSTRAINTS", "FmapProblem", "FmapWeights", "fmap_problem",
]

#: Largest ``k_tgt · k_src`` for which :meth:`FmapProblem.solve` forms the dense normal
#: equations (2500 unknowns: a 50 MB matrix, about a second to factor).
EXACT_MAX_UNKNOWNS = 2500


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


register("FmapWeights", WEIGHTS_CONSTRAINTS, lambda name, value: FmapWeights(**{name: value}))
