"""Seconds per pair of ``torch_awft.match`` for each method × pipeline, cold and with cached bases.

One FAUST_r pair (N ≈ 5000) and, with ``--large``, the same pair of MPI-FAUST registrations
midpoint-subdivided once (N = 27554, as the other large-mesh rows of RESULTS.md).  Per method,
a *cold* match computes the spectral bases into an empty cache; then every pipeline matches the
pair again with the bases *cached* (read back from that cache: descriptors and the map are
recomputed).  Cold seconds per pipeline = cold bases + describe + that pipeline's map; the
ratio cold / cached is printed side by side from the same run.

    OMP_NUM_THREADS=1 python benchmarks/match.py [--large]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft.apps.match import Matcher  # noqa: E402
from torch_awft.geometry.mesh import load_mesh  # noqa: E402

PIPELINES = ("nn", "fmap", "fmap+zoomout", "fmap+orient+zoomout")


def _pair(root: Path, a: str, b: str, large: bool):
    if not large:
        return [load_mesh(root / "FAUST_r" / "off" / f"{n}.ply") for n in (a, b)]
    import trimesh

    out = []
    for n in (a, b):
        m = load_mesh(root / "MPI-FAUST" / "training" / "registrations" / f"{n}.ply")
        v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
        out.append(load_mesh(v, f, source=f"{n} (FAUST, subdivided)"))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data-root", default=os.environ.get("AWFT_DATA_ROOT", ""))
    p.add_argument("--pair", nargs=2, default=["tr_reg_080", "tr_reg_081"])
    p.add_argument("--methods", default="awft,wks")
    p.add_argument("--pipelines", default=",".join(PIPELINES))
    p.add_argument("--large", action="store_true", help="also N = 27554 (slow: minutes)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    root = Path(args.data_root)
    rows = []
    for large in (False, True) if args.large else (False,):
        x, y = _pair(root, *args.pair, large)
        n = f"{x.n_vertices}/{y.n_vertices}"
        for method in args.methods.split(","):
            with tempfile.TemporaryDirectory(prefix="awft-bench-") as cache:
                t = time.perf_counter()
                cold = Matcher(method, "nn", cache=cache)(x, y).timings
                print(f"N={n} {method}: cold bases {cold['bases']:.2f} s, describe "
                      f"{cold['describe']:.2f} s ({time.perf_counter() - t:.1f} s)", flush=True)
                for pipe in args.pipelines.split(","):
                    warm = Matcher(method, pipe, cache=cache)(x, y).timings
                    cold_s = cold["bases"] + warm["describe"] + warm["map"]
                    rows.append((n, method, pipe, cold_s, warm["total"], warm["bases"],
                                 warm["describe"], warm["map"]))
                    print(f"  {pipe}: cold {cold_s:.2f} s, cached {warm['total']:.2f} s",
                          flush=True)
    print("\n| N (src/tgt) | method | pipeline | cold s/pair | cached s/pair | cold/cached "
          "| cached: bases | describe | map |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for n, method, pipe, c, w, b, d, m in rows:
        print(f"| {n} | {method} | {pipe} | {c:.2f} | {w:.2f} | {c / w:.1f}x | {b:.2f} | "
              f"{d:.2f} | {m:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
