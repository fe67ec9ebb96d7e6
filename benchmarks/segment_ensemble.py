"""k-means ensemble of the consensus segmentation: ``KMeansEnsemble(jobs=1)`` vs ``jobs=N``.

Times the base clusterings alone (the stage that dominates ``torch-awft segment`` on large
meshes) on the prepared AWFT segmentation features of one mesh, the two variants alternated
``--rounds`` times in one run, and checks that the labels are identical. The default mesh is
PSB 192 midpoint-subdivided once (27958 vertices), as in RESULTS.md.

    OMP_NUM_THREADS=1 python benchmarks/segment_ensemble.py --cache C
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft.apps.segmentation import KMeansEnsemble, prepare_features  # noqa: E402
from torch_awft.geometry.mesh import load_mesh  # noqa: E402
from torch_awft.nn.descriptors import compute_descriptor  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", help="mesh file (default: $AWFT_DATA_ROOT/PSB/meshes/192.ply)")
    p.add_argument("--subdivide", type=int, default=1, help="midpoint subdivisions (default 1)")
    p.add_argument("--cache", help="bases cache folder")
    p.add_argument("--runs", type=int, default=24, help="base clusterings per variant")
    p.add_argument("--k", type=int, default=6, help="segments K")
    p.add_argument("--jobs", type=int, default=2, help="worker processes of the parallel variant")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    path = args.mesh or Path(os.environ.get("AWFT_DATA_ROOT", "")) / "PSB/meshes/192.ply"
    mesh = load_mesh(path)
    if args.subdivide:
        import trimesh

        v, f = mesh.vertices, mesh.faces
        for _ in range(args.subdivide):
            v, f = trimesh.remesh.subdivide(v, f)
        mesh = load_mesh(v, f, source=f"{path} (subdivided x{args.subdivide})")
    desc, _ = compute_descriptor(mesh, "segmentation", cache=args.cache)
    x = prepare_features(desc)
    seed = np.random.SeedSequence(0)
    print(f"{mesh.source}: N={mesh.n_vertices}, D={x.shape[1]}, {args.runs} runs, K={args.k}")
    seconds: dict[int, list[float]] = {1: [], args.jobs: []}
    for r in range(args.rounds):
        labels = {}
        for jobs in seconds:
            t = time.perf_counter()
            labels[jobs] = KMeansEnsemble(n_runs=args.runs, jobs=jobs)(x, args.k, seed)
            seconds[jobs].append(time.perf_counter() - t)
            print(f"round {r}: jobs={jobs} {seconds[jobs][-1]:.2f} s", flush=True)
        if not np.array_equal(labels[1], labels[args.jobs]):
            print("error: the labels depend on jobs", file=sys.stderr)
            return 1
    ratios = [a / b for a, b in zip(seconds[1], seconds[args.jobs], strict=True)]
    print(f"speedup jobs={args.jobs} vs 1: " + ", ".join(f"{q:.2f}x" for q in ratios)
          + "; labels identical")
    return 0


if __name__ == "__main__":
    sys.exit(main())
