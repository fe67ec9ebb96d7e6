"""The whole paper descriptor from a mesh file, stage by stage, cold cache (issue #16, item 2).

Times what ``torch-awft describe MESH --preset paper-awft`` does without a cache, one stage at
a time, with the library's own functions: reading the file, validation (``load_mesh`` on the
arrays), curvature, the nine operators (mass, frames, W(α, θ); curvature excluded), the
eigen-solves (``eigenpairs_many`` with the preset's method), the input functions, the
transform (the preset's layer) and writing the ``.npy``.  Each stage is printed as a ratio to
ONE plain scipy ``eigsh`` (shift-invert, ``torch_awft.eigen.eigenpairs(method="eigsh")``) of
the isotropic operator, measured in the same run; medians of ``--repeats`` interleaved runs.

``--against REV`` (default ``main``) also times the transform of revision REV
(``torch_awft/nn/transform.py`` and ``_chunks.py`` taken with ``git show``) on the same inputs,
alternating with the current one, and prints both with their ratio and the largest relative
difference of the two descriptors; CPU seconds (user + system of this process) are printed
next to the wall seconds, since on a loaded machine they move less.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/describe.py \\
        [MESH (default $AWFT_DATA_ROOT/MPI-FAUST/.../tr_reg_090.ply)] [--repeats 3] \\
        [--threads 1] [--jobs 1] [--against main | --against none]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("AWFT_DATA_ROOT", ROOT.parent / "shared" / "data"))
FAUST_PLY = DATA / "MPI-FAUST" / "training" / "registrations" / "tr_reg_090.ply"


def load_transform_of(rev: str, tmp: Path):
    """The module ``torch_awft.nn.transform`` of git revision ``rev``, with its own ``_chunks``
    (the other modules it imports are those of this checkout), or ``None`` without git."""
    import torch_awft.nn.transform  # noqa: F401  (this checkout's _chunks, restored below)

    mods = {}
    for name in ("_chunks", "transform"):
        try:
            src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:torch_awft/nn/{name}.py"],
                                 check=True, capture_output=True, text=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None
        file = tmp / f"{name}_{rev.replace('/', '_')}.py"
        file.write_text(src)
        spec = importlib.util.spec_from_file_location(f"_awft_{rev}_{name}", file)
        mods[name] = importlib.util.module_from_spec(spec)
        here = sys.modules["torch_awft.nn._chunks"]
        if name == "transform":  # its "from torch_awft.nn._chunks import ..." gets rev's module
            sys.modules["torch_awft.nn._chunks"] = mods["_chunks"]
        try:
            spec.loader.exec_module(mods[name])
        finally:
            sys.modules["torch_awft.nn._chunks"] = here
    return mods["transform"]


def _timed(fn):
    c, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - c, time.process_time() - cpu


def one_run(path: Path, out: Path, jobs: int = 1, reference=None,
            reference_first: bool = False) -> dict[str, float]:
    import numpy as np
    import torch
    from torch_awft.curvature import principal_curvature
    from torch_awft.descriptors import PRESETS, preset_config, preset_functions, preset_layer
    from torch_awft.eigen import eigenpairs, eigenpairs_many
    from torch_awft.laplacian import lumped_mass
    from torch_awft.precompute import assemble_bases, operator_configs, stiffness_matrices

    from torch_awft._atomic import atomic_write
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.mesh.readers import _read_trimesh_file

    p = PRESETS["paper-awft"]
    cfg = preset_config(p, "aligned")
    t: dict[str, float] = {}
    c = time.perf_counter()
    v, f = _read_trimesh_file(path, str(path))
    t["loading"] = time.perf_counter() - c
    c = time.perf_counter()
    mesh = load_mesh(v, f)
    t["validation"] = time.perf_counter() - c
    c = time.perf_counter()
    principal_curvature(mesh.vertices, mesh.faces_oriented, smoothing=cfg.smoothing,
                        mode="robust")
    t["curvature"] = time.perf_counter() - c
    configs = operator_configs(cfg.alphas, cfg.thetas, cfg.include_isotropic)
    c = time.perf_counter()
    mass = lumped_mass(mesh.vertices, mesh.faces_oriented)
    stiff = stiffness_matrices(mesh, configs, "aligned", cfg.smoothing)
    t["operators"] = time.perf_counter() - c - t["curvature"]  # it recomputes the curvature
    c = time.perf_counter()
    pairs = eigenpairs_many(stiff, mass, cfg.k, method=cfg.eigen_method, sigma=cfg.sigma,
                            jobs=jobs)
    t["eigen-solves"] = time.perf_counter() - c
    bases = assemble_bases(mass, configs, pairs, None, "bench", {}, cfg.k, cfg.eigen_method,
                           0.0, 0.0)
    c = time.perf_counter()
    fn = preset_functions(p, mesh, bases, "aligned")
    t["input functions"] = time.perf_counter() - c
    import torch_awft.nn.layer as layer_module

    def transform():
        with torch.no_grad():
            return preset_layer(p).to(torch.float64)(torch.as_tensor(fn), bases.truncate(p.k))

    here = layer_module.total_weighted_power

    def transform_of_reference():
        layer_module.total_weighted_power = reference.total_weighted_power
        try:
            return _timed(transform)
        finally:
            layer_module.total_weighted_power = here

    extra = {}
    if reference is not None and reference_first:  # alternated: neither always runs first
        ref, extra["transform (REV)"], extra["transform (REV) cpu"] = transform_of_reference()
    desc, t["transform"], extra["transform cpu"] = _timed(transform)
    desc = desc.numpy()
    if reference is not None:  # the same layer calling REV's total_weighted_power
        if not reference_first:
            ref, extra["transform (REV)"], extra["transform (REV) cpu"] = transform_of_reference()
        ref = ref.numpy()
        scale = np.abs(ref).max(axis=0)
        extra["max rel diff vs REV"] = float((np.abs(desc - ref).max(axis=0)
                                              / np.where(scale > 0, scale, 1)).max())
    c = time.perf_counter()
    with atomic_write(out / "desc.npy") as fh:
        np.save(fh, desc)
    t["writing"] = time.perf_counter() - c
    t["total"] = sum(t.values())
    c = time.perf_counter()
    eigenpairs(stiff[0], mass, cfg.k, method="eigsh", sigma=cfg.sigma)
    t["one plain eigsh (iso)"] = time.perf_counter() - c
    return {**t, **extra}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", nargs="?", default=str(FAUST_PLY))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch / BLAS threads")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes of the eigen-solves")
    ap.add_argument("--against", default="main",
                    help="git revision whose transform is timed alongside ('none': skip)")
    args = ap.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    runs = []
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(args.threads):
        reference = None
        if args.against != "none":
            reference = load_transform_of(args.against, Path(tmp))
            if reference is None:
                print(f"(no transform of {args.against!r} from git: comparison skipped)")
        for i in range(args.repeats):
            runs.append(one_run(Path(args.mesh), Path(tmp), args.jobs, reference, i % 2 == 1))
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    unit = med["one plain eigsh (iso)"]
    print(f"{Path(args.mesh).name}, paper-awft, cold cache, {args.threads} thread(s), "
          f"{args.jobs} eigen worker(s), median of {args.repeats}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'stage':<24}{'seconds':>9}{'x eigsh':>9}")
    for k, v in med.items():
        if k.startswith(("transform", "max rel")) and k != "transform":
            continue
        print(f"{k:<24}{v:9.3f}{v / unit:9.2f}")
    print(f"transform: {med['transform']:.3f} s wall, {med['transform cpu']:.3f} s CPU")
    if reference is not None:
        rev = args.against
        pairs = [(r["transform"] / r["transform (REV)"],
                  r["transform cpu"] / r["transform (REV) cpu"]) for r in runs]
        print(f"transform of {rev}: {med['transform (REV)']:.3f} s wall, "
              f"{med['transform (REV) cpu']:.3f} s CPU; this / {rev} per run (wall, CPU): "
              + ", ".join(f"{w:.2f} / {c:.2f}" for w, c in pairs)
              + f"; median {statistics.median(w for w, _ in pairs):.2f} / "
              f"{statistics.median(c for _, c in pairs):.2f}")
        print(f"descriptor: largest |this - {rev}| / max |{rev}| over channels: "
              f"{max(r['max rel diff vs REV'] for r in runs):.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
