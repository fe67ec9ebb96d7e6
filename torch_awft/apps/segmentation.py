"""Probabilistic consensus segmentation of a mesh from per-vertex features (protocols §1.1–§1.2).

numpy/scipy only: no torch anywhere in the algorithm (the descriptors it consumes may come from
the torch side, :func:`torch_awft.nn.descriptors.compute_descriptor`, as plain numpy arrays).

The method is the consensus clustering of Rodolà, Rota Bulò, Cremers (SGP/CGF 2014), the ℓ2
member of the probabilistic evidence-accumulation family (Lourenço et al., Machine Learning
2015), as restated in ``shared/docs/protocols.md`` §1.2:

1. **Ensemble** — ``T`` base clusterings of the vertices (:class:`KMeansEnsemble`: k-means++
   and Lloyd on a random half of the feature columns, ``k_t`` uniform in ``{K..2K}``).
2. **Atoms** — vertices with identical label vectors over the ``T`` runs
   (:func:`ensemble_atoms`); weight = vertex count (or area).
3. **Co-association** — ``c̄_ij`` = fraction of runs in which atoms ``i`` and ``j`` share a
   label (:class:`CoAssociation`, stored as integer counts, ``c̄_ii = 1``).
4. **Objective** (:func:`consensus_objective`), with ``N_ij = w_i w_j``, ``C_ij = N_ij c̄_ij``::

       J(Y) = Σ_{i≠j} N_ij (y_iᵀy_j − c̄_ij)² + Σ_i N_ii (1 − 2 c̄_ii) ‖y_i‖²,

   each column ``y_i`` of ``Y (K, n_atoms)`` on the probability simplex.
5. **Solver** (:func:`solve_consensus`) — greedy (Gauss–Southwell) pairwise mass exchange on one
   simplex per iteration with the exact closed-form line search; every iterate stays on the
   simplices and ``J`` never increases (``J(α) = J(0) − 4γα + 2hα²`` with the step
   ``α = min(γ/h, Y_vi)``, or ``Y_vi`` when ``h ≤ 0``).
6. **Labels** — ``argmax_u Y_ui`` (ties: smallest ``u``), per-vertex confidence
   ``max_u Y_u,atom(v)``.

Entry points
------------
:func:`prepare_features`
    Column scaling of a raw descriptor matrix (protocols §1.1 open choice: per-column L2 norm,
    default; z-score; none).
:func:`consensus_segmentation`
    Features ``(N, D)`` → :class:`SegmentationResult` (vertex and face labels, confidence, soft
    assignments, objective history).
:func:`segment_mesh`
    Mesh + descriptor preset → :class:`SegmentationResult` (calls
    :func:`torch_awft.nn.descriptors.compute_descriptor`, then the two functions above).
:func:`render_segmentation`
    A PNG of a segmented mesh (matplotlib's Agg canvas, imported lazily).
:func:`add_segment_arguments`, :func:`run_segment`
    The ``torch-awft segment`` subcommand (arguments and body; wired in :mod:`torch_awft.cli.main`).

Vertex → face labels
--------------------
A face takes the majority label of its three vertices; when the three labels differ it takes
the label of the vertex with the largest lumped area (``mass``; without ``mass``, the first
corner of the face). This is the face rule of protocols §1.3 (:func:`vertex_to_face_labels`).

Open choices (protocols §1.1–§1.2) — the default comes first
------------------------------------------------------------
* Column scaling: ``"l2"`` (divide each column by its Euclidean norm over vertices), ``"zscore"``,
  ``"none"`` (:func:`prepare_features`).
* Ensemble: ``T = 100`` k-means runs, k-means++ init, ≤ 100 Lloyd iterations, one restart,
  ``⌈D/2⌉`` random columns per run, ``k_t`` uniform in ``{K..2K}``, per-run seeds spawned from
  one master seed (:class:`KMeansEnsemble`; ``backend="scipy"`` uses ``scipy.cluster.vq.kmeans2``
  instead of the own vectorised k-means). Any callable ``(features, n_segments, seed_sequence)
  -> (T, N) int`` can be plugged in.
* Atom weights: ``"count"`` (number of vertices) or ``"area"`` (sum of lumped areas, rescaled so
  the weights sum to ``N``, which keeps the tolerance on the same scale as with counts).
* Solver updates: ``"sequential"`` (the exact greedy rule of the reference) or ``"batched"``
  (non-default; select the ``batch_size`` atoms of largest violation at once, then take exact
  steps on each in turn — a different trajectory, still monotone, recorded in ``params``).
* Confidence: ``"max"`` (probability of the chosen label) or ``"entropy"``
  (``1 − H(y)/log K``).
* Connectivity: ``"keep"`` (a label may cover several patches; the number of connected
  patches is reported as :attr:`SegmentationResult.n_components`) or ``"split"`` (each
  connected patch becomes its own segment).
* The number of segments ``K`` is the caller's (the PSB "ByModel" rule lives in
  :func:`torch_awft.eval.segmentation.target_n_segments`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.blas import dger
from scipy.sparse.csgraph import connected_components

from torch_awft._progress import phase, steps
from torch_awft._validation import (
    Boolean,
    Interval,
    ListOf,
    Options,
    Satisfies,
    register,
    validate,
)

__all__ = [
    "CONFIDENCES",
    "CONNECTIVITIES",
    "SCALINGS",
    "SOLVER_MODES",
    "WEIGHTINGS",
    "CoAssociation",
    "EnsembleGenerator",
    "KMeansEnsemble",
    "SegmentationResult",
    "SolverResult",
    "add_segment_arguments",
    "consensus_objective",
    "consensus_segmentation",
    "ensemble_atoms",
    "kmeans",
    "label_components",
    "prepare_features",
    "render_segmentation",
    "run_segment",
    "segment_mesh",
    "solve_consensus",
    "vertex_to_face_labels",
]

log = logging.getLogger(__name__)

SCALINGS = ("l2", "zscore", "none")
WEIGHTINGS = ("count", "area")
SOLVER_MODES = ("sequential", "batched")
CONFIDENCES = ("max", "entropy")
CONNECTIVITIES = ("keep", "split")

#: Default cap on the number of atoms (the co-association matrix is dense, n_atoms² entries).
#: 16 000² one-byte counts are 256 MB; the largest PSB mesh has 15 493 vertices.
MAX_ATOMS = 16_000

_BLOCK_ELEMENTS = 1 << 22  # rows per block in the O(n²) passes: block_rows · n ≤ 4M entries


_POSITIVE_INT = [Interval(int, 1, None)]

#: Options of :func:`prepare_features`.
FEATURE_CONSTRAINTS = {
    "scaling": [Options(SCALINGS)],
    "max_columns": [Interval(int, 1, None), None],
    "drop_constant": [Boolean()],
}

def _factor_pair(v: Any) -> bool:
    positive = ListOf(Interval(float, 0, None, closed="neither"))
    return positive.is_satisfied_by(v) and len(v) == 2 and v[0] <= v[1]


#: Options of :class:`KMeansEnsemble`.
ENSEMBLE_CONSTRAINTS = {
    "n_runs": _POSITIVE_INT,
    "subspace": [Interval(float, 0, 1, closed="right")],
    "k_factors": [Satisfies(_factor_pair, "a pair (lo, hi) with 0 < lo <= hi",
                            examples=[(2.0, 1.0), (0.0, 1.0), (1.0,), "ab"])],
    "max_iter": _POSITIVE_INT,
    "backend": [Options(("numpy", "scipy"))],
    "jobs": _POSITIVE_INT,
}

#: Options of :func:`solve_consensus`.
SOLVER_CONSTRAINTS = {
    "n_clusters": _POSITIVE_INT,
    "tol": [Interval(float, 0, None)],
    "max_iter": [Interval(int, 0, None)],  # 0: the initialisation alone
    "mode": [Options(SOLVER_MODES)],
    "batch_size": _POSITIVE_INT,
    "refresh_every": [Interval(int, 0, None)],
}

#: Options of :func:`consensus_segmentation` (and, through it, of :func:`segment_mesh`).
CONSENSUS_CONSTRAINTS = {
    **{k: c for k, c in SOLVER_CONSTRAINTS.items() if k != "n_clusters"},
    "n_segments": _POSITIVE_INT,
    "atom_weights": [Options(WEIGHTINGS)],
    "confidence": [Options(CONFIDENCES)],
    "connectivity": [Options(CONNECTIVITIES)],
    "max_atoms": _POSITIVE_INT,
    "keep_ensemble": [Boolean()],
}

#: Options of :func:`segment_mesh` beyond the features' and the consensus'.
SEGMENT_CONSTRAINTS = {
    **FEATURE_CONSTRAINTS, **CONSENSUS_CONSTRAINTS,
    "frames": [Options(("aligned", "reference"))],
    "jobs": _POSITIVE_INT,
}


# --------------------------------------------------------------------------------------------
# Features
# --------------------------------------------------------------------------------------------


def prepare_features(
    desc: ArrayLike,
    *,
    scaling: str = "l2",
    max_columns: int | None = None,
    drop_constant: bool = True,
    source: str = "<array>",
) -> NDArray[np.float64]:
    """Scale the columns of a raw per-vertex descriptor for k-means (protocols §1.1).

    Parameters
    ----------
    desc : (N, C) array_like of float
        Raw descriptor, one row per vertex (e.g. from ``compute_descriptor``).
    scaling : ``"l2"`` (default), ``"zscore"`` or ``"none"``
        ``"l2"`` divides each column by its Euclidean norm over the vertices (the per-column
        normalisation of the authors' code); ``"zscore"`` subtracts the column mean and divides
        by the standard deviation; ``"none"`` leaves the values.
    max_columns : int, optional
        Keep only the first ``max_columns`` columns before scaling (e.g. the GPS dimension
        ``d``, whose columns are ordered by eigenvalue).
    drop_constant : bool
        Drop columns that carry no information: all-zero columns for ``"l2"``/``"none"``,
        constant columns for ``"zscore"``. Logged at INFO.
    source : str
        Name used in error messages.

    Returns
    -------
    (N, D) float64, a new array, ``D ≤ C``.

    Raises
    ------
    ValueError
        Not a 2-D array, non-finite values, or no informative column left.
    """
    validate({"scaling": scaling, "max_columns": max_columns, "drop_constant": drop_constant},
             FEATURE_CONSTRAINTS, "prepare_features")
    x = np.array(desc, dtype=np.float64, copy=True)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"{source}: features must be a non-empty (N, C) array, got {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(
            f"{source}: {int(bad.sum())} non-finite feature values (first: vertex {r}, column {c})"
        )
    if max_columns is not None:
        if max_columns > x.shape[1]:
            log.warning("%s: max_columns=%d but only %d columns", source, max_columns, x.shape[1])
        x = x[:, :max_columns]
    if scaling == "zscore":
        x -= x.mean(axis=0)
        scale = x.std(axis=0)
    elif scaling == "l2":
        scale = np.linalg.norm(x, axis=0)
    else:
        scale = np.abs(x).max(axis=0)  # only to find empty columns
    keep = scale > 0
    if not drop_constant:
        keep[:] = True
    if not keep.any():
        raise ValueError(f"{source}: every feature column is constant")
    if (~keep).any():
        log.info("%s: dropped %d constant feature columns of %d", source, int((~keep).sum()),
                 keep.size)
    x = x[:, keep]
    if scaling != "none":
        s = scale[keep]
        x /= np.where(s > 0, s, 1.0)
    return x


# --------------------------------------------------------------------------------------------
# k-means and the ensemble
# --------------------------------------------------------------------------------------------


def _sq_dists(x: NDArray, xx: NDArray, c: NDArray) -> NDArray:
    """Squared distances ``(N, k)`` between rows of ``x`` and rows of ``c`` (clipped at 0)."""
    d = xx[:, None] - 2.0 * (x @ c.T) + np.einsum("kd,kd->k", c, c)[None, :]
    np.maximum(d, 0.0, out=d)
    return d


def _kmeans_pp(x: NDArray, xx: NDArray, k: int, rng: np.random.Generator) -> NDArray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): one D²-weighted draw per centre."""
    n = x.shape[0]
    idx = np.empty(k, dtype=np.int64)
    idx[0] = rng.integers(n)
    d2 = _sq_dists(x, xx, x[idx[:1]])[:, 0]
    for j in range(1, k):
        total = d2.sum()
        if total > 0:
            c = np.cumsum(d2)
            idx[j] = min(int(np.searchsorted(c, rng.random() * c[-1], side="right")), n - 1)
        else:  # every point coincides with a centre already
            idx[j] = rng.integers(n)
        np.minimum(d2, _sq_dists(x, xx, x[idx[j : j + 1]])[:, 0], out=d2)
    return x[idx].copy()


def kmeans(
    x: ArrayLike,
    k: int,
    *,
    rng: np.random.Generator | int | None = 0,
    max_iter: int = 100,
) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """Lloyd's k-means with k-means++ seeding, vectorised and deterministic given ``rng``.

    An empty cluster is re-seeded at the point farthest from its current centre. Iteration
    stops when no label changes, or after ``max_iter`` assignment steps.

    Parameters
    ----------
    x : (N, D) float
    k : number of clusters, ``1 ≤ k ≤ N``
    rng : numpy Generator or seed
    max_iter : maximum number of Lloyd iterations

    Returns
    -------
    labels : (N,) int64 in ``0..k-1`` (a label may be unused only if fewer than ``k`` distinct
        points exist)
    centers : (k, D) float64
    n_iter : Lloyd iterations run
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, N={n}], got {k}")
    rng = np.random.default_rng(rng)
    xx = np.einsum("nd,nd->n", x, x)
    c = _kmeans_pp(x, xx, k, rng)
    labels = np.full(n, -1, dtype=np.int64)
    ones = np.ones(n)
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        d = _sq_dists(x, xx, c)
        new = np.argmin(d, axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        m = sp.csr_matrix((ones, (labels, np.arange(n))), shape=(k, n))
        c = np.asarray(m @ x) / np.maximum(counts, 1)[:, None]
        empty = np.flatnonzero(counts == 0)
        if empty.size:
            far = d[np.arange(n), labels]
            for e in empty:  # a few at most
                j = int(np.argmax(far))
                if far[j] <= 0:
                    break
                c[e] = x[j]
                far[j] = -1.0
    return labels, c, n_iter


class EnsembleGenerator(Protocol):
    """A base-clustering generator: ``(features (N, D), n_segments K, seed) -> (T, N) int``.

    ``seed`` is a :class:`numpy.random.SeedSequence` derived from the master seed; the generator
    must be deterministic given it (derive per-run children from its ``entropy`` and
    ``spawn_key`` rather than calling ``spawn``, which mutates it). Labels of each run may be any
    integers.
    """

    def __call__(
        self, features: NDArray[np.float64], n_segments: int, seed: np.random.SeedSequence
    ) -> NDArray[np.integer]: ...


@dataclass(frozen=True)
class KMeansEnsemble:
    """The default ensemble of protocols §1.2 step 1 (an open choice, documented there).

    Parameters
    ----------
    n_runs : T, the number of base clusterings (default 100)
    subspace : fraction of the feature columns each run sees, ``⌈subspace·D⌉`` drawn without
        replacement (default 0.5)
    k_factors : ``(lo, hi)``; ``k_t`` is uniform on the integers ``{⌈lo·K⌉..⌊hi·K⌋}``, capped
        at N (default ``(1, 2)``, i.e. ``{K..2K}``)
    max_iter : Lloyd iterations per run (default 100); one restart per run
    backend : ``"numpy"`` (the vectorised :func:`kmeans`, default) or ``"scipy"``
        (``scipy.cluster.vq.kmeans2(minit="++")``, which always runs ``max_iter`` iterations)
    jobs : worker processes sharing the runs (one BLAS thread each; default 1, in-process).
        Run ``t`` depends only on its own seed, so the labels do not depend on ``jobs``
        (bit-identical when this process also runs on one BLAS thread).
    """

    n_runs: int = 100
    subspace: float = 0.5
    k_factors: tuple[float, float] = (1.0, 2.0)
    max_iter: int = 100
    backend: str = "numpy"
    jobs: int = 1

    def __post_init__(self) -> None:
        validate(vars(self), ENSEMBLE_CONSTRAINTS, "KMeansEnsemble")

    def describe(self) -> dict[str, Any]:
        """The settings, for the record of a run."""
        return {
            "kind": "kmeans",
            "n_runs": self.n_runs,
            "subspace": self.subspace,
            "k_factors": list(self.k_factors),
            "max_iter": self.max_iter,
            "backend": self.backend,
        }

    def __call__(
        self, features: NDArray[np.float64], n_segments: int, seed: np.random.SeedSequence
    ) -> NDArray[np.int32]:
        x = np.asarray(features, dtype=np.float64)
        n = x.shape[0]
        k_lo = max(1, math.ceil(self.k_factors[0] * n_segments))
        k_hi = max(k_lo, math.floor(self.k_factors[1] * n_segments))
        k_lo, k_hi = min(k_lo, n), min(k_hi, n)
        seeds = [_child(seed, t) for t in range(self.n_runs)]
        jobs = min(self.jobs, self.n_runs)
        if jobs == 1:
            return self._runs(x, k_lo, k_hi, seeds)
        from torch_awft._pool import process_pool

        # contiguous groups of runs, so the features travel to each worker once
        groups = [g.tolist() for g in np.array_split(np.arange(self.n_runs), jobs)]
        with process_pool(jobs) as pool:
            parts = pool.map(_ensemble_worker, [(self, x, k_lo, k_hi, [seeds[t] for t in g])
                                                for g in groups])
            return np.concatenate(list(steps(parts, total=len(groups),
                                             desc=f"k-means ensemble ({self.n_runs} runs)",
                                             unit="group")), axis=0)

    def _runs(self, x: NDArray[np.float64], k_lo: int, k_hi: int,
              seeds: list[np.random.SeedSequence]) -> NDArray[np.int32]:
        """Base clusterings ``(len(seeds), N) int32``, run ``t`` from ``seeds[t]`` alone."""
        n, d = x.shape
        m = max(1, math.ceil(self.subspace * d))
        out = np.empty((len(seeds), n), dtype=np.int32)
        for t, run_seed in steps(enumerate(seeds), total=len(seeds), desc="k-means ensemble",
                                 unit="run"):
            rng = np.random.default_rng(run_seed)
            k = int(rng.integers(k_lo, k_hi + 1))
            cols = np.sort(rng.choice(d, size=m, replace=False)) if m < d else np.arange(d)
            xs = np.ascontiguousarray(x[:, cols])
            if self.backend == "numpy":
                out[t] = kmeans(xs, k, rng=rng, max_iter=self.max_iter)[0]
            else:
                from scipy.cluster.vq import kmeans2

                out[t] = kmeans2(xs, k, iter=self.max_iter, minit="++", seed=rng,
                                 missing="warn")[1]
        return out


def _ensemble_worker(args: tuple[Any, ...]) -> NDArray[np.int32]:
    """Process-pool task: a group of :class:`KMeansEnsemble` runs on one BLAS thread."""
    from threadpoolctl import threadpool_limits

    ensemble, x, k_lo, k_hi, seeds = args
    with threadpool_limits(1):
        return ensemble._runs(x, k_lo, k_hi, seeds)


# --------------------------------------------------------------------------------------------
# Atoms and co-association
# --------------------------------------------------------------------------------------------


def ensemble_atoms(
    ensemble: ArrayLike,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Group vertices with identical label vectors across the runs (protocols §1.2 step 2).

    Parameters
    ----------
    ensemble : (T, N) int, the base clusterings

    Returns
    -------
    atom_of_vertex : (N,) int64 in ``0..n_atoms-1`` (atoms ordered lexicographically by their
        label vectors)
    atom_labels : (T, n_atoms) int64, the label vector of each atom
    atom_sizes : (n_atoms,) int64, number of vertices per atom
    """
    e = np.asarray(ensemble)
    if e.ndim != 2 or e.shape[1] == 0:
        raise ValueError(f"ensemble must be a (T, N) integer array, got shape {e.shape}")
    key = np.zeros(e.shape[1], dtype=np.int64)
    for row in e:  # combine run by run, re-compressing keys so they stay < N
        r = np.unique(row, return_inverse=True)[1].astype(np.int64)
        key = np.unique(key * (int(r.max()) + 1) + r, return_inverse=True)[1].astype(np.int64)
    sizes = np.bincount(key)
    first = np.full(sizes.size, -1, dtype=np.int64)
    first[key[::-1]] = np.arange(e.shape[1] - 1, -1, -1)  # first vertex of each atom
    return key, e[:, first].astype(np.int64), sizes


class CoAssociation:
    """The co-association matrix of atoms, kept as exact integer counts (protocols §1.2 step 3).

    ``c̄_ij = counts_ij / T`` is the fraction of runs in which atoms ``i`` and ``j`` share a label;
    ``c̄_ii = 1``. Counts are ``uint8`` for ``T ≤ 255`` (else ``uint16``/``uint32``), so the dense
    matrix costs 1 byte per atom pair.

    Parameters
    ----------
    atom_labels : (T, n_atoms) int, label vector of each atom (from :func:`ensemble_atoms`)
    """

    def __init__(self, atom_labels: ArrayLike) -> None:
        lab = np.asarray(atom_labels)
        t, n = lab.shape
        self.n_runs = int(t)
        self.n = int(n)
        dtype = np.uint8 if t <= 255 else (np.uint16 if t <= 65535 else np.uint32)
        # One-hot matrix H (n, Σk_t) and counts = H Hᵀ; float32 products of 0/1 entries are
        # exact integers far below 2^24.
        offs, cols = 0, np.empty((t, n), dtype=np.int64)
        for r in range(t):
            inv = np.unique(lab[r], return_inverse=True)[1]
            cols[r] = inv + offs
            offs += int(inv.max()) + 1
        h = np.zeros((n, offs), dtype=np.float32)
        h[np.repeat(np.arange(n), t), cols.T.ravel()] = 1.0
        self.counts = np.empty((n, n), dtype=dtype)
        step = max(1, _BLOCK_ELEMENTS // max(n, 1))
        for s in range(0, n, step):
            self.counts[s : s + step] = np.rint(h[s : s + step] @ h.T).astype(dtype)

    @classmethod
    def from_matrix(cls, cbar: ArrayLike, n_runs: int) -> CoAssociation:
        """Wrap a given co-association matrix ``(n, n)`` with entries ``m/n_runs``."""
        c = np.asarray(cbar, dtype=np.float64)
        obj = cls.__new__(cls)
        obj.n_runs, obj.n = int(n_runs), int(c.shape[0])
        counts = np.rint(c * n_runs)
        if not np.allclose(counts, c * n_runs, atol=1e-6) or not np.allclose(c, c.T):
            raise ValueError("cbar must be symmetric with entries m / n_runs")
        obj.counts = counts.astype(np.uint8 if n_runs <= 255 else np.uint32)
        np.fill_diagonal(obj.counts, n_runs)
        return obj

    def row(self, i: int) -> NDArray[np.float64]:
        """``c̄_i·`` as float64, ``(n,)``."""
        return self.counts[i].astype(np.float64) / self.n_runs

    def block(self, rows: slice) -> NDArray[np.float64]:
        """``c̄[rows]`` as float64, ``(len(rows), n)``."""
        return self.counts[rows].astype(np.float64) / self.n_runs

    def dense(self) -> NDArray[np.float64]:
        """The whole ``(n, n)`` float64 matrix (small problems and tests only)."""
        return self.block(slice(None))


# --------------------------------------------------------------------------------------------
# Objective and solver
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Labels on faces, connectivity
# --------------------------------------------------------------------------------------------


def vertex_to_face_labels(
    labels: ArrayLike, faces: ArrayLike, mass: ArrayLike | None = None
) -> NDArray[np.int64]:
    """Face labels from vertex labels: majority of the three corners (protocols §1.3).

    When the three corner labels differ, the face takes the label of the corner with the
    largest ``mass`` (lumped vertex area; ties and ``mass=None``: the first such corner).

    Parameters
    ----------
    labels : (N,) int
    faces : (F, 3) int, 0-based
    mass : (N,) float, optional

    Returns
    -------
    (F,) int64
    """
    lab = np.asarray(labels, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64)
    lf = lab[f]
    if mass is None:
        tie = lf[:, 0]
    else:
        m = np.asarray(mass, dtype=np.float64)[f]
        tie = lf[np.arange(f.shape[0]), np.argmax(m, axis=1)]
    a, b, c = lf[:, 0], lf[:, 1], lf[:, 2]
    return np.where((a == b) | (a == c), a, np.where(b == c, b, tie))


def label_components(
    labels: ArrayLike, faces: ArrayLike, n_vertices: int | None = None
) -> tuple[int, NDArray[np.int64]]:
    """Connected patches of equally labelled vertices (edges of the mesh whose ends agree).

    Returns
    -------
    n_components : int, total number of patches over all labels
    component : (N,) int64, patch id of each vertex
    """
    lab = np.asarray(labels, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64)
    n = lab.size if n_vertices is None else int(n_vertices)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[lab[e[:, 0]] == lab[e[:, 1]]]
    adj = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(adj, directed=False)
    return int(n_comp), comp.astype(np.int64)


# --------------------------------------------------------------------------------------------
# The consensus segmentation
# --------------------------------------------------------------------------------------------


@dataclass
class SegmentationResult:
    """Output of :func:`consensus_segmentation`.

    Attributes
    ----------
    labels : (N,) int64, hard vertex labels ``0..m-1`` (``m ≤ K``; ordered by the row of ``Y``
        they come from)
    face_labels : (F,) int64 or None, by :func:`vertex_to_face_labels` when faces were given
    confidence : (N,) float64 in [0, 1]
    soft_atoms : (K, n_atoms) float64, ``Y``; columns on the simplex
    atom_of_vertex : (N,) int64
    atom_weights : (n_atoms,) float64
    objective : (n_iter + 1,) float64, ``J`` per iteration (non-increasing)
    gamma : (n_iter,) float64, KKT violation per iteration
    n_iter : int
    converged : bool
    n_components : int or None, connected patches over all labels (faces given)
    params : dict, every setting of the run (seed, ensemble, open choices, sizes)
    timings : dict, seconds per stage
    ensemble : (T, N) int32 or None (``keep_ensemble=True``)
    """

    labels: NDArray[np.int64]
    face_labels: NDArray[np.int64] | None
    confidence: NDArray[np.float64]
    soft_atoms: NDArray[np.float64]
    atom_of_vertex: NDArray[np.int64]
    atom_weights: NDArray[np.float64]
    objective: NDArray[np.float64]
    gamma: NDArray[np.float64]
    n_iter: int
    converged: bool
    n_components: int | None
    params: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    ensemble: NDArray[np.int32] | None = None

    @property
    def soft(self) -> NDArray[np.float64]:
        """Per-vertex soft assignments ``(N, K)`` (the column of each vertex's atom)."""
        return self.soft_atoms[:, self.atom_of_vertex].T

    @property
    def n_atoms(self) -> int:
        """Number of atoms."""
        return int(self.soft_atoms.shape[1])

    @property
    def n_segments(self) -> int:
        """Number of distinct labels produced (can be less than the K asked for)."""
        return int(self.labels.max()) + 1 if self.labels.size else 0


def _child(seed: np.random.SeedSequence, i: int) -> np.random.SeedSequence:
    """Child ``i`` of ``seed``, as ``seed.spawn`` would make it, without mutating ``seed``.

    So the same SeedSequence passed twice gives the same results.
    """
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, i),
                                  pool_size=seed.pool_size)


def _as_seed_sequence(seed: Any) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(int(seed.integers(2**63)))
    return np.random.SeedSequence(seed)


def consensus_segmentation(
    features: ArrayLike,
    n_segments: int,
    *,
    faces: ArrayLike | None = None,
    mass: ArrayLike | None = None,
    ensemble: EnsembleGenerator | Callable[..., Any] | None = None,
    seed: int | np.random.SeedSequence | np.random.Generator | None = 0,
    atom_weights: str = "count",
    tol: float = 1e-7,
    max_iter: int = 100_000,
    mode: str = "sequential",
    batch_size: int = 64,
    refresh_every: int = 10_000,
    confidence: str = "max",
    connectivity: str = "keep",
    max_atoms: int = MAX_ATOMS,
    keep_ensemble: bool = False,
    source: str = "<array>",
) -> SegmentationResult:
    """Segment the vertices of a shape by probabilistic consensus clustering (protocols §1.2).

    Parameters
    ----------
    features : (N, D) float
        Per-vertex features, already scaled (see :func:`prepare_features`).
    n_segments : int
        K, the number of segments asked for (rows of ``Y``; the base runs use ``{K..2K}``).
    faces : (F, 3) int, optional
        Mesh faces; enables ``face_labels``, ``n_components`` and ``connectivity="split"``.
    mass : (N,) float, optional
        Lumped vertex areas; used by ``atom_weights="area"`` and the face tie rule.
    ensemble : EnsembleGenerator, optional
        Base-clustering generator; default ``KMeansEnsemble()`` (T = 100).
    seed : int, SeedSequence or Generator
        Master seed. Two children are derived (spawn keys 0 and 1, without mutating a given
        SeedSequence): the ensemble's (whose run ``t`` uses child ``t`` of it) and the solver
        initialisation's. Recorded in ``params["seed"]`` (the SeedSequence entropy) and
        ``params["seed_spawn_key"]``.
    atom_weights : ``"count"`` (default) or ``"area"``
    tol, max_iter, mode, batch_size, refresh_every
        Solver settings, see :func:`solve_consensus`.
    confidence : ``"max"`` (default) or ``"entropy"``
    connectivity : ``"keep"`` (default) or ``"split"`` (needs ``faces``)
    max_atoms : int
        Fail (``ValueError``) when the ensemble gives more atoms than this (the co-association
        matrix is dense, ``n_atoms²`` bytes).
    keep_ensemble : bool
        Keep the ``(T, N)`` base labels in the result.
    source : str
        Name for messages and logs.

    Returns
    -------
    SegmentationResult
    """
    validate({"n_segments": n_segments, "atom_weights": atom_weights, "tol": tol,
              "max_iter": max_iter, "mode": mode, "batch_size": batch_size,
              "refresh_every": refresh_every, "confidence": confidence,
              "connectivity": connectivity, "max_atoms": max_atoms,
              "keep_ensemble": keep_ensemble}, CONSENSUS_CONSTRAINTS, source)
    x = np.asarray(features, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"{source}: features must be (N, D), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{source}: features contain non-finite values")
    n = x.shape[0]
    k = int(n_segments)
    if not 1 <= k <= n:
        raise ValueError(f"{source}: n_segments must be in [1, N={n}], got {n_segments}")
    f = None if faces is None else np.asarray(faces, dtype=np.int64)
    if f is not None and (f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= n):
        raise ValueError(f"{source}: faces must be (F, 3) indices into the {n} vertices")
    m = None if mass is None else np.asarray(mass, dtype=np.float64)
    if m is not None and (m.shape != (n,) or np.any(m <= 0)):
        raise ValueError(f"{source}: mass must be ({n},) and positive")
    if atom_weights == "area" and m is None:
        raise ValueError(f"{source}: atom_weights='area' needs mass")
    if connectivity == "split" and f is None:
        raise ValueError(f"{source}: connectivity='split' needs faces")
    gen = KMeansEnsemble() if ensemble is None else ensemble

    ss = _as_seed_sequence(seed)
    ens_ss, init_ss = _child(ss, 0), _child(ss, 1)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    phase("%s: ensemble of base clusterings (N=%d, K=%d)", source, n, k)
    ens = np.asarray(gen(x, k, ens_ss))
    if ens.ndim != 2 or ens.shape[1] != n:
        raise ValueError(f"{source}: the ensemble returned shape {ens.shape}, expected (T, {n})")
    timings["ensemble"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    atom, atom_lab, sizes = ensemble_atoms(ens)
    n_atoms = sizes.size
    log.info("%s: %d base clusterings, %d atoms from %d vertices", source, ens.shape[0],
             n_atoms, n)
    if n_atoms > max_atoms:
        raise ValueError(
            f"{source}: {n_atoms} atoms exceed max_atoms={max_atoms} (co-association "
            f"{n_atoms}² entries); use fewer runs, coarser base clusterings or raise max_atoms"
        )
    if atom_weights == "count":
        w = sizes.astype(np.float64)
    else:
        w = np.bincount(atom, weights=m, minlength=n_atoms)
        w *= n / w.sum()
    coassoc = CoAssociation(atom_lab)
    timings["coassociation"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    phase("%s: consensus solver on %d atoms", source, n_atoms)
    sol = solve_consensus(
        coassoc, w, k, seed=init_ss, tol=tol, max_iter=max_iter, mode=mode,
        batch_size=batch_size, refresh_every=refresh_every,
    )
    timings["solver"] = time.perf_counter() - t0
    del coassoc

    y = sol.y
    raw = np.argmax(y, axis=0)  # ties: the smallest row
    labels = np.unique(raw, return_inverse=True)[1].astype(np.int64)[atom]
    if confidence == "max":
        conf_atom = y.max(axis=0)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            ent = -np.sum(np.where(y > 0, y * np.log(y), 0.0), axis=0)
        conf_atom = 1.0 - ent / math.log(k) if k > 1 else np.ones(n_atoms)
    conf = np.clip(conf_atom[atom], 0.0, 1.0)

    n_comp = None
    if f is not None:
        n_comp, comp = label_components(labels, f, n)
        if connectivity == "split":
            # new label per (label, patch), ordered by label then by first vertex of the patch
            first = np.full(n_comp, n, dtype=np.int64)
            np.minimum.at(first, comp, np.arange(n))
            order = np.lexsort((first, labels[first]))
            rank = np.empty(n_comp, dtype=np.int64)
            rank[order] = np.arange(n_comp)
            labels = rank[comp]
    face_labels = None if f is None else vertex_to_face_labels(labels, f, m)

    params = {
        "n_segments": k,
        "n_vertices": n,
        "n_features": int(x.shape[1]),
        "seed": ss.entropy,
        "seed_spawn_key": list(ss.spawn_key),
        "ensemble": gen.describe() if hasattr(gen, "describe") else repr(gen),
        "n_runs": int(ens.shape[0]),
        "n_atoms": int(n_atoms),
        "atom_weights": atom_weights,
        "tol": tol,
        "max_iter": max_iter,
        "mode": mode,
        "batch_size": batch_size if mode == "batched" else None,
        "refresh_every": refresh_every,
        "confidence": confidence,
        "connectivity": connectivity,
        "objective_exact": sol.objective_exact,
        "n_unvisited_atoms": int((~sol.visited).sum()),
        "unvisited_vertex_fraction": float((~sol.visited)[atom].mean()),
    }
    return SegmentationResult(
        labels=labels,
        face_labels=face_labels,
        confidence=conf,
        soft_atoms=y,
        atom_of_vertex=atom,
        atom_weights=w,
        objective=sol.objective,
        gamma=sol.gamma,
        n_iter=sol.n_iter,
        converged=sol.converged,
        n_components=n_comp,
        params=params,
        timings=timings,
        ensemble=ens.astype(np.int32) if keep_ensemble else None,
    )


def segment_mesh(
    mesh: Any,
    n_segments: int,
    preset: str = "segmentation",
    *,
    frames: str = "aligned",
    cache: Any = None,
    scaling: str = "l2",
    max_columns: int | None = None,
    jobs: int = 1,
    **kwargs: Any,
) -> SegmentationResult:
    """Descriptor preset → scaled features → consensus segmentation of one mesh.

    Parameters
    ----------
    mesh : :class:`~torch_awft.geometry.mesh.Mesh` or anything :func:`~torch_awft.load_mesh` takes
    n_segments : K
    preset : a :func:`torch_awft.nn.descriptors.compute_descriptor` preset: ``"segmentation"``
        (AWFT, default), ``"hks"``, ``"wks"``, ``"gps"``, ``"wft"``
    frames, cache : passed to ``compute_descriptor``
    scaling, max_columns : passed to :func:`prepare_features`
    jobs : worker processes for the precompute of the bases and, unless ``ensemble`` is
        given, for the default :class:`KMeansEnsemble`'s runs (results do not depend on it)
    **kwargs : passed to :func:`consensus_segmentation` (``faces`` and ``mass`` are filled in)

    Returns
    -------
    SegmentationResult, with ``params["preset"]`` and ``params["channels"]`` added.
    """
    from torch_awft.geometry.laplacian import lumped_mass
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.descriptors import compute_descriptor  # torch side, imported on use

    validate({"n_segments": n_segments, "frames": frames, "scaling": scaling,
              "max_columns": max_columns, "jobs": jobs, **kwargs}, SEGMENT_CONSTRAINTS,
             "segment_mesh")
    mesh = load_mesh(mesh)
    t0 = time.perf_counter()
    desc, names = compute_descriptor(mesh, preset, frames=frames, cache=cache, jobs=jobs)
    t_desc = time.perf_counter() - t0
    x = prepare_features(desc, scaling=scaling, max_columns=max_columns, source=mesh.source)
    if kwargs.get("ensemble") is None:
        kwargs["ensemble"] = KMeansEnsemble(jobs=jobs)
    kwargs.setdefault("faces", mesh.faces)
    kwargs.setdefault("mass", lumped_mass(mesh.vertices, mesh.faces))
    kwargs.setdefault("source", mesh.source)
    res = consensus_segmentation(x, n_segments, **kwargs)
    res.timings["descriptor"] = t_desc
    res.params.update(preset=preset, frames=frames, scaling=scaling, max_columns=max_columns,
                      channels=len(names))
    return res


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def render_segmentation(
    vertices: ArrayLike,
    faces: ArrayLike,
    face_labels: ArrayLike,
    path: str | os.PathLike,
    *,
    elev: float = 20.0,
    azim: float = -60.0,
    cmap: str = "tab20",
    title: str | None = None,
    size: float = 5.0,
    dpi: int = 100,
    shade: bool = True,
) -> Path:
    """Write a PNG of a mesh with one colour per face label (matplotlib's Agg canvas).

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    face_labels : (F,) int
    path : output file (parent folders are created)
    elev, azim : view angles in degrees
    cmap : a qualitative matplotlib colour map; labels cycle through its colours
    title : optional title
    size, dpi : figure size in inches (square) and resolution
    shade : darken faces by a simple Lambert term so the shape reads in 3-D

    Returns
    -------
    Path of the written file.
    """
    import matplotlib
    from matplotlib.colors import ListedColormap

    from torch_awft.apps.render import draw_mesh, new_figure, save_figure

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lab = np.asarray(face_labels, dtype=np.int64)
    if lab.shape != (f.shape[0],):
        raise ValueError(f"face_labels must have shape ({f.shape[0]},), got {lab.shape}")
    cm = matplotlib.colormaps[cmap]
    ids = np.unique(lab, return_inverse=True)[1]
    if isinstance(cm, ListedColormap):
        colors = np.asarray(cm(ids % cm.N))
    else:
        colors = np.asarray(cm(ids / max(int(ids.max()), 1)))
    fig = new_figure(size, size, dpi)
    ax = fig.add_subplot(projection="3d")
    draw_mesh(ax, v, f, colors, elev=elev, azim=azim, shade=shade)
    if title:
        ax.set_title(title)
    return save_figure(fig, path, tight=True)


# --------------------------------------------------------------------------------------------
# Command line (``torch-awft segment``); the parser lives in torch_awft.cli.main
# --------------------------------------------------------------------------------------------


def add_segment_arguments(p: Any) -> None:
    """Add the ``segment`` subcommand's arguments to an ``argparse`` parser."""
    p.add_argument("meshes", nargs="+", help="mesh files (any format load_mesh reads)")
    p.add_argument("-k", "--k", "--segments", dest="segments", type=int,
                   help="number of segments K (default with --eval: the PSB ByModel rule)")
    p.add_argument("--preset", default="segmentation",
                   help="descriptor preset: segmentation (AWFT, default), hks, wks, gps, wft")
    p.add_argument("--cache", help="precompute cache folder for the spectral bases")
    p.add_argument("--frames", default="aligned", choices=["aligned", "reference"],
                   help="frames of the anisotropic operators (default aligned)")
    p.add_argument("--scaling", default="l2", choices=list(SCALINGS),
                   help="feature column scaling before k-means (default l2)")
    p.add_argument("--max-columns", type=int, help="keep the first columns only (GPS: 20)")
    p.add_argument("--runs", type=int, default=100, help="base clusterings T (default 100)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for the precompute and the base clusterings "
                        "(default 1; results do not depend on it)")
    p.add_argument("--max-iter", type=int, default=100_000, help="solver iterations cap")
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--atom-weights", default="count", choices=list(WEIGHTINGS),
                   help="atom weights of the consensus (default count)")
    p.add_argument("--mode", default="sequential", choices=list(SOLVER_MODES),
                   help="solver mode (default sequential, the reference's)")
    p.add_argument("--confidence", default="max", choices=list(CONFIDENCES),
                   help="per-vertex confidence: max soft assignment or 1 - entropy")
    p.add_argument("--connectivity", default="keep", choices=list(CONNECTIVITIES),
                   help="keep segments as they are, or split disconnected ones")
    p.add_argument("--out", default=".", help="output folder (default: current folder)")
    p.add_argument("--png", action="store_true", help="also write <stem>.png")
    from torch_awft.geometry.mesh import REPAIR_HELP

    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)
    p.add_argument("--eval", nargs="+", metavar="SEG",
                   help="human .seg files to score against (one mesh only)")


def run_segment(args: Any) -> int:
    """Body of ``torch-awft segment``: segment meshes, write labels, optionally score them.

    Writes per mesh, each file atomically, ``<out>/<stem>.seg`` (face labels, one per line,
    PSB format) and ``<out>/<stem>.npz`` (``labels``, ``face_labels``, ``confidence``,
    ``soft``, ``objective``, and as JSON ``params`` and ``timings``, seconds per stage); with
    ``--png`` a render; with ``--eval`` prints the metrics of
    :func:`torch_awft.eval.segmentation.evaluate_segmentation` as one JSON line. Returns 0, or
    1 when some mesh failed (each failure is printed as one line).
    """
    import json
    import sys

    from torch_awft.errors import TorchAWFTError
    from torch_awft.eval.segmentation import evaluate_segmentation, read_seg, target_n_segments
    from torch_awft.geometry.mesh import load_mesh

    if args.eval and len(args.meshes) != 1:
        print("error: --eval needs exactly one mesh", file=sys.stderr)
        return 2
    if args.segments is None and not args.eval:
        print("error: give --segments K (or --eval SEG... for the PSB ByModel rule)",
              file=sys.stderr)
        return 2
    from torch_awft._outputs import failure_line, output_file, plan_outputs
    from torch_awft.nn.descriptors import PRESETS

    if args.preset not in PRESETS:  # before any mesh is read
        print(f"error: unknown preset {args.preset!r}; choose from {sorted(PRESETS)}",
              file=sys.stderr)
        return 2
    stems = plan_outputs(args.meshes, args.out, args.cache)  # before computing anything
    failed = 0
    for path, stem in stems.items():
        try:
            mesh = load_mesh(path, repair=getattr(args, "repair", False))
            humans = [read_seg(s, mesh.n_faces) for s in (args.eval or [])]
            k = args.segments if args.segments is not None else target_n_segments(humans)
            res = segment_mesh(
                mesh, k, args.preset, frames=args.frames, cache=args.cache,
                scaling=args.scaling, max_columns=args.max_columns,
                ensemble=KMeansEnsemble(n_runs=args.runs, jobs=args.jobs), seed=args.seed,
                jobs=args.jobs,
                max_iter=args.max_iter, atom_weights=args.atom_weights, mode=args.mode,
                confidence=args.confidence, connectivity=args.connectivity,
            )
        except (TorchAWFTError, ValueError, OSError) as exc:
            failed += 1
            print(f"error: {path}: {exc}", file=sys.stderr)
            continue
        try:
            with output_file(f"{stem}.seg") as fh:
                np.savetxt(fh, res.face_labels, fmt="%d")
            with output_file(f"{stem}.npz") as fh:
                np.savez_compressed(
                    fh, labels=res.labels, face_labels=res.face_labels,
                    confidence=res.confidence, soft=res.soft.astype(np.float32),
                    objective=res.objective, params=json.dumps(res.params, default=str),
                    timings=json.dumps(res.timings),
                )
            if args.png:
                render_segmentation(mesh.vertices, mesh.faces, res.face_labels,
                                    f"{stem}.png", title=f"{stem.name}: {args.preset}, K={k}")
        except (TorchAWFTError, OSError) as exc:  # this output is unwritable: others go on
            failed += 1
            print(failure_line(exc, stem), file=sys.stderr)
            continue
        t = sum(res.timings.values())
        stages = ", ".join(f"{name} {sec:.1f}" for name, sec in res.timings.items())
        if not getattr(args, "quiet", False):
            print(f"{path}: {res.n_segments} segments (K={k}), {res.n_atoms} atoms, "
                  f"{res.n_iter} iterations{' (converged)' if res.converged else ''}, "
                  f"{t:.1f} s ({stages}) -> {stem}.seg")
        if humans:
            ev = evaluate_segmentation(mesh.vertices, mesh.faces, res.face_labels, humans,
                                       pred_vertex_labels=res.labels)
            print(json.dumps({"mesh": str(path), "k": k, **ev}))
    if failed:
        print(f"{failed} of {len(args.meshes)} meshes failed", file=sys.stderr)
    return 1 if failed else 0


register("prepare_features", FEATURE_CONSTRAINTS,
         lambda name, value: prepare_features(np.ones((3, 2)), **{name: value}))
register("KMeansEnsemble", ENSEMBLE_CONSTRAINTS,
         lambda name, value: KMeansEnsemble(**{name: value}))
register("solve_consensus", SOLVER_CONSTRAINTS,
         lambda name, value: solve_consensus(None, None, **{"n_clusters": 2, name: value}))
register("consensus_segmentation", CONSENSUS_CONSTRAINTS,
         lambda name, value: consensus_segmentation(np.ones((3, 2)),
                                                    **{"n_segments": 2, name: value}))
register("segment_mesh", SEGMENT_CONSTRAINTS,
         lambda name, value: segment_mesh(None, **{"n_segments": 2, name: value}))
