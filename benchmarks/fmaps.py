"""Functional-map pipeline benchmark: seconds per pair at inference on FAUST_r-sized shapes.

Two FAUST_r shapes (tr_reg_080, tr_reg_081, ≈5k vertices; bases from the precompute cache
or computed) with WKS descriptors (100 channels), timed side by side in one run (interleaved
repeats, median): the per-shape part (projection + descriptor operators, computed once per
shape and shared by all its pairs), the per-pair functional map (k = 30, exact solve), its
point map, ZoomOut 30 -> 100 in steps of 5, the orientation term of Ren et al. 2018, and
pyFM's ZoomOut on the same input when pyFM is installed.  Prints JSON lines and a Markdown
table.

    OMP_NUM_THREADS=1 python benchmarks/fmaps.py --cache /tmp/awft_cache --repeats 3

``evaluate`` runs :func:`torch_awft.apps.correspondence.run_evaluation` with map pipelines on a
documented pair subset (the numbers of the README's functional-map table)::

    OMP_NUM_THREADS=1 python benchmarks/fmaps.py evaluate --dataset faust_r --protocol 80-99 \
        --methods hks,wks,wft,awft --pipeline fmap,fmap+zoomout --subset mod5 \
        --cache /tmp/awft_cache --out /tmp/fmap_eval/faust_r_mod5

``--subset modM`` keeps the ordered pairs (i, j) with (i + j) % M == 0 (i, j: positions in
the test split, i.e. shape id − 80): every shape appears as source and as target; ``--subset
N`` keeps the first N pairs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from torch_awft.spectral import fmaps


def _load(cache):
    from torch_awft.apps.correspondence import _isotropic_bases, describe_samples, make_dataset

    ds = make_dataset("faust_r", cache=cache)
    samples = [ds[0], ds[1]]
    desc = describe_samples(samples, ["wks"], cache=cache, progress=False)["wks"]
    out = []
    for s in samples:
        b = _isotropic_bases(s, "aligned", cache)
        out.append((s, desc[s.name], b.evecs[0][:, :100], b.evals[0][:100], b.mass))
    return out


def evaluate(argv: list[str]) -> None:
    """The ``evaluate`` subcommand (see the module docstring)."""
    from torch_awft.apps.correspondence import make_dataset, run_evaluation

    ap = argparse.ArgumentParser(prog="fmaps.py evaluate")
    ap.add_argument("--dataset", default="faust_r")
    ap.add_argument("--protocol", default="80-99")
    ap.add_argument("--methods", default="hks,wks,wft,awft")
    ap.add_argument("--pipeline", default="fmap,fmap+zoomout")
    ap.add_argument("--subset", default=None, help="modM or N (see the module docstring)")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    ds = make_dataset(args.dataset, cache=args.cache)
    pairs = ds.pairs(args.protocol)
    if args.subset and args.subset.startswith("mod"):
        m = int(args.subset[3:])
        pairs = [(i, j) for i, j in pairs if (i + j) % m == 0]
    elif args.subset:
        pairs = pairs[: int(args.subset)]
    t = time.perf_counter()
    res = run_evaluation(ds, pairs, args.methods.split(","), args.out, cache=args.cache,
                         pipeline=args.pipeline)
    print(res.markdown())
    print(f"{len(pairs)} pairs, {time.perf_counter() - t:.1f} s; report in {args.out}")


def main() -> None:
    import sys

    if sys.argv[1:2] == ["evaluate"]:
        evaluate(sys.argv[2:])
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=None, help="precompute cache folder")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    (sx_, dx, ex, lx, mx), (sy_, dy, ey, ly, my) = _load(args.cache)
    settings = fmaps.FmapSettings()
    w_orient = fmaps.FmapWeights(orientation=1.0)

    def shapes(orient=False):
        kw = dict(k=settings.k, orientation=orient)
        a = fmaps.spectral_shape(dx, ex, lx, mx, vertices=sx_.mesh.vertices,
                                 faces=sx_.mesh.faces_oriented, **kw)
        b = fmaps.spectral_shape(dy, ey, ly, my, vertices=sy_.mesh.vertices,
                                 faces=sy_.mesh.faces_oriented, **kw)
        return a, b

    a, b = shapes()
    ao, bo = shapes(orient=True)
    c = fmaps.fmap_problem(b, a).solve()
    try:
        from pyFM.refine.zoomout import zoomout_refine
    except ImportError:
        zoomout_refine = None
    nit = (settings.zoomout_to - settings.k) // settings.zoomout_step
    cases = {
        "per shape: project + descriptor operators (k=30)": lambda: shapes(),
        "per shape: + orientation operators": lambda: shapes(orient=True),
        "per pair: fmap solve (k=30)": lambda: fmaps.fmap_problem(b, a).solve(),
        "per pair: point map (float32 NN)": lambda: fmaps.point_map(c, b.evecs, a.evecs),
        "per pair: point map (float64 NN)":
            lambda: fmaps.point_map(c, b.evecs, a.evecs, dtype=np.float64),
        "per pair: fmap total": lambda: fmaps.match_shapes(a, b),
        "per pair: fmap+zoomout 30->100 step 5": lambda: fmaps.match_shapes(a, b, zoomout_to=100),
        "per pair: fmap+orient solve": lambda: fmaps.fmap_problem(bo, ao, w_orient).solve(),
        "per pair: zoomout alone (float32 NN)":
            lambda: fmaps.zoomout(c, b.evecs, a.evecs, a.mass, k_final=100, step=5),
    }
    if zoomout_refine is not None:
        cases["per pair: pyFM zoomout_refine (same input)"] = lambda: zoomout_refine(
            c, b.evecs, a.evecs, nit=nit, step=settings.zoomout_step, A2=a.mass,
            return_p2p=True, n_jobs=1)
    times: dict[str, list[float]] = {k: [] for k in cases}
    with threadpool_limits(args.threads):
        for _ in range(args.repeats):
            for name, fn in cases.items():
                t = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t)
    rows = []
    for name, ts in times.items():
        row = {"case": name, "median_s": round(statistics.median(ts), 4),
               "min_s": round(min(ts), 4), "repeats": len(ts), "n_x": int(len(ex)),
               "n_y": int(len(ey)), "threads": args.threads}
        rows.append(row)
        print(json.dumps(row))
    print()
    print(f"| case (N = {len(ex)} / {len(ey)}, {args.threads} thread) | median s | min s |")
    print("|---|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['median_s']:.3f} | {r['min_s']:.3f} |")
    if zoomout_refine is not None:
        ratio = (statistics.median(times["per pair: pyFM zoomout_refine (same input)"])
                 / statistics.median(times["per pair: zoomout alone (float32 NN)"]))
        print(f"\npyFM zoomout / torch_awft zoomout (same input, same run): {ratio:.2f}x")


if __name__ == "__main__":
    main()
