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
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import importlib
import logging
import math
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

from torch_awft._atomic import atomic_write
from torch_awft._validation import Boolean, Interval, Options, Satisfies, invalid, register
from torch_awft._validation import validate as validate_options
from torch_awft.errors import ConfigError
from torch_awft.training.checkpoints import load_checkpoint
from torch_awft.training.common import (
    atomic_text,
    atomic_torch,
    attach_log_file,
    console_logging,
    descriptor_code_hash,
    layered_config,
    lr_factor,
    plain,
    resolve_cache,
    semantic_diff,
    write_metrics,
)

__all__ = ["DEFAULTS", "FmapTrainResult", "export_model", "load_fmap_config", "main",
           "model_code_hash", "pair_loss", "prepare_shapes", "train", "validate"]

log = logging.getLogger("torch_awft.training.fmap")

_DATASETS = ("synthetic", "faust_r")
_LOSSES = ("supervised", "unsupervised")

#: Every configuration key with its default; a YAML file overrides any subset.
DEFAULTS: dict[str, Any] = {
    "name": None,
    "dataset": "faust_r",  # faust_r | synthetic
    "data_root": None,  # folder holding FAUST_r/ (default $AWFT_DATA_ROOT)
    "cache": None,  # bases cache folder (None: $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases)
    "out": None,  # output folder (default out/train_fmap/<config name>)
    "seed": 0,
    "threads": None,  # torch.set_num_threads (None: torch's default)
    "device": "cpu",
    "input": "awft",  # one of torch_awft.nn.fmap_net.INPUTS
    "frames": "aligned",  # aligned | reference
    "synthetic": {"n_subjects": 2, "n_poses": 3, "resolution": 1, "seed": 0, "pose_scale": 1.0},
    "shapes": {  # dataset indices: "a-b" (inclusive) or a list
        "train": "0-69",
        "val": "70-79",
    },
    "model": {
        "out_channels": 256, "width": 128, "n_blocks": 4, "k": 30, "k_diffusion": 128,
        "lam": 100.0, "mask": "resolvent", "gamma": 0.5, "dropout": 0.0, "temperature": 0.07,
    },
    "train": {
        "epochs": 10,
        "pairs_per_epoch": 100,
        "max_minutes": None,  # wall-clock budget of the training loop (None: off)
        "loss": "supervised",  # supervised | unsupervised
        "w_sup": 1.0,
        "w_orth": 1.0, "w_lap": 1.0e-3, "w_bij": 1.0,  # unsupervised weights
        "w_couple": 1.0,  # spatial-spectral coupling with the soft point map (0: off)
        "coupling_rows": 1024,  # rows of Y per direction in the coupling term (None: all)
        "augment_rotation": None,  # random rotations (None: for the xyz input only)
        "lr": 1.0e-3,
        "weight_decay": 1.0e-4,
        "lr_schedule": "cosine",  # constant | cosine
        "lr_min_factor": 0.05,
        "grad_clip": 1.0,  # max gradient norm (None: off)
    },
    "val": {"n_pairs": 10, "seed": 0},
}

# keys a --resume invocation may change
_RESUME_FREE = {"out", "data_root", "cache", "threads", "name", "device"}


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


def load_fmap_config(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Defaults ← YAML file (or mapping) ← ``overrides`` (dotted keys), validated.

    Raises
    ------
    ConfigError
        Unreadable file, unknown key or bad value (the message names it).
    """
    cfg, where = layered_config(DEFAULTS, config, overrides)
    _validate(cfg, where)
    return cfg


def _shape_spec(spec: Any) -> bool:
    try:
        _shape_ids(spec, "")
    except ConfigError:
        return False
    return True


_INT1, _REAL_POS = [Interval(int, 1, None)], [Interval(float, 0, None, closed="neither")]
_SEED = [Interval(int, 0, None)]
_SHAPES = [Satisfies(_shape_spec, "'a-b' with a <= b, an index or a non-empty list of indices",
                     examples=["5-2", "abc", [], 2.5])]

#: Constraints of the fmap training config (dotted keys), for the API, the YAML and the CLI.
CONSTRAINTS = {
    "dataset": [Options(_DATASETS)],
    "frames": [Options(("aligned", "reference"))],
    "seed": _SEED,
    "threads": [*_INT1, None],
    "synthetic.n_subjects": _INT1, "synthetic.n_poses": _INT1,
    "synthetic.resolution": [Interval(int, 0, 4)], "synthetic.seed": _SEED,
    "synthetic.pose_scale": [Interval(float, 0, None)],
    "shapes.train": _SHAPES, "shapes.val": _SHAPES,
    **{f"model.{key}": _INT1 for key in ("out_channels", "width", "k", "k_diffusion")},
    "model.n_blocks": [Interval(int, 0, None)],
    "model.lam": [Interval(float, 0, None)],
    "model.temperature": [Interval(float, 0, None)],
    "model.mask": [Options(("resolvent", "difference"))],
    "model.gamma": _REAL_POS,
    "model.dropout": [Interval(float, 0, 1, closed="left")],
    "train.epochs": [Interval(int, 0, None)],
    "train.pairs_per_epoch": _INT1,
    "train.max_minutes": [*_REAL_POS, None],
    "train.loss": [Options(_LOSSES)],
    "train.coupling_rows": [*_INT1, None],
    "train.augment_rotation": [Boolean(), None],
    **{f"train.{key}": [Interval(float, 0, None)]
       for key in ("w_sup", "w_orth", "w_lap", "w_bij", "w_couple", "weight_decay")},
    "train.lr": _REAL_POS,
    "train.lr_schedule": [Options(("constant", "cosine"))],
    "train.lr_min_factor": [Interval(float, 0, 1)],
    "train.grad_clip": [*_REAL_POS, None],
    "val.n_pairs": _INT1,
    "val.seed": _SEED,
}


def _validate(cfg: Mapping[str, Any], where: str) -> None:
    from torch_awft.nn.fmap_net import INPUTS

    validate_options(cfg, {**CONSTRAINTS, "input": [Options(sorted(INPUTS))]}, where)
    m = cfg["model"]
    if m["k_diffusion"] < m["k"]:
        raise invalid(where, "model.k_diffusion", f"an int >= model.k ({m['k']})",
                      m["k_diffusion"])


register("fmap training config", CONSTRAINTS,
         lambda name, value: load_fmap_config(overrides={name: value}))


def _shape_ids(spec: Any, where: str) -> list[int]:
    """Dataset indices from ``"a-b"`` (inclusive), an integer or a list of integers."""
    if isinstance(spec, str):
        parts = spec.split("-")
        if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
            lo, hi = int(parts[0]), int(parts[1])
            if lo <= hi:
                return list(range(lo, hi + 1))
        raise ConfigError(f"{where}: expected 'a-b' with a <= b or a list of indices, "
                          f"got {spec!r}")
    if isinstance(spec, int):
        return [spec]
    if isinstance(spec, Sequence) and spec and all(isinstance(i, int) for i in spec):
        return [int(i) for i in spec]
    raise ConfigError(f"{where}: expected 'a-b' or a non-empty list of indices, got {spec!r}")


# ---------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def model_code_hash() -> str:
    """Hash of the sources that compute the model's inputs and features (the descriptor code,
    the gradient operators, DiffusionNet and the fmap model)."""
    h = hashlib.sha256(descriptor_code_hash().encode())
    for mod in ("torch_awft.geometry.gradients", "torch_awft.nn.diffusion_net",
                "torch_awft.nn.fmap_inputs", "torch_awft.nn.fmap_layer",
                "torch_awft.nn.fmap_losses", "torch_awft.nn.fmap_net"):
        h.update(Path(importlib.import_module(mod).__file__).read_bytes())
    return h.hexdigest()[:16]


def _inputs_code_hash() -> str:
    h = hashlib.sha256(descriptor_code_hash().encode())
    for mod in ("torch_awft.geometry.gradients", "torch_awft.nn.fmap_inputs"):
        h.update(Path(importlib.import_module(mod).__file__).read_bytes())
    return h.hexdigest()[:16]


def make_dataset(cfg: Mapping[str, Any], split: str = "train"):
    """The configured dataset, with lazy bases (the ``paper-awft`` operators) via the cache."""
    from torch_awft.nn.descriptors import preset_config

    cache = resolve_cache(cfg["cache"])
    kw = {"cache": None if cache is None else str(cache),
          "precompute_config": preset_config("paper-awft", cfg["frames"])}
    if cfg["dataset"] == "synthetic":
        from torch_awft.data.synthetic import SyntheticHumans

        return SyntheticHumans(**cfg["synthetic"], **kw)
    from torch_awft.data.faust_r import FaustR

    return FaustR(cfg["data_root"], split=split, **kw)


def _input_key(sample: Any, cfg: Mapping[str, Any]) -> str:
    """Content key of one shape's cached inputs (mesh bytes, input, frames, K_d, code)."""
    from torch_awft.geometry.cache import cache_key

    params = {"what": "fmap-net-input", "version": 2, "input": cfg["input"],
              "frames": cfg["frames"], "k_diffusion": int(cfg["model"]["k_diffusion"]),
              "code": _inputs_code_hash()}
    return cache_key(sample.mesh.vertices, sample.mesh.faces, params)


_ARRAYS = ("desc", "evecs", "evals", "mass", "grad_rows", "grad_cols", "grad_vals", "area")


def _load_inputs(path: Path | None, n: int, kd: int) -> dict[str, np.ndarray] | None:
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in _ARRAYS}
    except (OSError, ValueError, KeyError):
        return None
    ok = (d["desc"].shape[0] == n and d["evecs"].shape == (n, kd) and d["evals"].shape == (kd,)
          and d["mass"].shape == (n,) and d["grad_rows"].shape == d["grad_vals"].shape
          and all(np.isfinite(d[k]).all() for k in ("desc", "evecs", "evals", "mass",
                                                    "grad_vals")))
    return d if ok else None


def prepare_shapes(dataset: Any, indices: Sequence[int], cfg: Mapping[str, Any], *,
                   progress: bool = True, desc: str = "shapes") -> dict[int, Any]:
    """:class:`~torch_awft.nn.fmap_net.FmapShape` of each shape (inputs, eigenpairs, gradient
    operators), computed once and kept in ``<cache>/fmap_inputs/<key>.npz``."""
    from tqdm import tqdm

    from torch_awft.nn.fmap_net import make_shape, shape_arrays

    kd = int(cfg["model"]["k_diffusion"])
    cache = resolve_cache(cfg["cache"])
    folder = None if cache is None else cache / "fmap_inputs"
    learn = cfg["input"] == "awft-learn"
    out: dict[int, Any] = {}
    for i in tqdm(list(indices), desc=desc, unit="shape", disable=not progress, file=sys.stderr):
        if not 0 <= i < len(dataset):
            raise ConfigError(f"shape index {i} outside {dataset!r} (0..{len(dataset) - 1})")
        s = dataset[i]
        if s.vts is None:
            raise ConfigError(f"{s.name}: no correspondence rows (vts); cannot train on it")
        path = None if folder is None else folder / f"{_input_key(s, cfg)}.npz"
        arrays = _load_inputs(path, s.n_vertices, kd)
        if arrays is None:
            arrays = shape_arrays(s.mesh, cfg["input"], s.bases, k_diffusion=kd,
                                  frames=cfg["frames"])
            if path is not None:
                with atomic_write(path) as fh:
                    np.savez(fh, **arrays)
        out[int(i)] = make_shape(arrays, name=s.name, bases=s.bases if learn else None,
                                 vertices=s.mesh.vertices, vts=s.vts)
    return out


# ---------------------------------------------------------------------------------------------
# Model, loss, validation
# ---------------------------------------------------------------------------------------------


def build_model(cfg: Mapping[str, Any], in_channels: int):
    """The :class:`~torch_awft.nn.fmap_net.FmapNet` of a config."""
    from torch_awft.nn.fmap_net import FmapNet

    m = cfg["model"]
    return FmapNet(in_channels, input=cfg["input"], out_channels=m["out_channels"],
                   width=m["width"], n_blocks=m["n_blocks"], k=m["k"],
                   k_diffusion=m["k_diffusion"], lam=float(m["lam"]), mask=m["mask"],
                   gamma=float(m["gamma"]), dropout=float(m["dropout"]),
                   temperature=float(m["temperature"]), frames=cfg["frames"])


def _in_channels(cfg: Mapping[str, Any], shape: Any) -> int:
    if cfg["input"] == "awft-learn":
        from torch_awft.nn.descriptors import PRESETS

        p = PRESETS["paper-awft80"]
        return len(p.taus) * len(p.slots) * len(p.functions)
    return int(shape.desc.shape[1])


def _gt_fmap(x: Any, y: Any, k: int) -> torch.Tensor:
    from torch_awft.nn.fmap_net import ground_truth_fmap

    return ground_truth_fmap(x.ops.evecs[:, :k], y.ops.evecs[:, :k], y.ops.mass, x.vts, y.vts)


def _random_rotation(gen: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
    """A uniformly random 3 × 3 rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = torch.linalg.qr(torch.randn(3, 3, generator=gen, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r)).unsqueeze(0)
    if torch.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q.to(dtype)


def pair_loss(model, x: Any, y: Any, tc: Mapping[str, Any], *,
              gen: torch.Generator | None = None, rotate: bool = False):
    """Loss of one ordered pair and its parts (floats); see the module docstring."""
    from torch_awft.nn.fmap_net import coupling_loss, fmap_supervised_loss, fmap_unsupervised_loss

    gen = gen if gen is not None else torch.default_generator
    dx = x.desc @ _random_rotation(gen, x.desc.dtype).T if rotate else None
    dy = y.desc @ _random_rotation(gen, y.desc.dtype).T if rotate else None
    fx, fy = model.features(x, dx), model.features(y, dy)
    c_xy, c_yx = model.fmap(fx, fy, x, y), model.fmap(fy, fx, y, x)
    k = model.k
    parts: dict[str, float] = {}
    if tc["loss"] == "supervised":
        sup = 0.5 * (fmap_supervised_loss(c_xy, _gt_fmap(x, y, k))
                     + fmap_supervised_loss(c_yx, _gt_fmap(y, x, k)))
        loss = float(tc["w_sup"]) * sup
        parts["sup"] = float(sup.detach())
    else:
        loss, parts = fmap_unsupervised_loss(c_xy, x.ops.evals[:k], y.ops.evals[:k], c_yx,
                                             w_orth=float(tc["w_orth"]),
                                             w_lap=float(tc["w_lap"]), w_bij=float(tc["w_bij"]))
    if float(tc["w_couple"]) > 0:
        nr = tc["coupling_rows"]

        def rows(n: int):
            return None if nr is None or nr >= n else torch.randperm(n, generator=gen)[:nr]

        dt = fx.dtype
        cp = 0.5 * (
            coupling_loss(fx, fy, c_xy, x.ops.evecs.to(dt), y.ops.evecs.to(dt),
                          y.ops.mass.to(dt), temperature=model.temperature,
                          rows=rows(y.ops.n_vertices))
            + coupling_loss(fy, fx, c_yx, y.ops.evecs.to(dt), x.ops.evecs.to(dt),
                            x.ops.mass.to(dt), temperature=model.temperature,
                            rows=rows(x.ops.n_vertices)))
        loss = loss + float(tc["w_couple"]) * cp
        parts["couple"] = float(cp.detach())
    return loss, parts


@torch.no_grad()
def validate(model, shapes: Mapping[int, Any], pairs: Sequence[tuple[int, int]]):
    """Test-time map (nearest features) error: mean Euclidean distance / √area on the vts
    rows, and ‖C_xy − C_gt‖²."""
    from torch_awft.nn.fmap_net import feature_point_map

    was = model.training
    model.eval()
    feats = {i: model.features(s) for i, s in shapes.items()}
    errs, ferrs = [], []
    for i, j in pairs:
        x, y = shapes[i], shapes[j]
        c_xy = model.fmap(feats[i], feats[j], x, y)
        p2p = feature_point_map(feats[i], feats[j])
        vx, vy = x.vts.numpy(), y.vts.numpy()
        e = np.linalg.norm(y.vertices[p2p[vx]] - y.vertices[vy], axis=1) / math.sqrt(y.area)
        errs.append(float(e.mean()))
        ferrs.append(float((c_xy - _gt_fmap(x, y, model.k).to(c_xy)).square().sum()))
    model.train(was)
    return {"err": float(np.mean(errs)), "fmap_err": float(np.mean(ferrs)),
            "pairs": [[shapes[i].name, shapes[j].name, e]
                      for (i, j), e in zip(pairs, errs, strict=True)]}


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

    Parameters
    ----------
    config : YAML path or mapping (None: the defaults; with ``resume``, the checkpoint's)
    out : output folder (overrides ``config["out"]``)
    resume : continue from ``OUT/last.pt`` when it exists (else start afresh)
    overrides : dotted keys, e.g. ``{"train.epochs": 3, "data_root": ...}``
    progress : tqdm bars on stderr
    stop_after : stop after this epoch (an interruption, for tests); resume later
    command : the command line, stored in the checkpoints (default ``sys.argv``)
    """
    t_start = time.perf_counter()
    overrides = dict(overrides or {})
    if out is not None:
        overrides["out"] = str(out)
    cfg = load_fmap_config(config, overrides)
    if cfg["out"] is None:
        cfg["out"] = str(Path("out") / "train_fmap" / (cfg["name"] or cfg["dataset"]))
    out_dir = Path(cfg["out"]).expanduser()
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    ckpt = None
    if resume and last_path.is_file():
        ckpt = load_checkpoint(last_path)
        old = load_fmap_config(ckpt["config"])
        if config is None:
            cfg = load_fmap_config(old, overrides)
        # the budget (epochs, max_minutes) may grow on resume; nothing that changes a step
        diff = [k for k in semantic_diff(cfg, old, _RESUME_FREE) if k != "train.max_minutes"]
        if diff:
            raise ConfigError(f"--resume: the config differs from {last_path}'s in {diff}; only "
                              f"train.epochs, train.max_minutes and {sorted(_RESUME_FREE)} may "
                              "change")
    elif resume:
        log.info("--resume: no %s yet, starting a new run", last_path)
    cfg["out"] = str(out_dir)
    cache = resolve_cache(cfg["cache"])
    cfg["cache"] = None if cache is None else str(cache)
    cfg = plain(cfg)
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


def _checkpoint(cfg, model, opt, rng, gen, epoch, step, metrics, best, command, seconds):
    from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

    return {
        "kind": "fmap_net",
        "format": CHECKPOINT_FORMAT,
        "model_config": plain(model.config()),
        "model_state": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "optimizer_state": opt.state_dict(),
        "epoch": epoch,
        "step": step,
        "rng": {"torch_global": torch.get_rng_state(), "numpy": plain(rng.bit_generator.state),
                "steps": gen.get_state()},
        "config": cfg,
        "metrics": plain(metrics),
        "best": best,
        "code_hash": model_code_hash(),
        "command": command,
        "train_seconds": float(seconds),
    }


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
        state = _checkpoint(cfg, model, opt, rng, gen, epoch, step, metrics, best, command,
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
        command = " ".join(["python training/train_fmap.py", *argv])
        res = train(args.config, out=args.out, resume=args.resume, overrides=overrides,
                    progress=not args.no_progress, stop_after=args.stop_after,
                    command=command)
    except (TorchAWFTError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"best val err {(res.best or {}).get('val_err', float('nan')):.4f} "
              f"(epoch {(res.best or {}).get('epoch')}); {res.seconds:.1f} s; "
              f"checkpoints in {res.out}")
    return 0
