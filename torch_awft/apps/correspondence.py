"""Correspondence by nearest neighbours in descriptor space: describe shapes, build evaluation
pairs, run the metrics of :mod:`torch_awft.eval` for several methods.

Layer 5 (glue over datasets, descriptors and the evaluation package).

Methods
-------
``hks``, ``wks``, ``gps``, ``wft``, ``bmm``
    Baselines on the isotropic basis (presets of :mod:`torch_awft.nn.descriptors`).
``awft``
    The paper's 80-channel AWFT descriptor (``paper-awft80``), untrained.
``awft100``
    The authors' 100-channel layout (the isotropic block twice).
``awft+head:PATH``
    ``awft`` followed by a trained :class:`~torch_awft.nn.heads.DescriptorHead` checkpoint.

Pipelines (how descriptors become a vertex map X -> Y, :func:`run_evaluation`)
-----------------------------------------------------------------------------
Every map follows the direction convention of :mod:`torch_awft.spectral.maps` (``map[x]`` is
the vertex of Y matched to vertex ``x`` of X); :func:`torch_awft.match` runs the same code on
one pair.

``nn``
    Nearest neighbours in descriptor space (CMC, ROC, CQC, mean error, flip rate).
``fmap``, ``fmap+zoomout``
    A functional map on the isotropic bases from the descriptors, then its point map,
    optionally refined by ZoomOut (:mod:`torch_awft.spectral.fmaps`, ``FmapSettings``);
    ``fmap+orient``, ``fmap+orient+zoomout`` add the orientation term of Ren et al. 2018.
    Reported as ``<method>+fmap`` etc.; geodesic metrics only (no CMC / ROC).
``learned-fmap:CKPT``, ``learned-fmap+zoomout:CKPT``
    A trained deep functional-map model (:mod:`torch_awft.nn.fmap_net`; ``CKPT`` a checkpoint
    file or a shipped model name such as ``faust_r``): the point map from its features,
    optionally refined by ZoomOut.  The model computes its own inputs; reported as
    ``<input>+learned-fmap`` / ``<input>+learned-fmap+zoomout``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft.errors import ConfigError
from torch_awft.nn.descriptors import compute_descriptor

__all__ = ["BASE_METHODS", "PIPELINES", "check_evaluation", "describe_samples",
           "evaluation_pairs", "method_preset", "parse_pipelines"]

log = logging.getLogger(__name__)

BASE_METHODS = {
    "hks": "hks", "wks": "wks", "gps": "gps", "wft": "wft", "bmm": "bmm",
    "awft": "paper-awft80", "awft100": "paper-awft",
}


#: Pipeline names accepted by :func:`run_evaluation` (``learned-fmap`` takes ``:CHECKPOINT``).
PIPELINES = ("nn", "fmap", "fmap+zoomout", "fmap+orient", "fmap+orient+zoomout", "learned-fmap",
             "learned-fmap+zoomout")


def parse_pipelines(pipeline: str | Sequence[str]) -> list[str]:
    """Pipeline names from a comma list or a sequence (validated; order kept, duplicates
    dropped)."""
    items = pipeline.split(",") if isinstance(pipeline, str) else list(pipeline)
    out = []
    for p in (x.strip() for x in items):
        if not p:
            continue
        base = p.split(":", 1)[0]
        if base not in PIPELINES:
            raise ConfigError(f"unknown pipeline {p!r}; choose from {', '.join(PIPELINES[:-2])} "
                              "or learned-fmap[+zoomout]:CHECKPOINT")
        if base.startswith("learned-fmap") and ":" not in p:
            raise ConfigError(f"pipeline {base} needs a checkpoint: {base}:PATH")
        if p not in out:
            out.append(p)
    if not out:
        raise ConfigError("no pipeline given")
    return out


def method_preset(method: str) -> str:
    """The descriptor preset behind a method name (``awft+head:...`` uses ``awft``'s)."""
    base = method.split("+", 1)[0]
    if base not in BASE_METHODS:
        raise ConfigError(f"unknown method {method!r}; choose from {sorted(BASE_METHODS)} "
                         "or 'awft+head:CHECKPOINT'")
    return BASE_METHODS[base]


def describe_samples(
    samples: Sequence[Any],
    methods: Iterable[str],
    *,
    frames: str = "aligned",
    cache: Any = None,
    progress: bool = True,
    jobs: int = 1,
) -> dict[str, dict[str, np.ndarray]]:
    """Descriptors ``{method: {shape name: (N, C) float64}}`` of dataset samples.

    Each sample's bases are computed once (through the precompute cache) and shared by all
    methods; a method ``awft+head:PATH`` applies the checkpointed head to ``awft``.
    With ``jobs > 1`` the shapes are described in that many worker processes (one thread
    each); the descriptors are the same.
    """
    from tqdm import tqdm

    methods = list(methods)
    presets = {m: method_preset(m) for m in methods}
    heads = {m: _load_head(m.split(":", 1)[1]) for m in methods if "+head:" in m}
    out: dict[str, dict[str, np.ndarray]] = {m: {} for m in methods}
    wanted = list(dict.fromkeys(presets.values()))
    bar = tqdm(total=len(samples), desc="describe", unit="shape", disable=not progress)
    if jobs > 1 and len(samples) > 1:
        from torch_awft._pool import process_pool

        with process_pool(min(jobs, len(samples))) as pool:
            futures = [pool.submit(_describe_one, s, wanted, frames, cache, True)
                       for s in samples]
            described = []
            for fut in futures:
                described.append(fut.result())
                bar.update()
    else:
        described = []
        for s in samples:
            described.append(_describe_one(s, wanted, frames, cache))
            bar.update()
    bar.close()
    for s, memo in zip(samples, described, strict=True):
        for m in methods:
            d = memo[presets[m]]
            out[m][s.name] = _apply_head(heads[m], d) if m in heads else d
    return out


def _describe_one(sample: Any, presets: Sequence[str], frames: str, cache: Any,
                  single_thread: bool = False) -> dict[str, np.ndarray]:
    """``{preset: (N, C) descriptor}`` of one sample, its bases shared by the presets (also
    a worker task of :func:`describe_samples`)."""
    if single_thread:
        import torch
        from threadpoolctl import threadpool_limits

        torch.set_num_threads(1)
        with threadpool_limits(1):
            return _describe_one(sample, presets, frames, cache)
    bases = _bases_for(sample, frames, cache)
    return {p: compute_descriptor(sample.mesh, p, frames=frames, bases=bases)[0]
            for p in presets}


def _bases_for(sample: Any, frames: str, cache: Any):
    from torch_awft.geometry.precompute import precompute
    from torch_awft.nn.descriptors import preset_config

    if getattr(sample, "has_bases", False) and sample.bases.meta.get("frames") == frames:
        return sample.bases
    return precompute(sample.mesh, config=preset_config("paper-awft", frames), cache=cache)


def check_evaluation(methods: Sequence[str], pipeline: str | Sequence[str] = "nn") -> None:
    """ConfigError (one line) for an unknown method or pipeline or an unreadable checkpoint,
    before anything is computed (the CLI calls it first; :func:`run_evaluation` too)."""
    for m in methods:
        method_preset(m)
        if "+head:" in m:
            _load_head(m.split(":", 1)[1])
    for p in parse_pipelines(pipeline):
        if p.startswith("learned-fmap"):
            _load_fmap_model(p.split(":", 1)[1])


def _load_head(path: str):
    from torch_awft.nn._checkpoint import load_weights
    from torch_awft.nn.heads import DescriptorHead

    state = load_weights(path, "head checkpoint")
    if not isinstance(state, dict) or "head_config" not in state:
        raise ConfigError(f"{path}: not a descriptor-head checkpoint (no head_config)")
    if state.get("model", "head") != "head":
        raise ConfigError(f"{path}: a {state['model']!r} checkpoint; 'awft+head:' needs a head "
                          "trained on untrained AWFT descriptors (model: head)")
    head = DescriptorHead(**state["head_config"])
    head.load_state_dict(state["head_state"])
    head.checkpoint = str(path)
    return head.eval()


def _apply_head(head, desc: np.ndarray) -> np.ndarray:
    import torch

    if desc.shape[1] != head.in_channels:
        raise ConfigError(f"{getattr(head, 'checkpoint', 'head')}: the head takes "
                          f"{head.in_channels} channels, the 'awft' descriptor has "
                          f"{desc.shape[1]} (a checkpoint for another input)")
    with torch.no_grad():
        x = torch.as_tensor(desc, dtype=next(head.parameters()).dtype)
        return head(x).to(torch.float64).numpy()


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
    the map pipelines run in this process.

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
                               progress=progress, jobs=jobs)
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


def _isotropic_bases(sample: Any, frames: str, cache: Any):
    """The sample's bases reduced to the isotropic operator, float64."""
    from torch_awft.geometry.bases import SpectralBases

    b = _bases_for(sample, frames, cache).select([(0.0, 0.0)])
    return SpectralBases(b.mass, b.area, b.configs, b.evals.astype(np.float64),
                         b.evecs.astype(np.float64), b.meta)


def _load_fmap_model(path: str):
    from torch_awft.errors import TorchAWFTError
    from torch_awft.nn.fmap_net import load_fmap_checkpoint

    try:
        return load_fmap_checkpoint(path)
    except TorchAWFTError as exc:  # one line naming the pipeline and the file
        raise ConfigError(f"learned-fmap: {exc}") from None


def _map_sources(pipes, descriptors, methods, learned, bases, meshes, settings, cache=None,
                 fmaps_out=None):
    """``({label: callable(Pair) -> (n_x,) map}, {label: [seconds]})`` for the map pipelines.

    ``descriptors``, ``bases`` and ``meshes`` (keyed by shape name) are read when a pair is
    mapped, so a caller may add shapes after this call (:class:`torch_awft.apps.match.Matcher`
    does).  With a dict ``fmaps_out`` the functional map ``C_yx`` of every axiomatic pair is
    kept there under ``(label, pair.x, pair.y)``.

    Per-shape spectral quantities (projected descriptors, commutativity and orientation
    operators) are computed once per (descriptor, shape) and reused by every pair and every
    pipeline: the pipelines without the orientation term give it weight 0, which ignores the
    orientation operators.
    """
    from torch_awft.spectral import fmaps

    settings = settings or fmaps.FmapSettings()
    kmax = max(settings.k, settings.zoomout_to)
    orient_any = any("orient" in p.split("+")[1:] for p in pipes)
    shapes: dict[tuple[str, str], Any] = {}

    def shape(desc_name: str, name: str):
        key = (desc_name, name)
        if key not in shapes:
            b = bases[name]
            if b.k < kmax:
                raise ConfigError(f"{name}: {b.k} eigenpairs, the fmap pipeline needs {kmax}")
            m = meshes[name]
            shapes[key] = fmaps.spectral_shape(
                descriptors[desc_name][name], b.evecs[0][:, :kmax], b.evals[0][:kmax], b.mass,
                k=settings.k, commutativity=settings.weights.commutativity > 0,
                orientation=orient_any, vertices=m.vertices, faces=m.faces_oriented)
        return shapes[key]

    maps: dict[str, Any] = {}
    clocks: dict[str, list[float]] = {}
    learned_inputs: dict[str, dict[str, Any]] = {}  # checkpoint -> shape -> (inputs, features)

    def timed(label, fn):
        clocks[label] = [0.0]

        def run(pair):
            t = time.perf_counter()
            p2p = fn(pair)
            clocks[label][0] += time.perf_counter() - t
            return p2p

        maps[label] = run

    method_labels = {m.split(":", 1)[0] for m in methods}
    for pipe in pipes:
        if pipe.startswith("learned-fmap"):
            base, ckpt = pipe.split(":", 1)
            model = learned[pipe]
            zoom = base.endswith("+zoomout")
            inputs = learned_inputs.setdefault(ckpt, {})  # per shape, shared by the pairs

            def learned_fn(pair, model=model, zoom=zoom, inputs=inputs):
                import torch

                from torch_awft.nn.fmap_net import predict_shapes, shape_for_mesh

                for name in (pair.x, pair.y):
                    if name not in inputs:
                        # the isotropic bases at hand serve the isotropic inputs (the same
                        # eigenpairs training used); AWFT inputs load all operators
                        own = None if model.input_name.startswith("awft") else bases[name]
                        s = shape_for_mesh(model, meshes[name], cache=cache, name=name,
                                           bases=own)
                        with torch.no_grad():
                            inputs[name] = (s, model.eval().features(s))
                (sx, fx), (sy, fy) = inputs[pair.x], inputs[pair.y]
                p2p, _ = predict_shapes(model, sx, sy, zoomout=zoom, feat_x=fx, feat_y=fy,
                                        zoomout_to=settings.zoomout_to,
                                        zoomout_step=settings.zoomout_step)
                return p2p

            label = f"{model.method}+{base}"
            if len({p.split(":", 1)[1] for p in pipes if p.startswith("learned-fmap")}) > 1:
                c = Path(ckpt)
                label += f"[{c.parent.name}/{c.stem}]" if c.suffix else f"[{ckpt}]"
            timed(label, learned_fn)
            continue
        tokens = set(pipe.split("+")[1:])
        orient = "orient" in tokens
        weights = settings.weights
        if orient and weights.orientation <= 0:
            from dataclasses import replace

            weights = replace(weights, orientation=1.0)  # pyFM README's w_orient
        elif not orient:
            from dataclasses import replace

            weights = replace(weights, orientation=0.0)
        zoom = settings.zoomout_to if "zoomout" in tokens else None
        for desc_name in descriptors:
            if desc_name.split("[", 1)[0] not in method_labels:
                continue

            def fmap_fn(pair, desc_name=desc_name, weights=weights, zoom=zoom,
                        label=f"{desc_name}+{pipe}"):
                p2p, c_yx = fmaps.match_shapes(
                    shape(desc_name, pair.x), shape(desc_name, pair.y),
                    weights=weights, zoomout_to=zoom, zoomout_step=settings.zoomout_step,
                    method=settings.method, return_fmap=True)
                if fmaps_out is not None:
                    fmaps_out[(label, pair.x, pair.y)] = c_yx
                return p2p

            timed(f"{desc_name}+{pipe}", fmap_fn)
    return maps, clocks
