"""Generalised eigenpairs of the (an)isotropic Laplacians (spec §7, §14.1 item 5).

Layer 2 (numpy/scipy only).  The stiffness ``W`` is **negative semidefinite** (sparse (N, N),
``W·1 = 0``), the mass ``A = diag(mass)`` lumped and positive.  The authors solve
``W φ = μ A φ`` with ``eigs(W, A, K, -1e-5)`` and keep ``λ = |μ|`` ascending with A-orthonormal
eigenvectors (``Φᵀ A Φ = I``).  These methods give the same pairs (to solver tolerance):

``"eigsh"``
    The parity baseline: ``scipy.sparse.linalg.eigsh(W, k, M=A, sigma, which="LM")`` (ARPACK
    shift-invert Lanczos) from a seeded start vector, then ``|μ|`` sorted.
``"dense"``
    LAPACK ``eigh`` of the dense symmetric ``A^{-1/2} (−W) A^{-1/2}``; for small N or k ≈ N.
``"fast"``
    Block Krylov (full CGS2 re-orthogonalisation as matrix products, Rayleigh–Ritz on the whole
    subspace) on ``C = A^{1/2} (−W − τA)^{-1} A^{1/2}`` with a shift ``τ`` placed *inside* the
    wanted range (about ``λ_{k/2}``, found by inertia counts), which halves the spread of the
    wanted spectrum seen by the Krylov space compared with ``τ ≈ 0``.  Convergence is judged on
    the Ritz residuals of ``C``; completeness (no eigenvalue missed in a cluster, no duplicate)
    is proved by a Sturm count: the number of negative pivots of a symmetric LDLᵀ of
    ``−W − xA`` equals the number of eigenvalues below ``x``.  The shift has 0.6k ± 0.03k
    eigenvalues below it (a power-law model of the count locates it), the guard pairs above ``λ_k``
    that only place the Sturm cut need a residual of 1e-6, new blocks are orthonormalised by
    CholQR2, and the vertices are renumbered by reverse Cuthill–McKee before SuperLU orders
    them (SuperLU's minimum-degree ordering is slow on some vertex orders: see :func:`_factor`).
``"fast-v1"``
    The same Krylov method as it was before (session 5: 0.6k ± 0.1k eigenvalues below the
    shift, guard pairs at the full tolerance, Householder QR, no renumbering): kept
    selectable, bit-identical to its earlier results.
    On FAUST (9 operators, K = 200) it needs 416–440 columns, 1–2 Rayleigh–Ritz checks and
    2–4 factorisations per operator where ``"fast"`` needs 416–424, 1 and 3–4: 3–20 % more
    time (``benchmarks/precompute_eigen.py``, benchmarks/RESULTS.md).

Every result is checked (finite, ascending, backward error of each pair, ``max|ΦᵀAΦ − I|``);
any failure, including ARPACK/LAPACK/SuperLU exceptions, is raised as
:class:`~torch_awft.errors.SolverError` with a one-line message naming ``source``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import reverse_cuthill_mckee
from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, eigsh, splu

from torch_awft._pool import process_pool
from torch_awft._progress import steps
from torch_awft.errors import SolverError

__all__ = ["DENSE_MAX_N", "METHODS", "eigenpairs", "eigenpairs_many"]

log = logging.getLogger(__name__)

METHODS = ("auto", "eigsh", "dense", "fast", "fast-v1")
DENSE_MAX_N = 1500
"""``"auto"`` uses the dense solver up to this many vertices (and whenever ``3k ≥ N``)."""

_ORTH_TOL = 1e-8  # max |ΦᵀAΦ − I| accepted
_BACKWARD_TOL = 1e-9  # max normwise backward error accepted
_GUARD = 4  # extra converged Ritz pairs beyond k required by the Krylov methods
_SHIFT_AT = 0.6  # the Krylov methods' shift τ sits near λ_{0.6k} (measured optimum on FAUST)


@dataclass(frozen=True)
class _Krylov:
    """Settings of a block Krylov method (``"fast"``, ``"fast-v1"``).

    block : block size b
    shift_tol : accepted ``|count(τ) − 0.6k|`` as a fraction of k
    check_at, step_at : first convergence check at ``check_at·k + 2b`` columns, then every
        ``step_at·k + b`` (both rounded up to whole blocks)
    cholqr : orthonormalise each new block by CholQR2 (two Cholesky passes, matrix products)
        instead of Householder QR
    power_law : locate the shift with a power-law model of the Sturm count (else linear)
    guard_tol : residual required of the guard pairs above the Sturm cut (they only locate
        the cut: the count there is exact); None: the solver's tol, like the returned pairs
    preorder : renumber the vertices by reverse Cuthill–McKee before SuperLU orders them
        (see :func:`_factor`)
    """

    block: int
    shift_tol: float
    check_at: float
    step_at: float
    cholqr: bool
    power_law: bool
    guard_tol: float | None
    preorder: bool = False


# The solver of session 5 ("fast" until then), kept selectable and bit-identical.
_FAST_V1 = _Krylov(block=8, shift_tol=0.1, check_at=2.0, step_at=0.06, cholqr=False,
                   power_law=False, guard_tol=None)
# The default: 0.6k ± 0.03k eigenvalues below the shift (± 0.1k costs up to 30 more columns,
# more than one more factorisation), found by a power-law count model; guard pairs at 1e-6 (8–16
# fewer columns); CholQR2 blocks; first check at the column count that usually suffices.
# The RCM preorder: SuperLU took 480 CPU-s to factor a 200k-vertex Loop-subdivided mesh in its
# file's vertex order and 2.7 s after RCM, for the same fill (benchmarks/RESULTS.md, #16 item 4).
_FAST = _Krylov(block=8, shift_tol=0.03, check_at=2.0, step_at=0.0, cholqr=True,
                power_law=True, guard_tol=1e-6, preorder=True)


@dataclass
class _Stats:
    """What the fast solver did (logged at DEBUG level)."""

    shift: float = 0.0
    factorisations: int = 0
    dim: int = 0
    checks: int = 0


def _fail(source: str, cause: str) -> SolverError:
    return SolverError(f"{source}: eigen-solve failed: {cause}")


def _check_inputs(stiffness, mass, k: int, source: str) -> tuple[sp.csr_matrix, NDArray]:
    """Validate and convert: W (N, N) csr float64, mass (N,) float64 > 0, 1 ≤ k ≤ N."""
    if not sp.issparse(stiffness):
        stiffness = sp.csr_matrix(np.asarray(stiffness, dtype=np.float64))
    W = sp.csr_matrix(stiffness, dtype=np.float64)
    a = np.asarray(mass, dtype=np.float64).reshape(-1)
    n = a.size
    if W.shape != (n, n):
        raise _fail(source, f"stiffness shape {W.shape} does not match mass of length {n}")
    if not np.all(np.isfinite(W.data)):
        raise _fail(source, "stiffness has non-finite entries")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise _fail(source, "mass must be finite and strictly positive")
    if abs(W - W.T).max() > 1e-10 * max(abs(W).max(), 1e-300):
        raise _fail(source, "stiffness is not symmetric")
    if n and W.diagonal().max() > 0:
        raise _fail(source, "stiffness has a positive diagonal entry (W must be negative "
                            "semidefinite)")
    if not 1 <= k <= n:
        raise _fail(source, f"k={k} eigenpairs requested, must be between 1 and N={n}")
    return W, a


def _sorted_pairs(mu: NDArray, vecs: NDArray) -> tuple[NDArray, NDArray]:
    """λ = |μ| ascending (stable sort), eigenvectors reordered the same way."""
    lam = np.abs(mu)
    order = np.argsort(lam, kind="stable")
    if np.array_equal(order, np.arange(lam.size)):
        return lam, vecs
    return lam[order], vecs[:, order]


def _solve_eigsh(W, a, k, sigma, seed):
    v0 = np.random.default_rng(seed).standard_normal(a.size)
    mu, vecs = eigsh(W, k=k, M=sp.diags(a), sigma=sigma, which="LM", v0=v0)
    return _sorted_pairs(mu, vecs)


def _solve_dense(W, a, k):
    d = 1.0 / np.sqrt(a)
    S = -(W.toarray() * d[:, None]) * d[None, :]
    lam, Y = sla.eigh(0.5 * (S + S.T), subset_by_index=[0, k - 1], driver="evr")
    return _sorted_pairs(lam, Y * d[:, None])


class _PermutedLU:
    """``splu`` of ``P M Pᵀ`` that solves with ``M`` (``perm``: the new order of the rows)."""

    def __init__(self, lu, perm: NDArray) -> None:
        self.lu, self.perm = lu, perm

    def solve(self, rhs: NDArray) -> NDArray:
        out = np.empty_like(rhs)
        out[self.perm] = self.lu.solve(np.asfortranarray(rhs[self.perm]))
        return out


def _preorder(K: sp.csr_matrix) -> NDArray:
    """Reverse Cuthill–McKee order of the pattern of ``K`` (that of every ``K − xA``)."""
    return reverse_cuthill_mckee(K, symmetric_mode=True)


def _factor(K: sp.csr_matrix, a: NDArray, x: float, perm: NDArray | None = None):
    """Symmetric-mode SuperLU of ``K − x·A`` and its inertia (eigenvalues of (K, A) below x).

    With diagonal pivoting and one symmetric ordering, ``P(K − xA)Pᵀ = L U`` with ``U = D Lᵀ``,
    so the signs of ``diag(U)`` give the inertia (Sylvester).  The count is None if SuperLU had
    to pivot off the diagonal.  With ``perm`` the matrix is first renumbered by it: SuperLU's
    minimum-degree ordering depends on the order it is given (ties are broken by index), and
    for some vertex orders (a Loop-subdivided mesh's, which appends the edge points) it makes
    a factorisation of the same fill 100× slower; the result is solved in the original order.
    """
    M = K - x * sp.diags(a)
    if perm is not None:
        M = M[perm][:, perm]
    lu = splu(M.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    count = None
    if np.array_equal(lu.perm_r, lu.perm_c):
        count = int(np.count_nonzero(lu.U.diagonal() < 0))
    return (lu if perm is None else _PermutedLU(lu, perm)), count


def _choose_shift(K, a, k, hint, stats, variant, perm=None):
    """Factor ``K − τA`` with τ ≈ λ_{0.6k} located by Sturm counts, from a Weyl-law start.

    ``variant.power_law``: model the count as ``N(τ) ∝ τ^p`` (p = 0.9 until two counts give
    their log–log slope), which lands within ± 0.03k of the target in 1–3 factorisations on the
    anisotropic FAUST operators; otherwise (``"fast-v1"``) ``N ∝ τ``.
    """
    target = _SHIFT_AT * k
    tau = hint if hint is not None and hint > 0 else 4.0 * math.pi * target / a.sum()
    seen = []  # (τ, count) with count > 0
    for attempt in range(8):
        lu, count = _factor(K, a, tau, perm)
        stats.factorisations += 1
        if count is None or abs(count - target) <= max(variant.shift_tol * k, 3) or attempt == 7:
            break
        if count == 0:
            tau *= 4.0
            continue
        if not variant.power_law:
            tau *= target / count
            continue
        seen.append((tau, count))
        p = 0.9
        if len(seen) >= 2:
            (t0, c0), (t1, c1) = seen[-2:]
            if c0 != c1:
                p = min(max(math.log(c1 / c0) / math.log(t1 / t0), 0.3), 2.0)
        tau *= (target / count) ** (1.0 / p)
    return tau, lu


def _cholqr2(X: NDArray) -> tuple[NDArray, NDArray] | None:
    """``X = q r`` by two CholQR passes (matrix products only); None if X is ill-conditioned."""
    r = None
    for _ in range(2):
        try:
            c = np.linalg.cholesky(X.T @ X).T  # upper triangular, X.T X = cᵀ c
        except np.linalg.LinAlgError:
            return None
        d = np.abs(np.diag(c))
        if d.min() <= 1e-6 * d.max():  # cond(X) ≳ 1e6: CholQR would lose digits
            return None
        X = sla.solve_triangular(c, X.T, trans="T", lower=False, check_finite=False).T
        r = c if r is None else c @ r
    return X, r


def _orthonormalise(P: NDArray, X: NDArray, rng, cholqr: bool = False
                    ) -> tuple[NDArray, NDArray, NDArray]:
    """Classical Gram–Schmidt of the block X against the orthonormal columns P, then QR.

    One pass, and a second ("twice is enough") only if it removed a large part of some
    column.  Returns (h, q, r) with ``X = P h + q r``; columns that X cannot span (breakdown)
    are replaced by random directions orthogonal to P (r is then ~0 there).  ``cholqr``:
    CholQR2 for the final QR when X is well conditioned (else Householder, as without it).
    """
    norm0 = np.linalg.norm(X, axis=0)
    h = P.T @ X
    X = X - P @ h
    if np.any(np.linalg.norm(X, axis=0) < 0.5 * norm0):
        h2 = P.T @ X
        X -= P @ h2
        h += h2
    qr = _cholqr2(X) if cholqr else None
    if qr is not None:
        return h, qr[0], qr[1]
    q, r = np.linalg.qr(X)
    weak = np.abs(np.diag(r)) <= 1e-12 * max(norm0.max(), 1e-300)
    if weak.any():
        basis = np.hstack([P, q[:, ~weak]])
        Z = rng.standard_normal((X.shape[0], int(weak.sum())))
        for _ in range(2):
            Z -= basis @ (basis.T @ Z)
        q[:, weak] = np.linalg.qr(Z)[0]
    return h, q, r


def _solve_fast(W, a, k, tol, seed, hint=None, variant: _Krylov = _FAST_V1):
    """Block Krylov–Rayleigh–Ritz with an interior shift and a Sturm-count completeness check."""
    n, b = a.size, variant.block
    K = (-W).tocsr()
    sq = np.sqrt(a)[:, None]
    stats = _Stats()
    perm = _preorder(K) if variant.preorder else None
    tau, lu = _choose_shift(K, a, k, hint, stats, variant, perm)
    stats.shift = tau

    want = min(k + _GUARD, n)
    m_max = min(n - b, b * math.ceil((4 * k + 16 * b) / b))
    m_check = min(m_max, b * math.ceil((variant.check_at * k + 2 * b) / b))
    step = b * math.ceil((variant.step_at * k + b) / b)
    rng = np.random.default_rng(seed)
    Q = np.empty((n, m_max + b), order="F")
    H = np.zeros((m_max + b, m_max))
    Q[:, :b] = np.linalg.qr(rng.standard_normal((n, b)))[0]
    j = 0
    while True:
        while j < m_check:  # extend the block Krylov space to m_check columns
            X = sq * lu.solve(np.asfortranarray(sq * Q[:, j:j + b]))
            # block Lanczos three-term step (uses C = Cᵀ), then full re-orthogonalisation
            local = np.zeros((2 * b, b))
            if j:
                local[:b] = H[j:j + b, j - b:j].T
                X -= Q[:, j - b:j] @ local[:b]
            local[b:] = Q[:, j:j + b].T @ X
            X -= Q[:, j:j + b] @ local[b:]
            h, q, r = _orthonormalise(Q[:, :j + b], X, rng, variant.cholqr)
            h[max(j - b, 0):j + b] += local[b if j == 0 else 0:]
            H[:j + b, j:j + b] = h
            Q[:, j + b:j + 2 * b] = q
            H[j + b:j + 2 * b, j:j + b] = r
            j += b
        stats.dim, stats.checks = j, stats.checks + 1
        theta, Z = np.linalg.eigh(0.5 * (H[:j, :j] + H[:j, :j].T))
        resid = np.linalg.norm(H[j:j + b, j - b:j] @ Z[j - b:j], axis=0) / np.abs(theta)
        lam = 1.0 / theta + tau
        order = np.argsort(lam)[:want]
        # the k returned pairs need tol; the guard pairs above them only place the Sturm cut
        limit = np.full(order.size, tol)
        limit[k:] = variant.guard_tol or tol
        done = bool(np.all(resid[order] <= limit))
        if done:
            # Sturm count in the first clear gap at or after λ_k proves completeness.
            ls = lam[order]
            gaps = np.flatnonzero(np.diff(ls[k - 1:]) > 1e-6 * np.abs(ls[k:]))
            if gaps.size == 0:  # a cluster straddles λ_k: ask for more converged pairs
                want, done = min(want + b, j - 1), False
            else:
                cut = k + int(gaps[0])  # ls[:cut] lie below the gap
                x = 0.5 * (ls[cut - 1] + ls[cut])
            if done and cut > k and np.any(resid[order[k:cut]] > tol):
                done = False  # a cluster straddles λ_k: all pairs below the cut need tol
            elif done:
                count = _factor(K, a, x, perm)[1]
                stats.factorisations += 1
                if count is None:
                    log.warning("Sturm count unavailable (off-diagonal pivot); completeness of "
                                "the fast eigen-solve is not proved")
                elif count < cut:
                    raise RuntimeError(f"{cut} Ritz values below {x:.6g} but the Sturm count "
                                       f"is {count} (duplicated eigenpair)")
                elif count > cut:
                    log.debug("Sturm count %d > %d Ritz values: extending", count, cut)
                    done = False
        if done:
            break
        if j >= m_max:
            raise RuntimeError(f"fast solver did not converge in a {j}-dimensional Krylov space")
        m_check = min(m_max, j + step)
    sel = order[:k]
    Y = Q[:, :j] @ Z[:, sel]
    log.debug("fast eigen-solve (b=%d): N=%d k=%d shift=%.6g dim=%d checks=%d "
              "factorisations=%d", b, n, k, stats.shift, stats.dim, stats.checks,
              stats.factorisations)
    return _sorted_pairs(lam[sel], Y / sq)


def _verify(W, a, evals, evecs, k, source, method):
    """Finite, ascending, A-orthonormal, small normwise backward error; else SolverError."""
    if evals.shape != (k,) or evecs.shape != (a.size, k):
        raise _fail(source, f"{method} returned shapes {evals.shape}, {evecs.shape}")
    if not (np.all(np.isfinite(evals)) and np.all(np.isfinite(evecs))):
        raise _fail(source, f"{method} returned non-finite values")
    if np.any(np.diff(evals) < 0):
        raise _fail(source, f"{method} eigenvalues are not ascending")
    scaled = np.sqrt(a)[:, None] * evecs
    gram = scaled.T @ scaled  # one symmetric rank-k product (BLAS syrk)
    orth = float(np.abs(gram - np.eye(k)).max())
    if orth > _ORTH_TOL:
        raise _fail(source, f"{method} eigenvectors not A-orthonormal (max|ΦᵀAΦ−I|={orth:.2e})")
    R = W @ evecs + (a[:, None] * evecs) * evals  # W φ − μ A φ with μ = −λ
    scale = (sp.linalg.norm(W, 1) + evals * a.max()) * np.linalg.norm(evecs, axis=0)
    back = float((np.linalg.norm(R, axis=0) / scale).max())
    if not back <= _BACKWARD_TOL:
        raise _fail(source, f"{method} residual too large (backward error {back:.2e})")
    log.debug("%s: %s eigen-solve verified: backward error %.1e, orthonormality %.1e",
              source, method, back, orth)


def eigenpairs(
    stiffness,
    mass,
    k: int = 200,
    *,
    method: str = "auto",
    sigma: float = -1e-5,
    tol: float = 1e-10,
    seed: int = 0,
    source: str = "<array>",
    shift_hint: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ``k`` eigenpairs of smallest ``|μ|`` of ``W φ = μ A φ``, as ``λ = |μ|`` ascending.

    Parameters
    ----------
    stiffness : (N, N) scipy sparse (or dense) float, symmetric negative semidefinite ``W``
    mass : (N,) float, diagonal of the lumped mass ``A`` (strictly positive)
    k : number of eigenpairs, ``1 ≤ k ≤ N``
    method : ``"auto"`` (``"dense"`` if ``N ≤ DENSE_MAX_N`` or ``3k ≥ N``, else ``"fast"``),
        ``"eigsh"`` (ARPACK parity baseline), ``"dense"``, ``"fast"`` or ``"fast-v1"`` (the
        fast method's earlier settings; module docstring)
    sigma : shift of ``"eigsh"`` (authors: −1e-5, absolute); the fast method picks its own
    tol : relative Ritz-residual tolerance of the returned pairs of ``"fast"``/``"fast-v1"``
        (``‖Cy − θy‖ ≤ tol·|θ|``)
    seed : seed of the start vector(s) (``np.random.default_rng(seed)``)
    source : name of the shape in error messages
    shift_hint : optional estimate of ``λ_{0.6k}`` for ``"fast"``/``"fast-v1"`` (saves
        factorisations)

    Returns
    -------
    evals : (k,) float64, ascending, ``≥ 0`` (``λ₁ ≈ 0`` for the constant null mode)
    evecs : (N, k) float64, ``evecs.T @ (mass[:, None] * evecs) ≈ I``, arbitrary signs

    Raises
    ------
    SolverError
        bad input (shapes, non-finite, non-positive mass, asymmetric W, k outside [1, N]), a
        solver exception (ARPACK non-convergence, singular factorisation, ...) or a result that
        fails the residual/orthonormality checks.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    W, a = _check_inputs(stiffness, mass, k, source)
    n = a.size
    if method == "auto":
        method = "dense" if n <= DENSE_MAX_N or 3 * k >= n else "fast"
    if method in ("eigsh", "fast", "fast-v1") and k >= n - 1:
        raise _fail(source, f"method {method!r} needs k < N-1 (k={k}, N={n}); use 'dense'")
    try:
        if method == "dense":
            evals, evecs = _solve_dense(W, a, k)
        elif method == "eigsh":
            evals, evecs = _solve_eigsh(W, a, k, sigma, seed)
        elif method == "fast-v1":
            evals, evecs = _solve_fast(W, a, k, tol, seed, shift_hint, _FAST_V1)
        else:
            evals, evecs = _solve_fast(W, a, k, tol, seed, shift_hint, _FAST)
    except SolverError:
        raise
    except ArpackNoConvergence as exc:
        raise _fail(source, f"ARPACK did not converge ({len(exc.eigenvalues)} of {k} pairs)") \
            from None
    except (ArpackError, RuntimeError, ValueError, np.linalg.LinAlgError, MemoryError) as exc:
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise _fail(source, f"{method}: {msg}") from None
    _verify(W, a, evals, evecs, k, source, method)
    return evals, evecs


def _worker(args):
    """Process-pool task: one eigen-solve on one BLAS thread."""
    from threadpoolctl import threadpool_limits

    stiffness, mass, k, kwargs = args
    with threadpool_limits(1):
        return eigenpairs(stiffness, mass, k, **kwargs)


def solves_label(source: str) -> str:
    """The progress label of one shape's eigen-solves (one step per operator), whichever
    path solves them."""
    return f"{source}: eigen-solves"


def eigenpairs_many(
    stiffnesses: list,
    mass,
    k: int = 200,
    *,
    method: str = "auto",
    jobs: int = 1,
    sources: list[str] | None = None,
    **kwargs,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """:func:`eigenpairs` of several stiffness matrices of one shape (same ``mass``).

    Parameters
    ----------
    stiffnesses : list of (N, N) sparse NSD ``W`` (e.g. isotropic + anisotropic operators)
    mass : (N,) float64 lumped mass shared by all
    k, method : as in :func:`eigenpairs`; other keyword arguments are passed on
    jobs : worker processes (``"forkserver"``/``"spawn"`` context, one BLAS thread each);
        ``1`` solves in this process.  Every solve is independent and seeded identically, so
        the results do not depend on ``jobs`` (bit-identical when this process also runs on
        one BLAS thread).
    sources : names for error messages (default ``"<array>[i]"``)

    Returns
    -------
    list of ``(evals (k,) float64, evecs (N, k) float64)``, in the order of ``stiffnesses``.
    """
    names = sources or [f"<array>[{i}]" for i in range(len(stiffnesses))]
    if len(names) != len(stiffnesses):
        raise ValueError("sources and stiffnesses differ in length")
    tasks = [(W, mass, k, dict(kwargs, method=method, source=s))
             for W, s in zip(stiffnesses, names, strict=True)]
    jobs = max(1, min(int(jobs), len(tasks)))
    desc = solves_label(names[0].split(" [")[0])
    if jobs == 1:
        return [eigenpairs(W, m, kk, **kw)
                for W, m, kk, kw in steps(tasks, desc=desc, unit="operator")]
    with process_pool(jobs) as pool:  # results arrive in order: one step per operator
        return list(steps(pool.map(_worker, tasks), total=len(tasks), desc=desc,
                          unit="operator"))
