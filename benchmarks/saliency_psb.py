"""Salient points on the 160 PSB models against the BIM landmarks — a PROXY ground truth.

Protocols §2.3: the Dutagaci et al. interest-point data is not available here, so the
hand-picked BIM correspondence landmarks of ``shared/data/PSB/points/<id>.txt`` (one
annotator, 7–24 per model, all votes 1) stand in for it. Absolute AUCs are NOT comparable with
AWFT Table 2 or the Dutagaci figures; rankings between methods run through this same harness
are. With one annotator WME equals FNE.

Methods (all through the same geodesics, NMS and curve code):

* ``AWFT``, ``AWFT2``: 60 TWP maps (α = 300, 12 θ, 5 τ, K = 200), NMS 0.03 / 0.06 D_M, with
  the literal input function ``log(|H| + ε)`` of protocols §2.1 (``offset="none"``);
* ``WFT``: the same with the isotropic operator alone (5 maps), NMS 0.03;
* ``AWFT-eps``, ``AWFT2-eps``, ``WFT-eps``: the same with ``log(1 + |H|/ε)`` (``offset="eps"``,
  the library default, see :mod:`torch_awft.apps.saliency`);
* ``MeanCurv``, ``HKS``, ``MeshSaliency``: classical baselines (``|H|``; HKS at t = 0.0055;
  Lee et al. 2005), NMS 0.03.

Outputs in ``--out``: ``summary.md`` (AUC tables), ``curves.csv`` (mean curves per method and
category), ``per_model.csv``, ``curves.png``, ``renders/*.png`` and ``models/<id>.json`` (per
model results, reused by a rerun with the same parameters, so an interrupted run resumes).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/saliency_psb.py --cache /tmp/awft_cache --limit 8
    OMP_NUM_THREADS=1 python benchmarks/saliency_psb.py --cache /tmp/awft_cache   # all 160
    python benchmarks/saliency_psb.py --measure 123 --cache /tmp/awft_cache       # time/memory
    python benchmarks/saliency_psb.py --measure 90 --subdivide --cache /tmp/c      # ~30k vertices
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft._atomic import atomic_write
from torch_awft.apps.saliency import (
    PAPER_ALPHA,
    PAPER_TAUS,
    PAPER_THETAS,
    SaliencyPipeline,
    detect_baseline,
    detect_salient_points,
    render_saliency,
)
from torch_awft.eval.saliency import (
    DEFAULT_RADII,
    MeshGeodesics,
    auc,
    close_pairs,
    error_curves,
    load_proxy_ground_truth,
)
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute

log = logging.getLogger("saliency_psb")

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
#: name -> (kind, options); kind "pipe:<method>:<offset>:<setting>" or "base:<baseline>"
METHODS = {
    "AWFT": "pipe:awft:none:awft",
    "AWFT2": "pipe:awft:none:awft2",
    "WFT": "pipe:wft:none:awft",
    "AWFT-eps": "pipe:awft:eps:awft",
    "AWFT2-eps": "pipe:awft:eps:awft2",
    "WFT-eps": "pipe:wft:eps:awft",
    "MeanCurv": "base:mean_curvature",
    "HKS": "base:hks",
    "MeshSaliency": "base:mesh_saliency",
}
RENDER_METHODS = ("AWFT", "AWFT-eps", "MeshSaliency")
SCHEMA = 1


def model_list(data: Path, categories: list[str] | None, models: list[int] | None, limit: int):
    """``[(id, category)]``: all 160 in category order, or interleaved across categories when
    ``limit`` is set (so a quick run sees every category)."""
    cats = json.loads((data / "PSB" / "categories.json").read_text())
    if categories:
        cats = {c: cats[c] for c in categories}
    if models:
        want = set(models)
        return [(i, c) for c, ids in cats.items() for i in ids if i in want]
    if limit:
        out, depth = [], 0
        while len(out) < limit and any(depth < len(v) for v in cats.values()):
            out += [(ids[depth], c) for c, ids in cats.items() if depth < len(ids)]
            depth += 1
        return out[:limit]
    return [(i, c) for c, ids in cats.items() for i in ids]


def run_model(mid: int, cat: str, args, params: dict) -> dict:
    """All methods on one model; returns a JSON-able record."""
    t0 = time.perf_counter()
    path = args.data / "PSB" / "meshes" / f"{mid}.ply"
    mesh = load_mesh(path)
    bases = precompute(
        mesh,
        alphas=(PAPER_ALPHA,),
        thetas=PAPER_THETAS,
        k=args.k,
        include_isotropic=True,
        cache=args.cache,
        jobs=args.jobs,
    )
    t_bases = time.perf_counter() - t0
    geo = MeshGeodesics(mesh.vertices, mesh.faces_oriented, args.geodesic)
    diam = geo.diameter()
    gt = load_proxy_ground_truth(args.data, mid, mesh.n_vertices)
    gd = geo.distances(gt.points)
    rec = {
        "model": mid,
        "category": cat,
        "n_vertices": mesh.n_vertices,
        "diameter": diam,
        "n_gt": int(gt.points.size),
        "params": params,
        "seconds_bases": t_bases,
        "close_pairs_2sigma": close_pairs(gt.points, geo, 2 * 0.03 * diam),
        "methods": {},
    }
    pipes: dict[tuple[str, str], SaliencyPipeline] = {}
    for name in args.methods:
        t = time.perf_counter()
        kind = METHODS[name].split(":")
        if kind[0] == "pipe":
            _, meth, offset, setting = kind
            key = (meth, offset)
            if key not in pipes:
                pipes[key] = SaliencyPipeline(
                    mesh,
                    bases,
                    method=meth,
                    geodesics=geo,
                    function_kw={"offset": offset},
                )
            res = pipes[key].detect(setting, keep_maps=False)
        else:
            res = detect_baseline(mesh, bases, kind[1], setting="awft", geodesics=geo)
        c = error_curves(gt.points, res.points, gt_distances=gd, diameter=diam)
        rec["methods"][name] = {
            "points": res.points.tolist(),
            "fne": c.fne.tolist(),
            "fpe": c.fpe.tolist(),
            "wme": c.wme.tolist(),
            "auc": c.auc(),
            "seconds": time.perf_counter() - t,
        }
        if args.render_ids and mid in args.render_ids and name in RENDER_METHODS:
            render_saliency(
                mesh.vertices,
                mesh.faces,
                res.saliency,
                res.points,
                args.out / "renders" / f"{mid}_{name}.png",
                gt_points=gt.points,
                title=f"PSB {mid} ({cat}) {name}: {res.points.size} points (red), "
                f"{gt.points.size} BIM landmarks (white x)",
            )
    rec["seconds"] = time.perf_counter() - t0
    return rec


def aggregate(records: list[dict], methods: list[str]):
    """Mean curves per (method, category) incl. ``"all"``: ``{(m, c): {FNE, FPE, WME, n}}``."""
    out = {}
    cats = ["all", *sorted({r["category"] for r in records})]
    for m in methods:
        for c in cats:
            rs = [r for r in records if c in ("all", r["category"]) and m in r["methods"]]
            if not rs:
                continue
            out[(m, c)] = {
                k.upper(): np.mean([r["methods"][m][k] for r in rs], axis=0)
                for k in ("fne", "fpe", "wme")
            }
            out[(m, c)]["n"] = len(rs)
            out[(m, c)]["points"] = float(np.mean([len(r["methods"][m]["points"]) for r in rs]))
    return out, cats


def add_budget(rec: dict, args) -> bool:
    """Add ``rec["budget"][method]``: AUCs of the G strongest points (G = landmark count).

    Returns whether anything was added (the record is then rewritten)."""
    todo = [m for m in rec["methods"] if m not in rec.get("budget", {})]
    if not todo:
        return False
    mesh = load_mesh(args.data / "PSB" / "meshes" / f"{rec['model']}.ply")
    geo = MeshGeodesics(mesh.vertices, mesh.faces_oriented, args.geodesic)
    gt = load_proxy_ground_truth(args.data, rec["model"], mesh.n_vertices)
    gd = geo.distances(gt.points)
    rec.setdefault("budget", {})
    for m in todo:
        top = rec["methods"][m]["points"][: gt.points.size]
        c = error_curves(gt.points, top, gt_distances=gd, diameter=rec["diameter"])
        rec["budget"][m] = c.auc()
    return True


def _write_json(path: Path, obj: Any) -> None:
    with atomic_write(path, "w") as fh:
        json.dump(obj, fh)


def write_outputs(records: list[dict], args, params: dict, wall: float) -> str:
    methods = [m for m in args.methods if any(m in r["methods"] for r in records)]
    agg, cats = aggregate(records, methods)
    r = DEFAULT_RADII
    with atomic_write(args.out / "curves.csv", "w") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "category", "r", "FNE", "FPE", "WME"])
        for (m, c), a in agg.items():
            for i, ri in enumerate(r):
                w.writerow(
                    [
                        m,
                        c,
                        f"{ri:.3f}",
                        f"{a['FNE'][i]:.6f}",
                        f"{a['FPE'][i]:.6f}",
                        f"{a['WME'][i]:.6f}",
                    ]
                )
    with atomic_write(args.out / "per_model.csv", "w") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "model",
                "category",
                "n_vertices",
                "method",
                "n_gt",
                "n_detected",
                "auc_FNE",
                "auc_FPE",
                "auc_WME",
                "seconds",
            ]
        )
        for rec in records:
            for m in methods:
                x = rec["methods"].get(m)
                if x is None:
                    continue
                w.writerow(
                    [
                        rec["model"],
                        rec["category"],
                        rec["n_vertices"],
                        m,
                        rec["n_gt"],
                        len(x["points"]),
                        f"{x['auc']['FNE']:.4f}",
                        f"{x['auc']['FPE']:.4f}",
                        f"{x['auc']['WME']:.4f}",
                        f"{x['seconds']:.2f}",
                    ]
                )
    n_models = len(records)
    per_cat = ", ".join(f"{c} {agg[(methods[0], c)]['n']}" for c in cats[1:]) if methods else ""
    lines = [
        "# Salient points on PSB against a PROXY ground truth",
        "",
        "**Proxy ground truth:** the BIM correspondence landmarks (`PSB/points/<id>.txt`, one "
        "annotator per category, 7–24 points, all votes 1) — not the Dutagaci et al. "
        "interest points. Absolute values are not comparable with AWFT Table 2 (0.57–0.63) "
        "or the Dutagaci curves; only the ranking of methods run through this harness is. "
        "With one annotator WME = FNE (reported as such).",
        "",
        f"Models: {n_models} ({per_cat})",
        f"Geodesics: {args.geodesic} (edge graph); tolerance r = 0…0.12 D_M in steps of 0.001; "
        "AUC = trapezoid area / 0.12 (lower is better); curves averaged over models; greedy "
        "one-to-one matching.",
        f"Settings: α = {PAPER_ALPHA:g}, 12 θ = lπ/12, τ = {list(PAPER_TAUS)}, K = {args.k}; "
        "final threshold 0.1, half-maximum windows, per-map NMS on.",
        "",
        "| method | AUC FNE | AUC FPE | AUC WME (= FNE) | mean #points | mean s/model |",
        "|---|---|---|---|---|---|",
    ]
    for m in methods:
        a = agg[(m, "all")]
        secs = np.mean([rec["methods"][m]["seconds"] for rec in records if m in rec["methods"]])
        lines.append(
            f"| {m} | {auc(a['FNE'], r):.3f} | {auc(a['FPE'], r):.3f} | {auc(a['WME'], r):.3f} "
            f"| {a['points']:.1f} | {secs:.2f} |"
        )
    lines += [
        "",
        "Per category, AUC FNE / FPE:",
        "",
        "| method | " + " | ".join(cats[1:]) + " |",
        "|---|" + "---|" * (len(cats) - 1),
    ]
    for m in methods:
        cells = [
            f"{auc(agg[(m, c)]['FNE'], r):.2f} / {auc(agg[(m, c)]['FPE'], r):.2f}" for c in cats[1:]
        ]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    budget = [rec.get("budget", {}) for rec in records]
    if all(m in b for b in budget for m in methods):
        lines += [
            "",
            "Extra analysis (not part of the protocol): equal budget — each method's G "
            "strongest points, G = the model's landmark count, so that FNE and FPE are "
            "comparable across methods that return different numbers of points.",
            "",
            "| method | AUC FNE (top-G) | AUC FPE (top-G) |",
            "|---|---|---|",
        ]
        for m in methods:
            fne = np.mean([b[m]["FNE"] for b in budget])
            fpe = np.mean([b[m]["FPE"] for b in budget])
            lines.append(f"| {m} | {fne:.3f} | {fpe:.3f} |")
    close = sum(rec["close_pairs_2sigma"] for rec in records)
    lines += [
        "",
        f"Landmark pairs closer than 2σD_M (σ = 0.03), kept unmerged: {close} over "
        f"{n_models} models.",
        f"Mean landmark count {np.mean([rec['n_gt'] for rec in records]):.1f}; mean vertex "
        f"count {np.mean([rec['n_vertices'] for rec in records]):.0f}; mean precompute "
        f"(or cache read) {np.mean([rec['seconds_bases'] for rec in records]):.1f} s/model; "
        f"wall time this run {wall:.0f} s (threads: OMP_NUM_THREADS="
        f"{os.environ.get('OMP_NUM_THREADS', 'unset')}).",
    ]
    text = "\n".join(lines) + "\n"
    with atomic_write(args.out / "summary.md", "w") as fh:
        fh.write(text)
    plot_curves(agg, methods, args.out / "curves.png", n_models)
    return text


def plot_curves(agg, methods, path: Path, n_models: int) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4), dpi=110)
    FigureCanvasAgg(fig)
    for i, key in enumerate(("FNE", "FPE", "WME")):
        ax = fig.add_subplot(1, 3, i + 1)
        for m in methods:
            style = "--" if m.endswith("-eps") else ("-" if m.startswith(("AWFT", "WFT")) else ":")
            ax.plot(DEFAULT_RADII, agg[(m, "all")][key], style, label=m)
        ax.set_xlabel("r (fraction of geodesic diameter)")
        ax.set_title(f"{key} (PROXY GT: BIM landmarks, {n_models} models)", fontsize=9)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    fig.axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def measure(args) -> int:
    """Time and peak memory of the saliency command on one mesh (optionally subdivided)."""
    import trimesh

    path = args.data / "PSB" / "meshes" / f"{args.measure}.ply"
    mesh = load_mesh(path)
    if args.subdivide:
        v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
        mesh = load_mesh(v, f, source=f"{path} (midpoint-subdivided)")
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = time.perf_counter()
    res = detect_salient_points(mesh, setting="awft", k=args.k, cache=args.cache, jobs=args.jobs)
    wall = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {
        "mesh": mesh.source,
        "n_vertices": mesh.n_vertices,
        "k": args.k,
        "n_maps": len(res.map_specs),
        "points": int(res.points.size),
        "seconds_total": round(wall, 2),
        **{f"seconds_{k}": round(v, 2) for k, v in res.timings.items()},
        "peak_rss_mb": round(rss, 1),
        "rss_before_mb": round(rss0, 1),
        "threads": os.environ.get("OMP_NUM_THREADS", "unset"),
    }
    print(json.dumps(out))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="shared/data folder")
    p.add_argument("--cache", help="precompute cache folder (strongly recommended)")
    p.add_argument("--out", type=Path, default=Path("results/saliency_psb"))
    p.add_argument("--limit", type=int, default=0, help="only N models (across categories)")
    p.add_argument("--models", type=int, nargs="*", help="explicit PSB ids")
    p.add_argument("--categories", nargs="*", help="restrict to these categories")
    p.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    p.add_argument("--k", type=int, default=200)
    p.add_argument("--jobs", type=int, default=1, help="worker processes for eigensolves")
    p.add_argument("--geodesic", default="dijkstra", choices=["dijkstra", "heat"])
    p.add_argument("--render", type=int, default=4, help="render the first N models (0: none)")
    p.add_argument("--no-resume", action="store_true", help="ignore models/<id>.json")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--measure", type=int, help="time/memory of the saliency command on one id")
    p.add_argument("--subdivide", action="store_true", help="with --measure: 4x the vertices")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if not (args.data / "PSB" / "points").is_dir():
        print(f"error: no PSB/points under {args.data} (give --data)", file=sys.stderr)
        return 2
    if args.measure is not None:
        return measure(args)
    items = model_list(args.data, args.categories, args.models, args.limit)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "models").mkdir(exist_ok=True)
    # render the first models of each category in turn (one per category first)
    seen: dict[str, int] = {}
    depth = []
    for mid, cat in items:
        depth.append((seen.get(cat, 0), mid))
        seen[cat] = seen.get(cat, 0) + 1
    args.render_ids = {mid for _, mid in sorted(depth)[: args.render]}
    params = {"schema": SCHEMA, "k": args.k, "geodesic": args.geodesic}
    records = []
    from tqdm import tqdm

    t0 = time.perf_counter()
    bar = tqdm(items, desc="saliency PSB", unit="model", disable=args.no_progress, file=sys.stderr)
    for mid, cat in bar:
        bar.set_postfix_str(f"{cat} {mid}")
        f = args.out / "models" / f"{mid}.json"
        rec = None
        if f.is_file() and not args.no_resume:
            old = json.loads(f.read_text())
            if (
                old.get("params") == params
                and all(m in old["methods"] for m in args.methods)
                and not (
                    mid in args.render_ids
                    and not all(
                        (args.out / "renders" / f"{mid}_{m}.png").is_file()
                        for m in RENDER_METHODS
                        if m in args.methods
                    )
                )
            ):
                rec = old
        if rec is None:
            rec = run_model(mid, cat, args, params)
            add_budget(rec, args)
            _write_json(f, rec)
        elif add_budget(rec, args):
            _write_json(f, rec)
        records.append(rec)
    print(write_outputs(records, args, params, time.perf_counter() - t0))
    print(f"outputs in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
