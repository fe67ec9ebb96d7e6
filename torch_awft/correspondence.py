"""Correspondence by nearest neighbours in descriptor space: describe shapes, build evaluation
pairs, run the metrics of :mod:`torch_awft.eval` for several methods.

Layer 5 (glue over datasets, descriptors and the evaluation package).

Methods
-------
``hks``, ``wks``, ``gps``, ``wft``, ``bmm``
    Baselines on the isotropic basis (presets of :mod:`torch_awft.descriptors`).
``awft``
    The paper's 80-channel AWFT descriptor (``paper-awft80``), untrained.
``awft100``
    The authors' 100-channel layout (the isotropic block twice).
``awft+head:PATH``
    ``awft`` followed by a trained :class:`~torch_awft.heads.DescriptorHead` checkpoint.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft.descriptors import compute_descriptor

__all__ = ["BASE_METHODS", "describe_samples", "evaluation_pairs", "method_preset"]

log = logging.getLogger(__name__)

BASE_METHODS = {
    "hks": "hks", "wks": "wks", "gps": "gps", "wft": "wft", "bmm": "bmm",
    "awft": "paper-awft80", "awft100": "paper-awft",
}


def method_preset(method: str) -> str:
    """The descriptor preset behind a method name (``awft+head:...`` uses ``awft``'s)."""
    base = method.split("+", 1)[0]
    if base not in BASE_METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {sorted(BASE_METHODS)} "
                         "or 'awft+head:CHECKPOINT'")
    return BASE_METHODS[base]


def describe_samples(
    samples: Sequence[Any],
    methods: Iterable[str],
    *,
    frames: str = "aligned",
    cache: Any = None,
    progress: bool = True,
) -> dict[str, dict[str, np.ndarray]]:
    """Descriptors ``{method: {shape name: (N, C) float64}}`` of dataset samples.

    Each sample's bases are computed once (through the precompute cache) and shared by all
    methods; a method ``awft+head:PATH`` applies the checkpointed head to ``awft``.
    """
    from tqdm import tqdm

    methods = list(methods)
    presets = {m: method_preset(m) for m in methods}
    heads = {m: _load_head(m.split(":", 1)[1]) for m in methods if "+head:" in m}
    out: dict[str, dict[str, np.ndarray]] = {m: {} for m in methods}
    for s in tqdm(samples, desc="describe", unit="shape", disable=not progress):
        bases = _bases_for(s, frames, cache)
        memo: dict[str, np.ndarray] = {}
        for m in methods:
            p = presets[m]
            if p not in memo:
                memo[p], _ = compute_descriptor(s.mesh, p, frames=frames, bases=bases)
            d = memo[p]
            if m in heads:
                d = _apply_head(heads[m], d)
            out[m][s.name] = d
    return out


def _bases_for(sample: Any, frames: str, cache: Any):
    from torch_awft.descriptors import preset_config
    from torch_awft.precompute import precompute

    if getattr(sample, "has_bases", False) and sample.bases.meta.get("frames") == frames:
        return sample.bases
    return precompute(sample.mesh, config=preset_config("paper-awft", frames), cache=cache)


def _load_head(path: str):
    import torch

    from torch_awft.heads import DescriptorHead

    state = torch.load(Path(path), map_location="cpu", weights_only=True)
    if state.get("model", "head") != "head":
        raise ValueError(f"{path}: a {state['model']!r} checkpoint; 'awft+head:' needs a head "
                         "trained on untrained AWFT descriptors (model: head)")
    head = DescriptorHead(**state["head_config"])
    head.load_state_dict(state["head_state"])
    return head.eval()


def _apply_head(head, desc: np.ndarray) -> np.ndarray:
    import torch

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
) -> list[Any]:
    """:class:`~torch_awft.eval.report.Pair` objects for ``(i, j)`` positions in ``samples``.

    Ground truth comes from the samples' correspondence rows (``vts``; identity for FAUST
    registrations and synthetic shapes), the mirrored ground truth from ``vts_sym``.  Pairs
    are sorted by target so that each target's geodesic solver (and its rows) is built once.
    """
    from torch_awft.data.base import make_pair
    from torch_awft.eval.geodesics import GeodesicSolver
    from torch_awft.eval.geodesics import normaliser as make_normaliser

    pairs = []
    solvers: dict[int, Any] = {}
    for i, j in sorted(index_pairs, key=lambda p: (p[1], p[0])):
        x, y = samples[i], samples[j]
        sp = make_pair(x, y)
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
                 seed: int = 1):
    """A dataset by name: ``faust`` (registrations), ``faust_r``, ``synthetic``, or a folder.

    ``synthetic`` ignores ``split`` and uses ``seed`` (the demo trains on seed 0 and
    evaluates on seed 1: other subjects and poses).
    """
    from torch_awft import data

    if name == "faust":
        return data.FaustRegistrations(root, split=split, cache=cache)
    if name == "faust_r":
        return data.FaustR(root, split=split, cache=cache)
    if name == "synthetic":
        return data.SyntheticHumans(seed=seed, cache=cache)
    if Path(name).is_dir():
        return data.MeshFolder(name, cache=cache)
    raise ValueError(f"unknown dataset {name!r}: faust, faust_r, synthetic or a folder")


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
) -> Any:
    """Describe the shapes in ``index_pairs`` with every method, evaluate, write the report.

    With several ``frames`` modes, frame-dependent methods (the AWFT ones) are reported once
    per mode as ``awft[aligned]``, ``awft[reference]``; isotropic ones once.

    Writes ``curves.csv``, ``pairs.csv``, ``summary.csv``, ``summary.md`` and PNG figures to
    ``out``; returns the :class:`~torch_awft.eval.report.EvaluationResults`.
    """
    from torch_awft.eval.report import evaluate_methods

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
                               progress=progress)
        for m, d in got.items():
            label = m.split(":", 1)[0]  # "awft+head:PATH" is reported as "awft+head"
            name = f"{label}[{fr}]" if (len(frames) > 1 and m in aniso) else label
            descriptors[name] = d
    t1 = time.perf_counter()
    seq = [samples[i] if i in samples else None for i in range(max(used) + 1)]
    pairs = evaluation_pairs(seq, index_pairs, geodesic_method=geodesic_method,
                             geodesic_cache=geodesic_cache)
    results = evaluate_methods(descriptors, pairs, progress=progress)
    t2 = time.perf_counter()
    results.write(out)
    if plots:
        from torch_awft.eval.plots import save_report_figures

        save_report_figures(results, out)
    timing = {"describe_s": round(t1 - t0, 2), "evaluate_s": round(t2 - t1, 2),
              "n_pairs": len(pairs), "n_shapes": len(used), "methods": list(descriptors)}
    (out / "timing.json").write_text(json.dumps(timing, indent=1))
    log.info("described %d shapes in %.1f s, evaluated %d pairs in %.1f s",
             len(used), t1 - t0, len(pairs), t2 - t1)
    return results
