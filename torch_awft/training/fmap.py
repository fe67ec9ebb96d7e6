"""Train the deep functional-map model (:class:`torch_awft.nn.fmap_net.FmapNet`: DiffusionNet
features, regularised functional maps) on FAUST_r or SyntheticHumans.  CPU or CUDA, one
process.

Run (``training/train_fmap.py`` is a thin wrapper)::

    python training/train_fmap.py --config configs/train_fmap.yaml --data-root /path/to/data \\
        --cache /work/cache --out /tmp/fmap_awft [--input wks] [--epochs N] [--resume]
    python training/train_fmap.py --export /tmp/fmap_awft/best.pt --to faust_r.pt

What it does
------------
1. One dataset (``dataset: faust_r | synthetic``) and two disjoint lists of its shapes:
   ``shapes.train`` and ``shapes.val`` (FAUST_r default: 0–69 and 70–79, for checkpoint
   selection; the test shapes 80–99 are never read).  With ``train.augment_remeshed``, the
   remeshed copies of those shapes in that folder (same file stems, ``.vts`` rows) join each
   list, so training and validation pairs mix originals and copies (mesh augmentation).
2. Per shape, once: the ``input`` channels (:data:`torch_awft.nn.fmap_net.INPUTS`), the first
   ``model.k_diffusion`` isotropic eigenpairs and DiffusionNet's tangent gradient operators,
   from the ``paper-awft`` bases of the precompute cache; kept content-addressed in
   ``<cache>/fmap_inputs/<key>.npz`` (key: mesh bytes, input, frames, K, code hash), so a
   rerun or a resume skips them.
3. Each step takes one ordered training pair (X, Y) (a seeded random subset of all ordered
   pairs each epoch; ``xyz`` inputs get an independent random rotation per shape and step),
   computes the features, ``C_xy`` and ``C_yx`` and the loss

   * ``supervised``: ``w_sup · ½(‖C_xy − C_gt‖² + ‖C_yx − C_gt‖²)`` (ground truth from the
     ``vts`` rows), or ``unsupervised``: orthogonality + Laplacian commutativity + bijectivity;
   * plus ``w_couple ·`` the spatial–spectral coupling of C with the soft point map of the
     features (:func:`~torch_awft.nn.fmap_net.coupling_loss`, on ``coupling_rows`` random rows
     of each target), both directions.

   AdamW, cosine learning rate, gradient clipping.  ``train.max_minutes`` stops the run at a
   wall-clock budget (after the step that crosses it; the epoch is validated and saved).
4. After each epoch: validation on ``val.n_pairs`` ordered pairs of the validation shapes with
   the test-time map (nearest features, :func:`~torch_awft.nn.fmap_net.feature_point_map`),
   scored on the ``vts`` rows by the Euclidean distance on Y / √area(Y) (a cheap proxy of the
   geodesic error, used for checkpoint selection), and ``‖C_xy − C_gt‖²``.  Epoch 0 is the
   initialised network.

Outputs in ``OUT``: ``config.yaml``, ``metrics.jsonl`` (one record per epoch), ``last.pt``
(every epoch) and ``best.pt`` (lowest validation error), written atomically and loadable with
:func:`torch_awft.nn.fmap_net.load_fmap_checkpoint` (keys ``kind="fmap_net"``, ``format``,
``model_config``, ``model_state``, ``optimizer_state``, ``epoch``, ``step``, ``rng``,
``config``, ``metrics``, ``best``, ``code_hash``, ``command``), and ``train.log``.
``--resume`` restores the model, optimiser, step counter and generators, so a resumed run ends
with the same weights as an uninterrupted one (same thread count).  :func:`export_model`
writes the small shipped form (float32 weights, config, code hash, command; no optimiser).
Evaluate checkpoints with ``torch-awft evaluate --pipeline learned-fmap:CKPT``.

The configuration is :mod:`.fmap_config`, the data :mod:`.fmap_data`, the model, loss,
validation and checkpoint state :mod:`.fmap_model`; this module holds the task
(:class:`FmapTask`, a plug-in of the one loop :func:`~torch_awft.training.loop.run_training`)
and the command line and is the one import path of the trainer's public names.
"""


from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_awft.errors import ConfigError
from torch_awft.training.checkpoints import load_checkpoint
from torch_awft.training.common import atomic_torch
from torch_awft.training.distributed import DistContext
from torch_awft.training.fmap_config import (
    _RESUME_FREE,
    CONSTRAINTS,
    DEFAULTS,
    _shape_ids,
    load_fmap_config,
)
from torch_awft.training.fmap_data import (
    make_dataset,
    model_code_hash,
    prepare_shapes,
    remeshed_copies,
)
from torch_awft.training.fmap_model import (
    _in_channels,
    build_model,
    checkpoint_state,
    pair_loss,
    validate,
)
from torch_awft.training.loop import EpochStats, TrainingTask, run_training

# the task and the command line are defined here (the loop is .loop); the other names are
# re-exported from the modules above, so that ``torch_awft.training.fmap`` stays the task's one
# import path
__all__ = ["CONSTRAINTS", "DEFAULTS", "FmapTask", "FmapTrainResult", "export_model",
           "load_fmap_config", "make_dataset", "model_code_hash", "pair_loss",
           "prepare_shapes", "remeshed_copies", "train", "validate"]

log = logging.getLogger("torch_awft.training.fmap")


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------


@dataclass
class FmapTrainResult:
    """What :func:`train` returns."""

    model: Any
    out: Path
    metrics: list[dict[str, Any]]
    best: dict[str, Any] | None
    seconds: float
    config: dict[str, Any]


class FmapTask(TrainingTask):
    """The functional-map task of :func:`~torch_awft.training.loop.run_training` (see the
    module docstring): an :class:`~torch_awft.nn.fmap_net.FmapNet` on ordered shape pairs,
    best epoch = lowest validation error, one process on the CPU or a CUDA device."""

    log = log
    load_config = staticmethod(load_fmap_config)
    resume_free = _RESUME_FREE
    checkpoint_name = "last.pt"
    default_out = "train_fmap"
    score_key = "val_err"

    def __init__(self, cfg: dict[str, Any], out_dir: Path, dist: DistContext, progress: bool,
                 *, command: str) -> None:
        super().__init__(cfg, out_dir, dist, progress)
        self.command = command

    def setup(self) -> None:
        cfg, progress = self.cfg, self.progress
        tc = cfg["train"]
        device = torch.device(cfg["device"])
        log.info("training fmap net %s (%s, input %s, loss=%s) -> %s", cfg["name"] or "",
                 cfg["dataset"], cfg["input"], tc["loss"], self.out_dir)
        t0 = time.perf_counter()
        ds = make_dataset(cfg, "train")
        train_idx = _shape_ids(cfg["shapes"]["train"], "shapes.train")
        val_idx = _shape_ids(cfg["shapes"]["val"], "shapes.val")
        both = sorted(set(train_idx) & set(val_idx))
        if both:
            raise ConfigError(f"shapes.val overlaps shapes.train (first: {both[0]})")
        shapes = prepare_shapes(ds, train_idx, cfg, progress=progress, desc="train shapes")
        val_shapes = prepare_shapes(ds, val_idx, cfg, progress=progress, desc="val shapes")
        if tc["augment_remeshed"] is not None:
            # the copies join under keys len(ds) + their index, so pairs mix both freely
            copies, at = remeshed_copies(cfg, ds, train_idx + val_idx)
            extra = prepare_shapes(copies, at, cfg, progress=progress, desc="remeshed copies")
            for d, idx in ((shapes, at[:len(train_idx)]), (val_shapes, at[len(train_idx):])):
                d.update({len(ds) + j: replace(extra[j], name=f"{extra[j].name}@remeshed")
                          for j in idx})
            train_idx, val_idx = sorted(shapes), sorted(val_shapes)
        if device.type != "cpu":
            for d in (shapes, val_shapes):
                for i, s in d.items():
                    d[i] = replace(s, ops=s.ops.to(device), desc=s.desc.to(device))
        log.info("%d training and %d validation shapes prepared in %.1f s", len(shapes),
                 len(val_shapes), time.perf_counter() - t0)
        self.shapes, self.val_shapes = shapes, val_shapes
        self.pairs = [(i, j) for i in train_idx for j in train_idx if i != j]
        all_val = [(i, j) for i in val_idx for j in val_idx if i != j]
        if not self.pairs or not all_val:
            raise ConfigError("shapes.train and shapes.val need at least two shapes each")
        vrng = np.random.default_rng(int(cfg["val"]["seed"]))
        pick = vrng.permutation(len(all_val))[: int(cfg["val"]["n_pairs"])]
        self.val_pairs = [all_val[p] for p in sorted(pick)]

        seed = int(cfg["seed"])
        torch.manual_seed(seed)
        first = next(iter(shapes.values()))
        self.model = model = build_model(cfg, _in_channels(cfg, first))
        model.fit_normalization(list(shapes.values()))
        model.to(device)
        self.optimizer = torch.optim.AdamW(model.parameters(), lr=float(tc["lr"]),
                                           weight_decay=float(tc["weight_decay"]))
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator().manual_seed(seed + 1)  # rotations and coupling rows
        self.rotate = tc["augment_rotation"] if tc["augment_rotation"] is not None \
            else cfg["input"] == "xyz"
        self.n_per_epoch = min(len(self.pairs), int(tc["pairs_per_epoch"]))
        self.budget_seconds = None if tc["max_minutes"] is None \
            else 60.0 * float(tc["max_minutes"])

    def restore(self, ckpt: Mapping[str, Any], path: Path) -> None:
        from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

        if ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("kind") != "fmap_net":
            raise ConfigError(f"{path}: not a functional-map checkpoint of this version")
        self.model.load_state_dict(ckpt["model_state"])
        self.optimizer.load_state_dict(ckpt["optimizer_state"])
        torch.set_rng_state(ckpt["rng"]["torch_global"])
        self.rng.bit_generator.state = ckpt["rng"]["numpy"]
        self.gen.set_state(ckpt["rng"]["steps"])

    def baseline(self) -> dict[str, Any]:
        val = validate(self.model, self.val_shapes, self.val_pairs)
        log.info("epoch 0 (initialised network): val err %.4f  fmap err %.3f", val["err"],
                 val["fmap_err"])
        return {"epoch": 0, "val_err": val["err"], "val_fmap_err": val["fmap_err"], "val": val}

    def train_step(self, pair: tuple[int, int]) -> tuple[float, dict[str, float]]:
        model, opt, tc = self.model, self.optimizer, self.cfg["train"]
        i, j = pair
        loss, part = pair_loss(model, self.shapes[i], self.shapes[j], tc, gen=self.gen,
                               rotate=self.rotate)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if tc["grad_clip"] is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
        opt.step()
        return float(loss.detach()), part

    def validate(self) -> dict[str, Any]:
        return validate(self.model, self.val_shapes, self.val_pairs)

    def epoch_record(self, stats: EpochStats, val: dict[str, Any]) -> dict[str, Any]:
        return {"epoch": stats.epoch, "step": stats.step, "loss": float(np.mean(stats.losses)),
                **{f"loss_{k}": float(np.mean(v)) for k, v in stats.parts.items()},
                "val_err": val["err"], "val_fmap_err": val["fmap_err"], "val": val,
                "lr": stats.lr, "seconds_train": round(stats.seconds_train, 3),
                "seconds_per_step": round(stats.seconds_train / max(1, len(stats.losses)), 4),
                "seconds": round(stats.seconds, 3)}

    def checkpoint_state(self, epoch, step, metrics, best, train_seconds) -> dict[str, Any]:
        return checkpoint_state(self.cfg, self.model, self.optimizer, self.rng, self.gen,
                                epoch, step, metrics, best, self.command, train_seconds)

    def log_epoch(self, rec: Mapping[str, Any], best: Mapping[str, Any]) -> None:
        log.info("epoch %d/%d  loss %.4f  val err %.4f  fmap err %.3f  best %.4f @%d  "
                 "%.1f s (%.3f s/step)", rec["epoch"], self.cfg["train"]["epochs"],
                 rec["loss"], rec["val_err"], rec["val_fmap_err"], best["val_err"],
                 best["epoch"], rec["seconds"], rec["seconds_per_step"])

    def result(self, metrics, best, seconds, train_seconds) -> FmapTrainResult:
        log.info("done in %.1f s (training loop %.1f s); best %s -> %s", seconds,
                 train_seconds, best, self.out_dir / "best.pt")
        return FmapTrainResult(model=self.model.cpu(), out=self.out_dir, metrics=metrics,
                               best=best, seconds=seconds, config=self.cfg)


def train(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    *,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    stop_after: int | None = None,
    command: str | None = None,
) -> FmapTrainResult:
    """Train as configured (see the module docstring; the loop is
    :func:`~torch_awft.training.loop.run_training` with :class:`FmapTask`).

    The parameters are those of :func:`torch_awft.training.triplet.train` (``resume``
    continues from ``OUT/last.pt``; a resumed run may also change ``train.max_minutes``), plus
    ``command``, the command line stored in the checkpoints (default ``sys.argv``).
    """
    command = command if command is not None else " ".join(sys.argv)
    return run_training(FmapTask, config, out=out, resume=resume, overrides=overrides,
                        progress=progress, stop_after=stop_after, command=command)


def export_model(checkpoint: str | os.PathLike, dest: str | os.PathLike, *,
                 commands: Sequence[str] = ()) -> Path:
    """Write the shipped form of a training checkpoint: float32 weights, model and training
    config, code hash, the producing command, best validation record; no optimiser state.

    ``commands`` lists the commands that produced it when there were several (a run and its
    resumptions); the checkpoint itself records the last one.

    Raises
    ------
    TorchAWFTError
        The source is not a readable functional-map checkpoint.
    """
    from torch_awft.nn.fmap_net import load_fmap_checkpoint

    load_fmap_checkpoint(checkpoint)  # validates (one-line error otherwise)
    src = load_checkpoint(checkpoint)
    keep = {k: src.get(k) for k in ("kind", "format", "model_config", "config", "epoch",
                                    "step", "best", "code_hash", "command", "train_seconds")}
    keep["model_state"] = {k: (v.float() if v.is_floating_point() else v).contiguous()
                           for k, v in src["model_state"].items()}
    keep["metrics"] = [{k: v for k, v in m.items() if k != "val"} for m in src["metrics"]]
    if commands:
        keep["commands"] = list(commands)
    dest = Path(dest)
    atomic_torch(dest, keep)
    return dest


def __getattr__(name: str):
    # `main` and `build_parser` moved to the CLI layer; their old path keeps working
    from torch_awft import _compat

    return _compat.moved_attribute(__name__, name)
