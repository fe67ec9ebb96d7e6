"""k-means (k-means++ seeding, Lloyd) and the base-clustering ensemble (protocols §1.2 step 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import steps
from torch_awft._validation import (
    register,
    validate,
)
from torch_awft.apps.segmentation._options import ENSEMBLE_CONSTRAINTS
from torch_awft.spectral.neighbours import squared_distances

__all__ = ["EnsembleGenerator", "KMeansEnsemble", "kmeans"]


def _dists_to_centres(x: NDArray, xx: NDArray, c: NDArray) -> NDArray:
    """Squared distances ``(N, k)`` between rows of ``x`` (squared norms ``xx``) and rows of
    ``c`` (clipped at 0)."""
    return squared_distances(x, c, np.einsum("kd,kd->k", c, c), x_sq=xx)


def _kmeans_pp(x: NDArray, xx: NDArray, k: int, rng: np.random.Generator) -> NDArray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): one D²-weighted draw per centre."""
    n = x.shape[0]
    idx = np.empty(k, dtype=np.int64)
    idx[0] = rng.integers(n)
    d2 = _dists_to_centres(x, xx, x[idx[:1]])[:, 0]
    for j in range(1, k):
        total = d2.sum()
        if total > 0:
            c = np.cumsum(d2)
            idx[j] = min(int(np.searchsorted(c, rng.random() * c[-1], side="right")), n - 1)
        else:  # every point coincides with a centre already
            idx[j] = rng.integers(n)
        np.minimum(d2, _dists_to_centres(x, xx, x[idx[j : j + 1]])[:, 0], out=d2)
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
        d = _dists_to_centres(x, xx, c)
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


register("KMeansEnsemble", ENSEMBLE_CONSTRAINTS,
         lambda name, value: KMeansEnsemble(**{name: value}))
