"""Large meshes (issue #16 item 4): wall time and peak memory per stage against N and K.

Meshes (written to ``--work``, default /work/scratch/large/, never into git), all by Loop
subdivision (:func:`torch_awft.geometry.subdivision.loop_subdivision`) of closed meshes:

* ``faust<L>_090``, ``faust<L>_091``: FAUST ``tr_reg_090`` / ``tr_reg_091`` subdivided L = 0, 1, 2
  times (6890, 27554, 110210 vertices; the two shapes identically, for the match stage);
* ``teddy2_170``: PSB teddy 170 (12500 vertices) subdivided twice, 199970 vertices (a third
  level of FAUST would give 440k).

Every stage runs in a fresh subprocess per (mesh, K); a sampling thread reads the process's
resident set size every 20 ms and records its peak within each sub-stage:

``precompute``  curvature (principal curvature + face directions), operators (lumped mass,
                cotangent and 8 anisotropic stiffness matrices), eigen (the 9 eigen-solves),
                write (stack + cache entry) — the steps of :func:`torch_awft.precompute`,
                called one by one; the entry is the one ``precompute`` addresses.
``describe``    ``paper-awft`` (K = 200; a K = 100 copy of the preset for K = 100) from the
                cache: load (cache entry), functions (input functions), transform (AWFT layer).
``cold``        the same descriptor without a cache (precompute + describe in one call).
``match``       :class:`torch_awft.apps.match.Matcher` ``awft`` + ``fmap+zoomout`` (k 30 → 100;
                ZoomOut on 5000 samples from 50k vertices) of ``_090`` to ``_091``, and of the
                teddy to its shuffled, rotated twin, from the cache (paper-awft, K = 200):
                describe two (both shapes), fmap+zoomout (the map); the exact-vertex
                fraction and the mean Euclidean error ×100 / √area against the known truth.

Each sub-stage records wall seconds, CPU seconds (``time.process_time``: one thread, so about
the wall time on an idle core — on a loaded machine the only meaningful time) and peak RSS;
the fits and the figure use the CPU seconds and the peak RSS above the process's start.

Prints one JSON line per stage run (also appended to ``WORK/results.jsonl``); ``report`` prints
the Markdown table, the fitted exponents of time and memory in N per stage, and writes the
log-log plot ``benchmarks/figures/large_meshes.png``.

    nice -n 10 python benchmarks/large_meshes.py build
    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/large_meshes.py run \\
        --meshes faust1_090 faust2_090 --k 100 200 --stages precompute describe
    python benchmarks/large_meshes.py report
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "benchmarks" / "figures" / "large_meshes.png"
DATA = Path(os.environ.get("AWFT_DATA_ROOT", "/work/shared/data"))
BASES = {"faust": lambda i: DATA / f"MPI-FAUST/training/registrations/tr_reg_{i:03d}.ply",
         "teddy": lambda i: DATA / f"PSB/meshes/{i}.ply"}
PAGE = os.sysconf("SC_PAGE_SIZE")


# ------------------------------------------------------------------------------------------
# meshes
# ------------------------------------------------------------------------------------------

def mesh_path(work: Path, name: str) -> Path:
    return work / "meshes" / f"{name}.ply"


def build(work: Path) -> None:
    import trimesh

    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.subdivision import loop_subdivision

    (work / "meshes").mkdir(parents=True, exist_ok=True)
    plan = [("faust", 90, 2), ("faust", 91, 2), ("teddy", 170, 2)]
    for base, index, levels in plan:
        m = load_mesh(BASES[base](index))
        v, f = m.vertices, m.faces
        for level in range(levels + 1):
            if level:
                s, f, _ = loop_subdivision(f, v.shape[0])
                v = s @ v
            name = f"{base}{level}_{index:03d}"
            if base == "teddy" and level < levels:
                continue
            trimesh.Trimesh(v, f, process=False).export(mesh_path(work, name))
            print(json.dumps({"mesh": name, "n_vertices": int(v.shape[0]),
                              "n_faces": int(f.shape[0])}), flush=True)
            if base == "teddy":  # from the file as written (float32 coordinates)
                source = load_mesh(mesh_path(work, name))
                _write_twin(work, name, source.vertices, source.faces)


def _write_twin(work: Path, name: str, v: np.ndarray, f: np.ndarray) -> None:
    """``NAME_twin``: the same surface with its vertices shuffled (seeded), rotated and moved,
    the teddy's match target; ``NAME_twin.truth.npy`` holds each source vertex's twin."""
    import trimesh
    from scipy.spatial.transform import Rotation

    perm = np.random.default_rng(20261225).permutation(v.shape[0])  # twin vertex j = perm[j]
    truth = np.argsort(perm)
    rot = Rotation.random(random_state=7).as_matrix()
    twin = v[perm] @ rot.T + np.array([0.3, -0.2, 0.1])
    trimesh.Trimesh(twin, truth[f], process=False).export(mesh_path(work, f"{name}_twin"))
    np.save(work / "meshes" / f"{name}_twin.truth.npy", truth)
    print(json.dumps({"mesh": f"{name}_twin", "n_vertices": int(v.shape[0]),
                      "of": name}), flush=True)


def match_target(work: Path, name: str) -> tuple[str, np.ndarray | None]:
    """The match stage's target of ``name`` and the true map (None: the identity):
    ``faust<L>_091`` for ``faust<L>_090`` (same connectivity), the twin for the teddy."""
    if "_090" in name:
        return name.replace("_090", "_091"), None
    return f"{name}_twin", np.load(work / "meshes" / f"{name}_twin.truth.npy")


# ------------------------------------------------------------------------------------------
# measuring one stage (in the child process)
# ------------------------------------------------------------------------------------------

def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


class Meter:
    """Wall time, CPU time and peak RSS of named (possibly nested) sub-stages; the RSS is
    sampled every 20 ms by a thread."""

    def __init__(self) -> None:
        self.parts: dict[str, dict[str, float]] = {}
        self._open: list[list[int]] = []  # the running peak of each open part
        self._stop = threading.Event()
        threading.Thread(target=self._sample, daemon=True).start()

    def _sample(self) -> None:
        while not self._stop.wait(0.02):
            now = rss_bytes()
            for peak in list(self._open):
                peak[0] = max(peak[0], now)

    @contextmanager
    def part(self, name: str):
        before = rss_bytes()
        peak = [before]
        self._open.append(peak)
        t, cpu = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            wall, cpu = time.perf_counter() - t, time.process_time() - cpu
            self._open.remove(peak)
        self.parts[name] = {"s": round(wall, 2), "cpu_s": round(cpu, 2),
                            "peak_gb": round(max(peak[0], rss_bytes()) / 1e9, 3),
                            "start_gb": round(before / 1e9, 3)}

    def close(self) -> dict:
        self._stop.set()
        return {"parts": self.parts,
                "maxrss_gb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 3)}


def preset_for(k: int):
    from torch_awft.nn.descriptors import PRESETS

    p = PRESETS["paper-awft"]
    return p if k == p.k else replace(p, name=f"paper-awft-k{k}", k=k)


def cache_for(work: Path, k: int):
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import preset_config

    return BasesCache(work / f"cache-k{k}", dtype=preset_config(preset_for(k)).cache_dtype)


def stage_precompute(meter: Meter, path: Path, k: int, work: Path) -> dict:
    """The steps of :func:`torch_awft.precompute`, timed one by one (same cache entry)."""
    from torch_awft.geometry.cache import mesh_key
    from torch_awft.geometry.curvature import principal_curvature
    from torch_awft.geometry.eigen import eigenpairs_many
    from torch_awft.geometry.frames import face_directions, face_frames
    from torch_awft.geometry.laplacian import (
        anisotropic_stiffness,
        cotangent_stiffness,
        lumped_mass,
    )
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.precompute import (  # _draining: as precompute frees the pairs
        _draining,
        assemble_bases,
        operator_configs,
    )
    from torch_awft.nn.descriptors import preset_config

    cfg = preset_config(preset_for(k))
    cache = cache_for(work, k)
    with meter.part("load"):
        m = load_mesh(path)
        v, f = m.vertices, m.faces_oriented
    configs = operator_configs(cfg.alphas, cfg.thetas, cfg.include_isotropic)
    with meter.part("curvature"):
        curv = principal_curvature(v, f, smoothing=cfg.smoothing, mode="robust")
        directions = face_directions(v, f, curv, cfg.frames)
    t0 = time.perf_counter()
    with meter.part("operators"):
        mass = lumped_mass(v, f)
        stiffness = [cotangent_stiffness(v, f) if c.isotropic else
                     anisotropic_stiffness(v, f, face_frames(v, f, curv, c.theta, cfg.frames,
                                                             directions), c.alpha)
                     for c in configs]
    t1 = time.perf_counter()
    with meter.part("eigen"):
        pairs = eigenpairs_many(stiffness, mass, k, method=cfg.eigen_method, sigma=cfg.sigma,
                                sources=[f"{m.source} [{c.label}]" for c in configs])
    nnz_per_row = float(np.mean([w.nnz for w in stiffness])) / m.n_vertices
    del stiffness
    t2 = time.perf_counter()
    with meter.part("write"):
        key, params = _bases_key(m, cfg)
        bases = assemble_bases(mass, configs, _draining(pairs), m.source, key, params, k,
                               cfg.eigen_method, t1 - t0, t2 - t1,
                               mesh_key=mesh_key(m.vertices, m.faces))
        cache.save(key, bases, bases.meta)
    return {"n_vertices": m.n_vertices, "n_operators": len(configs),
            "nnz_per_row": round(nnz_per_row, 2)}


def _describe(meter: Meter, path: Path, k: int, cache) -> dict:
    import torch

    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.precompute import precompute
    from torch_awft.nn.descriptors import preset_config, preset_functions, preset_layer

    p = preset_for(k)
    with meter.part("load" if cache is not None else "load + precompute"):
        m = load_mesh(path)
        bases = precompute(m, config=preset_config(p), cache=cache)
    if cache is not None and "cache_path" not in bases.meta:
        raise SystemExit(f"{path}: no cache entry for K={k}: run the precompute stage first")
    with meter.part("functions"):
        f = preset_functions(p, m, bases)
    with meter.part("transform"):
        layer = preset_layer(p).to(dtype=torch.float64)
        with torch.no_grad():
            out = layer(torch.as_tensor(f), bases.truncate(p.k)).numpy()
    assert np.all(np.isfinite(out)), "non-finite descriptor"
    return {"n_vertices": m.n_vertices, "channels": int(out.shape[1])}


def stage_describe(meter: Meter, path: Path, k: int, work: Path) -> dict:
    return _describe(meter, path, k, cache_for(work, k))


def stage_cold(meter: Meter, path: Path, k: int, work: Path) -> dict:
    return _describe(meter, path, k, None)


def stage_match(meter: Meter, path: Path, k: int, work: Path) -> dict:
    """From meshes of ``LARGE_MESH`` vertices ZoomOut iterates on 5000 samples (``match
    --zoomout-samples 5000``); every-vertex ZoomOut is O(N²) per iteration."""
    from torch_awft._progress import is_large
    from torch_awft.apps.match import Matcher
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.spectral.fmaps import FmapSettings

    if k != 200:
        raise SystemExit("match uses paper-awft (K = 200)")
    name, truth = match_target(work, path.stem)
    target = mesh_path(work, name)
    source = load_mesh(path)
    samples = 5000 if is_large(source.n_vertices) else None
    matcher = Matcher("awft", "fmap+zoomout", cache=cache_for(work, k),
                      fmap_settings=FmapSettings(zoomout_samples=samples))
    with meter.part("total"):
        with meter.part("describe two"):  # load, bases from the cache, descriptors
            for shape in (path, target):
                matcher.mesh(str(shape))
        with meter.part("fmap+zoomout"):  # the map of the pair (shapes served from memory)
            c = matcher(str(path), str(target))
    truth = np.arange(source.n_vertices) if truth is None else truth
    v = source.vertices  # the error on the source: where its twin vertex sits on it
    back = np.argsort(truth)  # target vertex -> source vertex
    err = np.linalg.norm(v[back[c.map]] - v, axis=1) / np.sqrt(source.area)
    return {"n_vertices": c.n_source, "target": name, "zoomout_samples": samples,
            "exact_fraction": round(float(np.mean(c.map == truth)), 4),
            "mean_error_x100": round(100 * float(err.mean()), 3)}


STAGES = {"precompute": stage_precompute, "describe": stage_describe, "cold": stage_cold,
          "match": stage_match}


def child(stage: str, mesh: str, k: int, work: Path) -> None:
    import torch

    torch.set_num_threads(1)
    logging.basicConfig(level=logging.WARNING, format="    %(asctime)s %(message)s",
                        datefmt="%H:%M:%S", stream=sys.stderr)
    logging.getLogger("torch_awft.progress").setLevel(logging.INFO)
    meter = Meter()
    t = time.perf_counter()
    info = STAGES[stage](meter, mesh_path(work, mesh), k, work)
    wall = time.perf_counter() - t
    rec = {"stage": stage, "mesh": mesh, "k": k, **info, "wall_s": round(wall, 2),
           "cpu_s": round(time.process_time(), 2),
           **meter.close(), "load1": round(os.getloadavg()[0], 2)}
    print("RESULT " + json.dumps(rec), flush=True)


# ------------------------------------------------------------------------------------------
# the parent: runs, table, fits, plot
# ------------------------------------------------------------------------------------------

def run(work: Path, meshes: list[str], ks: list[int], stages: list[str]) -> None:
    results = work / "results.jsonl"
    for mesh in meshes:
        for k in ks:
            for stage in stages:
                if stage == "match" and k != 200:
                    continue
                target = match_target(work, mesh)[0]
                if stage == "match" and not _cached(work, target, k):
                    _spawn("precompute", target, k, work, None)  # its bases, not reported
                _spawn(stage, mesh, k, work, results)


def _bases_key(m, cfg) -> tuple[str, dict]:
    """The cache key of mesh ``m``'s bases under precompute config ``cfg``, and its params."""
    from torch_awft.geometry.cache import cache_key
    from torch_awft.geometry.precompute import key_params, operator_configs

    params = key_params(operator_configs(cfg.alphas, cfg.thetas, cfg.include_isotropic),
                        cfg.frames, cfg.smoothing, cfg.sigma)
    return cache_key(m.vertices, m.faces, params), params


def _cached(work: Path, name: str, k: int) -> bool:
    """Whether the bases of mesh ``name`` at ``k`` are in the benchmark's cache (the entry's
    headers only: at 200k the arrays are 1.4 GB)."""
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.descriptors import preset_config

    m = load_mesh(mesh_path(work, name))
    key, _ = _bases_key(m, preset_config(preset_for(k)))
    return cache_for(work, k).probe(key, k, m.n_vertices)


def _spawn(stage: str, mesh: str, k: int, work: Path, results: Path | None) -> None:
    cmd = [sys.executable, __file__, "child", stage, mesh, str(k), "--work", str(work)]
    print(f"# {stage} {mesh} K={k}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if proc.returncode or not lines:
        print(json.dumps({"stage": stage, "mesh": mesh, "k": k, "failed": proc.returncode}),
              flush=True)
        return
    rec = lines[-1][len("RESULT "):]
    print(rec, flush=True)
    if results is not None:
        with open(results, "a") as fh:
            fh.write(rec + "\n")


def load_results(work: Path) -> list[dict]:
    recs: dict[tuple, dict] = {}
    with open(work / "results.jsonl") as fh:
        for line in fh:
            r = json.loads(line)
            recs[(r["stage"], r["mesh"], r["k"])] = r  # the latest run of each
    return list(recs.values())


def _peak(r: dict) -> float:
    """Peak RSS of the stage's process (GB)."""
    return max([p.get("peak_gb", 0.0) for p in r["parts"].values()] + [r["maxrss_gb"]])


def _work(r: dict) -> float:
    """Peak RSS above the process's start (interpreter, numpy, torch: ~0.26 GB), GB."""
    first = next(iter(r["parts"].values()))
    return max(_peak(r) - first.get("start_gb", 0.0), 1e-3)


def fit(ns: list[int], ys: list[float]) -> float | None:
    """Least-squares slope of log y against log N (None with fewer than two sizes)."""
    if len(set(ns)) < 2:
        return None
    return float(np.polyfit(np.log(ns), np.log(ys), 1)[0])


def _fmt(x: float | None) -> str:
    return "–" if x is None else f"{x:.2f}"


def _cpu(r: dict, part: str | None = None) -> float:
    """CPU seconds of one sub-stage, or of the stage's work (its sub-stages, without the
    process's start: imports); wall seconds where CPU was not recorded."""
    if part is None:
        parts = r["parts"]
        return (_cpu(r, "total") if "total" in parts
                else sum(_cpu(r, name) for name in parts))
    d = r["parts"][part]
    return max(d.get("cpu_s", d["s"]), 1e-2)


def report(work: Path) -> None:
    recs = sorted(load_results(work), key=lambda r: (r["stage"], r["k"], r["n_vertices"]))
    print("| stage | K | N | wall s | work CPU s | sub-stages: CPU s (peak RSS GB) | peak RSS GB "
          "| above start GB | load |")
    print("|---|---:|---:|---:|---:|---|---:|---:|---:|")
    for r in recs:
        parts = ", ".join(f"{n} {_cpu(r, n):.1f}" + (f" ({p['peak_gb']:.2f})" if "peak_gb" in p
                                                    else "")
                          for n, p in r["parts"].items())
        print(f"| {r['stage']} | {r['k']} | {r['n_vertices']} | {r['wall_s']:.1f} "
              f"| {_cpu(r):.1f} | {parts} | {_peak(r):.2f} | {_work(r):.2f} | {r['load1']:.1f} |")
    print()
    print("| stage | K | sizes N | CPU-time exponent (sub-stages) | memory exponent "
          "(above start) |")
    print("|---|---:|---|---|---:|")
    series: dict[tuple, list[dict]] = {}
    for r in recs:
        series.setdefault((r["stage"], r["k"]), []).append(r)
    for (stage, k), rs in sorted(series.items()):
        ns = [r["n_vertices"] for r in rs]
        sub = {name: fit(ns, [_cpu(r, name) for r in rs])
               for name in rs[0]["parts"] if all(name in r["parts"] for r in rs)}
        subs = ", ".join(f"{n} {_fmt(x)}" for n, x in sub.items())
        print(f"| {stage} | {k} | {', '.join(map(str, ns))} | "
              f"{_fmt(fit(ns, [_cpu(r) for r in rs]))} ({subs}) | "
              f"{_fmt(fit(ns, [_work(r) for r in rs]))} |")
    plot(series)


def plot(series: dict[tuple, list[dict]]) -> None:
    """Log-log time and memory (above start) against N per stage and K, with N·K² (time) and
    N·K (memory) reference lines per K and an N^1.5 line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(9.5, 3.8), dpi=80)
    colours = {"precompute": "C0", "describe": "C1", "cold": "C2", "match": "C3"}
    for (stage, k), rs in sorted(series.items()):
        ns = np.array([r["n_vertices"] for r in rs])
        style = dict(color=colours.get(stage, "k"), marker="o", ms=4,
                     ls="-" if k == 200 else "--", label=f"{stage} K={k}")
        ax_t.plot(ns, [_cpu(r) for r in rs], **style)
        ax_m.plot(ns, [_work(r) for r in rs], **style)
    pre = series.get(("precompute", 100)) or next(iter(series.values()))
    n0, t0, m0 = pre[0]["n_vertices"], _cpu(pre[0]), _work(pre[0])
    k0 = pre[0]["k"]
    grid = np.geomspace(n0, max(r["n_vertices"] for rs in series.values() for r in rs), 20)
    for k, ls in ((100, ":"), (200, (0, (1, 4)))):
        ax_t.plot(grid, t0 * grid / n0 * (k / k0) ** 2, color="grey", ls=ls, lw=1,
                  label=f"∝ N·K², K={k}")
        ax_m.plot(grid, m0 * grid / n0 * (k / k0), color="grey", ls=ls, lw=1,
                  label=f"∝ N·K, K={k}")
    ax_t.plot(grid, t0 * (grid / n0) ** 1.5, "k-.", lw=0.8, label="∝ N^1.5")
    ax_t.set(xscale="log", yscale="log", xlabel="vertices N", ylabel="CPU time (s, 1 thread)",
             title="time per stage")
    ax_m.set(xscale="log", yscale="log", xlabel="vertices N", ylabel="peak RSS above start (GB)",
             title="memory per stage")
    ax_t.legend(fontsize=6, ncol=2)
    ax_m.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE)
    print(f"wrote {FIGURE}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["build", "run", "report", "child"])
    ap.add_argument("rest", nargs="*", help="child: STAGE MESH K")
    ap.add_argument("--work", default="/work/scratch/large")
    ap.add_argument("--meshes", nargs="+", default=["faust0_090", "faust1_090", "faust2_090",
                                                    "teddy2_170"])
    ap.add_argument("--k", nargs="+", type=int, default=[100, 200])
    ap.add_argument("--stages", nargs="+", default=["precompute", "describe", "match"],
                    choices=list(STAGES))
    args = ap.parse_args()
    work = Path(args.work)
    if args.command == "build":
        build(work)
    elif args.command == "run":
        run(work, args.meshes, args.k, args.stages)
    elif args.command == "report":
        report(work)
    else:
        stage, mesh, k = args.rest
        child(stage, mesh, int(k), work)


if __name__ == "__main__":
    main()
