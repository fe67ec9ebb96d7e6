"""The one training loop of the package.  The tasks are plug-ins implementing
:class:`TrainingTask`: :class:`~torch_awft.training.triplet.TripletTask` (triplet-trained
descriptor head) and :class:`~torch_awft.training.fmap.FmapTask` (functional-map network).

:func:`run_training` owns everything that does not depend on what is trained: the resolved
config and its output folder (``config.yaml``, ``train.log``), the resume check and the restore
of the counters, metrics and best epoch, the process group under ``torchrun`` (rank 0 alone
writes and shows progress), the epoch-0 record, the epochs (a seeded permutation of the
training pairs, the learning-rate schedule of :func:`~torch_awft.training.common.lr_factor`
before every step), per-epoch validation, ``metrics.jsonl``, the best epoch, the checkpoints
(the last one and ``best.pt``, atomically), the ``stop_after`` interruption and the wall-clock
budget.  A task supplies the data, the model and optimiser, one optimisation step, the
validation, the records and the checkpoint dictionary.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
import yaml

from torch_awft.training.checkpoints import start_or_resume, write_checkpoints
from torch_awft.training.common import atomic_text, attach_log_file, lr_factor, write_metrics
from torch_awft.training.distributed import (
    SINGLE_PROCESS,
    DistContext,
    backend_name,
    dist_from_env,
    init_distributed,
    pin_threads,
)

__all__ = ["EpochStats", "TrainingTask", "run_training"]


@dataclass
class EpochStats:
    """What the loop measured in one epoch, handed to :meth:`TrainingTask.epoch_record`.

    ``losses``: the loss of every step; ``parts``: the other per-step numbers a task's
    :meth:`~TrainingTask.train_step` returned, by name; ``lr``: the learning rate of the first
    parameter group at the last step; ``seconds_train`` the training part of the epoch and
    ``seconds`` the whole epoch with its validation."""

    epoch: int
    step: int
    losses: list[float]
    parts: dict[str, list[float]] = field(default_factory=dict)
    lr: float = 0.0
    seconds_train: float = 0.0
    seconds: float = 0.0


class TrainingTask:
    """What :func:`run_training` trains: a plug-in.

    Class attributes describe the run's files and config (used before the task exists);
    an instance is made with ``(cfg, out_dir, dist, progress, **options)`` and must, in
    :meth:`setup`, set :attr:`model` (the plain module: ``train()`` mode, results),
    :attr:`optimizer`, :attr:`pairs` (the training items, one per pair), :attr:`n_per_epoch`
    and :attr:`rng` (the numpy generator of the epochs' pair order).
    """

    log: ClassVar[logging.Logger]
    load_config: ClassVar[Callable[..., dict[str, Any]]]
    resume_free: ClassVar[Collection[str]]  # config keys a resumed run may change
    checkpoint_name: ClassVar[str]  # the checkpoint written every epoch (and resumed from)
    default_out: ClassVar[str]  # out/<default_out>/<name> without an ``out``
    config_leaves: ClassVar[Collection[str]] = ()
    distributed: ClassVar[bool] = False  # joins a torchrun process group
    score_key: ClassVar[str]  # the record key that picks ``best.pt``
    higher_is_better: ClassVar[bool] = False

    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    pairs: list[Any]
    n_per_epoch: int
    rng: np.random.Generator
    steps_per_pair: int = 1
    budget_seconds: float | None = None  # wall-clock budget of the training steps

    def __init__(self, cfg: dict[str, Any], out_dir: Path, dist: DistContext,
                 progress: bool) -> None:
        self.cfg, self.out_dir, self.dist, self.progress = cfg, out_dir, dist, progress

    @classmethod
    def check(cls, cfg: Mapping[str, Any], dist: DistContext) -> None:
        """Refuse a config this task cannot run (before any process group exists)."""

    def setup(self) -> None:
        """Data, model, optimiser and generators (seeded from the config)."""
        raise NotImplementedError

    def restore(self, ckpt: Mapping[str, Any], path: Path) -> None:
        """Weights, optimiser and generators from the checkpoint ``path`` (format checked)."""
        raise NotImplementedError

    def wrap(self) -> None:
        """Called after :meth:`restore`, before the first step (DDP wraps the model here)."""

    def baseline(self) -> dict[str, Any]:
        """The epoch-0 record (validation before training)."""
        raise NotImplementedError

    def begin_epoch(self, epoch: int) -> None:
        """Per-epoch switches (e.g. hard negatives from an epoch on)."""

    def train_step(self, pair: Any) -> tuple[float, dict[str, float]]:
        """One optimisation step on ``pair`` (the learning rate is already set); returns the
        loss and other per-step numbers by name."""
        raise NotImplementedError

    def validate(self) -> dict[str, Any]:
        """Validation of the current model (the same on every rank)."""
        raise NotImplementedError

    def epoch_record(self, stats: EpochStats, val: dict[str, Any]) -> dict[str, Any]:
        """The ``metrics.jsonl`` record of an epoch; must hold :attr:`score_key`."""
        raise NotImplementedError

    def checkpoint_state(self, epoch: int, step: int, metrics: list[dict[str, Any]],
                         best: dict[str, Any], train_seconds: float) -> dict[str, Any]:
        """The checkpoint dictionary (same on every rank; rank 0 writes it)."""
        raise NotImplementedError

    def log_epoch(self, rec: Mapping[str, Any], best: Mapping[str, Any]) -> None:
        """The log line of an epoch."""

    def result(self, metrics: list[dict[str, Any]], best: dict[str, Any] | None,
               seconds: float, train_seconds: float) -> Any:
        """What ``train`` returns (also logs the summary)."""
        raise NotImplementedError


def run_training(task_cls: type[TrainingTask], config: Any, *, out: Any, resume: bool,
                 overrides: Mapping[str, Any] | None, progress: bool, stop_after: int | None,
                 **options: Any) -> Any:
    """Train ``task_cls`` as configured; returns its :meth:`~TrainingTask.result`.

    The parameters are those of the tasks' ``train`` functions
    (:func:`torch_awft.training.triplet.train`): ``resume`` continues from
    ``OUT/<task_cls.checkpoint_name>`` when it exists, ``progress`` shows bars on rank 0
    only; ``options`` go to the task's constructor.

    Raises
    ------
    ConfigError
        Bad config, or one that differs from the checkpoint's on resume.
    """
    t_start = time.perf_counter()
    log = task_cls.log
    cfg, out_dir, ckpt = start_or_resume(
        config, out=out, resume=resume, overrides=overrides, load_config=task_cls.load_config,
        free=task_cls.resume_free, checkpoint=task_cls.checkpoint_name,
        default_out=task_cls.default_out, leaves=task_cls.config_leaves)
    ckpt_path = out_dir / task_cls.checkpoint_name
    dist = dist_from_env() if task_cls.distributed else SINGLE_PROCESS
    if resume and ckpt is None and dist.is_main:
        log.info("--resume: no %s yet, starting a new run", ckpt_path)
    task_cls.check(cfg, dist)
    created = init_distributed(dist)
    limiter = handler = None
    level = log.level
    try:
        if dist.enabled:
            limiter = pin_threads(dist, cfg["threads"])
        elif cfg["threads"] is not None:
            torch.set_num_threads(int(cfg["threads"]))
        if dist.is_main:
            out_dir.mkdir(parents=True, exist_ok=True)
            handler = attach_log_file(log, out_dir)
            if dist.enabled:
                log.info("distributed: %d ranks (%s), %d torch threads each", dist.world_size,
                         backend_name(), torch.get_num_threads())
        else:  # rank 0 alone logs (and writes, and shows progress)
            log.setLevel(logging.WARNING)
        task = task_cls(cfg, out_dir, dist, progress and dist.is_main, **options)
        return _epochs(task, ckpt, ckpt_path, stop_after, t_start)
    finally:
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        if not dist.is_main:
            log.setLevel(level)
        if limiter is not None:
            limiter.restore_original_limits()
        if created:
            from torch import distributed as torch_dist

            torch_dist.destroy_process_group()


def _epochs(task: TrainingTask, ckpt: Mapping[str, Any] | None, ckpt_path: Path,
            stop_after: int | None, t_start: float) -> Any:
    from tqdm import tqdm

    cfg, out_dir, dist, log = task.cfg, task.out_dir, task.dist, task.log
    tc, main = cfg["train"], dist.is_main
    if main:
        atomic_text(out_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    task.setup()
    opt = task.optimizer
    # the schedule scales the configured rates; read before a checkpoint overwrites them
    base_lrs = [g["lr"] for g in opt.param_groups]
    total_steps = int(tc["epochs"]) * task.n_per_epoch * task.steps_per_pair

    metrics: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    epoch = step = 0
    train_seconds = 0.0
    if ckpt is not None:
        task.restore(ckpt, ckpt_path)
        epoch, step = int(ckpt["epoch"]), int(ckpt["step"])
        metrics, best = list(ckpt["metrics"]), ckpt["best"]
        train_seconds = float(ckpt.get("train_seconds", 0.0))
        log.info("resumed from %s at epoch %d (step %d)", ckpt_path, epoch, step)
    task.wrap()
    if not metrics:
        metrics.append(task.baseline())
    if main:
        write_metrics(out_dir, metrics)

    key, budget = task.score_key, task.budget_seconds
    task.model.train()
    out_of_time = False
    while epoch < int(tc["epochs"]) and not out_of_time:
        epoch += 1
        t_ep = time.perf_counter()
        order = task.rng.permutation(len(task.pairs))[:task.n_per_epoch]
        task.begin_epoch(epoch)
        stats = EpochStats(epoch=epoch, step=step, losses=[])
        bar = tqdm(order, desc=f"epoch {epoch}/{tc['epochs']}", unit="pair",
                   disable=not task.progress, file=sys.stderr, leave=False)
        for k in bar:
            for _ in range(task.steps_per_pair):
                f = lr_factor(tc, step, total_steps)
                for g, base in zip(opt.param_groups, base_lrs, strict=True):
                    g["lr"] = base * f
                loss, part = task.train_step(task.pairs[k])
                step += 1
                stats.losses.append(loss)
                for name, v in part.items():
                    stats.parts.setdefault(name, []).append(v)
            bar.set_postfix(loss=f"{np.mean(stats.losses[-20:]):.4f}")
            if budget is not None and train_seconds + time.perf_counter() - t_ep > budget:
                out_of_time = True
                break
        bar.close()
        stats.step, stats.lr = step, float(opt.param_groups[0]["lr"])
        stats.seconds_train = time.perf_counter() - t_ep
        train_seconds += stats.seconds_train
        val = task.validate()
        stats.seconds = time.perf_counter() - t_ep
        rec = task.epoch_record(stats, val)
        metrics.append(rec)
        score = rec[key]
        improved = best is None or (score > best[key] if task.higher_is_better
                                    else score < best[key])
        if improved:
            best = {"epoch": epoch, key: score}
        if main:  # every rank holds the same state (weights, optimiser, generators)
            state = task.checkpoint_state(epoch, step, metrics, best, train_seconds)
            write_checkpoints(state, ckpt_path, out_dir / "best.pt" if improved else None)
            write_metrics(out_dir, metrics)
        task.log_epoch(rec, best)
        if out_of_time:
            log.info("train.max_minutes (%.1f) reached after step %d", budget / 60.0, step)
        if stop_after is not None and epoch >= stop_after and epoch < int(tc["epochs"]):
            log.info("stopping after epoch %d as asked (resume with --resume)", epoch)
            break
    dist.barrier()  # no rank leaves (and tears the group down) before rank 0 has written
    return task.result(metrics, best, time.perf_counter() - t_start, train_seconds)
