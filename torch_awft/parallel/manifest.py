"""The manifest of a collection run and its records (layer parallel, no torch, no Dask).

The *manifest* is a JSON file (default ``<cache>/manifest-<settings hash>.json``) listing each
shape with its cache key, status (``done`` | ``cached`` | ``failed``), timings and error,
rewritten as shapes complete (at most every ``manifest_interval`` seconds) by an atomic
read-modify-write under a lock (``<manifest>.lock``), so runs sharing one manifest merge their
records instead of erasing each other's (the newest record of a shape wins).  A rerun skips
shapes whose manifest entry is ``done``/``cached`` for the same settings and unchanged file
(size, mtime *and* SHA-256 of the bytes, so an edit that keeps size and mtime is seen) *and*
whose cache entry validates (:meth:`BasesCache.load`: structure and content; a truncated or
damaged entry is recomputed); everything else, failed shapes included, is scheduled again.

:class:`ShapeRecord` is one shape's outcome and :class:`CollectionReport` the outcome of a
run (:func:`torch_awft.parallel.collection.precompute_collection` returns it).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from torch_awft._atomic import atomic_write, file_lock
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.mesh import Mesh

if TYPE_CHECKING:
    from torch_awft.parallel.collection import _Settings

__all__ = ["MANIFEST_FORMAT", "STATUSES", "CollectionReport", "Manifest", "ShapeRecord",
           "file_stat"]

MANIFEST_FORMAT = 1
STATUSES = ("done", "cached", "failed")


@dataclass
class ShapeRecord:
    """What happened to one shape of a collection.

    ``status`` is ``"done"`` (computed in this run), ``"cached"`` (found in the cache, by the
    manifest or by a validated cache read) or ``"failed"`` (``error`` says why).  Timings in
    seconds: ``prepare`` (load, key, matrices), ``eigen`` (sum of the O solves, i.e. CPU time
    on one core), ``assemble`` (stack + write), ``wall`` (submission to completion as seen by
    the client, queueing included).  ``same_as`` names the shape of this run whose
    computation served this one (byte-identical meshes share one cache key and one entry).
    """

    name: str
    status: str
    key: str | None = None
    n_vertices: int | None = None
    k: int | None = None
    n_operators: int | None = None
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    file: dict[str, Any] | None = None
    settings: str | None = None
    finished: float | None = None
    same_as: str | None = None

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("name")
        d["seconds"] = {k: round(v, 4) for k, v in self.seconds.items()}
        return d


@dataclass
class CollectionReport:
    """The outcome of :func:`precompute_collection`: one :class:`ShapeRecord` per shape, in
    input order; ``computed`` / ``cached`` / ``failed`` list the names by status."""

    records: list[ShapeRecord]
    wall_seconds: float
    n_workers: int
    manifest: Path | None
    cache: Path

    def _names(self, status: str) -> list[str]:
        return [r.name for r in self.records if r.status == status]

    @property
    def computed(self) -> list[str]:
        return self._names("done")

    @property
    def cached(self) -> list[str]:
        return self._names("cached")

    @property
    def failed(self) -> list[str]:
        return self._names("failed")

    @property
    def errors(self) -> dict[str, str]:
        return {r.name: r.error or "" for r in self.records if r.status == "failed"}

    def __getitem__(self, name: str) -> ShapeRecord:
        for r in self.records:
            if r.name == name:
                return r
        raise KeyError(name)

    def summary(self) -> str:
        return (f"{len(self.records)} shapes: {len(self.computed)} computed, "
                f"{len(self.cached)} cached, {len(self.failed)} failed in "
                f"{self.wall_seconds:.1f} s on {self.n_workers} worker(s)")



class Manifest:
    """The JSON manifest: read at the start, this run's records merged into the file on disk
    under a lock and rewritten atomically (throttled)."""

    def __init__(self, path: Path | None, settings: _Settings, interval: float,
                 verify: str = "full") -> None:
        self.path, self.interval, self.verify = path, interval, verify
        self.settings = settings
        self.entries = self._read(warn=True)
        self.mine: dict[str, dict[str, Any]] = {}  # records of this run
        self._last_write = 0.0
        self._dirty = False

    def _read(self, warn: bool = False) -> dict[str, dict[str, Any]]:
        if self.path is None or not self.path.exists():
            return {}
        try:
            data = json.loads(self.path.read_text())
            if data.get("format") != MANIFEST_FORMAT:
                raise ValueError(f"manifest format {data.get('format')!r}")
            return dict(data.get("shapes", {}))
        except (OSError, ValueError, AttributeError) as exc:
            if warn:
                warnings.warn(f"{self.path}: ignoring unreadable manifest ({exc})",
                              stacklevel=4)
            return {}

    def reusable(self, name: str, file: dict[str, Any] | None, key: str | None,
                 cache: BasesCache) -> dict[str, Any] | None:
        """The entry of ``name`` if it can be trusted without touching the mesh: same
        settings, same file bytes, and a cache entry that validates."""
        e = self.entries.get(name)
        if not e or e.get("status") not in ("done", "cached"):
            return None
        if e.get("settings") != self.settings.token() or (e.get("k") or 0) < self.settings.k:
            return None
        if file is not None and e.get("file") != file:
            return None
        if key is not None and e.get("key") != key:
            return None
        if not e.get("key"):
            return None
        if self.verify == "structure":
            ok = cache.probe(e["key"], self.settings.k, e.get("n_vertices"))
        else:
            ok = cache.load(e["key"], self.settings.k, e.get("n_vertices")) is not None
        return e if ok else None

    def update(self, record: ShapeRecord) -> None:
        self.mine[record.name] = record.to_json()
        self._dirty = True
        self.flush(force=False)

    def flush(self, force: bool = True) -> None:
        if self.path is None or not self._dirty:
            return
        now = time.monotonic()
        if not force and now - self._last_write < self.interval:
            return
        with file_lock(self.path.with_name(self.path.name + ".lock")):
            merged = self._read()  # another run's records written since we started
            for name, e in self.mine.items():
                theirs = merged.get(name)
                if theirs is None or (theirs.get("finished") or 0) <= (e.get("finished") or 0):
                    merged[name] = e
            counts = {s: sum(e.get("status") == s for e in merged.values()) for s in STATUSES}
            doc = {"format": MANIFEST_FORMAT, "cache": self.settings.cache_root,
                   "settings": self.settings.token(), "updated": time.time(),
                   "counts": counts, "shapes": merged}
            with atomic_write(self.path, "w") as fh:
                json.dump(doc, fh, indent=1, sort_keys=True)
        # a huge manifest (1e5 shapes ≈ 30 MB) must not eat the driver's time: ≤ 10% of it
        spent = time.monotonic() - now
        self.interval = max(self.interval, 10 * spent)
        self._last_write, self._dirty = time.monotonic(), False


def file_stat(item: str | Mesh) -> dict[str, Any] | None:
    """Size, mtime and SHA-256 of a mesh file (None for a Mesh or an unreadable path).

    The hash catches an edit in place that keeps size and mtime (about 1 ms per MB).
    """
    if isinstance(item, Mesh):
        return None
    try:
        h = hashlib.sha256()
        with open(item, "rb") as fh:
            st = os.fstat(fh.fileno())
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": h.hexdigest()}
