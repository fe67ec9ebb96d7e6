"""``torch-awft precompute`` and ``torch-awft describe``: bases and descriptors of meshes."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from pathlib import Path

from torch_awft.cli._common import (
    _call,
    _check_cache_option,
    _collection,
    _config,
    _each_mesh,
    _meshes_for,
    _read_mesh_list,
    _scheduler,
)

log = logging.getLogger("torch_awft")


def cmd_precompute(args: argparse.Namespace) -> int:
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.geometry.precompute import precompute

    _read_mesh_list(args)
    cfg = _config(args)
    _check_cache_option(args)
    cache = BasesCache(args.cache, dtype=cfg.cache_dtype) if args.cache else None
    if cache is None:
        log.warning("no --cache given: results are computed and discarded")

    mode = _scheduler(args, len(args.meshes), cache is not None)
    if mode != "none" or cache is not None:  # a cache: the manifest, whatever the scheduler
        from torch_awft.errors import ConfigError

        if cache is None:
            raise ConfigError(f"--scheduler {mode} needs --cache (workers write the entries)")
        from torch_awft.parallel.collection import connect

        with connect("serial" if mode == "none" else mode, args.workers) as client:
            given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
            report = _collection(args, _meshes_for(args, args.meshes), cfg, cache,
                                 client or "serial", given, jobs=args.jobs)
        if not args.quiet:
            print(f"{report.summary()}; manifest {report.manifest}")
        if report.failed:
            print(f"{len(report.failed)} of {len(report.records)} meshes failed",
                  file=sys.stderr)
        return 1 if report.failed else 0

    def work(path: str) -> str:
        from torch_awft.geometry.mesh import load_mesh

        bases = precompute(load_mesh(path, repair=args.repair), config=cfg, cache=cache,
                           jobs=args.jobs)
        status = "cached" if "cache_path" in bases.meta else "computed"
        return (f"{status}, {bases.n_operators} operators x K={bases.k}, "
                f"N={bases.n_vertices}")

    return _each_mesh(args, "precompute", work)


def describe_one(path: str, preset: str, frames: str, cache, out: str, jobs: int = 1,
                 single_thread: bool = False, stem: str | None = None,
                 repair: bool = False) -> str:
    """Descriptor of one mesh written as ``<stem>.npy`` ``(N, C)`` and ``.json`` (atomic);
    ``stem`` from :func:`torch_awft._outputs.output_names` (default ``OUT/<mesh stem>``).

    A Dask task when ``describe`` runs with a scheduler (then on one torch thread).
    """
    import json

    import numpy as np

    from torch_awft._outputs import output_file
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.descriptors import PRESETS, compute_descriptor, preset_config

    if single_thread:
        import torch

        torch.set_num_threads(1)
    desc, names = compute_descriptor(load_mesh(path, repair=repair), preset, frames=frames,
                                     cache=cache, jobs=jobs)
    stem = Path(stem) if stem else Path(out) / Path(path).stem
    with output_file(f"{stem}.npy") as fh:
        np.save(fh, desc)
    meta = {
        "mesh": str(path), "preset": preset, "frames": frames, "shape": list(desc.shape),
        "channels": names, "precompute": preset_config(PRESETS[preset], frames).to_dict(),
    }
    with output_file(f"{stem}.json", "w") as fh:
        fh.write(json.dumps(meta, indent=1))
    return f"{desc.shape[0]} x {desc.shape[1]} -> {stem}.npy"


def cmd_describe(args: argparse.Namespace) -> int:
    from torch_awft._outputs import plan_outputs

    _read_mesh_list(args)
    _check_cache_option(args)
    stems = plan_outputs(args.meshes, args.out)  # before computing anything
    out = Path(args.out).expanduser().absolute()
    args.meshes = list(stems)
    mode = _scheduler(args, len(args.meshes), args.cache is not None)
    if mode != "none" or args.cache:  # a cache: the manifest, whatever the scheduler
        return _describe_distributed(args, mode, stems)

    def work(path: str) -> str:
        return describe_one(path, args.preset, args.frames, args.cache, str(out), args.jobs,
                            stem=str(stems[path]), repair=args.repair)

    return _each_mesh(args, "describe", work)


def _describe_distributed(args: argparse.Namespace, mode: str, stems: dict) -> int:
    """Precompute the bases as a collection (manifest; over Dask with retries, or in this
    process with ``--scheduler none``), then describe each mesh (a Dask task, or in-process).
    """
    import tempfile
    import uuid

    from torch_awft.errors import ConfigError
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import PRESETS, preset_config

    cfg = preset_config(PRESETS[args.preset], args.frames)
    tmp = None
    if args.cache is None:
        if mode != "local":
            raise ConfigError(f"--scheduler {mode} needs --cache on a folder the workers share")
        tmp = tempfile.TemporaryDirectory(prefix="awft-bases-")
    cache = BasesCache(args.cache or tmp.name, dtype=cfg.cache_dtype)
    from torch_awft._outputs import failure_line
    from torch_awft.parallel.collection import connect

    serial = mode == "none"
    stack = contextlib.ExitStack()
    client = stack.enter_context(connect("serial" if serial else mode, args.workers))
    failed = 0
    try:
        given = {str(Path(m).expanduser().absolute()): m for m in args.meshes}
        report = _collection(args, _meshes_for(args, args.meshes), cfg, cache,
                             client or "serial", given, label="describe",
                             jobs=args.jobs if serial else 1)
        failed = len(report.failed)
        # absolute paths: the workers need not share this process's working directory
        ok = [r.name for r in report.records if r.status != "failed"]
        out = str(Path(args.out).absolute())
        root = str(cache.root.absolute())
        if serial:
            results = ((given.get(m, m), _call(describe_one, m, args.preset, args.frames, root,
                                               out, args.jobs, False,
                                               str(stems[given.get(m, m)]), args.repair))
                       for m in ok)
        else:
            run = uuid.uuid4().hex[:8]  # a rerun after Ctrl-C must not meet cancelled keys
            futures = {client.submit(describe_one, m, args.preset, args.frames, root, out, 1,
                                     True, str(stems[given.get(m, m)]), args.repair,
                                     key=f"awft-describe-{run}-{i}-{Path(m).name}", retries=2):
                       given.get(m, m) for i, m in enumerate(ok)}
            from distributed import as_completed

            results = ((futures[fut], fut) for fut in as_completed(futures))
        for path, fut in results:
            try:
                line = fut.result()
            except Exception as exc:  # a library error, a worker lost too often: go on
                failed += 1
                print(failure_line(exc, path), file=sys.stderr)
                continue
            if not args.quiet:
                print(f"{path}: {line}")
    finally:
        stack.close()
        if tmp is not None:
            tmp.cleanup()
    if failed:
        print(f"{failed} of {len(args.meshes)} meshes failed", file=sys.stderr)
    return 1 if failed else 0
