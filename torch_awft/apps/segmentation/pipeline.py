"""The consensus segmentation of a shape (:func:`consensus_segmentation`) and of a mesh file
(:func:`segment_mesh`: descriptor preset → features → consensus).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._progress import phase
from torch_awft._validation import (
    register,
    validate,
)
from torch_awft.apps.segmentation._options import (
    CONSENSUS_CONSTRAINTS,
    MAX_ATOMS,
    SEGMENT_CONSTRAINTS,
)
from torch_awft.apps.segmentation.atoms import CoAssociation, ensemble_atoms
from torch_awft.apps.segmentation.ensemble import (
    EnsembleGenerator,
    KMeansEnsemble,
    _as_seed_sequence,
    _child,
)
from torch_awft.apps.segmentation.features import prepare_features
from torch_awft.apps.segmentation.labels import label_components, vertex_to_face_labels
from torch_awft.apps.segmentation.solver import solve_consensus

__all__ = ["SegmentationResult", "consensus_segmentation", "segment_mesh"]

log = logging.getLogger(__name__)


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


register("consensus_segmentation", CONSENSUS_CONSTRAINTS,
         lambda name, value: consensus_segmentation(np.ones((3, 2)),
                                                    **{"n_segments": 2, name: value}))
register("segment_mesh", SEGMENT_CONSTRAINTS,
         lambda name, value: segment_mesh(None, **{"n_segments": 2, name: value}))
