"""AWFT Table 1 on the Princeton Segmentation Benchmark: consensus segmentation on five features.

For the eight PSB categories of the AWFT paper's Table 1 (``$AWFT_DATA_ROOT/PSB/categories.json``)
each model is segmented by the probabilistic consensus clustering of
:mod:`torch_awft.apps.segmentation` on HKS, WKS, GPS, WFT and AWFT features
(:func:`torch_awft.nn.descriptors.compute_descriptor`), and scored against every human segmentation
of the model with :mod:`torch_awft.eval.segmentation` (Fidelity/Goodness, protocols §1.3; Cut
Discrepancy, Hamming, Rand index, GCE/LCE, §1.4).

Features (``--features``, default all five):

``hks``, ``wks``
    the library presets (protocols §3.4 defaults, unit area, 100 columns each);
``gps``
    the library preset, first ``--gps-dim`` (default 20) components;
``wft``
    the isotropic counterpart of the AWFT segmentation features: f = 1, τ = 0.002, K = 50,
    squared coefficients on the cotangent basis (50 columns); ``--wft-preset wft`` uses the
    library's matching ``wft`` preset instead;
``awft``
    the ``segmentation`` preset (f = 1, τ = 0.002, α ∈ {100, 300} × 4 angles, K = 50, squared
    coefficients, 400 columns).

All columns are scaled by ``--scaling`` (default: per-column L2 norm, protocols §1.1). The
number of segments is the PSB "ByModel" rule by default (``--k-rule``). Every (model, feature)
uses the seed ``SeedSequence([--seed, model id])``.

Outputs in ``--out``:

* ``results.csv`` — one row per (model, feature): every metric (means over the model's human
  segmentations), K, segments produced, atoms, solver iterations, timings; appended as it goes,
  so ``--resume`` skips finished pairs;
* ``table.png`` — Fidelity and Goodness per category and feature, as bars;
* ``table.md`` — Table 1 laid out as in the paper (rows = categories + mean, columns = HKS,
  WKS, GPS, WFT, AWFT; "Fidelity / Goodness"), the PSB metrics, diagnostics, the run settings
  and the paper's numbers for comparison;
* ``labels/<feature>/<id>.seg`` — the face labels (PSB format);
* ``png/<category>_<id>_<feature>.png`` — renders of the first ``--png`` models per category
  (and of their first human segmentation).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/segmentation_psb.py --out results/seg --cache cache \\
        --limit 2                       # quick: 2 models per category
    python benchmarks/segmentation_psb.py --out results/seg --cache cache --jobs 2 --human
    python benchmarks/segmentation_psb.py --out results/seg --tables-only   # rebuild table.md

The ground truth is each human segmentation with each label one segment (protocols §1.3 open
choice), not the paper's semantic per-category labelling, so the numbers are not expected to
match Table 1 exactly.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft._atomic import atomic_write
from torch_awft.apps.segmentation import (
    CONFIDENCES,
    SCALINGS,
    SOLVER_MODES,
    WEIGHTINGS,
    KMeansEnsemble,
    consensus_segmentation,
    prepare_features,
    render_segmentation,
)
from torch_awft.eval.segmentation import (
    METRIC_KEYS,
    aggregate,
    evaluate_segmentation,
    human_baseline,
    read_seg,
    target_n_segments,
)

log = logging.getLogger("segmentation_psb")

FEATURES = ("hks", "wks", "gps", "wft", "awft")
LABELS = {"hks": "HKS", "wks": "WKS", "gps": "GPS", "wft": "WFT", "awft": "AWFT",
          "human": "Human"}
CATEGORIES = ("airplane", "ant", "bird", "fish", "hand", "octopus", "plier", "teddy")  # Table 1
K_RULES = ("by_model", "by_category", "by_dataset", "by_segmentation")

#: The AWFT paper's Table 1 (Fidelity, Goodness), from shared/docs/anchors.md.
PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "airplane": {"hks": (0.41, 0.82), "wks": (0.38, 0.84), "gps": (0.47, 0.80),
                 "wft": (0.42, 0.85), "awft": (0.48, 0.91)},
    "ant": {"hks": (0.57, 0.97), "wks": (0.61, 0.90), "gps": (0.64, 0.84), "wft": (0.63, 0.90),
            "awft": (0.62, 0.90)},
    "bird": {"hks": (0.44, 0.84), "wks": (0.45, 0.89), "gps": (0.52, 0.86), "wft": (0.44, 0.86),
             "awft": (0.52, 0.89)},
    "fish": {"hks": (0.62, 0.95), "wks": (0.43, 0.92), "gps": (0.43, 0.86), "wft": (0.37, 0.86),
             "awft": (0.39, 0.91)},
    "hand": {"hks": (0.52, 0.91), "wks": (0.55, 0.92), "gps": (0.61, 0.88), "wft": (0.61, 0.88),
             "awft": (0.75, 0.94)},
    "octopus": {"hks": (0.35, 0.98), "wks": (0.35, 0.95), "gps": (0.44, 0.87),
                "wft": (0.32, 0.90), "awft": (0.40, 0.95)},
    "plier": {"hks": (0.35, 0.90), "wks": (0.36, 0.92), "gps": (0.43, 0.83), "wft": (0.39, 0.88),
              "awft": (0.51, 0.91)},
    "teddy": {"hks": (0.48, 0.90), "wks": (0.51, 0.88), "gps": (0.63, 0.75), "wft": (0.53, 0.83),
              "awft": (0.68, 0.93)},
    "mean": {"hks": (0.47, 0.91), "wks": (0.46, 0.90), "gps": (0.52, 0.84), "wft": (0.46, 0.87),
             "awft": (0.54, 0.92)},
}

INFO_COLUMNS = ("category", "model", "feature", "k", "k_values", "n_segments_pred", "n_atoms",
                "n_iter", "converged", "unvisited_fraction", "n_components", "n_features",
                "t_descriptor", "t_segment", "t_eval", "error")
COLUMNS = INFO_COLUMNS + tuple(METRIC_KEYS) + ("n_humans", "n_segments_human",
                                               "n_segments_split")


# --------------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------------


def default_data_root() -> Path | None:
    env = os.environ.get("AWFT_DATA_ROOT")
    if env:
        return Path(env)
    guess = Path(__file__).resolve().parents[2] / "shared" / "data"
    return guess if (guess / "PSB").is_dir() else None


def load_categories(root: Path, names: Sequence[str] | None, limit: int | None
                    ) -> list[tuple[str, int]]:
    path = root / "PSB" / "categories.json"
    if not path.is_file():
        raise SystemExit(f"error: {path} not found (set --data-root or $AWFT_DATA_ROOT)")
    cats = json.loads(path.read_text())
    names = list(names) if names else [c for c in CATEGORIES if c in cats]
    unknown = [c for c in names if c not in cats]
    if unknown:
        raise SystemExit(f"error: unknown categories {unknown}; {path} has {sorted(cats)}")
    out = []
    for c in names:
        ids = sorted(int(i) for i in cats[c])
        out += [(c, i) for i in (ids[:limit] if limit else ids)]
    return out


def load_humans(root: Path, model: int, n_faces: int) -> list[np.ndarray]:
    folder = root / "PSB" / "seg" / str(model)
    files = sorted(folder.glob(f"{model}_*.seg"), key=lambda p: int(p.stem.split("_")[-1]))
    if not files:
        raise FileNotFoundError(f"{folder}: no human segmentations")
    return [read_seg(p, n_faces) for p in files]


# --------------------------------------------------------------------------------------------
# features
# --------------------------------------------------------------------------------------------


def _preset(feature: str, settings: dict[str, Any]):
    from torch_awft.nn.descriptors import PRESETS

    if feature == "awft":
        return PRESETS["segmentation"]
    if feature == "wft":
        if settings["wft_preset"] == "wft":
            return PRESETS["wft"]
        return replace(PRESETS["segmentation"], name="segmentation-wft", slots=((0.0, 0.0),))
    return PRESETS[feature]


def features_of(mesh, feature: str, settings: dict[str, Any]) -> tuple[np.ndarray, float]:
    """Scaled features ``(N, D)`` of one mesh and the descriptor time in seconds."""
    from torch_awft.nn.descriptors import compute_descriptor

    t0 = time.perf_counter()
    desc, _ = compute_descriptor(mesh, _preset(feature, settings), frames=settings["frames"],
                                 cache=settings["cache"])
    dt = time.perf_counter() - t0
    max_cols = settings["gps_dim"] if feature == "gps" else None
    return prepare_features(desc, scaling=settings["scaling"], max_columns=max_cols,
                            source=f"{mesh.source}[{feature}]"), dt


# --------------------------------------------------------------------------------------------
# one model
# --------------------------------------------------------------------------------------------


def _segment(x, k, faces, mass, seed, settings):
    ens = KMeansEnsemble(n_runs=settings["runs"], subspace=settings["subspace"],
                         max_iter=settings["kmeans_iter"])
    return consensus_segmentation(
        x, k, faces=faces, mass=mass, ensemble=ens, seed=seed, max_iter=settings["max_iter"],
        atom_weights=settings["atom_weights"], mode=settings["mode"],
        confidence=settings["confidence"], connectivity=settings["connectivity"],
        max_atoms=settings["max_atoms"],
    )


def _blank(category: str, model: int, feature: str) -> dict[str, Any]:
    row: dict[str, Any] = {c: "" for c in COLUMNS}
    row.update(category=category, model=model, feature=feature)
    return row


def run_model(category: str, model: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """Every requested feature (and the human baseline) on one model; one row each."""
    _limit_threads()
    from torch_awft.geometry.laplacian import lumped_mass
    from torch_awft.geometry.mesh import load_mesh

    root, out = Path(settings["data_root"]), Path(settings["out"])
    rows = []
    try:
        mesh = load_mesh(root / "PSB" / "meshes" / f"{model}.ply")
        humans = load_humans(root, model, mesh.n_faces)
    except Exception as exc:  # noqa: BLE001 - recorded, the run goes on
        row = _blank(category, model, "*")
        row["error"] = f"{type(exc).__name__}: {exc}"
        return [row]
    mass = lumped_mass(mesh.vertices, mesh.faces)
    counts = [int(np.unique(h).size) for h in humans]
    if settings["k_rule"] == "by_segmentation":
        k_values = sorted(set(counts))
    else:
        k_values = [target_n_segments(humans, settings["k_rule"], category)]
    render = settings["png_models"].get(category, ()) and model in settings["png_models"][category]
    if render:
        render_segmentation(mesh.vertices, mesh.faces, humans[0],
                            out / "png" / f"{category}_{model}_human.png",
                            title=f"{category} {model}: human 0")
    if settings["human"] and "human" not in settings["skip"].get(model, ()):
        row = _blank(category, model, "human")
        t0 = time.perf_counter()
        row.update(human_baseline(mesh.vertices, mesh.faces, humans))
        row.update(t_eval=time.perf_counter() - t0, k=k_values[0], k_values=_ks(k_values),
                   n_segments_pred=row.pop("n_segments"))
        rows.append(row)
    for feature in settings["features"]:
        if feature in settings["skip"].get(model, ()):
            continue
        row = _blank(category, model, feature)
        row.update(k=k_values[0], k_values=_ks(k_values))
        try:
            x, t_desc = features_of(mesh, feature, settings)
            seed = np.random.SeedSequence([settings["seed"], model])
            t0 = time.perf_counter()
            res = {k: _segment(x, k, mesh.faces, mass, seed, settings) for k in k_values}
            t_seg = time.perf_counter() - t0
            t0 = time.perf_counter()
            if len(k_values) == 1:
                r = res[k_values[0]]
                ev = evaluate_segmentation(mesh.vertices, mesh.faces, r.face_labels, humans,
                                           pred_vertex_labels=r.labels,
                                           split_components=settings["psb_split"])
            else:  # BySegmentation: each human is scored against the run with its own count
                ev = _by_segmentation(mesh, humans, counts, res, settings["psb_split"])
            first = res[k_values[0]]
            row.update(ev)
            row.update(
                n_segments_pred=row.pop("n_segments"),
                n_atoms=int(np.mean([r.n_atoms for r in res.values()])),
                n_iter=int(np.mean([r.n_iter for r in res.values()])),
                converged=all(r.converged for r in res.values()),
                unvisited_fraction=float(np.mean([r.params["unvisited_vertex_fraction"]
                                                  for r in res.values()])),
                n_components=first.n_components, n_features=x.shape[1],
                t_descriptor=t_desc, t_segment=t_seg, t_eval=time.perf_counter() - t0,
            )
            _write_seg(out / "labels" / feature / f"{model}.seg", first.face_labels)
            if render:
                render_segmentation(
                    mesh.vertices, mesh.faces, first.face_labels,
                    out / "png" / f"{category}_{model}_{feature}.png",
                    title=f"{category} {model}: {LABELS.get(feature, feature)} (K={k_values[0]})",
                )
        except Exception as exc:  # noqa: BLE001 - one failure must not stop the benchmark
            row["error"] = f"{type(exc).__name__}: {exc}"
            log.debug("%s", traceback.format_exc())
        rows.append(row)
    return rows


def _ks(k_values: Sequence[int]) -> str:
    return " ".join(str(k) for k in k_values)


def _by_segmentation(mesh, humans, counts, res, split) -> dict[str, float]:
    parts, weights = [], []
    for k, r in res.items():
        hs = [h for h, c in zip(humans, counts, strict=True) if c == k]
        parts.append(evaluate_segmentation(mesh.vertices, mesh.faces, r.face_labels, hs,
                                           pred_vertex_labels=r.labels,
                                           split_components=split))
        weights.append(len(hs))
    out = {}
    for key in parts[0]:
        vals = np.array([p[key] for p in parts])
        w = np.array(weights, dtype=float)
        ok = np.isfinite(vals)
        out[key] = float(np.sum(vals[ok] * w[ok]) / w[ok].sum()) if ok.any() else float("nan")
    out["n_humans"] = float(len(humans))
    return out


def _write_seg(path: Path, labels: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    np.savetxt(tmp, np.asarray(labels, dtype=np.int64), fmt="%d")
    os.replace(tmp, path)


def _limit_threads() -> None:
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------


def _fmt(x: Any, nd: int = 2) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "–"
    return "–" if not math.isfinite(v) else f"{v:.{nd}f}"


def read_rows(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        lines = list(csv.reader(fh))
    if not lines:
        return []
    header = lines[0]
    if header == list(COLUMNS[: len(header)]):  # an older run's header: columns get appended
        header = list(COLUMNS)
    # rows are appended as models finish: a run killed mid-write leaves a short last row
    done = [r for r in lines[1:] if len(lines[0]) <= len(r) <= len(header)]
    rows = [dict(zip(header, r + [""] * (len(header) - len(r)), strict=True)) for r in done]
    last = {(r["model"], r["feature"]): r for r in rows}  # a pair redone by a rerun: the last
    return list(last.values())


def csv_header(path: Path) -> list[str]:
    with path.open(newline="") as fh:
        return next(csv.reader(fh), [])


def plot_fidelity_goodness(rows: list[dict[str, Any]], path: Path) -> None:
    """Bar chart of Fidelity and Goodness per category and feature (the README figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if not r.get("error")]
    feats = [f for f in (*FEATURES, "human") if any(r["feature"] == f for r in ok)]
    cats = [c for c in CATEGORIES if any(r["category"] == c for r in ok)]
    if not feats or not cats:
        return
    n_models = len({r["model"] for r in ok})
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), sharey=True)
    x = np.arange(len(cats) + 1)
    width = 0.8 / len(feats)
    for ax, metric in zip(axes, ("fidelity", "goodness"), strict=True):
        for i, f in enumerate(feats):
            per_cat = [np.mean([float(r[metric]) for r in ok
                                if r["category"] == c and r["feature"] == f] or [np.nan])
                       for c in cats]
            ax.bar(x + (i - (len(feats) - 1) / 2) * width, [*per_cat, np.nanmean(per_cat)],
                   width, label="human (l.o.o.)" if f == "human" else f.upper(),
                   color="0.6" if f == "human" else None)
        ax.set_xticks(x, [*cats, "mean"], rotation=30)
        ax.set_title(f"{metric.capitalize()} ({n_models} PSB models)")
        ax.set_ylim(0, 1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="lower left")
    fig.tight_layout()
    with atomic_write(path) as fh:
        fig.savefig(fh, format="png", dpi=90)
    plt.close(fig)


def paired_comparison(rows: list[dict[str, Any]], base: str = "awft", n_boot: int = 2000,
                      seed: int = 0) -> dict[str, dict[str, Any]]:
    """``base`` against every other feature on the models both have, per metric:
    ``higher``/``lower`` model counts, ``mean`` difference and its bootstrap ``lo``/``hi``."""
    value = {(int(r["model"]), r["feature"]): r for r in rows if not r.get("error")}
    out: dict[str, dict[str, Any]] = {}
    for other in FEATURES:
        if other == base:
            continue
        models = sorted(m for m, f in value if f == base and (m, other) in value)
        if not models:
            continue
        row: dict[str, Any] = {"n_models": len(models)}
        for metric in ("fidelity", "goodness"):
            d = np.array([float(value[(m, base)][metric]) - float(value[(m, other)][metric])
                          for m in models])
            rng = np.random.default_rng(seed)
            boot = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
            row[metric] = {"higher": int((d > 0).sum()), "lower": int((d < 0).sum()),
                           "mean": float(d.mean()), "lo": float(np.percentile(boot, 2.5)),
                           "hi": float(np.percentile(boot, 97.5))}
        out[other] = row
    return out


def write_tables(rows: list[dict[str, Any]], path: Path, settings: dict[str, Any]) -> str:
    """Markdown report from result rows (CSV rows or fresh dicts)."""
    ok = [r for r in rows if not r.get("error")]
    feats = [f for f in (*FEATURES, "human") if any(r["feature"] == f for r in ok)]
    feats += sorted({r["feature"] for r in ok} - set(feats))
    cats = [c for c in CATEGORIES if any(r["category"] == c for r in ok)]
    cats += sorted({r["category"] for r in ok} - set(cats))
    agg = {f: aggregate([r for r in ok if r["feature"] == f],
                        (*METRIC_KEYS, "n_segments_pred", "n_segments_human", "n_atoms",
                         "n_iter", "unvisited_fraction", "t_descriptor", "t_segment",
                         "t_eval"))
           for f in feats}
    lines = ["# Consensus segmentation on the PSB (AWFT Table 1 categories)", ""]
    n_models = len({r["model"] for r in ok})
    lines += [
        f"{n_models} models, {len(ok)} (model, feature) results"
        + (f", {len(rows) - len(ok)} failed" if len(rows) > len(ok) else "") + ". "
        "Ground truth: every human segmentation of `PSB/seg`, each label one segment, "
        "averaged per model, then per category; *mean* = mean of the category values. "
        "This is not the paper's semantic ground truth (protocols §1.3).",
        "",
    ]

    def table(title: str, key_pair: tuple[str, str] | None, key: str | None, nd: int = 2,
              with_mean: bool = True) -> None:
        lines.extend([f"## {title}", "", "| category | " + " | ".join(LABELS.get(f, f)
                                                                       for f in feats) + " |",
                      "|---" * (len(feats) + 1) + "|"])
        for c in [*cats, "mean"] if with_mean else cats:
            cells = []
            for f in feats:
                a = agg[f].get(c)
                if a is None:
                    cells.append("–")
                elif key_pair:
                    cells.append(f"{_fmt(a[key_pair[0]], nd)} / {_fmt(a[key_pair[1]], nd)}")
                else:
                    cells.append(_fmt(a[key], nd))
            name = f"**{c}**" if c == "mean" else c
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")

    table("Table 1 — Fidelity / Goodness (vertices; higher is better)",
          ("fidelity", "goodness"), None)
    table("Fidelity / Goodness on faces (method's face labels by vertex majority)",
          ("fidelity_face", "goodness_face"), None)
    table("Fidelity / Goodness, area-weighted (= 1 − Rm / 1 − Rf)",
          ("fidelity_area", "goodness_area"), None)

    lines += ["## PSB metrics, mean of the category values (errors: lower is better)", "",
              "| feature | CD | CD (paper) | HD | Rm | Rf | 1 − RI | GCE | LCE | GCEf | LCEf |",
              "|---" * 11 + "|"]
    for f in feats:
        a = agg[f].get("mean", {})
        vals = [a.get(k) for k in ("cd", "cd_paper", "hd", "rm", "rf", "ri", "gce", "lce",
                                   "gcef", "lcef")]
        lines.append(f"| {LABELS.get(f, f)} | " + " | ".join(_fmt(v, 3) for v in vals) + " |")
    lines.append("")
    for key, name in (("cd", "Cut Discrepancy (PSB pooled)"), ("hd", "Hamming distance"),
                      ("ri", "1 − Rand index"), ("gce", "GCE (area)"), ("lce", "LCE (area)")):
        table(f"{name} per category", None, key, nd=3)

    lines += ["## Diagnostics (means over models)", "",
              "| feature | K asked | segments produced | human segments | atoms | solver "
              "iterations | converged | unvisited vertices | descriptor s | segmentation s |",
              "|---" * 10 + "|"]
    for f in feats:
        a = agg[f].get("mean", {})
        rs = [r for r in ok if r["feature"] == f]
        ks = [float(r["k"]) for r in rs if r.get("k") not in ("", None)]
        conv = [str(r.get("converged")) == "True" for r in rs if f != "human"]
        lines.append(
            f"| {LABELS.get(f, f)} | {_fmt(np.mean(ks) if ks else None, 1)} | "
            f"{_fmt(a.get('n_segments_pred'), 1)} | {_fmt(a.get('n_segments_human'), 1)} | "
            f"{_fmt(a.get('n_atoms'), 0)} | {_fmt(a.get('n_iter'), 0)} | "
            f"{(f'{np.mean(conv):.0%}' if conv else '–')} | "
            f"{_fmt(a.get('unvisited_fraction'), 3)} | {_fmt(a.get('t_descriptor'), 1)} | "
            f"{_fmt(a.get('t_segment'), 1)} |"
        )
    lines.append("")

    paired = paired_comparison(ok)
    if paired:
        lines += ["## AWFT against each feature, model by model", "",
                  "Models where AWFT scores higher / lower, the mean difference (AWFT − other) "
                  "and its bootstrap 95% interval over models (2000 resamples, seed 0).", "",
                  "| against | models | Fidelity higher / lower | Fidelity diff [95%] "
                  "| Goodness higher / lower | Goodness diff [95%] |",
                  "|---" * 6 + "|"]
        for other, row in paired.items():
            cells = [f"{row[m]['higher']} / {row[m]['lower']} | {row[m]['mean']:+.3f} "
                     f"[{row[m]['lo']:.3f}, {row[m]['hi']:.3f}]"
                     for m in ("fidelity", "goodness")]
            lines.append(f"| {LABELS.get(other, other)} | {row['n_models']} | "
                         + " | ".join(cells) + " |")
        lines.append("")

    pf = [f for f in FEATURES if f in feats]
    lines += ["## The paper's Table 1 (semantic ground truth; for comparison only)", "",
              "| category | " + " | ".join(LABELS[f] for f in pf) + " |",
              "|---" * (len(pf) + 1) + "|"]
    for c in [*[c for c in cats if c in PAPER_TABLE1], "mean"]:
        cells = [f"{PAPER_TABLE1[c][f][0]:.2f} / {PAPER_TABLE1[c][f][1]:.2f}" for f in pf]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "## Settings", "", "```json",
              json.dumps({k: v for k, v in settings.items()
                          if k not in ("skip", "png_models")}, indent=1, default=str),
              "```", ""]
    text = "\n".join(lines)
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return text


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--data-root", help="folder holding PSB/ (default $AWFT_DATA_ROOT)")
    p.add_argument("--cache", help="precompute cache folder for the spectral bases")
    p.add_argument("--categories", help="comma-separated subset (default: the 8 of Table 1)")
    p.add_argument("--limit", type=int, help="first N models of each category")
    p.add_argument("--models", help="comma-separated model ids (overrides --limit)")
    p.add_argument("--features", default=",".join(FEATURES),
                   help=f"comma-separated subset of {FEATURES}")
    p.add_argument("--human", action="store_true",
                   help="also score the leave-one-out human baseline")
    p.add_argument("--k-rule", default="by_model", choices=K_RULES)
    p.add_argument("--runs", type=int, default=100, help="base clusterings T (default 100)")
    p.add_argument("--subspace", type=float, default=0.5, help="column fraction per run")
    p.add_argument("--kmeans-iter", type=int, default=100)
    p.add_argument("--max-iter", type=int, default=100_000, help="consensus solver iterations")
    p.add_argument("--mode", default="sequential", choices=SOLVER_MODES)
    p.add_argument("--atom-weights", default="count", choices=WEIGHTINGS)
    p.add_argument("--confidence", default="max", choices=CONFIDENCES)
    p.add_argument("--connectivity", default="keep", choices=("keep", "split"))
    p.add_argument("--max-atoms", type=int, default=16_000)
    p.add_argument("--psb-split", action="store_true",
                   help="score the PSB metrics on connected patches of the prediction (as the "
                        "PSB's segPreprocess); Fidelity/Goodness unchanged")
    p.add_argument("--scaling", default="l2", choices=SCALINGS)
    p.add_argument("--gps-dim", type=int, default=20)
    p.add_argument("--wft-preset", default="segmentation-wft",
                   choices=("segmentation-wft", "wft"))
    p.add_argument("--frames", default="aligned", choices=("aligned", "reference"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--png", type=int, default=1, help="models rendered per category")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (over models)")
    p.add_argument("--resume", action="store_true", help="skip pairs already in results.csv")
    p.add_argument("--tables-only", action="store_true", help="rebuild table.md from the CSV")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def interleave_categories(tasks: list[tuple[str, int]]) -> list[tuple[str, int]]:
    """Round-robin over categories, so an interrupted run stays balanced across them."""
    by_category: dict[str, list[tuple[str, int]]] = {}
    for task in tasks:
        by_category.setdefault(task[0], []).append(task)
    rounds = itertools.zip_longest(*by_category.values())
    return [task for round_ in rounds for task in round_ if task is not None]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "results.csv"
    features = [f.strip() for f in args.features.split(",") if f.strip()]
    bad = [f for f in features if f not in FEATURES]
    if bad:
        raise SystemExit(f"error: unknown features {bad}; choose from {FEATURES}")
    root = Path(args.data_root) if args.data_root else default_data_root()
    settings: dict[str, Any] = {
        "data_root": str(root), "out": str(out), "cache": args.cache, "features": features,
        "human": args.human, "k_rule": args.k_rule, "runs": args.runs,
        "subspace": args.subspace, "kmeans_iter": args.kmeans_iter, "max_iter": args.max_iter,
        "mode": args.mode, "atom_weights": args.atom_weights, "confidence": args.confidence,
        "connectivity": args.connectivity, "max_atoms": args.max_atoms,
        "scaling": args.scaling, "psb_split": args.psb_split, "gps_dim": args.gps_dim,
        "wft_preset": args.wft_preset, "frames": args.frames, "seed": args.seed,
    }
    if args.tables_only:  # the settings of the run that wrote the CSV, when recorded
        saved = out / "settings.json"
        if saved.is_file():
            settings = json.loads(saved.read_text())
        print(write_tables(read_rows(csv_path), out / "table.md", settings))
        plot_fidelity_goodness(read_rows(csv_path), out / "table.png")
        return 0
    if root is None:
        raise SystemExit("error: no data root: pass --data-root or set $AWFT_DATA_ROOT")
    cats = [c.strip() for c in args.categories.split(",")] if args.categories else None
    tasks = load_categories(root, cats, None if args.models else args.limit)
    if args.models:
        wanted = {int(m) for m in args.models.split(",")}
        tasks = [t for t in tasks if t[1] in wanted]
    png_models: dict[str, list[int]] = {}
    for c, m in tasks:
        png_models.setdefault(c, [])
        if len(png_models[c]) < args.png:
            png_models[c].append(m)
    old = read_rows(csv_path) if args.resume else []
    skip: dict[int, set[str]] = {}
    for r in old:
        if not r.get("error"):
            skip.setdefault(int(r["model"]), set()).add(r["feature"])
    settings.update(skip=skip, png_models=png_models)
    wanted_feats = set(features) | ({"human"} if args.human else set())
    tasks = interleave_categories([t for t in tasks if not wanted_feats <= skip.get(t[1], set())])
    with atomic_write(out / "settings.json", "w") as fh:
        json.dump({k: v for k, v in settings.items() if k not in ("skip", "png_models")}, fh,
                  indent=1)
    rows = [r for r in old if not r.get("error")]
    if not args.resume or not csv_path.is_file() or csv_header(csv_path) != list(COLUMNS):
        with atomic_write(csv_path, "w") as fh:
            csv.DictWriter(fh, fieldnames=COLUMNS).writeheader()
            for r in rows:
                csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore").writerow(r)

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="PSB models", unit="model", file=sys.stderr)

    def record(new: list[dict[str, Any]]) -> None:
        with csv_path.open("a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
            for r in new:
                w.writerow(r)
                if r.get("error"):
                    print(f"error: model {r['model']} {r['feature']}: {r['error']}",
                          file=sys.stderr)
        rows.extend(new)
        if bar is not None:
            bar.update(1)
            done = [r for r in new if not r.get("error") and r["feature"] in FEATURES]
            if done:
                bar.set_postfix_str(f"{new[0]['category']} {new[0]['model']}")

    t0 = time.perf_counter()
    if args.jobs <= 1:
        for c, m in tasks:
            record(run_model(c, m, settings))
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futs = [pool.submit(run_model, c, m, settings) for c, m in tasks]
            for fut in as_completed(futs):
                record(fut.result())
    if bar is not None:
        bar.close()
    write_tables(read_rows(csv_path), out / "table.md", settings)
    plot_fidelity_goodness(read_rows(csv_path), out / "table.png")
    n_err = sum(1 for r in rows if r.get("error"))
    print(f"{len(tasks)} models in {time.perf_counter() - t0:.0f} s; "
          f"{n_err} failures; wrote {csv_path} and {out / 'table.md'}")
    return 1 if n_err else 0


if __name__ == "__main__":
    sys.exit(main())
