"""Train a learned functional-map network (:class:`torch_awft.nn.fmap_net.FmapNet`) on AWFT
channels, and evaluate a checkpoint on FAUST_r test pairs.  CPU, one process.

Run::

    python training/train_fmap.py --config configs/train_fmap_synthetic.yaml --out out/fmap_syn
    python training/train_fmap.py --config configs/train_fmap.yaml --data-root /path/to/data \\
        --cache /tmp/awft_cache --out /tmp/fmap_train [--epochs N] [--resume]
    python training/train_fmap.py --evaluate /tmp/fmap_train/best.pt --data-root /path/to/data \\
        --cache /tmp/awft_cache --out /tmp/fmap_eval [--max-pairs N]

What it does
------------
1. One dataset (``dataset: faust_r | synthetic``) and two disjoint lists of its shapes:
   ``shapes.train`` and ``shapes.val`` (FAUST_r default: train split ids 0–69 and 70–79; the
   test shapes 80–99 are never read during training).
2. Per shape, once: the input descriptors of ``method`` (:func:`~torch_awft.apps.correspondence.
   describe_samples`, e.g. ``awft`` = the untrained 80-channel paper AWFT) from bases served
   by the precompute cache, and the first ``model.k_diffusion`` isotropic eigenpairs.
3. Each step takes one ordered training pair (X, Y) (a seeded random subset of all ordered
   pairs each epoch), computes the features of both shapes, ``C_xy`` (and ``C_yx`` with
   ``train.bidirectional``) with the functional-map layer, and the loss:
   ``supervised`` ``‖C − C_gt‖²`` (ground truth from the ``vts`` rows,
   :func:`~torch_awft.nn.fmap_net.ground_truth_fmap`) or ``unsupervised`` (orthogonality +
   Laplacian commutativity + bijectivity, no ground truth).  AdamW, cosine learning rate.
4. After each epoch: validation on ``val.n_pairs`` ordered pairs of the validation shapes:
   point map X → Y (:func:`~torch_awft.nn.fmap_net.point_map_from_fmap`) scored on the ``vts``
   rows by the Euclidean distance on Y divided by √area(Y) (a cheap proxy of the geodesic
   error, used for checkpoint selection), and ``‖C_xy − C_gt‖²``.  Epoch 0 is the
   initialised network.

Outputs in ``OUT``: ``config.yaml`` (resolved), ``metrics.jsonl`` (one record per epoch),
``last.pt`` (every epoch) and ``best.pt`` (lowest validation error), both written atomically
and loadable with ``weights_only=True`` / :func:`torch_awft.nn.fmap_net.load_fmap_checkpoint`
(keys ``kind="fmap_net"``, ``format``, ``model_config``, ``model_state``,
``optimizer_state``, ``epoch``, ``step``, ``rng``, ``config``, ``metrics``, ``best``), and
``train.log``.  ``--resume`` restores the model, optimiser, step counter and the torch and
numpy generators, so a resumed run ends with the same weights as an uninterrupted one (same
thread count).

``--evaluate CKPT`` describes the FAUST_r test shapes, matches the ``80-99`` pairs with
:func:`~torch_awft.nn.fmap_net.learned_point_map` and writes ``OUT/eval.json``: mean geodesic
error on the ``vts`` rows (heat method, normalised by √area(Y)), the fraction of rows within
0.05 / 0.10, and seconds per pair of the learned matching (descriptors excluded, reported
separately per shape).
"""

from __future__ import annotations

import argparse
import json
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

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torch_awft._atomic import atomic_write  # noqa: E402
from torch_awft._validation import (  # noqa: E402
    Boolean,
    Interval,
    Options,
    Satisfies,
    invalid,
    register,
)
from torch_awft._validation import validate as validate_options  # noqa: E402
from torch_awft.errors import ConfigError  # noqa: E402
from torch_awft.training.common import (  # noqa: E402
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

__all__ = ["DEFAULTS", "evaluate", "load_fmap_config", "main", "train"]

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
    "method": "awft",  # input descriptor method of torch_awft.apps.correspondence
    "frames": "aligned",  # aligned | reference
    "synthetic": {"n_subjects": 2, "n_poses": 3, "resolution": 1, "seed": 0, "pose_scale": 1.0},
    "shapes": {  # dataset indices: "a-b" (inclusive) or a list
        "train": "0-69",
        "val": "70-79",
    },
    "model": {
        "out_channels": 64, "width": 64, "n_blocks": 2, "k": 30, "k_diffusion": 128,
        "lam": 100.0, "mask": "resolvent", "gamma": 0.5, "dropout": 0.0,
    },
    "train": {
        "epochs": 10,
        "pairs_per_epoch": 100,
        "loss": "supervised",  # supervised | unsupervised
        "bidirectional": True,  # also C_yx (both supervised terms; bijectivity)
        "w_orth": 1.0, "w_lap": 1.0e-3, "w_bij": 1.0,  # unsupervised weights
        "lr": 1.0e-3,
        "weight_decay": 1.0e-4,
        "lr_schedule": "cosine",  # constant | cosine
        "lr_min_factor": 0.05,
        "grad_clip": 1.0,  # max gradient norm (None: off)
    },
    "val": {"n_pairs": 10, "seed": 0},
}

# keys a --resume invocation may change
_RESUME_FREE = {"out", "data_root", "cache", "threads", "name"}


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
    "model.mask": [Options(("resolvent", "difference"))],
    "model.gamma": _REAL_POS,
    "model.dropout": [Interval(float, 0, 1, closed="left")],
    "train.epochs": [Interval(int, 0, None)],
    "train.pairs_per_epoch": _INT1,
    "train.loss": [Options(_LOSSES)],
    "train.bidirectional": [Boolean()],
    **{f"train.{key}": [Interval(float, 0, None)] for key in ("w_orth", "w_lap", "w_bij",
                                                              "weight_decay")},
    "train.lr": _REAL_POS,
    "train.lr_schedule": [Options(("constant", "cosine"))],
    "train.lr_min_factor": [Interval(float, 0, 1)],
    "train.grad_clip": [*_REAL_POS, None],
    "val.n_pairs": _INT1,
    "val.seed": _SEED,
}


def _validate(cfg: Mapping[str, Any], where: str) -> None:
    from torch_awft.apps.correspondence import BASE_METHODS

    validate_options(cfg, {**CONSTRAINTS, "method": [Options(sorted(BASE_METHODS))]}, where)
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


@dataclass(eq=False)
class FmapShape:
    """What training keeps of one shape.

    ``desc`` (N, C) float32 input descriptors; ``evecs`` (N, K_d) float32, ``evals`` (K_d,),
    ``mass`` (N,) float32 of the isotropic operator; ``vertices`` (N, 3) float64 and
    ``vts`` (R,) int64 correspondence rows (for validation and ground truth).
    """

    name: str
    desc: torch.Tensor
    evecs: torch.Tensor
    evals: torch.Tensor
    mass: torch.Tensor
    vertices: np.ndarray
    vts: torch.Tensor
    area: float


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
    """Content key of one shape's cached inputs (mesh bytes, method, frames, K_d, code)."""
    from torch_awft.geometry.cache import cache_key

    params = {"what": "fmap-net-input", "version": 1, "method": cfg["method"],
              "frames": cfg["frames"], "k_diffusion": int(cfg["model"]["k_diffusion"]),
              "code": descriptor_code_hash()}
    return cache_key(sample.mesh.vertices, sample.mesh.faces, params)


def _load_inputs(path: Path | None, n: int, kd: int) -> dict[str, np.ndarray] | None:
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in ("desc", "evecs", "evals", "mass")}
    except (OSError, ValueError, KeyError):
        return None
    ok = (d["desc"].shape[0] == n and d["evecs"].shape == (n, kd) and d["evals"].shape == (kd,)
          and d["mass"].shape == (n,) and all(np.isfinite(v).all() for v in d.values()))
    return d if ok else None


def prepare_shapes(dataset: Any, indices: Sequence[int], cfg: Mapping[str, Any], *,
                   progress: bool = True, desc: str = "shapes") -> dict[int, FmapShape]:
    """Descriptors and isotropic eigenpairs of each shape, computed once.

    With a bases cache they are also kept in ``<cache>/fmap_inputs/<key>.npz`` (a few MB per
    shape), so that a resumed or repeated run skips the bases and descriptors.
    """
    from tqdm import tqdm

    from torch_awft.apps.correspondence import describe_samples

    kd = int(cfg["model"]["k_diffusion"])
    cache = resolve_cache(cfg["cache"])
    folder = None if cache is None else cache / "fmap_inputs"
    out: dict[int, FmapShape] = {}
    for i in tqdm(list(indices), desc=desc, unit="shape", disable=not progress, file=sys.stderr):
        if not 0 <= i < len(dataset):
            raise ConfigError(f"shape index {i} outside {dataset!r} (0..{len(dataset) - 1})")
        s = dataset[i]
        if s.vts is None:
            raise ConfigError(f"{s.name}: no correspondence rows (vts); cannot train on it")
        path = None if folder is None else folder / f"{_input_key(s, cfg)}.npz"
        arrays = _load_inputs(path, s.n_vertices, kd)
        if arrays is None:
            bases = s.bases
            if bases.k < kd:
                raise ConfigError(f"{s.name}: {bases.k} eigenpairs, model.k_diffusion = {kd}")
            d = describe_samples([s], [cfg["method"]], frames=cfg["frames"], progress=False)
            arrays = {"desc": np.asarray(d[cfg["method"]][s.name], np.float32),
                      "evecs": np.array(bases.evecs[0][:, :kd], np.float32),
                      "evals": np.asarray(bases.evals[0][:kd], np.float32),
                      "mass": np.asarray(bases.mass, np.float32)}
            if path is not None:
                with atomic_write(path) as fh:
                    np.savez(fh, **arrays)
        out[int(i)] = FmapShape(
            name=s.name, desc=torch.as_tensor(arrays["desc"]),
            evecs=torch.as_tensor(arrays["evecs"]), evals=torch.as_tensor(arrays["evals"]),
            mass=torch.as_tensor(arrays["mass"]),
            vertices=np.asarray(s.mesh.vertices, np.float64),
            vts=torch.as_tensor(np.asarray(s.vts, np.int64)), area=float(s.mesh.area),
        )
    return out


# ---------------------------------------------------------------------------------------------
# Model, loss, validation
# ---------------------------------------------------------------------------------------------


def build_model(cfg: Mapping[str, Any], in_channels: int):
    """The :class:`~torch_awft.nn.fmap_net.FmapNet` of a config."""
    from torch_awft.nn.fmap_net import FmapNet

    m = cfg["model"]
    return FmapNet(in_channels, out_channels=m["out_channels"], width=m["width"],
                   n_blocks=m["n_blocks"], k=m["k"], k_diffusion=m["k_diffusion"],
                   lam=float(m["lam"]), mask=m["mask"], gamma=float(m["gamma"]),
                   method=cfg["method"], dropout=float(m["dropout"]))


def _gt_fmap(x: FmapShape, y: FmapShape, k: int) -> torch.Tensor:
    from torch_awft.nn.fmap_net import ground_truth_fmap

    return ground_truth_fmap(x.evecs[:, :k], y.evecs[:, :k], y.mass, x.vts, y.vts)


def pair_loss(model, x: FmapShape, y: FmapShape, tc: Mapping[str, Any]):
    """Loss of one ordered pair and its parts (floats)."""
    from torch_awft.nn.fmap_net import fmap_supervised_loss, fmap_unsupervised_loss

    fx = model.features(x.desc, x.evecs, x.evals, x.mass)
    fy = model.features(y.desc, y.evecs, y.evals, y.mass)
    c_xy = model.fmap(fx, fy, x.evecs, y.evecs, x.mass, y.mass, x.evals, y.evals)
    c_yx = None
    if tc["bidirectional"]:
        c_yx = model.fmap(fy, fx, y.evecs, x.evecs, y.mass, x.mass, y.evals, x.evals)
    k = model.k
    if tc["loss"] == "supervised":
        loss = fmap_supervised_loss(c_xy, _gt_fmap(x, y, k))
        if c_yx is not None:
            loss = 0.5 * (loss + fmap_supervised_loss(c_yx, _gt_fmap(y, x, k)))
        return loss, {}
    return fmap_unsupervised_loss(c_xy, x.evals[:k], y.evals[:k], c_yx,
                                  w_orth=float(tc["w_orth"]), w_lap=float(tc["w_lap"]),
                                  w_bij=float(tc["w_bij"]))


@torch.no_grad()
def validate(model, shapes: Mapping[int, FmapShape], pairs: Sequence[tuple[int, int]]):
    """Mean Euclidean point-map error / √area on the vts rows, and ‖C_xy − C_gt‖²."""
    from torch_awft.nn.fmap_net import point_map_from_fmap

    was = model.training
    model.eval()
    feats = {i: model.features(s.desc, s.evecs, s.evals, s.mass) for i, s in shapes.items()}
    errs, ferrs = [], []
    for i, j in pairs:
        x, y = shapes[i], shapes[j]
        c_yx = model.fmap(feats[j], feats[i], y.evecs, x.evecs, y.mass, x.mass, y.evals,
                          x.evals)
        c_xy = model.fmap(feats[i], feats[j], x.evecs, y.evecs, x.mass, y.mass, x.evals,
                          y.evals)
        p2p = point_map_from_fmap(c_yx, x.evecs.numpy(), y.evecs.numpy())
        vx, vy = x.vts.numpy(), y.vts.numpy()
        e = np.linalg.norm(y.vertices[p2p[vx]] - y.vertices[vy], axis=1) / math.sqrt(y.area)
        errs.append(float(e.mean()))
        ferrs.append(float((c_xy - _gt_fmap(x, y, model.k)).square().sum()))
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
        ckpt = torch.load(last_path, map_location="cpu", weights_only=True)
        old = load_fmap_config(ckpt["config"])
        if config is None:
            cfg = load_fmap_config(old, overrides)
        diff = semantic_diff(cfg, old, _RESUME_FREE)
        if diff:
            raise ConfigError(f"--resume: the config differs from {last_path}'s in {diff}; only "
                              f"train.epochs and {sorted(_RESUME_FREE)} may change")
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
    try:
        return _run(cfg, out_dir, ckpt, last_path, best_path, progress, stop_after, t_start)
    finally:
        log.removeHandler(handler)
        handler.close()


def _checkpoint(cfg, model, opt, rng, epoch, step, metrics, best) -> dict[str, Any]:
    from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

    return {
        "kind": "fmap_net",
        "format": CHECKPOINT_FORMAT,
        "model_config": plain(model.config()),
        "model_state": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "optimizer_state": opt.state_dict(),
        "epoch": epoch,
        "step": step,
        "rng": {"torch_global": torch.get_rng_state(), "numpy": plain(rng.bit_generator.state)},
        "config": cfg,
        "metrics": plain(metrics),
        "best": best,
    }


def _run(cfg, out_dir, ckpt, last_path, best_path, progress, stop_after, t_start):
    from tqdm import tqdm

    from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

    tc = cfg["train"]
    atomic_text(out_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    log.info("training fmap net %s (%s, %s, loss=%s) -> %s", cfg["name"] or "", cfg["dataset"],
             cfg["method"], tc["loss"], out_dir)
    t0 = time.perf_counter()
    ds = make_dataset(cfg, "train")
    train_idx = _shape_ids(cfg["shapes"]["train"], "shapes.train")
    val_idx = _shape_ids(cfg["shapes"]["val"], "shapes.val")
    both = sorted(set(train_idx) & set(val_idx))
    if both:
        raise ConfigError(f"shapes.val overlaps shapes.train (first: {both[0]})")
    shapes = prepare_shapes(ds, train_idx, cfg, progress=progress, desc="train shapes")
    val_shapes = prepare_shapes(ds, val_idx, cfg, progress=progress, desc="val shapes")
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
    model = build_model(cfg, next(iter(shapes.values())).desc.shape[1])
    model.fit_normalization([s.desc for s in shapes.values()])
    opt = torch.optim.AdamW(model.parameters(), lr=float(tc["lr"]),
                            weight_decay=float(tc["weight_decay"]))
    rng = np.random.default_rng(seed)
    n_per_epoch = min(len(train_pairs), int(tc["pairs_per_epoch"]))
    total_steps = int(tc["epochs"]) * n_per_epoch
    metrics: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    epoch = step = 0
    if ckpt is not None:
        if ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("kind") != "fmap_net":
            raise ConfigError(f"{last_path}: not a functional-map checkpoint of this version")
        model.load_state_dict(ckpt["model_state"])
        opt.load_state_dict(ckpt["optimizer_state"])
        torch.set_rng_state(ckpt["rng"]["torch_global"])
        rng.bit_generator.state = ckpt["rng"]["numpy"]
        epoch, step = int(ckpt["epoch"]), int(ckpt["step"])
        metrics, best = list(ckpt["metrics"]), ckpt["best"]
        log.info("resumed from %s at epoch %d (step %d)", last_path, epoch, step)
    if not metrics:
        val = validate(model, val_shapes, val_pairs)
        metrics.append({"epoch": 0, "val_err": val["err"], "val_fmap_err": val["fmap_err"],
                        "val": val})
        log.info("epoch 0 (initialised network): val err %.4f  fmap err %.3f", val["err"],
                 val["fmap_err"])
    write_metrics(out_dir, metrics)

    model.train()
    while epoch < int(tc["epochs"]):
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
            loss, part = pair_loss(model, shapes[i], shapes[j], tc)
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
        bar.close()
        t_train = time.perf_counter() - t_ep
        val = validate(model, val_shapes, val_pairs)
        rec = {"epoch": epoch, "step": step, "loss": float(np.mean(losses)),
               **{f"loss_{k}": float(np.mean(v)) for k, v in parts.items()},
               "val_err": val["err"], "val_fmap_err": val["fmap_err"], "val": val,
               "lr": float(opt.param_groups[0]["lr"]), "seconds_train": round(t_train, 3),
               "seconds": round(time.perf_counter() - t_ep, 3)}
        metrics.append(rec)
        improved = best is None or val["err"] < best["val_err"]
        if improved:
            best = {"epoch": epoch, "val_err": val["err"]}
        state = _checkpoint(cfg, model, opt, rng, epoch, step, metrics, best)
        atomic_torch(last_path, state)
        if improved:
            atomic_torch(best_path, state)
        write_metrics(out_dir, metrics)
        log.info("epoch %d/%d  loss %.4f  val err %.4f  fmap err %.3f  best %.4f @%d  "
                 "%.1f s (%.3f s/step)", epoch, tc["epochs"], rec["loss"], val["err"],
                 val["fmap_err"], best["val_err"], best["epoch"], rec["seconds"],
                 t_train / max(1, len(order)))
        if stop_after is not None and epoch >= stop_after and epoch < int(tc["epochs"]):
            log.info("stopping after epoch %d as asked (resume with --resume)", epoch)
            break
    seconds = time.perf_counter() - t_start
    log.info("done in %.1f s; best %s -> %s", seconds, best, best_path)
    return FmapTrainResult(model=model, out=out_dir, metrics=metrics, best=best,
                           seconds=seconds, config=cfg)


# ---------------------------------------------------------------------------------------------
# Evaluation on FAUST_r test pairs
# ---------------------------------------------------------------------------------------------


def evaluate(checkpoint: str | os.PathLike, *, data_root: Any = None, cache: Any = None,
             out: str | os.PathLike | None = None, protocol: str = "80-99",
             max_pairs: int | None = None, frames: str = "aligned",
             geodesic_cache: Any = None, progress: bool = True) -> dict[str, Any]:
    """Mean geodesic error (/√area) of :func:`learned_point_map` on FAUST_r test pairs.

    Pairs are ``FaustR(split="test").pairs(protocol)``, optionally the first ``max_pairs``
    after sorting by target (so that each target's geodesic rows are computed once);
    ``geodesic_cache`` (a folder) keeps those rows on disk for later runs.
    """
    from tqdm import tqdm

    from torch_awft.apps.correspondence import describe_samples
    from torch_awft.data.faust_r import FaustR
    from torch_awft.eval.geodesics import GeodesicSolver
    from torch_awft.nn.descriptors import preset_config
    from torch_awft.nn.fmap_net import learned_point_map, load_fmap_checkpoint

    model = load_fmap_checkpoint(checkpoint)
    cache_dir = resolve_cache(cache)
    ds = FaustR(data_root, split="test", cache=None if cache_dir is None else str(cache_dir),
                precompute_config=preset_config("paper-awft", frames))
    pairs = sorted(ds.pairs(protocol), key=lambda p: (p[1], p[0]))
    if max_pairs is not None:
        pairs = pairs[:max_pairs]
    idx = sorted({i for p in pairs for i in p})
    samples = {i: ds[i] for i in idx}
    t0 = time.perf_counter()
    descs = describe_samples([samples[i] for i in idx], [model.method], frames=frames,
                             progress=progress)[model.method]
    t_desc = (time.perf_counter() - t0) / len(idx)
    errors, per_pair, seconds = [], [], []
    solver, solver_j = None, None
    for i, j in tqdm(pairs, desc="pairs", unit="pair", disable=not progress, file=sys.stderr):
        x, y = samples[i], samples[j]
        t1 = time.perf_counter()
        p2p = learned_point_map(model, descs[x.name], descs[y.name], x.bases, y.bases)
        seconds.append(time.perf_counter() - t1)
        if solver_j != j:
            solver, solver_j = GeodesicSolver(y.mesh.vertices, y.mesh.faces, method="heat",
                                              cache=geodesic_cache), j
        e = solver.pairwise(y.vts, p2p[x.vts]) / math.sqrt(y.mesh.area)
        errors.append(e)
        per_pair.append({"x": x.name, "y": y.name, "err": float(e.mean())})
    e_all = np.concatenate(errors)
    res = {
        "checkpoint": str(checkpoint), "method": model.method, "protocol": protocol,
        "n_pairs": len(pairs), "mean_geodesic_err": float(e_all.mean()),
        "frac_err_le_0.05": float(np.mean(e_all <= 0.05)),
        "frac_err_le_0.10": float(np.mean(e_all <= 0.10)),
        "seconds_per_pair_matching": float(np.mean(seconds)),
        "seconds_per_shape_descriptor": float(t_desc),
        "threads": torch.get_num_threads(), "geodesics": "heat (potpourri3d), / sqrt(area)",
        "pairs": per_pair,
    }
    if out is not None:
        atomic_text(Path(out) / "eval.json", json.dumps(res, indent=1))
    return res


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Train (or evaluate) a functional-map "
                                "network on AWFT channels (CPU).")
    p.add_argument("--config", help="training YAML (e.g. configs/train_fmap.yaml)")
    p.add_argument("--data-root", help="folder holding FAUST_r/ (default $AWFT_DATA_ROOT)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="bases cache folder (overrides 'cache')")
    p.add_argument("--epochs", type=int, help="total epochs (overrides train.epochs)")
    p.add_argument("--seed", type=int, help="overrides 'seed'")
    p.add_argument("--loss", choices=_LOSSES, help="overrides train.loss")
    p.add_argument("--threads", type=int, help="torch threads (overrides 'threads')")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--stop-after", type=int, metavar="N", help="stop after epoch N")
    p.add_argument("--evaluate", metavar="CKPT",
                   help="evaluate a checkpoint on FAUST_r test pairs instead of training")
    p.add_argument("--protocol", default="80-99", help="FAUST_r pair protocol for --evaluate")
    p.add_argument("--max-pairs", type=int, help="--evaluate: first N pairs (by target)")
    p.add_argument("--geodesic-cache", help="--evaluate: folder for geodesic rows")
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
        if args.evaluate:
            if args.threads:
                torch.set_num_threads(args.threads)
            res = evaluate(args.evaluate, data_root=args.data_root, cache=args.cache,
                           out=args.out, protocol=args.protocol, max_pairs=args.max_pairs,
                           geodesic_cache=args.geodesic_cache, progress=not args.no_progress)
            if not args.quiet:
                print(json.dumps({k: v for k, v in res.items() if k != "pairs"}))
            return 0
        if args.config is None and not (args.resume and args.out):
            print("error: --config is required (or --resume with --out)", file=sys.stderr)
            return 2
        overrides = {"data_root": args.data_root, "train.epochs": args.epochs,
                     "train.loss": args.loss,
                     "seed": args.seed, "cache": args.cache, "threads": args.threads}
        res = train(args.config, out=args.out, resume=args.resume, overrides=overrides,
                    progress=not args.no_progress, stop_after=args.stop_after)
    except (TorchAWFTError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ConfigError) else 1  # 2: usage/config, as torch-awft
    if not args.quiet:
        print(f"best val err {(res.best or {}).get('val_err', float('nan')):.4f} "
              f"(epoch {(res.best or {}).get('epoch')}); {res.seconds:.1f} s; "
              f"checkpoints in {res.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
