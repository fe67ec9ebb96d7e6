"""``torch-awft evaluate``: shape-correspondence benchmark of descriptors on a dataset."""

from __future__ import annotations

import argparse
import sys
import time

from torch_awft.cli._common import (
    _check_cache_option,
    _collection,
    _fmap_settings,
    _scheduler,
)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from torch_awft._outputs import check_writable_folder
    from torch_awft.apps.correspondence import check_evaluation, make_dataset, run_evaluation

    check_writable_folder(args.out, "--out")  # every check before anything is computed
    _check_cache_option(args)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    check_evaluation(methods, args.pipeline)
    ds = make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache,
                      repair=args.repair, gt=args.gt, gt_sym=args.gt_sym)
    if args.pairs:
        if not hasattr(ds, "read_pairs"):
            from torch_awft.errors import ConfigError

            raise ConfigError(f"--pairs needs --dataset FOLDER, not {args.dataset!r}")
        pairs = ds.read_pairs(args.pairs)
    else:
        pairs = ds.pairs(args.protocol)
    if args.limit_pairs:
        pairs = pairs[: args.limit_pairs]
    frames = [f.strip() for f in args.frames.split(",")]
    t = time.perf_counter()
    if not pairs:
        from torch_awft.errors import ConfigError

        raise ConfigError(f"{args.dataset}: protocol {args.protocol!r} gives no pairs "
                          f"({len(ds)} shapes)")
    used = sorted({i for p in pairs for i in p})
    if hasattr(ds, "has_ground_truth"):  # a MeshFolder: .vts rows or per-pair maps
        from torch_awft.errors import ConfigError

        lacking = [f"{ds.names[a]}-{ds.names[b]}" for a, b in pairs
                   if not ds.has_ground_truth(a, b)]
        shown = ", ".join(lacking[:3]) + (", ..." if len(lacking) > 3 else "")
        if lacking:
            raise ConfigError(f"{args.dataset}: no ground truth (.vts rows or a gt/ map) for "
                              f"{len(lacking)} pair(s) ({shown})")
    mode = _scheduler(args, len(used), args.cache is not None)
    if mode != "none" or args.cache:  # a cache: the manifest, whatever the scheduler
        _evaluate_bases(args, mode, ds, used, methods, frames)
    settings = _fmap_settings(args)
    results = run_evaluation(ds, pairs, methods, args.out, frames=frames, cache=args.cache,
                             geodesic_method=args.geodesic, progress=not args.quiet,
                             pipeline=args.pipeline, fmap_settings=settings,
                             geodesic_cache=args.geodesic_cache, jobs=args.jobs,
                             descriptor_cache=not args.no_descriptor_cache)
    print(results.markdown())
    print(f"{len(pairs)} pairs, {len(methods)} methods, {time.perf_counter() - t:.1f} s; "
          f"report in {args.out}")
    return 0


def _evaluate_bases(args, mode: str, ds, used: list[int], methods: list[str],
                    frames: list[str]) -> None:
    """Precompute the bases the evaluation will read into ``--cache``, as a collection (its
    manifest; over Dask, or in this process with ``--scheduler none``).

    The evaluation itself (descriptors, geodesics, matching) then runs as before and finds
    every shape's bases in the cache.
    """
    from torch_awft.errors import ConfigError
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import preset_config

    if args.cache is None:
        raise ConfigError(f"--scheduler {mode} needs --cache (the evaluation reads the bases "
                          "the workers write)")
    meshes = [ds[i].mesh for i in used]
    modes = frames if any(m.startswith("awft") for m in methods) else frames[:1]
    from torch_awft.parallel.collection import connect

    with connect("serial" if mode == "none" else mode, args.workers) as client:
        for fr in modes:
            cfg = preset_config("paper-awft", fr)
            report = _collection(args, meshes, cfg, BasesCache(args.cache, cfg.cache_dtype),
                                 client or "serial", label="evaluate")
            if not args.quiet:
                print(f"bases ({fr} frames): {report.summary()}", file=sys.stderr)
            if report.failed:
                raise ConfigError(f"{len(report.failed)} shapes failed to precompute: "
                                  f"{report.errors}")
