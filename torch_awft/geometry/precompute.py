"""The precompute stage: mesh → curvature → frames → W(α, θ) → eigenpairs → SpectralBases.

Layer 2 (numpy/scipy only).  :func:`precompute` is the public entry point; with a ``cache`` it
first looks up a content-addressed entry (:mod:`torch_awft.geometry.cache`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._progress import (
    estimate_precompute,
    format_estimate,
    is_large,
    operators_in_flight,
    phase,
)
from torch_awft._validation import Interval, register, validate
from torch_awft.geometry.bases import OperatorConfig, SpectralBases, canonical_config
from torch_awft.geometry.cache import BasesCache, cache_key, mesh_key
from torch_awft.geometry.config import PRECOMPUTE_CONSTRAINTS, PrecomputeConfig
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.eigen import eigenpairs_many
from torch_awft.geometry.frames import face_directions, face_frames
from torch_awft.geometry.laplacian import (
    _anisotropic_stiffness,
    _face_geometry,
    _stiffness,
    lumped_mass,
)
from torch_awft.geometry.mesh import Mesh, load_mesh

__all__ = ["key_params", "operator_configs", "precompute", "stiffness_matrices"]

log = logging.getLogger(__name__)
MeshLike = Mesh | str | os.PathLike | tuple[NDArray, NDArray]

#: The keyword parameters of :func:`precompute` (θ in radians, ``jobs`` worker processes).
CONSTRAINTS = {
    **{k: c for k, c in PRECOMPUTE_CONSTRAINTS.items() if k not in ("thetas_deg", "cache_dtype")},
    "thetas": PRECOMPUTE_CONSTRAINTS["thetas_deg"],
    "jobs": [Interval(int, 1, None)],
}


def operator_configs(
    alphas: Iterable[float], thetas: Iterable[float], include_isotropic: bool = True
) -> list[OperatorConfig]:
    """Distinct operators, isotropic first, then θ-major / α-minor (the authors' order).

    θ in radians; θ and θ+π, and every θ at α = 0, are the same operator and appear once.
    """
    out: list[OperatorConfig] = []
    candidates = [(0.0, 0.0)] if include_isotropic else []
    candidates += [(a, t) for t in thetas for a in alphas]
    for a, t in candidates:
        c = canonical_config(a, t)
        if not any(c.alpha == d.alpha and abs(c.theta - d.theta) < 1e-9 for d in out):
            out.append(c)
    if not out:
        raise ValueError("no operator requested (empty alphas/thetas and no isotropic)")
    return out


def key_params(
    configs: Sequence[OperatorConfig], frames: str, smoothing: int, sigma: float
) -> dict[str, Any]:
    """The parameters that enter the cache key: everything that changes the result except K.

    Shared by :func:`precompute` and :mod:`torch_awft.parallel.collection`, so both address the same
    cache entries.
    """
    return {
        "configs": [[c.alpha, round(c.theta, 12)] for c in configs],
        "frames": frames,
        "smoothing": smoothing,
        "sigma": sigma,
    }


def announce_precompute(source: str | None, n_vertices: int, n_operators: int, k: int,
                        why: str, workers: int = 1) -> None:
    """Say that bases are being computed (``why``: "cache miss", "no cache") with a rough
    time and memory estimate for ``workers`` operators at a time; a WARNING for meshes of
    :data:`~torch_awft._progress.LARGE_MESH` vertices or more, else INFO on
    ``torch_awft.progress``."""
    estimate = format_estimate(*estimate_precompute(n_vertices, n_operators, k, workers))
    in_flight = operators_in_flight(workers, n_operators)
    on = "one core" if in_flight == 1 else f"{in_flight} workers"
    args = (source, why, n_operators, k, n_vertices, estimate, on)
    msg = "%s: %s: computing %d operators x K=%d (N=%d; %s on %s)"
    if is_large(n_vertices):
        log.warning(msg, *args)
    else:
        phase(msg, *args)


def stiffness_matrices(
    mesh: Mesh, configs: Sequence[OperatorConfig], frames: str = "aligned", smoothing: int = 10
) -> list[Any]:
    """W(α, θ) for each config, on the mesh's consistently oriented faces, (N, N) csr each."""
    v, f = mesh.vertices, mesh.faces_oriented
    out = []
    directions = curvature = None
    # the edges and angles are the mesh's: computed once for all operators
    geometry = _face_geometry(np.asarray(v, np.float64), np.asarray(f, np.int64))
    for c in configs:
        if c.isotropic:
            out.append(_stiffness(np.asarray(v, np.float64), np.asarray(f, np.int64), None,
                                  geometry))
            continue
        if directions is None:
            mode = "reference" if frames == "reference" else "robust"
            curvature = principal_curvature(v, f, smoothing=smoothing, mode=mode)
            directions = face_directions(v, f, curvature, frames)  # type: ignore[arg-type]
        fr = face_frames(v, f, curvature, c.theta, frames, directions)  # type: ignore[arg-type]
        out.append(_anisotropic_stiffness(v, f, fr, c.alpha, geometry))
    return out


def assemble_bases(
    mass: np.ndarray,
    configs: Sequence[OperatorConfig],
    pairs: Iterable[tuple[np.ndarray, np.ndarray]],
    source: str | None,
    key: str,
    params: dict[str, Any],
    k: int,
    eigen_method: str,
    seconds_operators: float,
    seconds_eigen: float,
    **extra_meta: Any,
) -> SpectralBases:
    """Stack per-operator ``(evals (K,), evecs (N, K))`` into bases with the cache's meta.

    The one place the entry's metadata is written, so the in-process and the collection
    paths store the same keys.
    """
    meta = {
        "source": source,
        "key": key,
        **params,
        "k": k,
        "eigen_method": eigen_method,
        "seconds_operators": round(seconds_operators, 4),
        "seconds_eigen": round(seconds_eigen, 4),
        **extra_meta,
    }
    evals, evecs = _stack_pairs(pairs, len(configs))
    return SpectralBases(mass, float(mass.sum()), list(configs), evals, evecs, meta)


def _stack_pairs(pairs: Iterable[tuple[np.ndarray, np.ndarray]], n_operators: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``evals (O, K)`` and ``evecs (O, N, K)`` from ``O`` pairs, filled pair by pair.

    The same arrays as ``np.stack``; given an iterator that lets go of each pair once it is
    read (:func:`precompute`'s), a pair's ``(N, K)`` eigenvectors are freed as soon as they are
    copied, so the peak is one (O, N, K) array plus one pair instead of two (O, N, K) arrays
    (2.9 GB less at N = 200k, K = 200, O = 9).
    """
    evals = evecs = None
    count = 0
    for i, (lam, phi) in enumerate(pairs):
        if evecs is None:
            evals = np.empty((n_operators, *np.shape(lam)), np.result_type(lam))
            evecs = np.empty((n_operators, *np.shape(phi)), np.result_type(phi))
        evals[i], evecs[i] = lam, phi
        count = i + 1
    if count != n_operators:
        raise ValueError(f"{count} eigen-solves for {n_operators} operators")
    return evals, evecs


def _draining(items: list) -> Iterator:
    """Yield the items of ``items`` while removing them from the list (so that each can be
    freed once the consumer is done with it)."""
    items.reverse()
    while items:
        yield items.pop()


def precompute(
    mesh: MeshLike,
    alphas: Iterable[float] = (100.0, 300.0),
    thetas: Iterable[float] = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4),
    k: int = 200,
    frames: str = "aligned",
    include_isotropic: bool = True,
    *,
    smoothing: int = 10,
    sigma: float = -1e-5,
    eigen_method: str = "auto",
    jobs: int = 1,
    cache: BasesCache | str | os.PathLike | None = None,
    config: PrecomputeConfig | None = None,
) -> SpectralBases:
    """Spectral bases of the isotropic and anisotropic Laplacians of one mesh.

    Parameters
    ----------
    mesh : Mesh, path to a mesh file, or ``(vertices (N,3), faces (F,3))``
    alphas : anisotropy values α (0 = isotropic)
    thetas : frame rotations θ in **radians**
    k : eigenpairs per operator
    frames : "aligned" (sign-robust, default) or "reference" (the authors' exact frames)
    include_isotropic : put the isotropic operator ``(0, 0)`` first
    smoothing, sigma, eigen_method : curvature smoothing passes, eigen-solve shift and method
    jobs : worker processes for independent operators (1 = in-process)
    cache : a :class:`BasesCache` or a folder; looked up first, written after computing
    config : a :class:`PrecomputeConfig`; when given it overrides the keyword values above
        (θ from ``thetas_deg``)

    Returns
    -------
    SpectralBases
        ``mass (N,)``, ``evals (O, K)``, ``evecs (O, N, K)`` float64 (the cache's dtype when it
        is served from or written to a cache), ``configs`` as from :func:`operator_configs`.
    """
    if config is not None:
        alphas, thetas, k = config.alphas, config.thetas, config.k
        frames, include_isotropic = config.frames, config.include_isotropic
        smoothing, sigma, eigen_method = config.smoothing, config.sigma, config.eigen_method
        if cache is not None and not isinstance(cache, BasesCache):
            cache = BasesCache(cache, dtype=config.cache_dtype)
    # a one-shot iterator (generator) is read once here; anything else is checked as given
    alphas, thetas = (list(x) if hasattr(x, "__next__") else x for x in (alphas, thetas))
    validate({"alphas": alphas, "thetas": thetas, "k": k, "frames": frames,
              "include_isotropic": include_isotropic, "smoothing": smoothing, "sigma": sigma,
              "eigen_method": eigen_method, "jobs": jobs}, CONSTRAINTS, "precompute")
    k, smoothing = int(k), int(smoothing)
    m = load_mesh(mesh)
    configs = operator_configs(alphas, thetas, include_isotropic)
    if cache is not None and not isinstance(cache, BasesCache):
        cache = BasesCache(cache)
    params = key_params(configs, frames, smoothing, sigma)
    key = cache_key(m.vertices, m.faces, params)
    identity = mesh_key(m.vertices, m.faces)
    if cache is not None:
        hit = cache.load(key, k, m.n_vertices)
        if hit is not None:
            log.debug("%s: served from %s", m.source, cache.path(key))
            hit.meta["mesh_key"] = identity  # entries written before the key existed
            return hit
    announce_precompute(m.source, m.n_vertices, len(configs), k,
                        "cache miss" if cache is not None else "no cache", jobs)

    large = is_large(m.n_vertices)  # stages of minutes: say when each starts
    t0 = time.perf_counter()
    if large:
        phase("%s: curvature, frames and %d stiffness matrices", m.source, len(configs))
    mass = lumped_mass(m.vertices, m.faces_oriented)
    stiffness = stiffness_matrices(m, configs, frames, smoothing)
    t1 = time.perf_counter()
    if large:
        phase("%s: %d eigen-solves, K=%d (%.0f s so far)", m.source, len(configs), k, t1 - t0)
    pairs = eigenpairs_many(
        stiffness, mass, k, method=eigen_method, jobs=jobs, sigma=sigma,
        sources=[f"{m.source} [{c.label}]" for c in configs],
    )
    del stiffness
    t2 = time.perf_counter()
    bases = assemble_bases(mass, configs, _draining(pairs), m.source, key, params, k,
                           eigen_method, t1 - t0, t2 - t1, mesh_key=identity)
    log.info("%s: %d operators, K=%d in %.2f s", m.source, len(configs), k, t2 - t0)
    if cache is not None:
        if large:
            phase("%s: writing the cache entry (%.1f GB)", m.source,
                  bases.evecs.size * np.dtype(cache.dtype).itemsize / 1e9)
        cache.save(key, bases, bases.meta)
        bases = SpectralBases(mass, bases.area, bases.configs, bases.evals,
                              bases.evecs.astype(cache.dtype, copy=False), bases.meta)
    return bases


# a tetrahedron: the generated validation test never gets past the parameter check
_TET = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
register("precompute", CONSTRAINTS, lambda name, value: precompute(_TET, **{name: value}))
