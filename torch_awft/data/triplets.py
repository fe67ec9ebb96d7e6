"""Triplet sampling for metric learning on shape pairs, and a per-epoch pair sampler.

Layer 4 (torch).  A triplet is (anchor: vertex ``i`` of X, positive: its ground truth
``gt(i)`` on Y, negative: a vertex of Y farther than a geodesic ``radius`` from ``gt(i)``).
Indices come back as ``torch.long`` tensors; geometry stays numpy / scipy.

Geodesics
---------
``geodesics`` may be

* a callable ``f(sources (S,) int64) -> (S, N_y)`` distances (numpy or torch),
* a precomputed ``(N_y, N_y)`` distance matrix (numpy or torch),
* a :class:`~torch_awft.eval.geodesics.GeodesicSolver` (asked with a search ``limit``),
* ``None``: :class:`EdgeGeodesics` of Y, shortest paths along mesh edges (Dijkstra with
  Euclidean edge lengths, :func:`scipy.sparse.csgraph.dijkstra`), stopped at the radius
  (``limit``), so only the small balls around the positives are explored.  Edge paths
  overestimate surface geodesics by a few percent; a negative is therefore at least ``radius``
  away along the edges and a little less than that on the surface (record it when it matters).

Randomness comes only from the ``generator`` passed in (a :class:`torch.Generator`, a
:class:`numpy.random.Generator` or an int seed); no global state is used.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from torch_awft.data.base import ShapeDataset, ShapePair, make_pair
from torch_awft.eval.geodesics import GeodesicSolver
from torch_awft.geometry.mesh import Mesh

__all__ = [
    "EdgeGeodesics",
    "PairSampler",
    "Triplets",
    "as_generator",
    "pair_triplets",
    "sample_triplets",
]

GeodesicsLike = Callable[[NDArray[np.int64]], Any] | NDArray | torch.Tensor | None
GeneratorLike = torch.Generator | np.random.Generator | int | None

_HARD = (None, "descriptor", "symmetric")


class Triplets(NamedTuple):
    """``anchor`` (T,) on X, ``positive`` (T,) and ``negative`` (T,) on Y, ``torch.long``."""

    anchor: torch.Tensor
    positive: torch.Tensor
    negative: torch.Tensor


def as_generator(generator: GeneratorLike) -> torch.Generator:
    """A :class:`torch.Generator` from a torch / numpy generator or an int seed.

    A numpy generator is advanced by one draw (the seed of the torch generator); ``None``
    gives a generator seeded with 0 (deterministic, never the global state).
    """
    if isinstance(generator, torch.Generator):
        return generator
    g = torch.Generator()
    if isinstance(generator, np.random.Generator):
        g.manual_seed(int(generator.integers(0, 2**63 - 1)))
    else:
        g.manual_seed(0 if generator is None else int(generator))
    return g


class EdgeGeodesics(GeodesicSolver):
    """Approximate geodesic distances: Dijkstra on the edge graph of a mesh, the
    :class:`~torch_awft.eval.geodesics.GeodesicSolver` with ``method="dijkstra"``, float64
    rows computed per query (``keep_rows=False``).

    Parameters
    ----------
    mesh : Mesh or (N, 3) vertices
    faces : (F, 3) int, only with a vertex array

    Calling the object, ``geo(sources, limit=inf)``, returns the ``(S, N) float64`` distances
    from each source (``inf`` beyond ``limit``), as :meth:`distances` does.
    """

    def __init__(self, mesh: Mesh | ArrayLike, faces: ArrayLike | None = None) -> None:
        if isinstance(mesh, Mesh):
            v, f = mesh.vertices, mesh.faces
        else:
            if faces is None:
                raise TypeError("EdgeGeodesics: faces are required with a vertex array")
            v, f = mesh, faces
        super().__init__(v, f, "dijkstra", dtype=np.float64, keep_rows=False)

    def __call__(self, sources: ArrayLike, limit: float = np.inf) -> NDArray[np.float64]:
        return self.distances(sources, limit)


def _ball_mask(
    geodesics: GeodesicsLike, sources: NDArray[np.int64], radius: float, n: int, chunk: int = 256
) -> NDArray[np.bool_]:
    """``(S, n) bool``: within ``radius`` of each source."""
    out = np.zeros((sources.size, n), dtype=bool)
    for lo in range(0, sources.size, chunk):
        s = sources[lo : lo + chunk]
        if isinstance(geodesics, GeodesicSolver):
            d = geodesics.distances(s, limit=radius)
        elif callable(geodesics):
            d = geodesics(s)
        else:
            d = geodesics[torch.as_tensor(s) if isinstance(geodesics, torch.Tensor) else s]
        if isinstance(d, torch.Tensor):
            d = d.detach().cpu().numpy()
        d = np.asarray(d)
        if d.shape != (s.size, n):
            raise ValueError(f"geodesics returned shape {d.shape}, expected {(s.size, n)}")
        out[lo : lo + chunk] = d <= radius
    return out


def sample_triplets(
    query: ArrayLike,
    target: ArrayLike,
    n_targets: int,
    n_triplets: int,
    radius: float,
    geodesics: GeodesicsLike = None,
    *,
    target_faces: ArrayLike | None = None,
    target_vertices: ArrayLike | None = None,
    hard: str | None = None,
    hard_fraction: float = 1.0,
    desc_x: torch.Tensor | None = None,
    desc_y: torch.Tensor | None = None,
    target_sym: ArrayLike | None = None,
    generator: GeneratorLike = None,
    max_tries: int = 16,
) -> Triplets:
    """Sample (anchor, positive, negative) vertex triplets for one shape pair.

    Parameters
    ----------
    query : (R,) int
        Vertex ids on X with known ground truth.
    target : (R,) int
        Ground-truth vertex on Y of each query.
    n_targets : int
        Number of vertices N_y of Y.
    n_triplets : int
        T; rows are drawn without replacement when T ≤ R, with replacement otherwise.
    radius : float
        Negatives lie farther than this from the positive (Y's units).
    geodesics : callable, (N_y, N_y) matrix or None
        Distances on Y (see the module docstring); ``None`` needs ``target_vertices`` and
        ``target_faces`` and uses :class:`EdgeGeodesics`.
    hard : None, "descriptor" or "symmetric"
        Hard negatives for the first ``round(hard_fraction * T)`` triplets: the vertex of Y
        outside the ball nearest to the anchor in descriptor space (needs ``desc_x (N_x, D)``,
        ``desc_y (N_y, D)``), or the mirrored ground truth ``target_sym`` (falls back to a
        random negative where it is unknown or inside the ball).  The rest are uniform.
    generator : torch.Generator, numpy Generator or int seed

    Returns
    -------
    Triplets
        ``anchor`` (T,), ``positive`` (T,), ``negative`` (T,) ``torch.long``; ``positive ==
        target[rows]`` and every ``negative`` is farther than ``radius`` from its positive.

    Raises
    ------
    ValueError
        Bad arguments, or a positive whose ball covers all of Y.
    """
    q = np.asarray(query, dtype=np.int64).reshape(-1)
    t = np.asarray(target, dtype=np.int64).reshape(-1)
    if q.shape != t.shape or q.size == 0:
        raise ValueError(f"query and target must be equal-length (R,), got {q.shape}, {t.shape}")
    n = int(n_targets)
    if t.min() < 0 or t.max() >= n:
        raise ValueError(f"target ids must lie in [0, {n - 1}]")
    if hard not in _HARD:
        raise ValueError(f"hard must be one of {_HARD}, got {hard!r}")
    if not radius >= 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    if not 0.0 <= hard_fraction <= 1.0:
        raise ValueError(f"hard_fraction must lie in [0, 1], got {hard_fraction}")
    if geodesics is None:
        if target_vertices is None or target_faces is None:
            raise ValueError("give geodesics, or target_vertices and target_faces")
        geodesics = EdgeGeodesics(target_vertices, target_faces)
    g = as_generator(generator)
    r = q.size
    nt = int(n_triplets)
    if nt <= r:
        rows = torch.randperm(r, generator=g)[:nt].numpy()
    else:
        rows = torch.randint(r, (nt,), generator=g).numpy()
    anchor, pos = q[rows], t[rows]
    upos, inv = np.unique(pos, return_inverse=True)
    ball = _ball_mask(geodesics, upos, float(radius), n)  # (U, n)
    full = ball.all(axis=1)
    if full.any():
        raise ValueError(
            f"radius {radius} covers all of Y around vertex {upos[full][0]}; use a smaller radius"
        )
    neg = np.full(nt, -1, dtype=np.int64)
    n_hard = int(round(hard_fraction * nt)) if hard is not None else 0
    if n_hard:
        h = np.arange(n_hard)
        if hard == "symmetric":
            if target_sym is None:
                raise ValueError("hard='symmetric' needs target_sym")
            ts = np.asarray(target_sym, dtype=np.int64).reshape(-1)
            if ts.shape != t.shape:
                raise ValueError(f"target_sym must have shape {t.shape}, got {ts.shape}")
            cand = ts[rows[h]]
            ok = cand >= 0
            ok[ok] = ~ball[inv[h[ok]], cand[ok]]
            neg[h[ok]] = cand[ok]
        else:
            if desc_x is None or desc_y is None:
                raise ValueError("hard='descriptor' needs desc_x (N_x, D) and desc_y (N_y, D)")
            dy = torch.as_tensor(desc_y).detach()
            dx = torch.as_tensor(desc_x).detach().to(dy.dtype)
            if dy.shape[0] != n:
                raise ValueError(f"desc_y has {dy.shape[0]} rows, Y has {n} vertices")
            for lo in range(0, n_hard, 256):
                hh = h[lo : lo + 256]
                d = torch.cdist(dx[torch.as_tensor(anchor[hh])], dy)  # (c, n)
                d[torch.as_tensor(ball[inv[hh]])] = float("inf")
                neg[hh] = d.argmin(dim=1).cpu().numpy()
    # uniform negatives outside the ball: rejection, then an exact draw for the rest
    todo = np.flatnonzero(neg < 0)
    for _ in range(max_tries):
        if todo.size == 0:
            break
        cand = torch.randint(n, (todo.size,), generator=g).numpy()
        ok = ~ball[inv[todo], cand]
        neg[todo[ok]] = cand[ok]
        todo = todo[~ok]
    if todo.size:
        scores = torch.rand((todo.size, n), generator=g).numpy()
        scores[ball[inv[todo]]] = -1.0
        neg[todo] = scores.argmax(axis=1)
    return Triplets(
        torch.as_tensor(anchor, dtype=torch.long),
        torch.as_tensor(pos, dtype=torch.long),
        torch.as_tensor(neg, dtype=torch.long),
    )


def pair_triplets(
    pair: ShapePair,
    n_triplets: int,
    radius: float,
    *,
    relative: bool = True,
    geodesics: GeodesicsLike = None,
    hard: str | None = None,
    hard_fraction: float = 1.0,
    desc_x: torch.Tensor | None = None,
    desc_y: torch.Tensor | None = None,
    generator: GeneratorLike = None,
) -> Triplets:
    """:func:`sample_triplets` for a :class:`~torch_awft.data.base.ShapePair`.

    ``radius`` is a fraction of ``sqrt(area(Y))`` when ``relative`` (default, so that it means
    the same on individually scaled shapes such as FAUST_r), else in Y's units.  The default
    geodesics are :class:`EdgeGeodesics` of ``pair.y.mesh``; ``hard="symmetric"`` uses
    ``pair.target_sym``.
    """
    y = pair.y.mesh
    rad = float(radius) * (np.sqrt(y.area) if relative else 1.0)
    return sample_triplets(
        pair.query,
        pair.target,
        y.n_vertices,
        n_triplets,
        rad,
        geodesics if geodesics is not None else EdgeGeodesics(y),
        hard=hard,
        hard_fraction=hard_fraction,
        desc_x=desc_x,
        desc_y=desc_y,
        target_sym=pair.target_sym,
        generator=generator,
    )


class PairSampler:
    """Iterate over shape pairs of a dataset, reshuffled every epoch.

    Parameters
    ----------
    dataset : ShapeDataset
    pairs : str or sequence of (i, j)
        A protocol name of ``dataset.pairs`` (default ``"all_ordered"``) or explicit index pairs.
    shuffle : bool
        Visit the pairs in a random order, a deterministic function of ``(seed, epoch)``.
    seed : int
    pairs_per_epoch : int, optional
        Visit only this many pairs per epoch (the first of the shuffled order).
    keep_samples : bool
        Keep loaded samples (and their lazily computed bases) in memory across pairs and
        epochs; off by default (bases of large shapes take tens of MB each).

    Iterating yields :class:`~torch_awft.data.base.ShapePair` objects (samples pass through
    the dataset's ``transform``).  Call :meth:`set_epoch` before each epoch.
    """

    def __init__(
        self,
        dataset: ShapeDataset,
        pairs: str | Sequence[tuple[int, int]] = "all_ordered",
        *,
        shuffle: bool = True,
        seed: int = 0,
        pairs_per_epoch: int | None = None,
        keep_samples: bool = False,
    ) -> None:
        self.dataset = dataset
        self.pair_list = (
            dataset.pairs(pairs) if isinstance(pairs, str) else [tuple(p) for p in pairs]
        )
        if not self.pair_list:
            raise ValueError("PairSampler: no pairs")
        n = len(dataset)
        for i, j in self.pair_list:
            if not (0 <= i < n and 0 <= j < n):
                raise ValueError(f"PairSampler: pair {(i, j)} out of range for {n} shapes")
        self.shuffle = shuffle
        self.seed = int(seed)
        self.pairs_per_epoch = pairs_per_epoch
        self.keep_samples = keep_samples
        self.epoch = 0
        self._samples: dict[int, Any] = {}

    def set_epoch(self, epoch: int) -> None:
        """Select the shuffled order of ``epoch``."""
        self.epoch = int(epoch)

    def order(self) -> list[tuple[int, int]]:
        """The pairs of the current epoch, in visiting order."""
        idx = np.arange(len(self.pair_list))
        if self.shuffle:
            idx = np.random.default_rng([self.seed, self.epoch]).permutation(idx)
        if self.pairs_per_epoch is not None:
            idx = idx[: self.pairs_per_epoch]
        return [self.pair_list[k] for k in idx]

    def __len__(self) -> int:
        n = len(self.pair_list)
        return n if self.pairs_per_epoch is None else min(n, self.pairs_per_epoch)

    def _sample(self, i: int) -> Any:
        if not self.keep_samples:
            return self.dataset[i]
        if i not in self._samples:
            self._samples[i] = self.dataset[i]
        return self._samples[i]

    def __iter__(self) -> Iterator[ShapePair]:
        for i, j in self.order():
            yield make_pair(self._sample(i), self._sample(j))
