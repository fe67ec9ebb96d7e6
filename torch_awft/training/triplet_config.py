"""The triplet trainer's configuration: every key with its default (:data:`DEFAULTS`), the
declarative constraints of its values (:data:`CONSTRAINTS`), :func:`load_training_config`
(defaults ← YAML ← overrides, validated) and the input-descriptor preset it names.

Layer training.  The keys are documented beside their defaults below and in
:mod:`torch_awft.training.triplet`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

from torch_awft._validation import Boolean, Interval, ListOf, Options, Satisfies, register
from torch_awft._validation import validate as validate_options
from torch_awft.errors import ConfigError
from torch_awft.training.common import layered_config

__all__ = ["CONSTRAINTS", "DEFAULTS", "input_preset", "load_training_config",
           "window_operators"]

_DATASETS = ("synthetic", "faust", "faust_r")
_MODELS = ("head", "learned_window")
_HARD = ("descriptor", "symmetric")


#: Every configuration key with its default.  A YAML file overrides any subset; unknown keys
#: are an error.
DEFAULTS: dict[str, Any] = {
    "name": None,  # free text, logged
    "dataset": "synthetic",  # synthetic | faust | faust_r
    "data_root": None,  # folder holding MPI-FAUST/ and FAUST_r/ (default $AWFT_DATA_ROOT)
    "cache": None,  # bases cache folder; None: $AWFT_CACHE_DIR or ~/.cache/torch_awft/bases;
    # false: no cache
    "descriptor_cache": True,  # also keep the input descriptors in <cache>/descriptors/
    "out": None,  # output folder (default out/train/<config name>)
    "seed": 0,  # training seed (initialisation, triplets, pair order)
    "threads": None,  # torch.set_num_threads (None: leave torch's default)
    "preset": "paper-awft80",  # input descriptor (a "twp" transform preset)
    "frames": "aligned",  # aligned | reference
    "k": None,  # eigenpairs (None: the preset's, 200)
    "model": "head",  # head | learned_window
    "synthetic": {  # SyntheticHumans of the training set
        "n_subjects": 3, "n_poses": 4, "resolution": 2, "seed": 0, "pose_scale": 1.0,
    },
    "synthetic_val": {  # the validation generator; null = as in "synthetic"
        "n_subjects": None, "n_poses": None, "resolution": None, "seed": 1, "pose_scale": None,
    },
    "head": {
        "out_channels": 32, "hidden": [128, 128], "dropout": 0.0, "log_input": True,
        "eps": 1.0e-6,
    },
    "window": {  # model: learned_window only
        "learn_tau": True, "window": "rbf", "n_window_params": 4, "lr": 1.0e-2,
        "checkpoint": False,
    },
    "train": {
        "split": "train",  # faust / faust_r split for training
        "epochs": 10,
        "pairs": "all_ordered",  # a pair protocol of the dataset or a list of [i, j]
        "pairs_per_epoch": None,  # None: every pair once per epoch
        "steps_per_pair": 1,
        "triplets_per_pair": 512,
        "radius": 0.05,  # negatives beyond radius * sqrt(area(Y)) (edge-path distance)
        "hard": {},  # fraction of triplets per hard-negative kind: descriptor, symmetric
        "hard_start_epoch": 1,  # first epoch (1-based) that uses hard negatives
        "loss": "triplet",  # triplet | contrastive
        "margin": 0.2,
        "lr": 1.0e-3,
        "weight_decay": 1.0e-4,
        "lr_schedule": "cosine",  # constant | cosine (per step, down to lr * lr_min_factor)
        "lr_min_factor": 0.05,
        "grad_clip": None,  # max gradient norm (None: off)
        "input_noise": 0.0,  # std of Gaussian noise on the standardised log-inputs (head only)
    },
    "val": {
        "split": "test",  # faust / faust_r split for validation
        "pairs": "first_to_rest",  # protocol, or a list of [i, j] (indices or shape names)
        "n_pairs": 4,  # keep the first n pairs (None: all)
        "n_queries": None,  # seeded subset of correspondence rows per pair (None: all)
        "normalize": "column_l2",  # column_l2 | zscore | none (as in the benchmarks)
        "seed": 0,
    },
}

# keys that may differ between a checkpoint's config and a --resume invocation
_RESUME_FREE = {"out", "data_root", "cache", "threads", "name"}


def load_training_config(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Defaults ← YAML file (or mapping) ← ``overrides`` (dotted keys allowed), validated.

    Raises
    ------
    ConfigError
        Unreadable file, unknown key or bad value (the message names it).
    """
    cfg, where = layered_config(DEFAULTS, config, overrides, leaves=("hard",))
    _validate(cfg, where)
    return cfg


def _hard_fractions(hard: Any) -> bool:
    if not isinstance(hard, Mapping) or any(k not in _HARD for k in hard):
        return False
    fractions = ListOf(Interval(float, 0, 1))
    return fractions.is_satisfied_by(list(hard.values())) and sum(hard.values()) <= 1


_INT1, _REAL_POS = [Interval(int, 1, None)], [Interval(float, 0, None, closed="neither")]
_SEED = [Interval(int, 0, None)]

#: Constraints of the training config (dotted keys), for the API, the YAML and the CLI.
CONSTRAINTS = {
    "dataset": [Options(_DATASETS)],
    "model": [Options(_MODELS)],
    "frames": [Options(("aligned", "reference"))],
    "k": [*_INT1, None],
    "descriptor_cache": [Boolean()],
    "seed": _SEED,
    "threads": [*_INT1, None],
    **{f"{g}.{key}": c for g in ("synthetic", "synthetic_val") for key, c in (
        ("n_subjects", _INT1), ("n_poses", _INT1), ("resolution", [Interval(int, 0, 4)]),
        ("seed", _SEED), ("pose_scale", [Interval(float, 0, None)]))},
    "head.out_channels": _INT1,
    "head.hidden": [ListOf(Interval(int, 1, None))],
    "head.dropout": [Interval(float, 0, 1, closed="left")],
    "head.log_input": [Boolean()],
    "head.eps": _REAL_POS,
    "window.learn_tau": [Boolean()],
    "window.window": [Options(("heat", "rbf"))],
    "window.n_window_params": _INT1,
    "window.lr": _REAL_POS,
    "window.checkpoint": [Boolean()],
    "train.epochs": [Interval(int, 0, None)],
    "train.pairs_per_epoch": [*_INT1, None],
    "train.steps_per_pair": _INT1,
    "train.triplets_per_pair": _INT1,
    "train.radius": _REAL_POS,
    "train.hard": [Satisfies(_hard_fractions,
                             f"a mapping from {_HARD} to fractions in [0, 1] summing to <= 1",
                             examples=[{"descriptor": 0.8, "symmetric": 0.8}, {"x": 0.1}, 1]),
                   None],
    "train.hard_start_epoch": _INT1,
    "train.loss": [Options(("triplet", "contrastive"))],
    "train.margin": _REAL_POS,
    "train.lr": _REAL_POS,
    "train.weight_decay": [Interval(float, 0, None)],
    "train.lr_schedule": [Options(("constant", "cosine"))],
    "train.lr_min_factor": [Interval(float, 0, 1)],
    "train.grad_clip": [*_REAL_POS, None],
    "train.input_noise": [Interval(float, 0, None)],
    "val.n_pairs": [*_INT1, None],
    "val.n_queries": [*_INT1, None],
    "val.normalize": [Options(("column_l2", "zscore", "none"))],
    "val.seed": _SEED,
}
# synthetic_val's null means "as in synthetic"
for _key in ("n_subjects", "n_poses", "resolution", "pose_scale"):
    CONSTRAINTS[f"synthetic_val.{_key}"] = [*CONSTRAINTS[f"synthetic_val.{_key}"], None]


def _validate(cfg: dict[str, Any], where: str) -> None:
    validate_options(cfg, CONSTRAINTS, where)
    cfg["train"]["hard"] = {k: float(x) for k, x in (cfg["train"]["hard"] or {}).items()}
    cfg["head"]["hidden"] = [int(h) for h in cfg["head"]["hidden"]]


register("training config", CONSTRAINTS,
         lambda name, value: load_training_config(overrides={name: value}))


def input_preset(cfg: Mapping[str, Any]):
    """The input descriptor's :class:`~torch_awft.nn.descriptors.DescriptorPreset` (a TWP transform
    preset), with ``k`` replaced when the config sets it."""
    from torch_awft.nn.descriptors import PRESETS

    if cfg["preset"] not in PRESETS:
        raise ConfigError(f"unknown preset {cfg['preset']!r}; choose from {sorted(PRESETS)}")
    p = PRESETS[cfg["preset"]]
    if p.kind != "transform" or p.mode != "twp":
        raise ConfigError(f"preset {p.name!r} is not a TWP transform preset (AWFT/WFT)")
    if cfg["k"] is not None:
        p = dataclasses.replace(p, k=int(cfg["k"]))
    return p


def window_operators(preset: Any) -> list[tuple[float, float]]:
    """The preset's (alpha, theta in radians) operator slots, for an AWFTLayer."""
    return [(float(a), math.radians(t)) for a, t in preset.slots]
