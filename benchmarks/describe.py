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
difference of the two descriptors. Every stage also gets its CPU seconds (user + system of
this process and of its reaped children): on a machine shared with other jobs they move far
less than the wall seconds. The eigen workers of ``--jobs`` > 1 are forkserver children, not
this process's, so their CPU is not in the eigen-solves' CPU column (read its wall column).
The loading stage of the previous reader (import trimesh + read) is timed once in a fresh
process.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/describe.py \\
        [MESH (default $AWFT_DATA_ROOT/MPI-FAUST/.../tr_reg_090.ply)] [--repeats 3] \\
        [--threads 1] [--jobs 1] [--against main | --against none]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import resource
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


_TRIMESH_READ = """
import sys, time, warnings
import torch_awft.geometry.mesh, torch_awft.geometry.precompute  # numpy, scipy: needed anyway
c = time.perf_counter()
import trimesh
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    trimesh.load(sys.argv[1], process=False, force="mesh")
print(time.perf_counter() - c)
"""


def trimesh_loading(path: Path) -> float | None:
    """Seconds to import trimesh and read ``path`` with it, in a fresh process (after the
    library's geometry modules, so numpy and scipy are already there):
    the loading stage of a cold ``describe`` before the PLY files of the plain layout were
    read with numpy; ``None`` without trimesh."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    res = subprocess.run([sys.executable, "-c", _TRIMESH_READ, str(path)], capture_output=True,
                         text=True, env=env)
    return float(res.stdout.split()[-1]) if res.returncode == 0 and res.stdout else None


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (not forkserver workers)."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


class _Clock:
    """Wall and CPU seconds per stage: ``with clock("name"): ...``."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        c, cpu = time.perf_counter(), _cpu()
        yield
        self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - c
        self.cpu[name] = self.cpu.get(name, 0.0) + _cpu() - cpu


def one_run(path: Path, out: Path, jobs: int = 1, reference=None,
            reference_first: bool = False) -> tuple[dict[str, float], dict[str, float]]:
    """``(wall, cpu)`` seconds per stage; with ``reference``, also the transform of REV
    (``"transform (REV)"``) and ``"max rel diff vs REV"`` (in ``wall``)."""
    import numpy as np
    import torch
    from torch_awft.curvature import principal_curvature
    from torch_awft.descriptors import PRESETS, preset_config, preset_functions, preset_layer
    from torch_awft.eigen import eigenpairs, eigenpairs_many
    from torch_awft.laplacian import lumped_mass
    from torch_awft.precompute import assemble_bases, operator_configs, stiffness_matrices

    import torch_awft.nn.layer as layer_module
    from torch_awft._atomic import atomic_write
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.mesh.readers import _read_trimesh_file

    p = PRESETS["paper-awft"]
    cfg = preset_config(p, "aligned")
    clock = _Clock()
    with clock("loading"):
        v, f = _read_trimesh_file(path, str(path))
    with clock("validation"):
        mesh = load_mesh(v, f)
    with clock("curvature"):
        principal_curvature(mesh.vertices, mesh.faces_oriented, smoothing=cfg.smoothing,
                            mode="robust")
    configs = operator_configs(cfg.alphas, cfg.thetas, cfg.include_isotropic)
    with clock("operators"):
        mass = lumped_mass(mesh.vertices, mesh.faces_oriented)
        stiff = stiffness_matrices(mesh, configs, "aligned", cfg.smoothing)
    for times in (clock.wall, clock.cpu):  # stiffness_matrices recomputes the curvature
        times["operators"] -= times["curvature"]
    with clock("eigen-solves"):
        pairs = eigenpairs_many(stiff, mass, cfg.k, method=cfg.eigen_method, sigma=cfg.sigma,
                                jobs=jobs)
    bases = assemble_bases(mass, configs, pairs, None, "bench", {}, cfg.k, cfg.eigen_method,
                           0.0, 0.0)
    with clock("input functions"):
        fn = preset_functions(p, mesh, bases, "aligned")

    def transform():
        with torch.no_grad():
            return preset_layer(p).to(torch.float64)(torch.as_tensor(fn), bases.truncate(p.k))

    here = layer_module.total_weighted_power

    def transform_of_reference():  # the same layer calling REV's total_weighted_power
        layer_module.total_weighted_power = reference.total_weighted_power
        try:
            with clock("transform (REV)"):
                return transform().numpy()
        finally:
            layer_module.total_weighted_power = here

    if reference is not None and reference_first:  # alternated: neither always runs first
        ref = transform_of_reference()
    with clock("transform"):
        desc = transform().numpy()
    if reference is not None:
        if not reference_first:
            ref = transform_of_reference()
        scale = np.abs(ref).max(axis=0)
        clock.wall["max rel diff vs REV"] = float((np.abs(desc - ref).max(axis=0)
                                                   / np.where(scale > 0, scale, 1)).max())
    with clock("writing"):
        with atomic_write(out / "desc.npy") as fh:
            np.save(fh, desc)
    for times in (clock.wall, clock.cpu):
        times["total"] = sum(v for k, v in times.items() if k in STAGES)
    with clock("one plain eigsh (iso)"):
        eigenpairs(stiff[0], mass, cfg.k, method="eigsh", sigma=cfg.sigma)
    return clock.wall, clock.cpu


STAGES = ("loading", "validation", "curvature", "operators", "eigen-solves", "input functions",
          "transform", "writing")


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
        trimesh_s = trimesh_loading(Path(args.mesh))
    wall = {k: statistics.median(r[0][k] for r in runs) for k in runs[0][0]}
    cpu = {k: statistics.median(r[1][k] for r in runs) for k in runs[0][1]}
    unit, unit_cpu = wall["one plain eigsh (iso)"], cpu["one plain eigsh (iso)"]
    print(f"{Path(args.mesh).name}, paper-awft, cold cache, {args.threads} thread(s), "
          f"{args.jobs} eigen worker(s), median of {args.repeats}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'stage':<24}{'wall s':>9}{'x eigsh':>9}{'CPU s':>9}{'x eigsh':>9}")
    for k in (*STAGES, "total", "one plain eigsh (iso)"):
        print(f"{k:<24}{wall[k]:9.3f}{wall[k] / unit:9.2f}{cpu[k]:9.3f}{cpu[k] / unit_cpu:9.2f}")
    if trimesh_s is not None:
        print(f"{'(loading via trimesh)':<24}{trimesh_s:9.3f}{trimesh_s / unit:9.2f}"
              "   import + read in a fresh process, once (wall)")
    if reference is not None:
        rev = args.against
        ratios = [(r[0]["transform"] / r[0]["transform (REV)"],
                   r[1]["transform"] / r[1]["transform (REV)"]) for r in runs]
        print(f"transform of {rev}: {wall['transform (REV)']:.3f} s wall "
              f"({wall['transform (REV)'] / unit:.2f} x eigsh), {cpu['transform (REV)']:.3f} s "
              f"CPU ({cpu['transform (REV)'] / unit_cpu:.2f} x eigsh)")
        print(f"transform, this / {rev}, per run (wall, CPU): "
              + ", ".join(f"{w:.2f} / {c:.2f}" for w, c in ratios)
              + f"; median {statistics.median(w for w, _ in ratios):.2f} / "
              f"{statistics.median(c for _, c in ratios):.2f}")
        print(f"descriptor: largest |this - {rev}| / max |{rev}| over channels: "
              f"{max(r[0]['max rel diff vs REV'] for r in runs):.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
