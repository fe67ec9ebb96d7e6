"""The whole paper descriptor from a mesh file, stage by stage, cold cache (issue #16, item 2).

Times what ``torch-awft describe MESH --preset paper-awft`` does without a cache, one stage at
a time, with the library's own functions: reading the file, validation (``load_mesh`` on the
arrays), curvature, the nine operators (mass, frames, W(α, θ); curvature excluded), the
eigen-solves (``eigenpairs_many`` with the preset's method), the input functions, the
transform (the preset's layer) and writing the ``.npy``.  Each stage is printed as a ratio to
ONE plain scipy ``eigsh`` (shift-invert, ``torch_awft.eigen.eigenpairs(method="eigsh")``) of
the isotropic operator, measured in the same run; medians of ``--repeats`` interleaved runs.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/describe.py \\
        [MESH (default $AWFT_DATA_ROOT/MPI-FAUST/.../tr_reg_090.ply)] [--repeats 3] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("AWFT_DATA_ROOT", ROOT.parent / "shared" / "data"))
FAUST_PLY = DATA / "MPI-FAUST" / "training" / "registrations" / "tr_reg_090.ply"


def one_run(path: Path, out: Path) -> dict[str, float]:
    import numpy as np
    import torch
    from torch_awft.curvature import principal_curvature
    from torch_awft.descriptors import PRESETS, _functions, preset_config, preset_layer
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
    pairs = eigenpairs_many(stiff, mass, cfg.k, method=cfg.eigen_method, sigma=cfg.sigma)
    t["eigen-solves"] = time.perf_counter() - c
    bases = assemble_bases(mass, configs, pairs, None, "bench", {}, cfg.k, cfg.eigen_method,
                           0.0, 0.0)
    c = time.perf_counter()
    fn = _functions(p, mesh, bases, "aligned")
    t["input functions"] = time.perf_counter() - c
    c = time.perf_counter()
    with torch.no_grad():
        desc = preset_layer(p).to(torch.float64)(torch.as_tensor(fn), bases.truncate(p.k))
    desc = desc.numpy()
    t["transform"] = time.perf_counter() - c
    c = time.perf_counter()
    with atomic_write(out / "desc.npy") as fh:
        np.save(fh, desc)
    t["writing"] = time.perf_counter() - c
    t["total"] = sum(t.values())
    c = time.perf_counter()
    eigenpairs(stiff[0], mass, cfg.k, method="eigsh", sigma=cfg.sigma)
    t["one plain eigsh (iso)"] = time.perf_counter() - c
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", nargs="?", default=str(FAUST_PLY))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="torch / BLAS threads")
    args = ap.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(args.threads)
    runs = []
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(args.threads):
        for _ in range(args.repeats):
            runs.append(one_run(Path(args.mesh), Path(tmp)))
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    unit = med["one plain eigsh (iso)"]
    print(f"{Path(args.mesh).name}, paper-awft, cold cache, {args.threads} thread(s), "
          f"median of {args.repeats}")
    print(f"{'stage':<24}{'seconds':>9}{'x eigsh':>9}")
    for k, v in med.items():
        print(f"{k:<24}{v:9.3f}{v / unit:9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
