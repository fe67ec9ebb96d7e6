"""Training checkpoints: the one public reader, the resume check, random-generator states and
the writer of ``last``/``best`` files, for every trainer.

Layer training (torch).  A checkpoint is a plain dict that :func:`torch.save` writes and
``torch.load(..., weights_only=True)`` reads back (tensors, numbers, strings, lists, dicts
only, so loading cannot run code).  Every trainer stores a ``format`` integer (its version,
checked with :func:`check_format`), its resolved ``config`` (compared on ``--resume`` by
:func:`resume_config`), ``epoch``, ``step``, ``metrics``, ``best``, ``optimizer_state`` and
``rng`` (:func:`rng_state`); the model's keys are the trainer's own.  Files are replaced
atomically (:func:`write_checkpoints`): an interrupted write leaves the previous checkpoint.

Reading goes through :func:`torch_awft.nn._checkpoint.load_weights` (the package's one
reader of torch files, which the network loaders of :mod:`torch_awft.nn` use as well), so
every unreadable file is the same one-line :class:`~torch_awft.errors.ConfigError`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_awft.errors import ConfigError
from torch_awft.training.common import atomic_torch, plain, resolve_cache, semantic_diff

__all__ = [
    "check_format", "load_checkpoint", "module_state", "restore_rng", "resume_config",
    "rng_state", "start_or_resume", "write_checkpoints",
]


def load_checkpoint(path: str | os.PathLike, what: str = "training checkpoint") -> dict[str, Any]:
    """A training checkpoint (``weights_only=True``: plain tensors and containers only); an
    unreadable file is a one-line ConfigError naming ``path`` and ``what`` it should be."""
    from torch_awft.nn._checkpoint import load_weights

    return load_weights(path, what)


def check_format(ckpt: Mapping[str, Any], path: str | os.PathLike, expected: int) -> None:
    """ConfigError unless ``ckpt["format"]`` is the trainer's checkpoint version ``expected``."""
    if ckpt.get("format") != expected:
        raise ConfigError(f"{path}: unknown checkpoint format {ckpt.get('format')!r}")


def resume_config(
    ckpt_path: Path,
    cfg: dict[str, Any],
    config: Any,
    overrides: Mapping[str, Any],
    load_config: Callable[..., dict[str, Any]],
    free: Collection[str],
    leaves: Collection[str] = (),
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(config, checkpoint)`` to resume from ``ckpt_path``.

    With ``config`` None (no file or mapping given) the checkpoint's config is used, with
    ``overrides`` applied (``load_config(old, overrides)``); otherwise ``cfg``.  The result
    must equal the checkpoint's config except for the keys in ``free`` (top-level or dotted,
    e.g. ``"train.max_minutes"``) and ``train.epochs``
    (:func:`~torch_awft.training.common.semantic_diff`).

    Raises
    ------
    ConfigError
        Unreadable checkpoint, or a config that differs (the message lists the keys).
    """
    ckpt = load_checkpoint(ckpt_path)
    old = load_config(ckpt["config"])
    if config is None:  # the checkpoint's config, with the command line's overrides
        cfg = load_config(old, overrides)
    diff = semantic_diff(cfg, old, free, leaves=leaves)
    if diff:
        raise ConfigError(
            f"--resume: the config differs from {ckpt_path}'s in {diff}; use the same "
            f"config (only train.epochs and {sorted(free)} may change) or start "
            "a new run without --resume"
        )
    return cfg, ckpt


def start_or_resume(
    config: Any,
    *,
    out: str | os.PathLike | None,
    resume: bool,
    overrides: Mapping[str, Any] | None,
    load_config: Callable[..., dict[str, Any]],
    free: Collection[str],
    checkpoint: str,
    default_out: str,
    leaves: Collection[str] = (),
) -> tuple[dict[str, Any], Path, dict[str, Any] | None]:
    """The resolved config of a run, its output folder and the checkpoint to resume from.

    ``config`` (a YAML path, a mapping or None) is layered with ``overrides`` (and ``out``)
    by ``load_config``; without an ``out`` the folder is ``out/<default_out>/<name or
    dataset>``.  With ``resume`` and an existing ``OUT/<checkpoint>``, the config is checked
    against the checkpoint's by :func:`resume_config` (``free``, ``leaves`` as there) and the
    checkpoint is returned; otherwise the checkpoint is None.  ``out`` and ``cache`` of the
    returned config are resolved paths (``cache`` None when off).

    Raises
    ------
    ConfigError
        Bad config, unreadable checkpoint, or a config that differs from the checkpoint's.
    """
    overrides = dict(overrides or {})
    if out is not None:
        overrides["out"] = str(out)
    cfg = load_config(config, overrides)
    if cfg["out"] is None:
        cfg["out"] = str(Path("out") / default_out / (cfg["name"] or cfg["dataset"]))
    out_dir = Path(cfg["out"]).expanduser()
    ckpt = None
    if resume and (out_dir / checkpoint).is_file():
        cfg, ckpt = resume_config(out_dir / checkpoint, cfg, config, overrides, load_config,
                                  free, leaves=leaves)
    cfg["out"] = str(out_dir)
    cache = resolve_cache(cfg["cache"])
    cfg["cache"] = None if cache is None else str(cache)
    return plain(cfg), out_dir, ckpt


def module_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """``module.state_dict()`` detached and cloned (safe to keep while training goes on)."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def rng_state(rng: np.random.Generator, generator: torch.Generator | None = None
              ) -> dict[str, Any]:
    """The states to store under ``"rng"``: ``torch_generator`` (when ``generator`` is given),
    ``torch_global`` (the torch default generator: initialisation, dropout) and ``numpy``."""
    out: dict[str, Any] = {}
    if generator is not None:
        out["torch_generator"] = generator.get_state()
    out["torch_global"] = torch.get_rng_state()
    out["numpy"] = plain(rng.bit_generator.state)
    return out


def restore_rng(state: Mapping[str, Any], rng: np.random.Generator,
                generator: torch.Generator | None = None) -> None:
    """Set the generators back to a :func:`rng_state` (the torch global one included)."""
    if generator is not None:
        generator.set_state(state["torch_generator"])
    torch.set_rng_state(state["torch_global"])
    rng.bit_generator.state = state["numpy"]


def write_checkpoints(state: Mapping[str, Any], last: Path, best: Path | None = None) -> None:
    """Write ``state`` atomically to ``last`` and, when given (the epoch improved), ``best``."""
    atomic_torch(last, state)
    if best is not None:
        atomic_torch(best, state)
