"""The ℓ2 consensus objective and its solver by pairwise mass exchange.

Protocols §1.2 steps 4–5.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.blas import dger

from torch_awft._progress import phase
from torch_awft._validation import (
    register,
    validate,
)
from torch_awft.apps.segmentation._options import _BLOCK_ELEMENTS, SOLVER_CONSTRAINTS
from torch_awft.apps.segmentation.atoms import CoAssociation

__all__ = ["SolverResult", "consensus_objective", "solve_consensus"]

log = logging.getLogger(__name__)


def _blocks(n: int) -> list[slice]:
    step = max(1, _BLOCK_ELEMENTS // max(n, 1))
    return [slice(s, min(s + step, n)) for s in range(0, n, step)]


def consensus_objective(
    y: ArrayLike, coassoc: CoAssociation, weights: ArrayLike
) -> float:
    """The ℓ2 consensus objective ``J(Y)`` of protocols §1.2 step 4, computed exactly.

    Parameters
    ----------
    y : (K, n) float, columns on the simplex
    coassoc : CoAssociation of the ``n`` atoms
    weights : (n,) float, atom weights ``w`` (``N_ij = w_i w_j``)

    Returns
    -------
    float, ``Σ_{i≠j} w_i w_j (y_iᵀy_j − c̄_ij)² − Σ_i w_i² ‖y_i‖²`` (``c̄_ii = 1``).
    Cost O(n²K) in blocks of rows.
    """
    y = np.asarray(y, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    n = y.shape[1]
    total = 0.0
    for b in _blocks(n):
        p = y[:, b].T @ y  # (B, n)
        e = p - coassoc.block(b)
        e *= e
        e *= w[b, None] * w[None, :]
        r = np.arange(b.start, b.stop)
        e[r - b.start, r] = 0.0
        total += float(e.sum())
    return total - float(np.sum(w * w * np.einsum("kn,kn->n", y, y)))


def _gradient_and_objective(
    y: NDArray, coassoc: CoAssociation, w: NDArray
) -> tuple[NDArray, float]:
    """``(G, J)`` in one pass over the co-association blocks (each block is read and
    converted once; the values equal :func:`consensus_objective` and the gradient exactly).

    ``G = −Y A`` with ``A_ij = w_i w_j (y_iᵀy_j − c̄_ij)``, ``A_ii = −½ w_i²``; (K, n).
    """
    n = y.shape[1]
    g = np.empty_like(y)
    total = 0.0
    for b in _blocks(n):
        e = y[:, b].T @ y
        e -= coassoc.block(b)
        ww = w[b, None] * w[None, :]
        r = np.arange(b.start, b.stop)
        sq = e * e
        sq *= ww
        sq[r - b.start, r] = 0.0
        total += float(sq.sum())
        e *= ww
        e[r - b.start, r] = -0.5 * w[b] ** 2
        g[:, b] = -(y @ e.T)
    return g, total - float(np.sum(w * w * np.einsum("kn,kn->n", y, y)))


@dataclass
class SolverResult:
    """Output of :func:`solve_consensus`.

    Attributes
    ----------
    y : (K, n) float64, soft assignments of the atoms, each column on the simplex
    objective : (n_iter + 1,) float64, ``J`` before the first and after every iteration
        (incremental ``J − 4γα + 2hα²``; re-anchored to the exact value at each refresh)
    gamma : (n_iter,) float64, the KKT violation ``γ`` of each iteration
    n_iter : iterations taken (steps for ``mode="batched"``)
    converged : whether ``γ ≤ tol`` was reached before ``max_iter``
    objective_exact : exact ``J`` of the final ``y``
    visited : (n,) bool, atoms whose column was updated at least once (an atom never visited
        keeps its near-uniform start, so its hard label is decided by the start's noise)
    """

    y: NDArray[np.float64]
    objective: NDArray[np.float64]
    gamma: NDArray[np.float64]
    n_iter: int
    converged: bool
    objective_exact: float
    visited: NDArray[np.bool_]


def solve_consensus(
    coassoc: CoAssociation,
    weights: ArrayLike,
    n_clusters: int,
    *,
    seed: int | np.random.SeedSequence | np.random.Generator | None = 0,
    y0: ArrayLike | None = None,
    tol: float = 1e-7,
    max_iter: int = 100_000,
    mode: str = "sequential",
    batch_size: int = 64,
    refresh_every: int = 10_000,
) -> SolverResult:
    """Minimise the ℓ2 consensus objective by pairwise mass exchange (protocols §1.2 step 5).

    Each iteration takes, over all atoms ``i``, ``u_i = argmax_u G_ui``, ``v_i = argmin`` of
    ``G_·i`` over the support of ``y_i`` and ``γ_i = G_{u_i i} − G_{v_i i}``; the atom of largest
    ``γ`` moves mass ``α`` from ``v`` to ``u`` with the exact minimiser along that line. Cost
    O(nK) per iteration; the O(n²K) gradient is formed once and refreshed every
    ``refresh_every`` iterations against round-off drift.

    Parameters
    ----------
    coassoc : CoAssociation of the ``n`` atoms
    weights : (n,) float > 0, atom weights
    n_clusters : K, rows of ``Y``
    seed : seed of the initialisation ``(U + 1000) / colsum``, ``U`` uniform in ``[-1, 1]``
    y0 : (K, n) optional start (columns are projected onto the simplex by clipping and
        renormalising)
    tol : stop when ``γ ≤ tol`` (reference 1e-7)
    max_iter : iteration cap (reference 1e5)
    mode : ``"sequential"`` (reference) or ``"batched"`` (see the module docstring)
    batch_size : atoms per selection in ``"batched"`` mode
    refresh_every : recompute ``G`` (and re-anchor ``J``) every so many iterations; 0 = never

    Returns
    -------
    SolverResult
    """
    validate({"n_clusters": n_clusters, "tol": tol, "max_iter": max_iter, "mode": mode,
              "batch_size": batch_size, "refresh_every": refresh_every}, SOLVER_CONSTRAINTS,
             "solve_consensus")
    w = np.asarray(weights, dtype=np.float64)
    n = coassoc.n
    k = int(n_clusters)
    if w.shape != (n,) or not np.all(w > 0):
        raise ValueError(f"weights must be ({n},) and positive")
    if y0 is None:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        y = rng.uniform(-1.0, 1.0, size=(k, n)) + 1000.0
    else:
        y = np.clip(np.array(y0, dtype=np.float64), 0.0, None)
        if y.shape != (k, n) or np.any(y.sum(axis=0) <= 0):
            raise ValueError(f"y0 must be ({k}, {n}) with a positive mass in every column")
    y /= y.sum(axis=0, keepdims=True)
    y = np.ascontiguousarray(y)

    g, j_cur = _gradient_and_objective(y, coassoc, w)
    obj = np.empty(max_iter + 1)
    gam_hist = np.empty(max_iter)
    obj[0] = j_cur
    pen = np.where(y > 0, 0.0, np.inf)  # +inf off the support (for the argmin over it)
    buf = np.empty_like(y)
    w2 = w * w
    converged = False
    it = 0
    queue: list[int] = []
    visited = np.zeros(n, dtype=bool)

    inv_t = 1.0 / coassoc.n_runs

    def step(i: int, u: int, v: int, gam: float) -> float:
        # Exact line search along y_i + α(e_u − e_v), then the O(nK) updates of G.
        wi = w[i]
        d = y[u] - y[v]  # (n,)  Y_uj − Y_vj
        wd = w * d
        h = wi * (float(np.dot(wd, d)) - wd[i] * d[i]) - w2[i]
        yv = y[v, i]
        alpha = yv if h <= 0 else min(gam / h, yv)
        dj = -4.0 * gam * alpha + 2.0 * h * alpha * alpha
        da = (alpha * wi) * wd  # δA_ij = α w_i w_j (Y_uj − Y_vj), j ≠ i
        da[i] = 0.0
        yi_old = y[:, i].copy()
        y[u, i] += alpha
        if alpha >= yv:
            y[v, i] = 0.0
            pen[v, i] = np.inf
        else:
            y[v, i] -= alpha
        pen[u, i] = 0.0
        # b = A_i· / w_i with A_ij = w_i w_j (y_iᵀy_j − c̄_ij), A_ii = −½ w_i²
        b = y[:, i] @ y
        b -= coassoc.counts[i] * inv_t
        b *= w
        b[i] = -0.5 * wi
        dger(-1.0, da, yi_old, a=g.T, overwrite_a=1)  # G −= y_i,old ⊗ δA_i·, in place
        t = (alpha * wi) * b
        g[u] -= t
        g[v] += t
        g[:, i] = -wi * (y @ b)
        return dj

    last_refresh = 0
    while it < max_iter:
        if refresh_every and it and it % refresh_every == 0 and it != last_refresh:
            last_refresh = it
            g, j_cur = _gradient_and_objective(y, coassoc, w)
            obj[it] = j_cur
            phase("consensus solver: %d of at most %d iterations, objective %.6g", it,
                  max_iter, j_cur)
        if mode == "sequential":
            np.add(g, pen, out=buf)
            gam_all = g.max(axis=0) - buf.min(axis=0)
            i = int(np.argmax(gam_all))
            gam = float(gam_all[i])
            if not gam > tol:
                converged = True
                break
            u = int(np.argmax(g[:, i]))
            v = int(np.argmin(g[:, i] + pen[:, i]))
        else:
            if not queue:
                np.add(g, pen, out=buf)
                gam_all = g.max(axis=0) - buf.min(axis=0)
                nb = min(batch_size, n)
                top = np.argpartition(-gam_all, nb - 1)[:nb] if nb < n else np.arange(n)
                top = top[np.argsort(-gam_all[top], kind="stable")]
                if not gam_all[top[0]] > tol:
                    converged = True
                    break
                queue = [int(t) for t in top[::-1]]
            i = queue.pop()
            col = g[:, i]
            u = int(np.argmax(col))
            v = int(np.argmin(col + pen[:, i]))
            gam = float(col[u] - col[v])
            if not gam > tol:
                continue
        gam_hist[it] = gam
        visited[i] = True
        j_cur += step(i, u, v, gam)
        it += 1
        obj[it] = j_cur
    if not converged and it >= max_iter > 0:
        log.warning("consensus solver did not converge: max_iter=%d reached (last gamma %.3g "
                    "> tol %.3g); raise max_iter (segment --max-iter) or tol", max_iter,
                    gam_hist[it - 1] if it else float("nan"), tol)
    return SolverResult(
        y=y,
        objective=obj[: it + 1].copy(),
        gamma=gam_hist[:it].copy(),
        n_iter=it,
        converged=converged,
        objective_exact=consensus_objective(y, coassoc, w),
        visited=visited,
    )


register("solve_consensus", SOLVER_CONSTRAINTS,
         lambda name, value: solve_consensus(None, None, **{"n_clusters": 2, name: value}))
