"""FAUST_r test evaluation of trained deep functional-map models (the README's table).

Runs :func:`torch_awft.apps.correspondence.run_evaluation` (the code behind ``torch-awft evaluate
--pipeline learned-fmap:CKPT``) on the 380 ordered test pairs among shapes 80–99, with and
without ZoomOut (ZoomOut optionally on a subset, ``--zoomout-subset M``: the pairs (i, j) of
test-split positions with (i + j) % M == 0, every shape a source and a target), optionally
split into shards by target (``--shard i/n``: targets with position % n == i) so that shards
run as parallel processes, optionally each unordered pair once (``--unordered``: (i, j) with
i < j, or i > j with ``--reverse``), optionally without the ZoomOut rows
(``--no-zoomout``); other datasets with ``--dataset faust | synthetic | FOLDER`` (a
:class:`~torch_awft.data.MeshFolder`, e.g. the output of ``benchmarks/remesh_faust_r.py``) and
``--protocol all_ordered``; the validation shapes with ``--split train --protocol
all_ordered --shapes 70-79`` (the ZoomOut size is chosen there: ``--zoomout-to``,
``--zoomout-step``, default 30→100 in steps of 5); ``summarize`` merges the shards' per-pair
records into one table:
mean geodesic error ×100 (heat geodesics / √area on the ``vts`` rows), PCK at 0.025 / 0.05 /
0.10, the fraction of flipped maps (closer to the mirrored ground truth ``.sym.vts``), the
worst pair, seconds per pair; ``compare --a A/records.json --b B/s*/records.json`` puts two
evaluations of the same pairs side by side (within / across subjects, pairs worse or better
by more than ``--margin`` ×100).

    python benchmarks/fmap_eval.py run --ckpt faust_r --ckpt faust_r_wks --cache /work/cache \\
        --data-root $AWFT_DATA_ROOT --shard 0/2 --out /tmp/fmap_eval/s0
    python benchmarks/fmap_eval.py summarize /tmp/fmap_eval/s*/records.json
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

_PCK = (0.025, 0.05, 0.10)


def pairs_within(pairs: list[tuple[int, int]], shapes: str) -> list[tuple[int, int]]:
    """The pairs of dataset indices both in ``shapes`` ("LO-HI", inclusive)."""
    try:
        lo, hi = (int(v) for v in shapes.split("-"))
    except ValueError:
        raise SystemExit(f"--shapes {shapes!r}: expected LO-HI, e.g. 70-79") from None
    return [p for p in pairs if lo <= min(p) and max(p) <= hi]


def run(args: argparse.Namespace) -> None:
    from torch_awft._atomic import atomic_write
    from torch_awft.apps.correspondence import make_dataset, run_evaluation
    from torch_awft.spectral.fmaps import FmapSettings

    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache)
    pairs = ds.pairs(args.protocol)
    if args.shapes:
        pairs = pairs_within(pairs, args.shapes)
    settings = FmapSettings(zoomout_to=args.zoomout_to, zoomout_step=args.zoomout_step,
                            zoomout_start=args.zoomout_start,
                            zoomout_feature_weight=args.zoomout_feature_weight)
    i, n = (int(v) for v in args.shard.split("/"))
    pairs = [p for p in pairs if (p[1] % n) == i]
    if args.unordered:
        pairs = [p for p in pairs if (p[0] > p[1]) == args.reverse]
    if args.limit_pairs:
        pairs = pairs[: args.limit_pairs]
    out = Path(args.out)
    rows, secs = [], {}
    m = args.zoomout_subset
    keep = (lambda p: (p[0] + p[1]) % m != 0) if args.complement else \
        (lambda p: (p[0] + p[1]) % m == 0)
    zoom_pairs = [p for p in pairs if keep(p)] if m else pairs
    jobs = [("plain", pairs, ""), ("zoomout", zoom_pairs, "+zoomout")]
    for tag, sub, z in jobs[1:] if args.zoomout_only else jobs[:1] if args.no_zoomout else jobs:
        if not sub:
            continue
        pipes = [f"learned-fmap{z}:{c}" for c in args.ckpt]
        res = run_evaluation(ds, sub, [], out / tag, cache=args.cache, pipeline=pipes,
                             plots=False, geodesic_cache=args.geodesic_cache,
                             progress=not args.quiet, fmap_settings=settings)
        timing = json.loads((out / tag / "timing.json").read_text())
        secs.update({k: [v, len(sub)] for k, v in timing.get("map_s_per_pair", {}).items()})
        for r in res.records:
            thr, curve = r.curves["cqc"]
            rows.append({"method": r.method, "pair": r.pair,
                         "mean_error": r.metrics["mean_error"],
                         "map_flipped": r.metrics["map_flipped"],
                         **{f"pck@{t:g}": float(np.interp(t, thr, curve)) for t in _PCK}})
    with atomic_write(out / "records.json", "w") as fh:
        json.dump({"records": rows, "map_s_per_pair": secs}, fh, indent=1)
    print(f"{len(rows)} records -> {out / 'records.json'}")


def _read(files: list[str]) -> tuple[list[dict], dict[str, list]]:
    """The per-pair records of ``run`` outputs and, per method, (seconds per pair, pairs)."""
    rows, secs = [], {}
    for f in files:
        d = json.loads(Path(f).read_text())
        rows += d["records"]
        for m, (s, n) in d["map_s_per_pair"].items():
            secs.setdefault(m, []).append((s, n))
    return rows, secs


def summarize(args: argparse.Namespace) -> None:
    rows, secs = _read(args.files)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    print("| model / pipeline | pairs | mean err ×100 | PCK@0.025 | PCK@0.05 | PCK@0.10 | "
          "flipped maps | worst pair (×100) | s / pair |")
    print("|---|---|---|---|---|---|---|---|---|")
    out = {}
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        e = np.array([r["mean_error"] for r in rs])
        worst = rs[int(np.argmax(e))]
        s = secs.get(m, [])
        sp = sum(a * b for a, b in s) / max(1, sum(b for _, b in s))
        out[m] = {"n_pairs": len(rs), "mean_error_x100": 100 * float(e.mean()),
                  **{f"pck@{t:g}": float(np.mean([r[f"pck@{t:g}"] for r in rs])) for t in _PCK},
                  "flipped": float(np.mean([r["map_flipped"] for r in rs])),
                  "n_flipped": int(sum(r["map_flipped"] for r in rs)),
                  "worst_pair": worst["pair"], "worst_x100": 100 * float(e.max()),
                  "s_per_pair": sp}
        o = out[m]
        print(f"| {m} | {o['n_pairs']} | {o['mean_error_x100']:.2f} | {o['pck@0.025']:.3f} | "
              f"{o['pck@0.05']:.3f} | {o['pck@0.1']:.3f} | {o['n_flipped']}/{o['n_pairs']} | "
              f"{o['worst_pair']} ({o['worst_x100']:.1f}) | {sp:.2f} |")
    if args.json:
        from torch_awft._atomic import atomic_write

        with atomic_write(Path(args.json), "w") as fh:
            json.dump(out, fh, indent=1)


def _subject(shape: str) -> int:
    """FAUST subject of a shape name (``tr_reg_085`` -> 8)."""
    return int(re.search(r"(\d+)$", shape).group(1)) // 10


def compare(args: argparse.Namespace) -> None:
    """Two evaluations of the same pairs, per method: mean error ×100 overall, within and
    across subjects, and the pairs more than ``--margin`` ×100 worse / better in ``--b``."""
    (rows_a, _), (rows_b, _) = _read(args.a), _read(args.b)
    print("| model / pipeline | pairs | A | B | intra-subject A → B | inter-subject A → B | "
          f"pairs worse in B by > {args.margin:g} | better |")
    print("|---|---|---|---|---|---|---|---|")
    for m in dict.fromkeys(r["method"] for r in rows_a):
        a = {r["pair"]: 100 * r["mean_error"] for r in rows_a if r["method"] == m}
        b = {r["pair"]: 100 * r["mean_error"] for r in rows_b if r["method"] == m}
        pairs = [k for k in a if k in b]
        if not pairs:
            continue
        intra = [k for k in pairs if len({_subject(n) for n in k.split("-")}) == 1]
        inter = [k for k in pairs if k not in set(intra)]

        def mean(d, ks):
            return f"{np.mean([d[k] for k in ks]):.2f}" if ks else "–"

        worse = sum(b[k] > a[k] + args.margin for k in pairs)
        better = sum(b[k] < a[k] - args.margin for k in pairs)
        print(f"| {m} | {len(pairs)} | {mean(a, pairs)} | {mean(b, pairs)} | "
              f"{mean(a, intra)} → {mean(b, intra)} ({len(intra)}) | "
              f"{mean(a, inter)} → {mean(b, inter)} ({len(inter)}) | {worse} | {better} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--ckpt", action="append", required=True,
                   help="checkpoint file or shipped model name (repeatable)")
    r.add_argument("--dataset", default="faust_r")
    r.add_argument("--protocol", default="80-99")
    r.add_argument("--split", default="test",
                   help="dataset split (train: FAUST_r 0-79, whose 70-79 are the validation "
                        "shapes of configs/train_fmap.yaml)")
    r.add_argument("--shapes", metavar="LO-HI",
                   help="only pairs of dataset indices in LO..HI (e.g. --split train "
                        "--protocol all_ordered --shapes 70-79: the 90 validation pairs)")
    r.add_argument("--zoomout-to", type=int, default=100, help="final ZoomOut size")
    r.add_argument("--zoomout-step", type=int, default=5, help="ZoomOut step")
    r.add_argument("--zoomout-start", type=int, help="ZoomOut start size (default: model k)")
    r.add_argument("--zoomout-feature-weight", type=float, default=0.0, metavar="ALPHA",
                   help="weight of the network's features in ZoomOut (FmapSettings)")
    r.add_argument("--data-root")
    r.add_argument("--cache")
    r.add_argument("--geodesic-cache")
    r.add_argument("--shard", default="0/1")
    r.add_argument("--limit-pairs", type=int)
    r.add_argument("--unordered", action="store_true",
                   help="each unordered pair once, as (i, j) with i < j (dataset indices): "
                        "190 of the 380 ordered pairs among 20 shapes")
    r.add_argument("--zoomout-subset", type=int, default=0, metavar="M",
                   help="ZoomOut rows only on the pairs (i, j) with (i + j) %% M == 0 "
                        "(i, j: dataset indices; 0 = all pairs)")
    r.add_argument("--complement", action="store_true",
                   help="ZoomOut on the pairs --zoomout-subset leaves out instead")
    r.add_argument("--zoomout-only", action="store_true", help="skip the rows without ZoomOut")
    r.add_argument("--reverse", action="store_true",
                   help="with --unordered: the other direction, (i, j) with i > j (the two "
                        "runs together: all ordered pairs)")
    r.add_argument("--no-zoomout", action="store_true", help="skip the ZoomOut rows")
    r.add_argument("--out", required=True)
    r.add_argument("-q", "--quiet", action="store_true")
    s = sub.add_parser("summarize")
    s.add_argument("files", nargs="+")
    s.add_argument("--json")
    c = sub.add_parser("compare", help="two evaluations of the same pairs, pair by pair")
    c.add_argument("--a", nargs="+", required=True, help="records.json files of evaluation A")
    c.add_argument("--b", nargs="+", required=True, help="records.json files of evaluation B")
    c.add_argument("--margin", type=float, default=1.0, help="×100 (default 1)")
    args = ap.parse_args()
    {"run": run, "summarize": summarize, "compare": compare}[args.cmd](args)


if __name__ == "__main__":
    main()
