"""Configuration of the deep functional-map trainer (:mod:`torch_awft.training.fmap`).

Layer training.  :data:`DEFAULTS` lists every key with its default; :func:`load_fmap_config`
layers a YAML file (or mapping) and dotted overrides on them and validates the result against
:data:`CONSTRAINTS` (one message format naming the key, the allowed values and the value).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from torch_awft._validation import Boolean, Interval, Options, Satisfies, invalid, register
from torch_awft._validation import validate as validate_options
from torch_awft.errors import ConfigError
from torch_awft.training.common import layered_config

__all__ = ["CONSTRAINTS", "DEFAULTS", "load_fmap_config"]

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
        # folder of remeshed copies of the dataset's shapes (same file stems, .vts rows, e.g.
        # from benchmarks/remesh_faust_r.py): the copies of the train and val shapes join
        # them, and pairs are drawn among originals and copies alike (None: off)
        "augment_remeshed": None,
        "lr": 1.0e-3,
        "weight_decay": 1.0e-4,
        "lr_schedule": "cosine",  # constant | cosine
        "lr_min_factor": 0.05,
        "grad_clip": 1.0,  # max gradient norm (None: off)
    },
    "val": {"n_pairs": 10, "seed": 0},
}

# keys a --resume invocation may change: paths, threads, device, and the budget (epochs are
# always free; the wall-clock budget may grow too), nothing that changes a step
_RESUME_FREE = {"out", "data_root", "cache", "threads", "name", "device", "train.max_minutes"}


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


def load_fmap_config(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The trainer's config: :data:`DEFAULTS` ← YAML file (or mapping) ← ``overrides``
    (dotted keys), validated against :data:`CONSTRAINTS` and ``model.k_diffusion >= model.k``.

    Raises
    ------
    ConfigError
        Unreadable file, unknown key or bad value; the message names the key.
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
    "train.augment_remeshed": [Satisfies(lambda v: isinstance(v, (str, os.PathLike)),
                                         "a folder path", examples=[1, True]), None],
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

