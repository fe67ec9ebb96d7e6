"""Window neighbourhoods, local maxima, non-maximum suppression and the map normalisation ``N(·)``
(steps 3–4 of :mod:`torch_awft.apps.saliency`).

The per-point windows are never formed as an N×N matrix: a vertex can only be a local maximum
if it beats every 1-ring neighbour that is *certainly* in its window (Cauchy–Schwarz bound
``|g_ξ(y)| ≤ (g_ξ(ξ) max_z g_z(z))^{1/2}``), and only those candidates (above the map's
threshold) get their full window row, in bounded chunks. The result is exact.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.apps.saliency._options import Reading
from torch_awft.eval.saliency import MeshGeodesics

__all__ = ["non_maximum_suppression", "normalize_map", "window_local_maxima", "window_spectrum"]

log = logging.getLogger(__name__)


_CHUNK_ELEMENTS = 2**22  # elements of the largest (rows × N) window block (32 MB in float64)


def window_spectrum(evals: ArrayLike, area: float, tau: float | ArrayLike) -> NDArray[np.float64]:
    """``ĝ_k = exp(−τ S |λ_k − λ_1|)``: ``(K,)`` for a scalar τ, ``(K, T)`` for T values."""
    lam = np.asarray(evals, dtype=np.float64)
    d = np.abs(lam - lam[0])
    t = np.asarray(tau, dtype=np.float64)
    if t.ndim == 0:
        return np.exp(-float(t) * area * d)
    return np.exp(-np.outer(d, t) * area)


def window_local_maxima(
    values: ArrayLike,
    evecs: ArrayLike,
    window: ArrayLike,
    edges: ArrayLike,
    *,
    level: float = 0.5,
    min_value: float | None = None,
    reading: Reading = "support",
    chunk_elements: int = _CHUNK_ELEMENTS,
    operator_cache: dict[str, Any] | None = None,
) -> NDArray[np.int64]:
    """Local maxima of a map with each vertex's own translated window as neighbourhood.

    ``W(ξ) = {y : |g_ξ(y)| ≥ level·max_z |g_ξ(z)|}``, ``g_ξ(y) = Σ_k ĝ_k φ_k(ξ) φ_k(y)``.

    Parameters
    ----------
    values : (N,) float64
        The map P.
    evecs : (N, K) float32 or float64
        Eigenvectors φ of the map's operator.
    window : (K,) float64
        The spectral window ĝ (:func:`window_spectrum`).
    edges : (E, 2) int
        Undirected mesh edges (for the exact 1-ring pre-filter).
    level : float
        Fraction of the window maximum that bounds the neighbourhood (0.5 = half maximum).
    min_value : float, optional
        Only maxima with ``P > min_value`` are returned (and searched for).
    reading : {"support", "argmax"}
        ``"support"`` (default): ξ is a maximum when it beats every y ∈ W(ξ) (ties: lowest
        index). ``"argmax"``: the set of arg-maxes of P over W(ξ) for every ξ (costs O(N² K);
        every vertex's window row is formed, in chunks).
    chunk_elements : int
        Bound on the elements of one block of window rows (memory).
    operator_cache : dict, optional
        Reused across calls with the same ``evecs`` and ``edges`` (several τ of one operator):
        holds ``φ²`` (N, K) and the edge products ``φ_i φ_j`` (E, K) in the dtype of evecs.

    Returns
    -------
    (L,) int64
        Vertex ids, sorted by decreasing value (ties: lower index first).
    """
    v = np.asarray(values, dtype=np.float64)
    phi = np.asarray(evecs)
    gh = np.asarray(window, dtype=np.float64)
    n = v.shape[0]
    if phi.shape[0] != n or gh.shape != (phi.shape[1],):
        raise ValueError(f"evecs {phi.shape}, window {gh.shape} and values {v.shape} disagree")
    if not 0.0 < level <= 1.0:
        raise ValueError(f"level must be in (0, 1], got {level}")
    lo = -np.inf if min_value is None else float(min_value)
    phi_g = phi * gh.astype(phi.dtype)[None, :]  # rows of the translated windows (unnormalised)
    # rank 0 = highest value (ties: lower index first); window columns in rank order, so the
    # first column of a row's neighbourhood is its best vertex
    order = np.lexsort((np.arange(n), -v))
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    phi_t = np.ascontiguousarray(phi[order].T)  # (K, N), columns by rank
    rows_per = max(1, int(chunk_elements) // max(1, n))

    def best_in_window(c: NDArray[np.int64]) -> NDArray[np.int64]:
        """Rank of the best vertex of W(ξ) for each ξ in ``c``."""
        a = phi_g[c] @ phi_t  # (n_c, N)
        np.abs(a, out=a)
        mask = a >= (level * a.max(axis=1, keepdims=True))
        return np.argmax(mask, axis=1)

    if reading == "argmax":
        won = np.zeros(n, dtype=bool)
        for s in range(0, n, rows_per):
            won[order[best_in_window(np.arange(s, min(n, s + rows_per)))]] = True
        out = np.nonzero(won & (v > lo))[0]
        return out[np.argsort(rank[out])].astype(np.int64)
    if reading != "support":
        raise ValueError(f"reading must be 'support' or 'argmax', got {reading!r}")

    # Stage 1: exact pre-filter on the 1-ring. g is a PSD kernel, so
    # |g_ξ(z)| ≤ sqrt(g_ξ(ξ) g_z(z)) = sqrt(D(ξ) D(z)), hence
    # M(ξ) := max_z |g_ξ(z)| ≤ sqrt(D(ξ) max D) =: U(ξ); a neighbour y with
    # |g_ξ(y)| ≥ level·U(ξ) is certainly in W(ξ) and kills ξ when it ranks higher.
    # Stage 1b tightens U for the survivors: with H the 10 % of vertices of largest D and
    # t = max D outside H, M(ξ) ≤ max(sqrt(D(ξ) t), max_{z∈H} |g_ξ(z)|).
    cand = v > lo
    e = np.asarray(edges, dtype=np.int64)
    if e.size:
        cache = operator_cache if operator_cache is not None else {}
        if "phi_sq" not in cache:  # in the dtype of evecs, like the window rows of stage 2
            cache["phi_sq"] = phi * phi
            cache["edge_prod"] = phi[e[:, 0]] * phi[e[:, 1]]
        ghw = gh.astype(phi.dtype)
        diag = np.maximum(cache["phi_sq"] @ ghw, 0.0).astype(np.float64)  # D = g_ξ(ξ) ≥ 0
        u = np.sqrt(diag * float(diag.max()))
        gij = np.abs(cache["edge_prod"] @ ghw).astype(np.float64)  # (E,) g_i(j) = g_j(i)

        def prune(bound: NDArray[np.float64]) -> None:
            for a, b in ((e[:, 0], e[:, 1]), (e[:, 1], e[:, 0])):
                kill = (gij >= level * bound[a]) & (rank[b] < rank[a])
                cand[a[kill]] = False

        prune(u)
        ids = np.nonzero(cand)[0]
        if ids.size > 64 and n > 64:
            hi_set = np.argsort(diag)[-max(1, n // 10) :]
            t_out = float(np.delete(diag, hi_set).max()) if hi_set.size < n else 0.0
            phi_h = np.ascontiguousarray(phi[hi_set].T)  # (K, |H|)
            rows_h = max(1, int(chunk_elements) // max(1, hi_set.size))
            u2 = u.copy()
            for s in range(0, ids.size, rows_h):
                c = ids[s : s + rows_h]
                mh = np.abs(phi_g[c] @ phi_h).max(axis=1)
                u2[c] = np.minimum(u[c], np.maximum(np.sqrt(diag[c] * t_out), mh))
            prune(u2)
    ids = np.nonzero(cand)[0]
    # Stage 2: full window rows of the remaining candidates only.
    keep = np.zeros(ids.size, dtype=bool)
    for s in range(0, ids.size, rows_per):
        c = ids[s : s + rows_per]
        keep[s : s + c.size] = best_in_window(c) >= rank[c]
    out = ids[keep]
    log.debug("window maxima: %d candidates after the 1-ring filter, %d maxima", ids.size, out.size)
    return out[np.argsort(rank[out])].astype(np.int64)


def non_maximum_suppression(
    candidates: ArrayLike,
    scores: ArrayLike,
    geodesics: MeshGeodesics,
    radius: float,
) -> NDArray[np.int64]:
    """Greedy geodesic non-maximum suppression (protocols §2.1).

    Candidates are visited by decreasing score (ties: lower vertex id); one is accepted when
    its geodesic distance to every accepted point is more than ``radius`` (absolute).

    Parameters
    ----------
    candidates : (C,) int
        Vertex ids.
    scores : (N,) float64
        Score of every vertex (indexed by the candidate ids).
    geodesics : MeshGeodesics
    radius : float

    Returns
    -------
    (P,) int64, accepted ids, strongest first
    """
    c = np.unique(np.asarray(candidates, dtype=np.int64))
    sc = np.asarray(scores, dtype=np.float64)
    if c.size == 0:
        return c
    c = c[np.lexsort((c, -sc[c]))]
    if radius <= 0:
        return c
    alive = np.ones(c.size, dtype=bool)
    out = []
    for i in range(c.size):
        if not alive[i]:
            continue
        out.append(c[i])
        d = geodesics.distances([c[i]], limit=radius)[0]
        alive &= ~(d[c] <= radius)
    return np.asarray(out, dtype=np.int64)


def normalize_map(
    values: ArrayLike,
    maxima: ArrayLike,
    *,
    m0: float = 1.0,
    threshold: float = 0.1,
    include_global_max: bool = False,
) -> tuple[NDArray[np.float64], float]:
    """The map normalisation ``N(·)`` of Itti, Koch, Niebur 1998 (protocols §2.1).

    Parameters
    ----------
    values : (N,) float64
        The map s.
    maxima : (L,) int
        Its local maxima (vertex ids), e.g. from :func:`window_local_maxima`.
    m0 : float
        Target range ``[0, M0]``.
    threshold : float
        Local maxima count only above ``threshold·M0``.
    include_global_max : bool
        Include the global maximum in the mean ``m̄`` (SaliencyToolbox) instead of excluding
        it (Itti, Lee; default).

    Returns
    -------
    normalised : (N,) float64
        ``s̃ (M0 − m̄)²`` (factor ``M0²`` when there is no other local maximum; all zeros for a
        constant map).
    factor : float
        The factor ``(M0 − m̄)²`` applied.
    """
    s = np.asarray(values, dtype=np.float64)
    lo, hi = float(s.min()), float(s.max())
    if not hi > lo:
        return np.zeros_like(s), 0.0
    st = m0 * (s - lo) / (hi - lo)
    mx = np.unique(np.asarray(maxima, dtype=np.int64))
    mx = mx[st[mx] > threshold * m0]
    g = int(np.argmax(st))
    others = mx[mx != g]
    if others.size == 0:
        factor = m0**2
    else:
        pool = np.r_[st[others], st[g]] if include_global_max else st[others]
        factor = (m0 - float(pool.mean())) ** 2
    return st * factor, float(factor)
