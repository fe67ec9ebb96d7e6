"""Dask clusters for the collection runs: a local cluster with one BLAS thread per worker, and
:func:`connect`, which turns a ``client`` argument (``"serial"``, ``"local"``, an address or a
``distributed.Client``) into a client for the length of a ``with`` block.

Layer parallel (``distributed`` imported lazily, only when a cluster is used; no torch).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from typing import Any

from torch_awft.errors import ConfigError

__all__ = ["connect", "local_client"]


def local_client(n_workers: int | None = None, **cluster_kwargs: Any):
    """A ``distributed.Client`` on a new ``LocalCluster``: ``n_workers`` processes (default
    one per core), one thread each, one BLAS thread each; the scheduler's HTTP server (the
    dashboard when bokeh is installed) on a random port, so clusters never clash.

    Returns ``(client, cluster)``; close both when done.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - distributed is a core dependency
        raise ConfigError("a Dask scheduler needs the 'distributed' package: "
                          "pip install 'dask[distributed]'") from exc
    n = n_workers or _cpu_count()
    blas = {v: "1" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    kwargs: dict[str, Any] = dict(n_workers=n, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=_dask_log_level(),
                                  env=blas)
    kwargs.update(cluster_kwargs)
    cluster = LocalCluster(**kwargs)
    return Client(cluster), cluster


def _dask_log_level() -> int | bool:
    """``LocalCluster(silence_logs=...)``: ERROR, unless the caller turned ``distributed``'s
    logger to INFO or finer (``torch-awft -vv``), then Dask's own lines are shown."""
    verbose = logging.getLogger("distributed").getEffectiveLevel() <= logging.INFO
    return False if verbose and logging.getLogger().getEffectiveLevel() <= logging.INFO \
        else logging.ERROR


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def connect(client: Any = "local", n_workers: int | None = None) -> Iterator[Any]:
    """Yield the Dask client that ``client`` names, closing whatever this opened.

    ``client`` is ``"serial"`` (yields ``None``: run in-process), ``"local"`` or ``None``
    (a :func:`local_client` of ``n_workers`` processes), a scheduler address such as
    ``"tcp://host:8786"``, or an existing ``distributed.Client`` (yielded as is, left open).
    """
    if client == "serial":
        yield None
        return
    if client is None or client == "local":
        c, cluster = local_client(n_workers)
        with cluster, c:
            yield c
        return
    if isinstance(client, str):
        from distributed import Client

        try:  # within distributed.comm.timeouts.connect (default 30 s)
            c = Client(client)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"scheduler {client}: unreachable "
                              f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                              ) from None
        with c:
            yield c
        return
    yield client
