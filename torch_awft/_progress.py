"""Progress of long work: logging in the library, progress bars at the edge (base layer).

The library wraps each long loop (operators of a precompute, runs of an ensemble, maps of the
saliency) in :func:`steps` and announces phases with :func:`phase`.  Both log to the
``torch_awft.progress`` logger at INFO — silent unless the caller configures logging — and,
inside :func:`progress_bars` (which the CLI enters on a terminal), :func:`steps` also draws a
bar with the factory it was given (``tqdm``), so that the library never imports tqdm.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

__all__ = ["LARGE_MESH", "estimate_precompute", "format_estimate", "is_large", "log", "phase",
           "progress_bars", "steps"]

log = logging.getLogger("torch_awft.progress")
T = TypeVar("T")

_bar_factory: Callable[..., Any] | None = None

#: Meshes from this many vertices get their estimated time and memory as a WARNING and each
#: long stage announced (precompute, describe, ZoomOut): a 200k-vertex mesh otherwise runs for
#: minutes in its first eigen-solve without a word.
LARGE_MESH = 50_000


def is_large(n_vertices: int) -> bool:
    """Whether a mesh is large enough (:data:`LARGE_MESH`) for its long stages (curvature and
    operators, eigen-solves, cache entry; input functions and transform; ZoomOut steps) to be
    announced."""
    return n_vertices >= LARGE_MESH


@contextlib.contextmanager
def progress_bars(factory: Callable[..., Any] | None) -> Iterator[None]:
    """Within this block :func:`steps` draws ``factory(iterable, total=, desc=, unit=)`` bars
    (e.g. ``functools.partial(tqdm, file=sys.stderr, leave=False)``); None: none."""
    global _bar_factory
    previous, _bar_factory = _bar_factory, factory
    try:
        yield
    finally:
        _bar_factory = previous


def steps(iterable: Iterable[T], total: int | None = None, desc: str = "",
          unit: str = "it") -> Iterator[T]:
    """Iterate over ``iterable``, reporting each step: an INFO line ``desc: i of total units,
    seconds`` (marked ``record.step``) per step, and a bar inside :func:`progress_bars`."""
    total = total if total is not None else (len(iterable) if hasattr(iterable, "__len__")
                                             else None)
    it: Iterable[T] = iterable
    if _bar_factory is not None:
        it = _bar_factory(iterable, total=total, desc=desc, unit=unit)
    t0 = time.perf_counter()
    for i, item in enumerate(it, 1):
        yield item
        if log.isEnabledFor(logging.INFO):
            log.info("%s: %d of %s %ss, %.1f s", desc, i, total if total is not None else "?",
                     unit, time.perf_counter() - t0, extra={"step": True})


def phase(message: str, *args: Any) -> None:
    """Announce the start of a phase of long work (INFO on ``torch_awft.progress``)."""
    log.info(message, *args)


def operators_in_flight(workers: int, n_operators: int) -> int:
    """How many of ``n_operators`` eigen-solves run at once on ``workers`` processes (≥ 1)."""
    return max(1, min(int(workers), n_operators))


def estimate_precompute(n_vertices: int, n_operators: int, k: int,
                        workers: int = 1) -> tuple[float, float]:
    """Rough ``(seconds, bytes)`` of a precompute, for the warning before a large mesh
    starts; ``workers`` operators are solved at a time (one core each).

    Memory: the solver's working set for each operator in flight, i.e. the LU factors of its
    shift-invert (~130 nonzeros of L + U per vertex at 200k vertices, 81 at 110k, 12 bytes
    each) and the Krylov block (N × (4K + 136) float64), plus all operators' eigenvectors
    (N × K × O × 8 bytes): 4.7 GB for N = 199,970, K = 200, 9 operators on one worker, where
    the process peaked at 5.0 GB; 6.5 GB on two workers, where the process tree peaked at
    6.2 GB (benchmarks/RESULTS.md, #16 item 4).
    Time: ~2e-6 s per vertex, eigenpair and operator for the default solver on one core of
    this project's machine (FAUST, N = 6890, K = 200, 9 operators: 15.8 s of eigen-solves,
    i.e. 1.3e-6, with a margin for the super-linear growth on large meshes; the whole 200k
    describe, 468 CPU-s, is 1.3e-6), times the operators one worker solves in turn.
    """
    in_flight = operators_in_flight(workers, n_operators)
    rounds = -(-n_operators // in_flight)
    per_op = n_vertices * (130 * 12 + (4 * k + 136) * 8)
    total = per_op * in_flight + n_vertices * k * n_operators * 8
    seconds = 2e-6 * n_vertices * k * rounds
    return seconds, float(total)


def format_estimate(seconds: float, nbytes: float) -> str:
    """``"roughly 3 min, 2.3 GB"`` (seconds under 1 min, MB under 1 GB)."""
    t = f"{seconds / 60:.0f} min" if seconds >= 90 else f"{max(seconds, 1):.0f} s"
    m = f"{nbytes / 1e9:.1f} GB" if nbytes >= 1e9 else f"{max(nbytes / 1e6, 1):.0f} MB"
    return f"roughly {t}, {m}"
