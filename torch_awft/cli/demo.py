"""``torch-awft demo``: the end-to-end correspondence demo (train a head, evaluate every method)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from torch_awft.cli.train import _run_training
from torch_awft.geometry.config import SHIPPED_CONFIGS as CONFIGS


def cmd_demo(args: argparse.Namespace) -> int:
    """Synthetic humans (or FAUST with --data-root): precompute, describe with every baseline
    and untrained AWFT, train a head for a short while, evaluate, write plots and tables."""
    from torch_awft.apps.correspondence import run_evaluation
    from torch_awft.training.common import resolve_cache

    out = Path(args.out)
    # the user's bases cache by default: ~350 MB of bases that later runs (and demos) reuse,
    # instead of a fresh copy inside OUT
    cache = str(resolve_cache(args.cache))
    methods = ["hks", "wks", "gps", "wft", "bmm", "awft"]
    quiet = ["--no-progress", "--quiet"] if args.quiet else []
    if args.data_root:
        from torch_awft.data import FaustRegistrations

        config = CONFIGS / "train_faust.yaml"
        ds = FaustRegistrations(args.data_root, split="test", cache=cache)
        pairs = ds.pairs("80_to_rest")
        extra = ["--data-root", args.data_root]
    else:
        from torch_awft.data import SyntheticHumans

        config = CONFIGS / "train_synthetic.yaml"
        # held-out subjects 3 and 4 (the head trains on subjects 0-2 of the same generator)
        ds = SyntheticHumans(n_subjects=5, n_poses=4, seed=0, cache=cache)
        held = [i for i in range(len(ds)) if ds[i].subject >= 3]
        pairs = [(i, j) for i in held for j in held if i != j]
        extra = []
    n_vertices = 6890 if args.data_root else 2402
    # FAUST: + the 80 training registrations; synthetic: the training shapes (subjects 0-2 of
    # the same generator) are among ds, cached once
    n_shapes = len(ds) + (80 if args.data_root else 0)
    cache_mb = n_shapes * 9 * n_vertices * 200 * 4 / 1e6  # 9 operators x K=200, float32
    print(f"[demo] writes ~{cache_mb:.0f} MB of bases to {cache} (skipped where cached; "
          f"--cache DIR puts them elsewhere) and ~{50 if not args.data_root else 400} MB of "
          f"results to {out}", flush=True)
    t = time.perf_counter()
    print(f"[1/2] training a head ({config.name}) -> {out / 'train'}", flush=True)
    rc = _run_training(["--config", str(config), "--out", str(out / "train"),
                                  "--cache", cache, *extra, *quiet])
    if rc:
        return rc
    best = out / "train" / "best.pt"
    methods.append(f"awft+head:{best}")
    print(f"[2/2] evaluating {len(methods)} methods on {len(pairs)} pairs -> {out / 'eval'}",
          flush=True)
    results = run_evaluation(ds, pairs, methods, out / "eval", cache=cache,
                             progress=not args.quiet)
    print(results.markdown())
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
    print(f"demo finished in {time.perf_counter() - t:.0f} s; tables, curves and plots in "
          f"{out / 'eval'} ({size:.0f} MB in {out}; bases in {cache})")
    return 0
