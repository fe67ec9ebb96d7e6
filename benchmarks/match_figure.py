"""The README picture: one FAUST_r pair matched by AWFT and by WKS (fmap+zoomout), one row each.

    OMP_NUM_THREADS=1 python benchmarks/match_figure.py --cache /work/cache \
        --out docs/figures/match_faust_r.png

Prints each map's mean geodesic error (normalised by √area of the target) against the FAUST_r
ground truth and the share of rows mapped nearer the mirrored ground truth (flips).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft.apps.match import Matcher, render_correspondence  # noqa: E402
from torch_awft.data.base import read_vts  # noqa: E402
from torch_awft.eval.geodesics import GeodesicSolver  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data-root", default=os.environ.get("AWFT_DATA_ROOT", ""))
    p.add_argument("--pair", nargs=2, default=["tr_reg_080", "tr_reg_081"])
    p.add_argument("--pipeline", default="fmap+zoomout")
    p.add_argument("--methods", default="awft,wks")
    p.add_argument("--cache")
    p.add_argument("--out", default="docs/figures/match_faust_r.png")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    root = Path(args.data_root) / "FAUST_r"
    a, b = (root / "off" / f"{n}.ply" for n in args.pair)
    rows = []
    for method in args.methods.split(","):
        m = Matcher(method, args.pipeline, cache=args.cache)
        c = m(str(a), str(b))
        x, y = m.mesh(str(a)), m.mesh(str(b))
        rows.append((f"{method} + {args.pipeline}", c.map))
        va, vb = (read_vts(root / "corres" / f"{n}.vts") for n in args.pair)
        vs = read_vts(root / "corres" / f"{args.pair[1]}.sym.vts")
        geo = GeodesicSolver(y.vertices, y.faces)
        z = np.sqrt(y.area)
        err = geo.pairwise(vb, c.map[va]) / z
        err_sym = geo.pairwise(vs, c.map[va]) / z
        print(f"{method}: mean error {err.mean():.4f}, rows nearer the mirror "
              f"{np.mean(err_sym < err):.1%}, {c.timings['total']:.1f} s")
    out = render_correspondence(rows, x, y, args.out)
    print(f"wrote {out} ({out.stat().st_size // 1024} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
