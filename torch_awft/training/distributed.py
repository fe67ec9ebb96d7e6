"""Distributed data parallel for any trainer: this process's place in a ``torchrun`` job, the
process group, the DDP wrapper, per-rank threads, and collectives that split work over the
ranks and give every rank the complete result.

Layer training (torch).  The scheme the trainers follow (:mod:`torch_awft.training.triplet`
documents it in full): every rank holds the whole data set and advances identically seeded
generators, so each step draws the single-process global batch; rank ``r`` keeps rows
``r::W`` (:meth:`DistContext.shard`) and weights its loss so that the gradient DDP averages is
the single-process gradient.  Evaluation work is split round-robin
(:func:`map_round_robin`) or by rows (:func:`embed_rows_sharded`) and gathered, so that
every rank sees the same numbers.  Rank 0 alone writes files, logs and shows progress
(:attr:`DistContext.is_main`).  Without ``WORLD_SIZE`` (or with 1) every function here is a
no-op or the plain single-process computation.

A trainer's skeleton::

    dist = dist_from_env()
    created = init_distributed(dist)
    limiter = pin_threads(dist, cfg["threads"])  # None in a single process
    try:
        net = wrap_ddp(model, dist)            # after loading any checkpoint
        ...                                    # dist.shard(n), dist.all_reduce_sum(...)
        dist.barrier()                         # before rank 0's files are read
    finally:
        if limiter is not None:
            limiter.restore_original_limits()
        if created:
            torch.distributed.destroy_process_group()
"""

from __future__ import annotations

import datetime
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import torch

from torch_awft.errors import ConfigError

__all__ = [
    "DIST_TIMEOUT", "SINGLE_PROCESS", "DistContext", "backend_name", "dist_from_env",
    "embed_rows_sharded", "init_distributed", "map_round_robin", "pin_threads", "wrap_ddp",
]

log = logging.getLogger("torch_awft.training")

_T = TypeVar("_T")
_R = TypeVar("_R")

#: How long a rank waits in a collective (e.g. for rank 0 filling a cold bases cache).
DIST_TIMEOUT = datetime.timedelta(hours=2)


@dataclass(frozen=True)
class DistContext:
    """This process's place in a ``torchrun`` job; ``world_size == 1`` is a plain run.

    Every rank holds the whole data set and draws the *same* global batch of triplets (the
    generators are seeded alike and advanced alike); :meth:`shard` picks this rank's rows.
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the only rank that writes files, logs and shows progress bars."""
        return self.rank == 0

    def shard(self, n: int) -> torch.Tensor | None:
        """Rows ``rank, rank + W, …`` of a global batch of ``n`` (int64); None: all rows."""
        if not self.enabled:
            return None
        return torch.arange(self.rank, n, self.world_size)

    def all_reduce_sum(self, values: Sequence[float]) -> list[float]:
        """Element-wise sum over the ranks (float64)."""
        if not self.enabled:
            return [float(v) for v in values]
        import torch.distributed as dist

        buf = torch.tensor([float(v) for v in values], dtype=torch.float64)
        dist.all_reduce(buf)
        return buf.tolist()

    def all_gather(self, obj: Any) -> list[Any]:
        """``obj`` of every rank (picklable), in rank order."""
        if not self.enabled:
            return [obj]
        import torch.distributed as dist

        out: list[Any] = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def barrier(self) -> None:
        if self.enabled:
            import torch.distributed as dist

            dist.barrier()


SINGLE_PROCESS = DistContext()


def dist_from_env(env: Mapping[str, str] | None = None) -> DistContext:
    """The :class:`DistContext` that ``torchrun`` describes in ``WORLD_SIZE``, ``RANK``,
    ``LOCAL_RANK`` and ``LOCAL_WORLD_SIZE``; a single process when ``WORLD_SIZE`` is unset or 1.

    Raises
    ------
    ConfigError
        A variable that is not an integer, or a rank outside ``[0, WORLD_SIZE)``.
    """
    env = os.environ if env is None else env
    values: dict[str, int] = {}
    for key, default in (("WORLD_SIZE", 1), ("RANK", 0), ("LOCAL_RANK", None),
                         ("LOCAL_WORLD_SIZE", None)):
        raw = env.get(key)
        if raw is None or raw == "":
            values[key] = default if default is not None else -1
            continue
        try:
            values[key] = int(raw)
        except ValueError:
            raise ConfigError(f"environment: {key}={raw!r} is not an integer") from None
    world, rank = values["WORLD_SIZE"], values["RANK"]
    if world <= 1:
        return SINGLE_PROCESS
    if not 0 <= rank < world:
        raise ConfigError(f"environment: RANK={rank} outside [0, WORLD_SIZE={world})")
    local_rank = rank if values["LOCAL_RANK"] < 0 else values["LOCAL_RANK"]
    local_world = world if values["LOCAL_WORLD_SIZE"] < 0 else values["LOCAL_WORLD_SIZE"]
    return DistContext(rank=rank, world_size=world, local_rank=local_rank,
                       local_world_size=local_world)


def init_distributed(ctx: DistContext, device: str | torch.device = "cpu") -> bool:
    """Join the process group of ``ctx`` (``env://``: ``MASTER_ADDR``, ``MASTER_PORT``).

    Backend gloo on CPU, nccl when ``device`` is CUDA.  Returns True when this call created
    the group (the caller then destroys it), False for a single process or a group that
    already exists (e.g. made by a test harness).
    """
    if not ctx.enabled:
        return False
    import torch.distributed as dist

    if dist.is_initialized():
        if dist.get_world_size() != ctx.world_size or dist.get_rank() != ctx.rank:
            raise ConfigError(
                f"a process group (rank {dist.get_rank()} of {dist.get_world_size()}) exists "
                f"but the environment says rank {ctx.rank} of {ctx.world_size}")
        return False
    missing = [k for k in ("MASTER_ADDR", "MASTER_PORT") if not os.environ.get(k)]
    if missing:
        raise ConfigError(f"environment: WORLD_SIZE={ctx.world_size} but {missing} unset; "
                          "start the run with torchrun (python -m torch.distributed.run)")
    backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
    dist.init_process_group(backend, rank=ctx.rank, world_size=ctx.world_size,
                            timeout=DIST_TIMEOUT)
    log.debug("rank %d/%d joined the %s process group", ctx.rank, ctx.world_size, backend)
    return True


def wrap_ddp(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """``model`` in :class:`~torch.nn.parallel.DistributedDataParallel` (itself when single).

    Buffers are not broadcast at every forward: the head's input standardisation is fitted
    on the same data on every rank and then frozen.
    """
    if not ctx.enabled:
        return model
    import inspect

    from torch.nn.parallel import DistributedDataParallel

    # newer torch renamed broadcast_buffers (and warns about the old name)
    params = inspect.signature(DistributedDataParallel).parameters
    key = "forward_sync_buffers" if "forward_sync_buffers" in params else "broadcast_buffers"
    return DistributedDataParallel(model, **{key: False})


def pin_threads(ctx: DistContext, threads: int | None):
    """Torch and BLAS threads of one rank: ``threads`` or cores // ranks on this node.

    Returns the threadpoolctl limiter (restore with ``.restore_original_limits()``) or None.
    """
    if not ctx.enabled:
        return None
    from threadpoolctl import threadpool_limits

    n = int(threads) if threads is not None else max(
        1, (os.cpu_count() or 1) // max(1, ctx.local_world_size))
    torch.set_num_threads(n)
    return threadpool_limits(limits=n)


def backend_name() -> str:
    """The process group's backend (``"gloo"``, ``"nccl"``), ``"-"`` without a group."""
    from torch import distributed as torch_dist

    return str(torch_dist.get_backend()) if torch_dist.is_initialized() else "-"


def map_round_robin(
    fn: Callable[[list[_T]], list[_R]], items: Sequence[_T], dist: DistContext
) -> list[_R]:
    """``fn(items)`` with the items split round-robin over the ranks and gathered.

    Rank ``r`` calls ``fn`` on ``items[r::W]`` (not at all when that is empty); ``fn`` returns
    one picklable result per item, in order.  Every rank returns the complete list, in the
    order of ``items``.  Single process: ``fn(list(items))`` (also when ``items`` is empty).
    """
    if not dist.enabled:
        return fn(list(items))
    mine = [items[k] for k in range(dist.rank, len(items), dist.world_size)]
    local: list[_R] = []
    if mine:
        local = fn(mine)
    parts = dist.all_gather(local)
    return [parts[k % dist.world_size][k // dist.world_size] for k in range(len(items))]


def embed_rows_sharded(
    head: torch.nn.Module, descs: Sequence[torch.Tensor], dist: DistContext
) -> list[torch.Tensor]:
    """``[head(d) for d in descs]`` (each (N_i, C) → (N_i, D)) with the rows of all of them
    split into W contiguous blocks, one per rank, and all-gathered: every rank gets the same
    full embeddings for a W-th of the forward cost.  The head is a per-row map, so the result
    is the single-process one up to the rounding of differently sized matrix products."""
    import torch.distributed as tdist

    rows = torch.cat(list(descs))
    blocks = torch.tensor_split(torch.arange(rows.shape[0]), dist.world_size)
    local = head(rows[blocks[dist.rank]])
    width = max(b.numel() for b in blocks)  # all_gather wants equal sizes: pad the short ones
    padded = local.new_zeros((width, local.shape[1]))
    padded[: local.shape[0]] = local
    gathered = [torch.empty_like(padded) for _ in range(dist.world_size)]
    tdist.all_gather(gathered, padded)
    emb = torch.cat([g[: b.numel()] for g, b in zip(gathered, blocks, strict=True)])
    return list(torch.split(emb, [d.shape[0] for d in descs]))
