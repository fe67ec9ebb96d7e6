"""Worker-process pools (layer 1, stdlib only).

``forkserver`` where the platform has it, else ``spawn``: never ``fork``, which would copy the
parent's BLAS and torch thread pools (and their locks) into the children.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

__all__ = ["process_pool"]


def process_pool(jobs: int) -> ProcessPoolExecutor:
    """A :class:`ProcessPoolExecutor` of ``jobs`` workers on a forkserver/spawn context.

    Tasks must pin their own BLAS threads (``threadpoolctl.threadpool_limits(1)``).
    """
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)
