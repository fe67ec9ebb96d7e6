"""Precompute a whole collection of shapes on a Dask cluster (or in this process).

Layer 2 (numpy/scipy; Dask ``distributed`` imported lazily, only when a cluster is used; no
torch).  :func:`precompute_collection` turns a list of meshes into cache entries of
:class:`~torch_awft.geometry.cache.BasesCache`, the same entries :func:`torch_awft.precompute` reads
and writes (same key, same arrays).

Work is scheduled per (shape, operator)::

    prepare(shape) ─▶ summary(shape) ─▶ client: cached / failed / to do
                 └──▶ eigen(shape, operator 0..O-1) ─▶ assemble(shape) ─▶ one cache entry

* ``prepare`` loads and validates the mesh, computes the cache key, checks the cache (a hit
  is validated by :meth:`BasesCache.load`) and builds the lumped mass and the O stiffness
  matrices (:func:`~torch_awft.geometry.precompute.stiffness_matrices`; FAUST: 0.34 s for all nine,
  5.5 MB of sparse matrices, against ≈ 4–7 s of eigen-solves, so they are built once and
  shipped rather than rebuilt per operator, which would repeat the curvature pass O times);
* ``summary`` is a tiny task on the same worker, so the client learns the status without
  fetching the matrices;
* one ``eigen`` task per operator (one BLAS thread,
  :func:`~torch_awft.geometry.eigen.eigenpairs` with the same seed as the serial path, so
  results are bit-identical to :func:`precompute` run on one BLAS thread); its eigenvectors
  travel in the cache's storage dtype;
* ``assemble`` stacks the pairs and is the only writer: :meth:`BasesCache.save` writes to a
  temporary file and renames it, so a worker killed at any point never leaves a half entry.

Task keys are derived from the content (name, cache key, settings) plus a random id of the
run, so within a run a retried or recomputed task is the same task, while a rerun right after
an interrupted one never meets the keys the scheduler is still cancelling (a resubmitted
cancelled key can come back cancelled).  Byte-identical shapes (same cache key) are computed
once: the first one to be prepared submits the eigen and assemble tasks, the others wait for
it and are recorded ``done`` with ``same_as`` naming it (submitting the same eigen keys again
with another prepare task as dependency is what made Dask mix the two up).

A worker that dies costs a re-run of its task (the scheduler's
``distributed.scheduler.allowed-failures``, default 3, then ``KilledWorker``); an exception
other than a library error is retried ``retries`` times; a library error
(:class:`~torch_awft.errors.MeshError`, ``SolverError``) is deterministic, is not retried and
is recorded with its message.

The *manifest* (a JSON file of one record per shape, merged under a lock, so that runs
sharing it keep each other's records; a rerun skips shapes that are done for the same
settings and file bytes and whose cache entry validates) lives in
:mod:`torch_awft.parallel.manifest`, the Dask clusters in :mod:`torch_awft.parallel.cluster`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from torch_awft._progress import steps
from torch_awft.errors import ConfigError, TorchAWFTError
from torch_awft.geometry.bases import OperatorConfig
from torch_awft.geometry.cache import BasesCache, cache_key, mesh_key
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.eigen import solves_label
from torch_awft.geometry.mesh import Mesh
from torch_awft.parallel.cluster import connect, local_client
from torch_awft.parallel.manifest import (
    MANIFEST_FORMAT,
    CollectionReport,
    Manifest,
    ShapeRecord,
    file_stat,
)

__all__ = [
    "MANIFEST_FORMAT",
    "CollectionReport",
    "ShapeRecord",
    "local_client",
    "precompute_collection",
]

log = logging.getLogger(__name__)

# scheduling priorities: finish started shapes before preparing new ones (bounded memory)
_PRIORITY = {"prepare": 0, "summary": 5, "eigen": 10, "assemble": 20}


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class _Settings:
    """Everything a task needs, picklable (shipped with every task)."""

    configs: tuple[OperatorConfig, ...]
    k: int
    frames: str
    smoothing: int
    sigma: float
    eigen_method: str
    cache_root: str
    cache_dtype: str

    @classmethod
    def from_config(cls, config: PrecomputeConfig, cache: BasesCache) -> _Settings:
        from torch_awft.geometry.precompute import operator_configs

        configs = operator_configs(config.alphas, config.thetas, config.include_isotropic)
        return cls(tuple(configs), config.k, config.frames, config.smoothing, config.sigma,
                   config.eigen_method, str(cache.root.expanduser().absolute()),
                   cache.dtype.name)  # absolute: workers need not share our cwd

    def key_params(self) -> dict[str, Any]:
        from torch_awft.geometry.precompute import key_params

        return key_params(self.configs, self.frames, self.smoothing, self.sigma)

    def token(self) -> str:
        """Hash of what makes two runs interchangeable (key params, K, method, dtype)."""
        blob = json.dumps({**self.key_params(), "k": self.k, "method": self.eigen_method,
                           "dtype": self.cache_dtype}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def cache(self) -> BasesCache:
        return BasesCache(self.cache_root, dtype=self.cache_dtype)


def _token(*parts: Any) -> str:
    return hashlib.sha256("\x1f".join(map(str, parts)).encode()).hexdigest()[:24]


# --------------------------------------------------------------------------- tasks


def _prepare(item: str | Mesh, settings: _Settings, workers: int = 1) -> dict[str, Any]:
    """Task: load + validate, key, cache check, mass and stiffness matrices of one shape
    (``workers``: how many of its operators will be solved at a time, for the estimate).

    Returns a dict with ``status`` ``"todo"`` (then also ``mass (N,) float64`` and
    ``stiffness``: O sparse (N, N) csr), ``"cached"`` or ``"failed"`` (with ``error``).
    """
    from torch_awft.geometry.laplacian import lumped_mass
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.geometry.precompute import announce_precompute, stiffness_matrices

    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "failed", "key": None, "n_vertices": None, "error": None}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            mesh = item if isinstance(item, Mesh) else load_mesh(item)
            out["source"] = mesh.source
            out["n_vertices"] = mesh.n_vertices
            out["key"] = key = cache_key(mesh.vertices, mesh.faces, settings.key_params())
            out["mesh_key"] = mesh_key(mesh.vertices, mesh.faces)
            hit = settings.cache().load(key, settings.k, mesh.n_vertices)
            if hit is not None:
                out["status"] = "cached"
            else:
                announce_precompute(mesh.source, mesh.n_vertices, len(settings.configs),
                                    settings.k, "cache miss", workers)
                out["mass"] = lumped_mass(mesh.vertices, mesh.faces_oriented)
                out["stiffness"] = stiffness_matrices(mesh, settings.configs, settings.frames,
                                                      settings.smoothing)
                out["status"] = "todo"
        except TorchAWFTError as exc:  # deterministic: report, do not retry
            out["error"] = str(exc)
    out["warnings"] = sorted({str(w.message) for w in caught})
    out["seconds_prepare"] = time.perf_counter() - t0
    return out


def _summary(prepared: dict[str, Any]) -> dict[str, Any]:
    """Task: the small part of a prepare result (everything but the stiffness matrices)."""
    return {k: v for k, v in prepared.items() if k != "stiffness"}


def _eigen(prepared: dict[str, Any], index: int, settings: _Settings) -> dict[str, Any]:
    """Task: the K eigenpairs of operator ``index`` on one BLAS thread.

    Returns ``evals (K,) float64`` and ``evecs (N, K)`` in the cache dtype, or ``error``.
    """
    from threadpoolctl import threadpool_limits

    from torch_awft.geometry.eigen import eigenpairs

    t0 = time.perf_counter()
    label = settings.configs[index].label
    try:
        with threadpool_limits(1):
            evals, evecs = eigenpairs(
                prepared["stiffness"][index], prepared["mass"], settings.k,
                method=settings.eigen_method, sigma=settings.sigma,
                source=f"{prepared.get('source', '<mesh>')} [{label}]",
            )
    except TorchAWFTError as exc:
        return {"error": str(exc), "seconds": time.perf_counter() - t0}
    return {"evals": evals, "evecs": evecs.astype(settings.cache_dtype, copy=False),
            "seconds": time.perf_counter() - t0}


def _assemble(summary: dict[str, Any], settings: _Settings, *pairs: dict[str, Any]
              ) -> dict[str, Any]:
    """Task: stack the O results and write the cache entry atomically (the only writer)."""
    t0 = time.perf_counter()
    seconds_eigen = float(sum(p["seconds"] for p in pairs))
    errors = [p["error"] for p in pairs if "error" in p]
    result = {"status": "failed", "error": "; ".join(errors) or None,
              "seconds_eigen": seconds_eigen}
    if errors:
        return result
    from torch_awft.geometry.precompute import assemble_bases

    bases = assemble_bases(summary["mass"], settings.configs,
                           [(p["evals"], p["evecs"]) for p in pairs], summary.get("source"),
                           summary["key"], settings.key_params(), settings.k,
                           settings.eigen_method, summary["seconds_prepare"], seconds_eigen,
                           scheduler="collection", mesh_key=summary.get("mesh_key"))
    try:
        path = settings.cache().save(summary["key"], bases, bases.meta)
    except TorchAWFTError as exc:  # the entry cannot be written (a folder in its place)
        result["error"] = str(exc)
        return result
    result.update(status="done", cache_path=str(path), seconds_assemble=time.perf_counter() - t0)
    return result


# --------------------------------------------------------------------------- driver


def _names(items: Sequence[str | os.PathLike | Mesh]) -> list[tuple[str, str | Mesh]]:
    """Unique names (absolute paths; a mesh's ``source``) with the items to ship."""
    out: list[tuple[str, str | Mesh]] = []
    seen: set[str] = set()
    for i, item in enumerate(items):
        if isinstance(item, Mesh):
            name = item.source if item.source not in seen else f"{item.source}#{i}"
            payload: str | Mesh = item
        else:
            payload = str(Path(item).expanduser().absolute())
            name = payload
            if name in seen:
                log.warning("%s listed twice: computed once", name)
                continue
        seen.add(name)
        out.append((name, payload))
    return out


def precompute_collection(
    items: Iterable[str | os.PathLike | Mesh],
    cache: BasesCache | str | os.PathLike,
    config: PrecomputeConfig | None = None,
    client: Any = None,
    *,
    n_workers: int | None = None,
    manifest: str | os.PathLike | bool | None = None,
    retries: int = 2,
    progress: bool = False,
    on_result: Callable[[ShapeRecord], None] | None = None,
    max_in_flight: int | None = None,
    manifest_interval: float = 5.0,
    jobs: int = 1,
    verify: str = "full",
) -> CollectionReport:
    """Spectral bases of every shape of a collection, in a cache, over Dask or in-process.

    Parameters
    ----------
    items : mesh paths (any format :func:`~torch_awft.load_mesh` reads; on a multi-machine
        cluster the workers must see them under the same path) and/or :class:`Mesh` objects
    cache : a :class:`BasesCache` or a folder (shared by all workers); its dtype wins over
        ``config.cache_dtype`` when a ``BasesCache`` is given
    config : :class:`PrecomputeConfig` (default: the paper's matching configuration)
    client : ``None`` or ``"local"`` — a new ``LocalCluster`` (``n_workers`` processes, one
        per core by default, one thread and one BLAS thread each), closed at the end; a
        scheduler address ``"tcp://host:port"``; an existing ``distributed.Client``; or
        ``"serial"`` — the same tasks in this process, one after the other, without Dask
    manifest : path of the JSON manifest; ``None`` for ``<cache>/manifest-<hash>.json`` (the
        hash covers the settings, so each configuration keeps its own); ``False`` for none
    retries : re-runs of a task that raised something other than a library error
    progress : a tqdm bar on stderr
    on_result : called in this process with each :class:`ShapeRecord` as it completes
    max_in_flight : shapes scheduled at once (default 2 × worker threads + 1); bounds the
        memory held by prepared matrices and eigenvectors in flight
    manifest_interval : minimum seconds between manifest rewrites (always written at the end)
    jobs : with ``client="serial"``, worker processes for the operators of one shape
        (:func:`~torch_awft.geometry.eigen.eigenpairs_many`; 1 = the Dask tasks' code path)
    verify : how a shape the manifest lists as done is re-checked before it is reported
        ``cached``: ``"full"`` (default) reads and validates its cache entry as any load does
        (≈ 0.1–0.3 s per FAUST shape, on this process); ``"structure"`` only
        :meth:`BasesCache.probe` (≈ 1 ms: catches a missing, truncated or foreign file, values
        are checked when the entry is read)

    Returns
    -------
    CollectionReport
        Records in input order; ``computed``, ``cached``, ``failed``; the manifest path.

    Raises
    ------
    KeyboardInterrupt
        Re-raised after cancelling the outstanding tasks, writing the manifest (finished
        shapes only) and closing a cluster this call started; finished entries are complete
        and unfinished ones absent, because the only writes are atomic renames.
    """
    config = config or PrecomputeConfig()
    if not isinstance(cache, BasesCache):
        cache = BasesCache(cache, dtype=config.cache_dtype)
    settings = _Settings.from_config(config, cache)
    if manifest is None or manifest is True:
        manifest_path: Path | None = cache.root / f"manifest-{settings.token()}.json"
    elif manifest is False:
        manifest_path = None
    else:
        manifest_path = Path(manifest)
    if verify not in ("full", "structure"):
        raise ConfigError(f"verify must be 'full' or 'structure', got {verify!r}")
    book = Manifest(manifest_path, settings, manifest_interval, verify)
    named = _names(list(items))
    records: dict[str, ShapeRecord] = {}
    t_start = time.perf_counter()

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(named), desc="precompute", unit="shape", smoothing=0.05)

    def finish(record: ShapeRecord) -> None:
        record.k = settings.k if record.status != "failed" else None
        record.n_operators = len(settings.configs)
        record.settings = settings.token()
        record.finished = time.time()
        records[record.name] = record
        book.update(record)
        for message in record.warnings:  # raised on a worker (e.g. orientation repaired)
            log.warning("%s: %s", record.name, message)
        if record.status == "failed":
            log.info("%s: failed: %s", record.name, record.error)
        if bar is not None:
            bar.update(1)
        if on_result is not None:
            on_result(record)

    todo: list[tuple[str, str | Mesh, dict[str, Any] | None]] = []
    for name, payload in named:
        stat = file_stat(payload)
        key = (cache_key(payload.vertices, payload.faces, settings.key_params())
               if isinstance(payload, Mesh) else None)
        e = book.reusable(name, stat, key, cache)
        if e is not None:  # timings stay those of the run that computed the entry
            finish(ShapeRecord(name, "cached", e["key"], e.get("n_vertices"), file=stat,
                               seconds=dict(e.get("seconds") or {})))
        else:
            todo.append((name, payload, stat))
    log.info("%d shapes: %d from the manifest, %d to schedule", len(named),
             len(named) - len(todo), len(todo))

    with contextlib.ExitStack() as stack:
        dask_client = stack.enter_context(connect(client, n_workers)) if todo else None
        n_threads = 1 if dask_client is None else max(1, sum(dask_client.nthreads().values()))
        try:
            if todo and dask_client is None:
                _run_serial(todo, settings, finish, jobs)
            elif todo:
                _run_dask(dask_client, todo, settings, finish, retries,
                          max_in_flight or 2 * n_threads + 1)
        finally:
            book.flush(force=True)
            if bar is not None:
                bar.close()
    ordered = [records[name] for name, _ in named if name in records]
    report = CollectionReport(ordered, time.perf_counter() - t_start, n_threads,
                              manifest_path, cache.root)
    log.info("%s", report.summary())
    return report


def _record(name: str, stat: dict[str, Any] | None, summary: dict[str, Any],
            result: dict[str, Any] | None, wall: float) -> ShapeRecord:
    status = summary["status"] if result is None else result["status"]
    error = summary.get("error") if result is None else result.get("error")
    seconds = {"prepare": summary.get("seconds_prepare", 0.0), "wall": wall}
    if result is not None:
        seconds["eigen"] = result.get("seconds_eigen", 0.0)
        if "seconds_assemble" in result:
            seconds["assemble"] = result["seconds_assemble"]
    return ShapeRecord(name, status, summary.get("key"),
                       summary.get("n_vertices"), error=error,
                       warnings=summary.get("warnings", []), seconds=seconds, file=stat)


def _shared(record: ShapeRecord, leader: str) -> ShapeRecord:
    """``record`` of a shape whose entry ``leader``'s computation of this run wrote."""
    record.status, record.error, record.same_as = "done", None, leader
    record.seconds.pop("eigen", None)
    record.seconds.pop("assemble", None)
    return record


def _eigen_jobs(prepared: dict[str, Any], settings: _Settings, jobs: int) -> list[dict]:
    """The O eigen results of one shape over ``jobs`` processes (results as :func:`_eigen`)."""
    from torch_awft.geometry.eigen import eigenpairs_many

    t0 = time.perf_counter()
    source = prepared.get("source", "<mesh>")
    try:
        pairs = eigenpairs_many(prepared["stiffness"], prepared["mass"], settings.k,
                                method=settings.eigen_method, jobs=jobs, sigma=settings.sigma,
                                sources=[f"{source} [{c.label}]" for c in settings.configs])
    except TorchAWFTError as exc:
        return [{"error": str(exc), "seconds": time.perf_counter() - t0}]
    share = (time.perf_counter() - t0) / len(pairs)
    return [{"evals": ev, "evecs": vec.astype(settings.cache_dtype, copy=False),
             "seconds": share} for ev, vec in pairs]


def _run_serial(todo, settings: _Settings, finish, jobs: int = 1) -> None:
    """The task functions called in this process, shape after shape (no Dask)."""
    computed: dict[str, str] = {}  # cache key -> the shape of this run that computed it
    for name, payload, stat in todo:
        t0 = time.perf_counter()
        prepared = _prepare(payload, settings, jobs)
        summary = _summary(prepared)
        result = None
        if summary["status"] == "todo":
            desc = solves_label(prepared.get("source", "<mesh>"))
            pairs = (_eigen_jobs(prepared, settings, jobs) if jobs > 1 else
                     [_eigen(prepared, o, settings) for o in
                      steps(range(len(settings.configs)), desc=desc, unit="operator")])
            del prepared
            result = _assemble(summary, settings, *pairs)
        record = _record(name, stat, summary, result, time.perf_counter() - t0)
        if record.status == "cached" and record.key in computed:
            record = _shared(record, computed[record.key])
        elif record.status == "done":
            computed[record.key] = name
        finish(record)


class _InFlight(NamedTuple):
    """A shape awaiting its summary or assembly future in :func:`_run_dask`."""

    stage: str  # "summary" or "assemble"
    name: str
    stat: dict[str, Any] | None
    t0: float
    summary: dict[str, Any] | None
    future: Any
    prepared: Any  # the prepare future, which the operator tasks take; None once submitted


def _run_dask(client, todo, settings: _Settings, finish, retries: int, window: int) -> None:
    """Drive the per-(shape, operator) tasks with a bounded number of shapes in flight."""
    from distributed import as_completed

    queue = list(reversed(todo))
    pending: dict[str, _InFlight] = {}  # by the key of the future awaited
    done_keys = as_completed()
    n_ops = len(settings.configs)
    tok = f"{settings.token()}-{uuid.uuid4().hex[:8]}"  # content + run id (module docstring)

    def launch() -> None:
        name, payload, stat = queue.pop()
        base = _token(name, tok)
        prep = client.submit(_prepare, payload, settings, key=f"awft-prepare-{base}",
                             retries=retries, priority=_PRIORITY["prepare"])
        summ = client.submit(_summary, prep, key=f"awft-summary-{base}", retries=retries,
                             priority=_PRIORITY["summary"])
        pending[summ.key] = _InFlight("summary", name, stat, time.perf_counter(), None, summ,
                                      prep)
        done_keys.add(summ)

    leaders: dict[str, str] = {}  # cache key -> shape whose computation is in flight
    done_content: dict[str, str] = {}  # cache key -> shape of this run that computed it
    outcome: dict[str, ShapeRecord] = {}  # cache key -> the leader's final record
    followers: dict[str, list] = {}  # cache key -> identical shapes waiting for the leader

    def _release(key: str) -> None:
        """Finish the identical shapes waiting for ``key``'s leader, as it ended."""
        lead = outcome[key]
        for name, stat, t0, summary in followers.pop(key, []):
            record = _record(name, stat, summary, {"status": lead.status, "error": lead.error},
                             time.perf_counter() - t0)
            finish(_shared(record, lead.name) if lead.status == "done" else record)

    def fail(name: str, stat, t0: float, exc: BaseException | None, summary=None) -> None:
        msg = f"{type(exc).__name__}: {exc}" if exc is not None else "task cancelled"
        record = _record(name, stat, summary or {"status": "failed"},
                         {"status": "failed", "error": msg}, time.perf_counter() - t0)
        finish(record)
        key = (summary or {}).get("key")
        if key is not None and leaders.get(key) == name:  # its followers fail with it
            del leaders[key]
            outcome[key] = record
            _release(key)

    try:
        while queue and len(pending) < window:
            launch()
        for fut in done_keys:
            entry = pending.pop(fut.key)
            stage, name, stat, t0, summary, prep = (entry.stage, entry.name, entry.stat,
                                                     entry.t0, entry.summary, entry.prepared)
            del entry
            if fut.status != "finished":
                fail(name, stat, t0, fut.exception() if fut.status == "error" else None,
                     summary)
            elif stage == "summary":
                summary = fut.result()
                key = summary["key"]
                if summary["status"] == "cached" and key in done_content:
                    # an identical shape of this run wrote the entry after this one's check
                    finish(_shared(_record(name, stat, summary, None,
                                           time.perf_counter() - t0), done_content[key]))
                elif summary["status"] != "todo":
                    finish(_record(name, stat, summary, None, time.perf_counter() - t0))
                elif key in leaders or key in done_content:
                    # byte-identical shapes: one computation (the first one's), every shape
                    # served; resubmitting the eigen tasks would reuse their keys with another
                    # prepare task as dependency (Dask: "different run_spec", KeyError)
                    followers.setdefault(key, []).append((name, stat, t0, summary))
                    if key in done_content:
                        _release(key)
                else:
                    leaders[key] = name
                    content = _token(key, tok)
                    pairs = [client.submit(_eigen, prep, o, settings,
                                           key=f"awft-eigen-{content}-{o}", retries=retries,
                                           priority=_PRIORITY["eigen"]) for o in range(n_ops)]
                    asm = client.submit(_assemble, fut, settings, *pairs,
                                        key=f"awft-assemble-{_token(name, tok)}",
                                        retries=retries, priority=_PRIORITY["assemble"])
                    pending[asm.key] = _InFlight("assemble", name, stat, t0, summary, asm,
                                                 None)
                    done_keys.add(asm)
                    del pairs, asm
            else:
                record = _record(name, stat, summary, fut.result(), time.perf_counter() - t0)
                finish(record)
                key = summary["key"]
                del leaders[key]
                done_content[key] = name
                outcome[key] = record
                _release(key)
            del fut, prep
            while queue and len(pending) < window:
                launch()
    except BaseException:
        # Ctrl-C or a driver error: stop the work; finished entries are complete on disk
        futures = [entry.future for entry in pending.values()]
        if futures:
            client.cancel(futures, force=True)
        raise
