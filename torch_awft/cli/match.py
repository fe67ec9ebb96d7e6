"""``torch-awft match``: the map between two meshes (or many pairs) as files and pictures.

For a pair ``SRC TGT`` it writes ``OUT/<src>__<tgt>.map.txt`` (one target vertex per source
vertex, 0-based, ``--one-based`` for MATLAB), ``.npy`` ((N_src,) int64, 0-based), ``.json``
(method, settings, seconds per stage) and with ``--png`` a picture of the map.  With
``--pairs FILE`` every line ``A B`` of FILE is a pair (paths relative to ``--root``); a bad
pair is reported and the others go on; pairs whose files exist are skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from torch_awft.errors import ConfigError, TorchAWFTError

_MESH_SUFFIXES = (".off", ".ply", ".obj", ".mat", ".stl")


def add_match_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``torch-awft match`` (added to a subparser)."""
    from torch_awft.apps.match import MatchPipelines
    from torch_awft.cli._common import _add_fmap_args, _add_scheduler_args
    from torch_awft.geometry.mesh import REPAIR_HELP

    p.add_argument("source", nargs="?", help="source mesh (every vertex gets a target vertex)")
    p.add_argument("target", nargs="?", help="target mesh")
    p.add_argument("--pairs", help="text file of pairs, one 'SRC TGT' per line (# comments); "
                                   "instead of SOURCE TARGET")
    p.add_argument("--root", help="folder the --pairs paths are relative to (default: the "
                                  "pairs file's folder); names without suffix find "
                                  "NAME.off/.ply/.obj/.mat")
    p.add_argument("--method", default="awft",
                   help="hks, wks, gps, wft, bmm, awft (default), awft100, awft+head:CKPT, "
                        "learned:NAME or learned:PATH")
    p.add_argument("--checkpoint", help="checkpoint of awft+head / learned (instead of ':')")
    p.add_argument("--pipeline", default="fmap+zoomout",
                   help=f"{', '.join(MatchPipelines)} (default fmap+zoomout)")
    p.add_argument("--frames", choices=["aligned", "reference"], default="aligned",
                   help="curvature frames of the AWFT operators (default aligned)")
    p.add_argument("--cache", help="precompute cache folder (bases are reused across runs)")
    p.add_argument("--repair", action="store_true", help=REPAIR_HELP)
    _add_fmap_args(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--one-based", action="store_true",
                   help="write 1-based vertex ids in .map.txt (the .npy stays 0-based)")
    p.add_argument("--png", action="store_true", help="also write a picture of each map")
    p.add_argument("--up", choices=["x", "y", "z"], default="y",
                   help="up axis of the meshes for --png (default y, as FAUST)")
    p.add_argument("--overwrite", action="store_true", help="redo pairs whose files exist")
    _add_scheduler_args(p)


def _resolve(name: str, root: Path) -> Path:
    p = Path(name).expanduser()
    p = p if p.is_absolute() else root / p
    if p.suffix.lower() not in _MESH_SUFFIXES and not p.is_file():
        for s in _MESH_SUFFIXES:
            if p.with_name(p.name + s).is_file():
                return p.with_name(p.name + s)
    return p


def read_pairs(path: str, root: str | None) -> list[tuple[str, str, str]]:
    """``[(source path, target path, "FILE:LINE")]`` from a pairs file
    (:func:`~torch_awft.data.folder.read_pair_lines`), paths resolved against ``root``
    (default: the pairs file's folder)."""
    from torch_awft.data.folder import read_pair_lines

    base = Path(root).expanduser() if root else Path(path).parent
    return [(str(_resolve(a, base)), str(_resolve(b, base)), where)
            for a, b, where in read_pair_lines(path)]


def _outputs(out: Path, stem: str, png: bool) -> list[Path]:
    paths = [out / f"{stem}.map.txt", out / f"{stem}.npy", out / f"{stem}.json"]
    return paths + ([out / f"{stem}.png"] if png else [])


def _write(corr, matcher, out: Path, stem: str, args: argparse.Namespace) -> None:
    from torch_awft._atomic import atomic_write

    corr.save(out, stem, one_based=args.one_based)
    meta = {"source": corr.source, "target": corr.target, "method": corr.method,
            "pipeline": corr.pipeline, "n_source": corr.n_source, "n_target": corr.n_target,
            "one_based_txt": bool(args.one_based), "timings_s": corr.timings,
            "settings": corr.settings,
            "convention": "map[x] = target vertex of source vertex x (torch_awft.spectral.maps)"}
    if args.png:
        from torch_awft.apps.match import render_correspondence

        x, y = matcher.mesh(corr.source), matcher.mesh(corr.target)
        render_correspondence([(corr.method.split(":", 1)[0], corr.map)], x, y,
                              out / f"{stem}.png", up=args.up)
    with atomic_write(out / f"{stem}.json", "w") as fh:  # last: its presence means done
        fh.write(json.dumps(meta, indent=1))


def _prefetch_bases(args, matcher, paths: list[str]) -> None:
    """With a scheduler, compute the bases of every shape over Dask into --cache first."""
    from torch_awft.cli._common import _collection, _scheduler

    mode = _scheduler(args, len(paths), args.cache is not None)
    if mode == "none" or matcher.kind == "learned":
        return
    if args.cache is None:
        raise ConfigError(f"--scheduler {mode} needs --cache (the matches read the bases the "
                          "workers write)")
    from torch_awft.apps.correspondence import method_preset
    from torch_awft.geometry.cache import BasesCache
    from torch_awft.nn.descriptors import preset_config
    from torch_awft.parallel.collection import connect

    preset = "paper-awft" if matcher.label.startswith("awft") else method_preset(matcher.label)
    cfg = preset_config(preset, args.frames)
    with connect(mode, args.workers) as client:
        report = _collection(args, paths, cfg, BasesCache(args.cache, cfg.cache_dtype), client,
                             label="match")
    for rec in report.failed:
        print(f"error: {rec.error}", file=sys.stderr)


def cmd_match(args: argparse.Namespace) -> int:
    """Body of ``torch-awft match``; returns the exit status (1 when any pair failed)."""
    from torch_awft.apps.match import Matcher, pair_stem
    from torch_awft.cli._common import _fmap_settings

    if args.pairs:
        if args.source or args.target:
            raise ConfigError("give SOURCE TARGET or --pairs FILE, not both")
        pairs = read_pairs(args.pairs, args.root)
    elif args.source and args.target:
        pairs = [(args.source, args.target, "")]
    else:
        raise ConfigError("give SOURCE TARGET or --pairs FILE")
    matcher = Matcher(args.method, args.pipeline, checkpoint=args.checkpoint, cache=args.cache,
                      frames=args.frames, fmap_settings=_fmap_settings(args), repair=args.repair)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stems = [pair_stem(s, t) for s, t, _ in pairs]
    todo = [(p, st) for p, st in zip(pairs, stems, strict=True)
            if args.overwrite or not all(q.is_file() for q in _outputs(out, st, args.png))]
    skipped = len(pairs) - len(todo)
    if skipped and not args.quiet:
        print(f"{skipped} of {len(pairs)} pairs skipped: their files exist in {out} "
              "(--overwrite to redo)")
    if len(todo) > 1:
        _prefetch_bases(args, matcher, sorted({q for (s, t, _), _ in todo for q in (s, t)
                                               if Path(q).is_file()}))
    failed = []
    shown = len(todo) > 1 and not args.quiet
    it = todo
    if shown:
        from tqdm import tqdm

        it = tqdm(todo, desc="match", unit="pair", file=sys.stderr)
    for (src, tgt, where), stem in it:
        t = time.perf_counter()
        try:
            for q in (src, tgt):
                if not Path(q).is_file():
                    raise ConfigError(f"{where + ': ' if where else ''}{q}: file not found")
            corr = matcher(src, tgt)
            _write(corr, matcher, out, stem, args)
        except TorchAWFTError as exc:
            failed.append(stem)
            msg = str(exc)
            if where and not msg.startswith(where):
                msg = f"{where}: {msg}"
            print(f"error: {msg}", file=sys.stderr)
            continue
        if not args.quiet:
            print(f"{stem}: {corr.n_source} -> {corr.n_target} vertices, "
                  f"{time.perf_counter() - t:.2f} s -> {out / stem}.map.txt")
    if failed:
        print(f"{len(failed)} of {len(pairs)} pairs failed: {', '.join(failed)}",
              file=sys.stderr)
    return 1 if failed else 0
