"""Evaluation runs: datasets by name, evaluation pairs with their geodesics, and
:func:`run_evaluation` (describe, map, score, write the report).

Layer 5.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft.apps.correspondence.describe import _isotropic_bases, describe_samples
from torch_awft.apps.correspondence.maps import _map_sources
from torch_awft.apps.correspondence.methods import (
    _load_fmap_model,
    check_evaluation,
    parse_pipelines,
)
from torch_awft.errors import ConfigError

__all__ = ["evaluation_pairs", "make_dataset", "run_evaluation"]

log = logging.getLogger("torch_awft.apps.correspondence")


def evaluation_pairs(
    samples: Sequence[Any],
    index_pairs: Iterable[tuple[int, int]],
    *,
    geodesic_method: str = "heat",
    geodesic_cache: Any = None,
    normaliser: str = "sqrt_area",
    queries: np.ndarray | None = None,
    pair_fn: Any = None,
) -> list[Any]:
    """:class:`~torch_awft.eval.report.Pair` objects for ``(i, j)`` positions in ``samples``.

    Ground truth comes from the samples' correspondence rows (``vts``; identity for FAUST
    registrations and synthetic shapes), the mirrored ground truth from ``vts_sym``, or from
    ``pair_fn(x, y) -> ShapePair`` when given (:meth:`MeshFolder.sample_pair
    <torch_awft.data.folder.MeshFolder.sample_pair>`: per-pair maps).  Pairs are sorted by
    target so that each target's geodesic solver (and its rows) is built once.
    """
    from torch_awft.data.base import make_pair
    from torch_awft.eval.geodesics import GeodesicSolver
    from torch_awft.eval.geodesics import normaliser as make_normaliser

    pairs = []
    solvers: dict[int, Any] = {}
    for i, j in sorted(index_pairs, key=lambda p: (p[1], p[0])):
        x, y = samples[i], samples[j]
        sp = (pair_fn or make_pair)(x, y)
        if j not in solvers:
            solvers.clear()  # keep one target's rows in memory at a time
            solvers[j] = GeodesicSolver(y.mesh.vertices, y.mesh.faces, method=geodesic_method,
                                        cache=geodesic_cache)
        solver = solvers[j]
        z = make_normaliser(y.mesh.vertices, y.mesh.faces, normaliser, geodesic=solver)
        q = sp.query if queries is None else sp.query[queries]
        t = sp.target if queries is None else sp.target[queries]
        ts = None
        if sp.target_sym is not None:
            ts = sp.target_sym if queries is None else sp.target_sym[queries]
        groups = ()
        if x.subject is not None and y.subject is not None:
            groups = ("intra",) if x.subject == y.subject else ("inter",)
        pairs.append(_pair(x.name, y.name, q, t, ts, solver, z, normaliser, groups))
    return pairs


def _pair(x, y, q, t, ts, solver, z, kind, groups):
    from torch_awft.eval.report import Pair

    return Pair(x=x, y=y, gt=t, gt_sym=ts, geodesic=solver, normaliser=float(z),
                normaliser_kind=kind, queries=q, groups=groups)


def make_dataset(name: str, *, root: Any = None, split: str = "test", cache: Any = None,
                 seed: int = 1, repair: bool = False, gt: Any = None, gt_sym: Any = None):
    """A dataset by name: ``faust`` (registrations), ``faust_r``, ``synthetic``, or a folder.

    ``synthetic`` ignores ``split`` and uses ``seed`` (the demo trains on seed 0 and
    evaluates on seed 1: other subjects and poses).  A folder is a
    :class:`~torch_awft.data.folder.MeshFolder` (``repair``, per-pair ground truth in ``gt``
    and ``gt_sym``).
    """
    from torch_awft import data

    if name == "faust":
        return data.FaustRegistrations(root, split=split, cache=cache)
    if name == "faust_r":
        return data.FaustR(root, split=split, cache=cache)
    if name == "synthetic":
        return data.SyntheticHumans(seed=seed, cache=cache)
    if Path(name).is_dir():
        return data.MeshFolder(name, cache=cache, repair=repair, gt=gt, gt_sym=gt_sym)
    raise ConfigError(f"unknown dataset {name!r}: faust, faust_r, synthetic or a folder")


def run_evaluation(
    dataset: Any,
    index_pairs: Sequence[tuple[int, int]],
    methods: Sequence[str],
    out: str | Path,
    *,
    frames: Sequence[str] = ("aligned",),
    cache: Any = None,
    geodesic_method: str = "heat",
    geodesic_cache: Any = None,
    progress: bool = True,
    plots: bool = True,
    pipeline: str | Sequence[str] = "nn",
    fmap_settings: Any = None,
    jobs: int = 1,
    descriptor_cache: Any = True,
) -> Any:
    """Describe the shapes in ``index_pairs`` with every method, evaluate, write the report.

    With several ``frames`` modes, frame-dependent methods (the AWFT ones) are reported once
    per mode as ``awft[aligned]``, ``awft[reference]``; isotropic ones once.

    ``pipeline`` (a comma list or a sequence, see :data:`PIPELINES`) says how descriptors
    become a map: ``nn`` rows keep the method's name, the others are reported as
    ``<method>+<pipeline>`` (``awft+fmap+zoomout``) with the geodesic metrics only;
    ``learned-fmap[+zoomout]:CKPT`` evaluates a trained model (it computes its own inputs).
    ``fmap_settings`` is a :class:`~torch_awft.spectral.fmaps.FmapSettings` (defaults if None).
    ``jobs`` worker processes describe the shapes and evaluate the ``nn`` pipeline, one
    target shape (geodesic rows) per task (:func:`~torch_awft.eval.report.evaluate_methods`);
    the map pipelines run in this process.  ``descriptor_cache`` is
    :func:`describe_samples`'s (default: ``<cache>/descriptors`` when ``cache`` is given).

    Writes ``curves.csv``, ``pairs.csv``, ``summary.csv``, ``summary.md``, ``timing.json``
    (with seconds per pair of each map pipeline) and PNG figures to ``out``; returns the
    :class:`~torch_awft.eval.report.EvaluationResults`.
    """
    from torch_awft.eval.report import EvaluationResults, evaluate_maps, evaluate_methods

    check_evaluation(methods, pipeline)
    pipes = parse_pipelines(pipeline)
    learned = {p: _load_fmap_model(p.split(":", 1)[1]) for p in pipes
               if p.startswith("learned-fmap")}
    methods = list(methods)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    used = sorted({i for p in index_pairs for i in p})
    samples = {i: dataset[i] for i in used}
    t0 = time.perf_counter()
    descriptors: dict[str, dict[str, np.ndarray]] = {}
    iso = [m for m in methods if not m.startswith("awft")]
    aniso = [m for m in methods if m.startswith("awft")]
    for k, fr in enumerate(frames):
        todo = aniso + (iso if k == 0 else [])
        if not todo:
            continue
        got = describe_samples([samples[i] for i in used], todo, frames=fr, cache=cache,
                               progress=progress, jobs=jobs, descriptor_cache=descriptor_cache)
        for m, d in got.items():
            label = m.split(":", 1)[0]  # "awft+head:PATH" is reported as "awft+head"
            name = f"{label}[{fr}]" if (len(frames) > 1 and m in aniso) else label
            descriptors[name] = d
    t1 = time.perf_counter()
    seq = [samples[i] if i in samples else None for i in range(max(used) + 1)]
    pairs = evaluation_pairs(seq, index_pairs, geodesic_method=geodesic_method,
                             geodesic_cache=geodesic_cache,
                             pair_fn=getattr(dataset, "sample_pair", None))
    records = []
    timing: dict[str, Any] = {"describe_s": round(t1 - t0, 2)}
    if "nn" in pipes:
        nn_desc = {n: d for n, d in descriptors.items()
                   if n.split("[", 1)[0] in {m.split(":", 1)[0] for m in methods}}
        records += evaluate_methods(nn_desc, pairs, progress=progress, jobs=jobs).records
    t2 = time.perf_counter()
    timing["evaluate_nn_s"] = round(t2 - t1, 2)
    map_pipes = [p for p in pipes if p != "nn"]
    if map_pipes:
        bases = {samples[i].name: _isotropic_bases(samples[i], frames[0], cache) for i in used}
        meshes = {samples[i].name: samples[i].mesh for i in used}
        maps, clocks = _map_sources(map_pipes, descriptors, methods, learned, bases, meshes,
                                    fmap_settings, cache)
        records += evaluate_maps(maps, pairs, progress=progress).records
        n = max(len(pairs), 1)
        timing["map_s_per_pair"] = {m: round(c[0] / n, 3) for m, c in clocks.items()}
    t3 = time.perf_counter()
    timing["evaluate_maps_s"] = round(t3 - t2, 2)
    results = EvaluationResults(records)
    results.write(out)
    if plots:
        from torch_awft.eval.plots import save_report_figures

        save_report_figures(results, out)
    timing.update({"evaluate_s": round(t3 - t1, 2), "n_pairs": len(pairs),
                   "n_shapes": len(used), "methods": results.methods, "pipelines": pipes})
    if map_pipes:
        timing["fmap_settings"] = _settings_dict(fmap_settings)
    from torch_awft._atomic import atomic_write

    with atomic_write(out / "timing.json", "w") as fh:
        fh.write(json.dumps(timing, indent=1))
    log.info("described %d shapes in %.1f s, evaluated %d pairs in %.1f s",
             len(used), t1 - t0, len(pairs), t3 - t1)
    return results


def _settings_dict(settings: Any) -> dict[str, Any]:
    from dataclasses import asdict

    from torch_awft.spectral.fmaps import FmapSettings

    return asdict(settings or FmapSettings())
