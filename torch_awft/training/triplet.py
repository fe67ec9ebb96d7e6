"""Metric learning on AWFT channels: a :class:`~torch_awft.nn.heads.DescriptorHead` trained with
triplets on shape pairs with known correspondence (or, with ``model: learned_window``, the AWFT
window and a head end to end).  CPU only; one process, or several under ``torchrun``.

Run::

    python training/train.py --config configs/train_synthetic.yaml --out out/train_syn
    python training/train.py --config configs/train_faust.yaml --data-root /path/to/data \\
        --out out/train_faust [--epochs N] [--seed S] [--resume]

or ``torch-awft train ...`` (the CLI calls :func:`main`).  From Python: :func:`train`.

What it does
------------
1. Datasets from the config (``dataset: synthetic | faust | faust_r``): the training split and
   a few validation pairs of the test split (FAUST: tr_reg_080 → 081 …).
2. Input descriptors: the untrained AWFT (``preset``, default ``paper-awft80``, 80 channels)
   of every shape, computed once from bases served by the precompute cache (``cache``) and
   kept in memory (``model: learned_window`` also keeps each shape's bases and its input
   functions).
3. A :class:`~torch_awft.nn.heads.DescriptorHead` whose input standardisation is fitted on the
   training descriptors.  Each step takes one training pair and draws ``triplets_per_pair``
   triplets (:func:`~torch_awft.data.triplets.sample_triplets`: positive = ground truth,
   negatives farther than ``radius``·√area(Y) along the edges; optionally a fraction of hard
   negatives, ``"descriptor"`` = nearest in the current embedding outside the ball and/or
   ``"symmetric"`` = the mirrored ground truth); loss = triplet margin (or contrastive);
   AdamW with a constant or cosine learning rate.
4. After each epoch: validation CMC@1 (also CMC@10 and the symmetry-aware CMC@1) with the
   evaluation package's matcher (:func:`~torch_awft.eval.matching.match_statistics`,
   ``normalize: column_l2`` like every method in the benchmarks); the untrained AWFT is scored
   once before training as the baseline ("epoch 0").

Outputs in ``OUT``
------------------
``config.yaml``
    The resolved configuration (defaults filled in, paths resolved).
``metrics.jsonl``
    One JSON object per epoch (epoch 0 = the AWFT baseline): ``loss``, ``active`` (fraction
    of triplets with a positive loss), ``val_cmc1``, ``val`` (all validation numbers), ``lr``,
    ``seconds``; ``taus`` for the learned window.
``checkpoint.pt``
    Written atomically (temporary file + :func:`os.replace`) after every epoch: a
    :func:`torch.save` dict with ``head_config``, ``head_state`` (what
    :func:`torch_awft.apps.correspondence._load_head` reads, i.e. ``awft+head:OUT/best.pt``),
    ``optimizer_state``, ``epoch``, ``step``, ``rng`` (torch generator, torch global and numpy
    states), ``config``, ``metrics``, ``best``, ``model`` and for ``learned_window`` also
    ``layer_config`` / ``layer_state`` (the head of such a checkpoint expects the *learned*
    layer's channels, not the untrained AWFT).  Loadable with ``weights_only=True``.
``best.pt``
    The same dict at the epoch with the best validation CMC@1.
``train.log``
    The log.

Distributed data parallel
-------------------------
Under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment)::

    python -m torch.distributed.run --standalone --nproc-per-node 2 \
        training/train.py --config configs/train_synthetic.yaml --out out/train_syn_ddp

every rank joins a process group (gloo on CPU; :func:`init_distributed` picks nccl for a
CUDA device, but training itself runs on the CPU), loads the same shapes and wraps the model
in :class:`~torch.nn.parallel.DistributedDataParallel`.  The generators stay identical on all
ranks, so each step draws the single-process global batch of ``triplets_per_pair``
triplets; rank r keeps rows ``r::W`` and weights its loss so that the averaged gradient is
the single-process gradient (:func:`train_step`).  Validation pairs are split over the ranks
and the per-pair numbers gathered, so every rank sees the same validation result and picks
the same best epoch.  Rank 0 alone writes ``OUT`` (checkpoints, metrics, log) and shows
progress; its checkpoint resumes under any number of ranks.  Each rank uses ``threads``
torch/BLAS threads, or cores // ranks when ``threads`` is null.  With a cache, rank 0
computes missing bases and descriptors first while the others wait.  The embeddings for
hard-negative mining are computed row-split over the ranks and all-gathered.  Not split:
triplet sampling, the optimizer step and (``learned_window``) the layer's forward pass run
in full on every rank, and with ``head.dropout`` > 0 each rank draws its dropout masks from
the same seeded generator (statistically not the single-process masks).  Without
``WORLD_SIZE`` (or with 1) nothing of this happens.

Determinism: every random draw comes from the seeded torch generator (triplets), the seeded
numpy generator (pair order) or the torch global generator seeded once (initialisation,
dropout); ``--resume`` restores all three, the optimizer and the step counter, so a resumed
run ends with the same weights as an uninterrupted one (same thread count).
"""


from __future__ import annotations

import functools
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_awft.errors import ConfigError
from torch_awft.training.checkpoints import check_format, load_checkpoint, restore_rng
from torch_awft.training.distributed import (
    SINGLE_PROCESS,
    DistContext,
    dist_from_env,
    embed_rows_sharded,
    init_distributed,
    wrap_ddp,
)
from torch_awft.training.loop import EpochStats, TrainingTask, run_training
from torch_awft.training.triplet_config import (
    _RESUME_FREE,
    DEFAULTS,
    load_training_config,
)
from torch_awft.training.triplet_data import (
    ShapeData,
    check_disjoint,
    index_pairs,
    make_datasets,
    prepare_shapes,
)
from torch_awft.training.triplet_model import (
    CHECKPOINT_FORMAT,
    build_model,
    checkpoint_state,
    draw_triplets,
    head_of,
    noisy_inputs,
    pair_loss,
)
from torch_awft.training.triplet_validation import (
    descriptor_embeddings,
    model_embeddings,
    validate_sharded,
)

# the task, its step and the command line are defined here (the loop is .loop); the other
# names are re-exported from the modules above, so that ``torch_awft.training.triplet`` stays
# the task's one import path
__all__ = [
    "DEFAULTS", "DistContext", "ShapeData", "TrainResult", "TripletTask", "dist_from_env",
    "init_distributed", "load_checkpoint", "load_training_config", "train", "train_step",
    "wrap_ddp",
]

log = logging.getLogger("torch_awft.training")


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    model: torch.nn.Module
    out: Path
    metrics: list[dict[str, Any]]
    baseline: dict[str, Any]
    best: dict[str, Any] | None
    seconds: float
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def head(self):
        return head_of(self.model)


class TripletTask(TrainingTask):
    """The triplet-head task of :func:`~torch_awft.training.loop.run_training` (see the module
    docstring): a descriptor head (or AWFT window + head) on pairs with known correspondence,
    best epoch = highest validation CMC@1, DDP under ``torchrun``."""

    log = log
    load_config = staticmethod(load_training_config)
    resume_free = _RESUME_FREE
    checkpoint_name = "checkpoint.pt"
    default_out = "train"
    config_leaves = ("hard",)
    distributed = True
    score_key = "val_cmc1"
    higher_is_better = True

    @classmethod
    def check(cls, cfg: Mapping[str, Any], dist: DistContext) -> None:
        if dist.enabled and int(cfg["train"]["triplets_per_pair"]) < dist.world_size:
            raise ConfigError(f"train.triplets_per_pair ({cfg['train']['triplets_per_pair']}) "
                              f"must be at least the number of ranks ({dist.world_size})")

    def setup(self) -> None:
        cfg, dist, progress = self.cfg, self.dist, self.progress
        tc, vc = cfg["train"], cfg["val"]
        log.info("training %s (%s, model=%s) -> %s", cfg["name"] or "", cfg["dataset"],
                 cfg["model"], self.out_dir)
        log.info("bases cache: %s", cfg["cache"] or "none")
        t0 = time.perf_counter()
        train_ds, val_ds = make_datasets(cfg)
        self.pairs = index_pairs(train_ds, tc["pairs"])
        self.val_pairs = index_pairs(val_ds, vc["pairs"], vc["n_pairs"])
        train_idx = sorted({i for p in self.pairs for i in p})
        val_idx = sorted({i for p in self.val_pairs for i in p})
        check_disjoint(cfg, train_ds, train_idx, val_ds, val_idx)
        # with a cache, rank 0 fills it first and the other ranks then read it (no duplicate
        # eigensolves); without one every rank computes its own copy
        rank0_first = dist.enabled and cfg["cache"] is not None
        if rank0_first and not dist.is_main:
            dist.barrier()
        self.shapes = prepare_shapes(train_ds, train_idx, cfg, geodesics=True,
                                     progress=progress, desc="train shapes")
        self.val_shapes = prepare_shapes(val_ds, val_idx, cfg, geodesics=False,
                                         progress=progress, desc="val shapes")
        if rank0_first and dist.is_main:
            dist.barrier()
        log.info("%d training shapes (%d pairs), %d validation pairs over %d shapes; "
                 "descriptors in %.1f s", len(self.shapes), len(self.pairs),
                 len(self.val_pairs), len(self.val_shapes), time.perf_counter() - t0)

        seed = int(cfg["seed"])
        torch.manual_seed(seed)
        in_channels = next(iter(self.shapes.values())).desc.shape[1]
        self.model = model = build_model(cfg, in_channels)
        head = head_of(model)
        head.fit_normalization([s.desc for s in self.shapes.values()])
        groups = [{"params": list(head.parameters()), "lr": float(tc["lr"]),
                   "weight_decay": float(tc["weight_decay"])}]
        if hasattr(model, "layer"):
            groups.append({"params": list(model.layer.parameters()),
                           "lr": float(cfg["window"]["lr"]), "weight_decay": 0.0})
        for g in groups:
            g["base_lr"] = g["lr"]  # kept in the optimiser state (checkpoint format 1)
        self.optimizer = torch.optim.AdamW(groups)
        self.gen = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.n_per_epoch = min(len(self.pairs), tc["pairs_per_epoch"] or len(self.pairs))
        self.steps_per_pair = int(tc["steps_per_pair"])
        self.net = model

    def restore(self, ckpt: Mapping[str, Any], path: Path) -> None:
        check_format(ckpt, path, CHECKPOINT_FORMAT)
        head_of(self.model).load_state_dict(ckpt["head_state"])
        if hasattr(self.model, "layer"):
            self.model.layer.load_state_dict(ckpt["layer_state"])
        self.optimizer.load_state_dict(ckpt["optimizer_state"])
        restore_rng(ckpt["rng"], self.rng, self.gen)

    def wrap(self) -> None:
        # DDP after the checkpoint is loaded: its constructor broadcasts rank 0's (equal) state
        self.net = wrap_ddp(self.model, self.dist)

    def baseline(self) -> dict[str, Any]:
        cfg = self.cfg
        base = validate_sharded(descriptor_embeddings, self.val_shapes, self.val_pairs,
                                cfg["val"], self.dist)
        log.info("baseline (untrained %s): val CMC@1 %.4f  CMC@10 %.4f  sym CMC@1 %s",
                 cfg["preset"], base["cmc1"], base["cmc10"], _fmt(base.get("cmc1_sym")))
        return {"epoch": 0, "model": f"untrained {cfg['preset']}", "val_cmc1": base["cmc1"],
                "val": base}

    def begin_epoch(self, epoch: int) -> None:
        tc = self.cfg["train"]
        self.use_hard = bool(tc["hard"]) and epoch >= int(tc["hard_start_epoch"])
        self.mine = self.use_hard and tc["hard"].get("descriptor", 0) > 0

    def train_step(self, pair: tuple[int, int]) -> tuple[float, dict[str, float]]:
        x, y = self.shapes[pair[0]], self.shapes[pair[1]]
        loss, active = train_step(self.model, self.optimizer, x, y, self.cfg["train"],
                                  self.gen, self.use_hard, self.mine, net=self.net,
                                  dist=self.dist)
        return loss, {"active": active}

    def validate(self) -> dict[str, Any]:
        return validate_sharded(functools.partial(model_embeddings, self.model),
                                self.val_shapes, self.val_pairs, self.cfg["val"], self.dist)

    def epoch_record(self, stats: EpochStats, val: dict[str, Any]) -> dict[str, Any]:
        rec: dict[str, Any] = {
            "epoch": stats.epoch, "step": stats.step, "loss": float(np.mean(stats.losses)),
            "active": float(np.mean(stats.parts["active"])), "val_cmc1": val["cmc1"],
            "val": val, "lr": stats.lr, "hard": self.use_hard,
            "seconds_train": round(stats.seconds_train, 3),
            "seconds": round(stats.seconds, 3),
        }
        if hasattr(self.model, "layer"):
            rec["taus"] = [float(t) for t in self.model.layer.taus.detach().tolist()]
        return rec

    def checkpoint_state(self, epoch, step, metrics, best, train_seconds) -> dict[str, Any]:
        return checkpoint_state(self.cfg, self.model, self.optimizer, self.gen, self.rng,
                                epoch, step, metrics, best)

    def log_epoch(self, rec: Mapping[str, Any], best: Mapping[str, Any]) -> None:
        val = rec["val"]
        log.info("epoch %d/%d  loss %.4f  active %.3f  val CMC@1 %.4f  CMC@10 %.4f  "
                 "sym CMC@1 %s  best %.4f @%d  %.1f s%s", rec["epoch"],
                 self.cfg["train"]["epochs"], rec["loss"], rec["active"], val["cmc1"],
                 val["cmc10"], _fmt(val.get("cmc1_sym")), best["val_cmc1"], best["epoch"],
                 rec["seconds"], f"  taus {rec['taus']}" if "taus" in rec else "")

    def result(self, metrics, best, seconds, train_seconds) -> TrainResult:
        baseline = metrics[0].get("val", {})
        if best is not None:
            log.info("done in %.1f s: val CMC@1 %.4f (untrained %s) -> %.4f (best, epoch %d);"
                     " best checkpoint %s", seconds, baseline.get("cmc1", float("nan")),
                     self.cfg["preset"], best["val_cmc1"], best["epoch"],
                     self.out_dir / "best.pt")
        return TrainResult(model=self.model, out=self.out_dir, metrics=metrics,
                           baseline=baseline, best=best, seconds=seconds, config=self.cfg)


def train(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    *,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    stop_after: int | None = None,
) -> TrainResult:
    """Train as configured; see the module docstring (the loop is
    :func:`~torch_awft.training.loop.run_training` with :class:`TripletTask`).

    Parameters
    ----------
    config : YAML path or mapping (None: the defaults; with ``resume``, the checkpoint's)
    out : output folder (overrides ``config["out"]``)
    resume : continue from ``OUT/checkpoint.pt`` when it exists (else start afresh)
    overrides : dotted keys, e.g. ``{"train.epochs": 3, "seed": 1, "data_root": ...}``
    progress : tqdm bars on stderr
    stop_after : stop after this epoch (an interruption, for tests); resume later
    """
    return run_training(TripletTask, config, out=out, resume=resume, overrides=overrides,
                        progress=progress, stop_after=stop_after)


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


def train_step(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    x: ShapeData,
    y: ShapeData,
    tc: Mapping[str, Any],
    gen: torch.Generator,
    use_hard: bool,
    mine: bool,
    *,
    net: torch.nn.Module | None = None,
    dist: DistContext = SINGLE_PROCESS,
) -> tuple[float, float]:
    """One optimisation step on the triplets of pair (x, y); returns the global (loss, active).

    ``model`` is the plain module (hard-negative mining, attributes), ``net`` the module that
    computes the loss (its :func:`wrap_ddp` wrapper under torchrun; default ``model``).

    Distributed: every rank draws the same global batch of T triplets (and input noise) from
    identically advanced generators and keeps rows ``rank::W``.  Its mean loss over those
    ``n_r`` rows is scaled by ``W·n_r/T`` before the backward pass, so the gradient that DDP
    averages over the ranks is the gradient of the global mean loss — the single-process
    gradient — also when W does not divide T.  The embeddings for descriptor-mined negatives
    are computed row-split and all-gathered
    (:func:`~torch_awft.training.distributed.embed_rows_sharded`).  The returned numbers are
    all-reduced.
    """
    net = model if net is None else net
    window = hasattr(model, "layer")
    if window:  # the whole shapes go through the layer anyway
        ex, ey = net(x.functions, x.bases), net(y.functions, y.bases)
        mx, my = ex.detach(), ey.detach()
    else:
        mx = my = None
        if mine:
            model.eval()
            with torch.no_grad():
                if dist.enabled:
                    mx, my = embed_rows_sharded(model, [x.desc, y.desc], dist)
                else:
                    mx, my = model(x.desc), model(y.desc)
            model.train()
    t = draw_triplets(x, y, tc, gen, use_hard=use_hard, emb_x=mx, emb_y=my)
    n_global = t.anchor.numel()
    rows = dist.shard(n_global)
    if window:
        anchor, positive, negative = t.anchor, t.positive, t.negative
        if rows is not None:
            anchor, positive, negative = anchor[rows], positive[rows], negative[rows]
        a, p, n = ex[anchor], ey[positive], ey[negative]
    else:
        sigma = float(tc["input_noise"])
        xa = noisy_inputs(model, x.desc[t.anchor], sigma, gen)
        xpn = noisy_inputs(model, y.desc[torch.cat([t.positive, t.negative])], sigma, gen)
        if rows is not None:  # the noise above was drawn for the global batch
            xa, xpn = xa[rows], torch.cat([xpn[rows], xpn[n_global + rows]])
        a = net(xa)
        pn = net(xpn)
        p, n = pn[: xa.shape[0]], pn[xa.shape[0]:]
    loss, active = pair_loss(a, p, n, tc)
    opt.zero_grad(set_to_none=True)
    if rows is None:
        loss.backward()
        value = float(loss.detach())
    else:
        share = rows.numel() / n_global
        (loss * (share * dist.world_size)).backward()  # DDP divides the summed gradient by W
        value, active = dist.all_reduce_sum([float(loss.detach()) * share, active * share])
    if tc["grad_clip"] is not None:  # on the averaged gradient: the same on every rank
        torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
    opt.step()
    return value, active


def __getattr__(name: str):
    # `main` and `build_parser` moved to the CLI layer; their old path keeps working
    from torch_awft import _compat

    return _compat.moved_attribute(__name__, name)
