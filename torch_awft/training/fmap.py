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
   selection; the test shapes 80–99 are never read).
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
validation and checkpoint state :mod:`.fmap_model`; this module holds the loop and the command
line and is the one import path of the trainer's public names.
"""


from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from torch_awft.errors import ConfigError
from torch_awft.training.checkpoints import load_checkpoint, start_or_resume
from torch_awft.training.common import (
    atomic_text,
    atomic_torch,
    attach_log_file,
    console_logging,
    lr_factor,
    write_metrics,
)
from torch_awft.training.fmap_config import (
    _LOSSES,
    _RESUME_FREE,
    CONSTRAINTS,
    DEFAULTS,
    _shape_ids,
    load_fmap_config,
)
from torch_awft.training.fmap_data import make_dataset, model_code_hash, prepare_shapes
from torch_awft.training.fmap_model import (
    _in_channels,
    build_model,
    checkpoint_state,
    pair_loss,
    validate,
)

# the loop and the command line are defined here; the other names are re-exported from the
# modules above, so that ``torch_awft.training.fmap`` stays the trainer's one import path
__all__ = ["CONSTRAINTS", "DEFAULTS", "FmapTrainResult", "export_model", "load_fmap_config",
           "main", "make_dataset", "model_code_hash", "pair_loss", "prepare_shapes", "train",
           "validate"]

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
    """Train as configured (see the module docstring).

    The parameters are those of :func:`torch_awft.training.triplet.train` (``resume``
    continues from ``OUT/last.pt``; a resumed run may also change ``train.max_minutes``), plus
    ``command``, the command line stored in the checkpoints (default ``sys.argv``).
    """
    t_start = time.perf_counter()
    cfg, out_dir, ckpt = start_or_resume(
        config, out=out, resume=resume, overrides=overrides, load_config=load_fmap_config,
        free=_RESUME_FREE, checkpoint="last.pt", default_out="train_fmap")
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    if resume and ckpt is None:
        log.info("--resume: no %s yet, starting a new run", last_path)
    if cfg["threads"] is not None:
        torch.set_num_threads(int(cfg["threads"]))
    out_dir.mkdir(parents=True, exist_ok=True)
    handler = attach_log_file(log, out_dir)
    command = command if command is not None else " ".join(sys.argv)
    try:
        return _run(cfg, out_dir, ckpt, last_path, best_path, progress, stop_after, t_start,
                    command)
    finally:
        log.removeHandler(handler)
        handler.close()


def _run(cfg, out_dir, ckpt, last_path, best_path, progress, stop_after, t_start, command):
    from tqdm import tqdm

    from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

    tc = cfg["train"]
    device = torch.device(cfg["device"])
    atomic_text(out_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    log.info("training fmap net %s (%s, input %s, loss=%s) -> %s", cfg["name"] or "",
             cfg["dataset"], cfg["input"], tc["loss"], out_dir)
    t0 = time.perf_counter()
    ds = make_dataset(cfg, "train")
    train_idx = _shape_ids(cfg["shapes"]["train"], "shapes.train")
    val_idx = _shape_ids(cfg["shapes"]["val"], "shapes.val")
    both = sorted(set(train_idx) & set(val_idx))
    if both:
        raise ConfigError(f"shapes.val overlaps shapes.train (first: {both[0]})")
    shapes = prepare_shapes(ds, train_idx, cfg, progress=progress, desc="train shapes")
    val_shapes = prepare_shapes(ds, val_idx, cfg, progress=progress, desc="val shapes")
    if device.type != "cpu":
        from dataclasses import replace

        for d in (shapes, val_shapes):
            for i, s in d.items():
                d[i] = replace(s, ops=s.ops.to(device), desc=s.desc.to(device))
    log.info("%d training and %d validation shapes prepared in %.1f s", len(shapes),
             len(val_shapes), time.perf_counter() - t0)
    train_pairs = [(i, j) for i in train_idx for j in train_idx if i != j]
    all_val = [(i, j) for i in val_idx for j in val_idx if i != j]
    if not train_pairs or not all_val:
        raise ConfigError("shapes.train and shapes.val need at least two shapes each")
    vrng = np.random.default_rng(int(cfg["val"]["seed"]))
    pick = vrng.permutation(len(all_val))[: int(cfg["val"]["n_pairs"])]
    val_pairs = [all_val[p] for p in sorted(pick)]

    seed = int(cfg["seed"])
    torch.manual_seed(seed)
    first = next(iter(shapes.values()))
    model = build_model(cfg, _in_channels(cfg, first))
    model.fit_normalization(list(shapes.values()))
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=float(tc["lr"]),
                            weight_decay=float(tc["weight_decay"]))
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed + 1)  # rotations and coupling rows
    rotate = tc["augment_rotation"] if tc["augment_rotation"] is not None \
        else cfg["input"] == "xyz"
    n_per_epoch = min(len(train_pairs), int(tc["pairs_per_epoch"]))
    total_steps = int(tc["epochs"]) * n_per_epoch
    metrics: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    epoch = step = 0
    train_seconds = 0.0
    if ckpt is not None:
        if ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("kind") != "fmap_net":
            raise ConfigError(f"{last_path}: not a functional-map checkpoint of this version")
        model.load_state_dict(ckpt["model_state"])
        opt.load_state_dict(ckpt["optimizer_state"])
        torch.set_rng_state(ckpt["rng"]["torch_global"])
        rng.bit_generator.state = ckpt["rng"]["numpy"]
        gen.set_state(ckpt["rng"]["steps"])
        epoch, step = int(ckpt["epoch"]), int(ckpt["step"])
        metrics, best = list(ckpt["metrics"]), ckpt["best"]
        train_seconds = float(ckpt.get("train_seconds", 0.0))
        log.info("resumed from %s at epoch %d (step %d)", last_path, epoch, step)
    if not metrics:
        val = validate(model, val_shapes, val_pairs)
        metrics.append({"epoch": 0, "val_err": val["err"], "val_fmap_err": val["fmap_err"],
                        "val": val})
        log.info("epoch 0 (initialised network): val err %.4f  fmap err %.3f", val["err"],
                 val["fmap_err"])
    write_metrics(out_dir, metrics)

    budget = None if tc["max_minutes"] is None else 60.0 * float(tc["max_minutes"])
    model.train()
    out_of_time = False
    while epoch < int(tc["epochs"]) and not out_of_time:
        epoch += 1
        t_ep = time.perf_counter()
        order = rng.permutation(len(train_pairs))[:n_per_epoch]
        losses: list[float] = []
        parts: dict[str, list[float]] = {}
        bar = tqdm(order, desc=f"epoch {epoch}/{tc['epochs']}", unit="pair",
                   disable=not progress, file=sys.stderr, leave=False)
        for p in bar:
            f = lr_factor(tc, step, total_steps)
            for g in opt.param_groups:
                g["lr"] = float(tc["lr"]) * f
            i, j = train_pairs[p]
            loss, part = pair_loss(model, shapes[i], shapes[j], tc, gen=gen, rotate=rotate)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if tc["grad_clip"] is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
            opt.step()
            step += 1
            losses.append(float(loss.detach()))
            for key, v in part.items():
                parts.setdefault(key, []).append(v)
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.4f}")
            if budget is not None and train_seconds + time.perf_counter() - t_ep > budget:
                out_of_time = True
                break
        bar.close()
        t_train = time.perf_counter() - t_ep
        train_seconds += t_train
        val = validate(model, val_shapes, val_pairs)
        rec = {"epoch": epoch, "step": step, "loss": float(np.mean(losses)),
               **{f"loss_{k}": float(np.mean(v)) for k, v in parts.items()},
               "val_err": val["err"], "val_fmap_err": val["fmap_err"], "val": val,
               "lr": float(opt.param_groups[0]["lr"]), "seconds_train": round(t_train, 3),
               "seconds_per_step": round(t_train / max(1, len(losses)), 4),
               "seconds": round(time.perf_counter() - t_ep, 3)}
        metrics.append(rec)
        improved = best is None or val["err"] < best["val_err"]
        if improved:
            best = {"epoch": epoch, "val_err": val["err"]}
        state = checkpoint_state(cfg, model, opt, rng, gen, epoch, step, metrics, best, command,
                            train_seconds)
        atomic_torch(last_path, state)
        if improved:
            atomic_torch(best_path, state)
        write_metrics(out_dir, metrics)
        log.info("epoch %d/%d  loss %.4f  val err %.4f  fmap err %.3f  best %.4f @%d  "
                 "%.1f s (%.3f s/step)", epoch, tc["epochs"], rec["loss"], val["err"],
                 val["fmap_err"], best["val_err"], best["epoch"], rec["seconds"],
                 rec["seconds_per_step"])
        if out_of_time:
            log.info("train.max_minutes (%.1f) reached after step %d", tc["max_minutes"], step)
        if stop_after is not None and epoch >= stop_after and epoch < int(tc["epochs"]):
            log.info("stopping after epoch %d as asked (resume with --resume)", epoch)
            break
    seconds = time.perf_counter() - t_start
    log.info("done in %.1f s (training loop %.1f s); best %s -> %s", seconds, train_seconds,
             best, best_path)
    return FmapTrainResult(model=model.cpu(), out=out_dir, metrics=metrics, best=best,
                           seconds=seconds, config=cfg)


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


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    from torch_awft.nn.fmap_net import INPUTS

    p = argparse.ArgumentParser(prog=prog, description="Train a deep functional-map network "
                                "(DiffusionNet features) on AWFT or other inputs.")
    p.add_argument("--config", help="training YAML (e.g. configs/train_fmap.yaml)")
    p.add_argument("--data-root", help="folder holding FAUST_r/ (default $AWFT_DATA_ROOT)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="bases cache folder (overrides 'cache')")
    p.add_argument("--input", choices=sorted(INPUTS), help="overrides 'input'")
    p.add_argument("--epochs", type=int, help="total epochs (overrides train.epochs)")
    p.add_argument("--max-minutes", type=float, help="overrides train.max_minutes")
    p.add_argument("--seed", type=int, help="overrides 'seed'")
    p.add_argument("--loss", choices=_LOSSES, help="overrides train.loss")
    p.add_argument("--threads", type=int, help="torch threads (overrides 'threads')")
    p.add_argument("--device", help="torch device (overrides 'device')")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--stop-after", type=int, metavar="N", help="stop after epoch N")
    p.add_argument("--export", metavar="CKPT", help="write the shipped form of CKPT to --to")
    p.add_argument("--to", metavar="PATH", help="destination of --export")
    p.add_argument("--command", action="append", metavar="CMD",
                   help="--export: a command that produced the checkpoint (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings")
    return p


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(prog).parse_args(argv)
    console_logging(log, args.quiet)
    from torch_awft.errors import TorchAWFTError

    try:
        if args.export:
            if not args.to:
                print("error: --export needs --to PATH", file=sys.stderr)
                return 2
            print(export_model(args.export, args.to, commands=args.command or ()))
            return 0
        if args.config is None and not (args.resume and args.out):
            print("error: --config is required (or --resume with --out)", file=sys.stderr)
            return 2
        overrides = {"data_root": args.data_root, "train.epochs": args.epochs,
                     "train.loss": args.loss, "train.max_minutes": args.max_minutes,
                     "input": args.input, "device": args.device,
                     "seed": args.seed, "cache": args.cache, "threads": args.threads}
        command = " ".join([prog or "python training/train_fmap.py", *argv])
        res = train(args.config, out=args.out, resume=args.resume, overrides=overrides,
                    progress=not args.no_progress, stop_after=args.stop_after,
                    command=command)
    except (TorchAWFTError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ConfigError) else 1  # 2: usage/config, as torch-awft
    if not args.quiet:
        print(f"best val err {(res.best or {}).get('val_err', float('nan')):.4f} "
              f"(epoch {(res.best or {}).get('epoch')}); {res.seconds:.1f} s; "
              f"checkpoints in {res.out}")
