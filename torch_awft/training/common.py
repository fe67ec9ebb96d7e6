"""Pieces shared by the training scripts: layered YAML configs, the run's log file, atomic
outputs, the bases-cache folder, the learning-rate schedule and resume checks."""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import sys
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft._atomic import atomic_write
from torch_awft.errors import ConfigError
from torch_awft.geometry.config import read_yaml_mapping
from torch_awft.nn.descriptor_cache import descriptor_code_hash  # moved to nn; old path kept

__all__ = [
    "atomic_npy", "atomic_text", "atomic_torch", "attach_log_file", "console_logging",
    "descriptor_code_hash", "layered_config", "lr_factor", "plain", "resolve_cache",
    "semantic_diff", "write_metrics",
]


def _merge(
    base: dict[str, Any], over: Mapping[str, Any], where: str, leaves: Collection[str],
    path: str = "",
) -> None:
    for key, val in over.items():
        full = f"{path}{key}"
        if key not in base:
            raise ConfigError(f"{where}: unknown key '{full}'; allowed here: {sorted(base)}")
        if isinstance(base[key], dict) and key not in leaves:
            if val is None:
                continue
            if not isinstance(val, Mapping):
                raise ConfigError(f"{where}: '{full}' must be a mapping, got {val!r}")
            _merge(base[key], val, where, leaves, f"{full}.")
        else:
            base[key] = copy.deepcopy(val)


def layered_config(
    defaults: Mapping[str, Any],
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    leaves: Collection[str] = (),
) -> tuple[dict[str, Any], str]:
    """Defaults ← YAML file (or mapping) ← ``overrides`` (dotted keys; None values skipped).

    Dict-valued keys named in ``leaves`` are replaced whole rather than merged. A file's name
    (stem) becomes ``name`` when neither the defaults nor the file set one. Returns the merged
    config and where it came from (for error messages); validation is the caller's.

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or an unknown key (the message names it).
    """
    cfg = copy.deepcopy(dict(defaults))
    where = "<config>"
    if config is not None:
        if isinstance(config, Mapping):
            data: Any = dict(config)
        else:
            where = str(config)
            data = read_yaml_mapping(config)
            if cfg.get("name") is None and "name" not in data:
                data["name"] = Path(config).stem
        _merge(cfg, data, where, leaves)
    for key, val in (overrides or {}).items():
        if val is None:
            continue
        nested: dict[str, Any] = {}
        cur = nested
        *parents, last = key.split(".")
        for p in parents:
            cur = cur.setdefault(p, {})
        cur[last] = val
        _merge(cfg, nested, "overrides", leaves)
    return cfg, where


def attach_log_file(log: logging.Logger, out_dir: Path) -> logging.Handler:
    """Log ``log`` at INFO or finer to ``out_dir/train.log``; returns the handler to remove."""
    handler = logging.FileHandler(out_dir / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    if log.getEffectiveLevel() > logging.INFO:
        log.setLevel(logging.INFO)
    return handler


_CONSOLE_HANDLERS: dict[str, logging.Handler] = {}  # logger name -> the handler added below


def console_logging(log: logging.Logger, quiet: bool) -> None:
    """Timestamped INFO lines on stdout (WARNING with ``quiet``) unless logging is configured.

    The level sits on the console handler, not only on the logger: ``attach_log_file`` lowers
    the logger to INFO for ``train.log``, which must not make a quiet console talk."""
    level = logging.WARNING if quiet else logging.INFO
    if not log.handlers and not logging.getLogger().handlers:
        h = logging.StreamHandler(sys.stdout)
        h.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
        _CONSOLE_HANDLERS[log.name] = h
        log.addHandler(h)
        log.propagate = False
    if log.name in _CONSOLE_HANDLERS:
        _CONSOLE_HANDLERS[log.name].setLevel(level)
    log.setLevel(level)


def resolve_cache(value: Any) -> Path | None:
    """The bases cache folder: ``value``, else ``$AWFT_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/torch_awft/bases`` or ``~/.cache/torch_awft/bases``.

    ``None`` or ``True`` pick the default; ``False`` or ``"none"``/``"off"``/``"false"`` mean
    no cache.
    """
    if value is False or (isinstance(value, str) and value.lower() in ("none", "off", "false")):
        return None
    if value is None or value is True:
        env = os.environ.get("AWFT_CACHE_DIR")
        if env:
            return Path(env).expanduser()
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
        return base / "torch_awft" / "bases"
    return Path(value).expanduser()


def plain(obj: Any) -> Any:
    """JSON/YAML/weights_only-safe copy (tuples → lists, numpy scalars → Python)."""
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def atomic_text(path: Path, text: str) -> None:
    with atomic_write(path, "w") as fh:
        fh.write(text)


def atomic_npy(path: Path, array: np.ndarray) -> None:
    """``np.save`` of ``array`` to ``path`` (the exact name), atomically, without pickles."""
    with atomic_write(path) as fh:  # a file object: np.save would append ".npy" to a name
        np.save(fh, array, allow_pickle=False)


def atomic_torch(path: Path, obj: Any) -> None:
    import torch

    with atomic_write(path) as fh:
        torch.save(obj, fh)


def write_metrics(out_dir: Path, metrics: Sequence[Mapping[str, Any]]) -> None:
    """``OUT/metrics.jsonl``, one JSON object per epoch, rewritten whole (atomically)."""
    atomic_text(out_dir / "metrics.jsonl", "".join(json.dumps(plain(m)) + "\n" for m in metrics))


def semantic_diff(new: Mapping[str, Any], old: Mapping[str, Any], free: Collection[str],
                  leaves: Collection[str] = ()) -> list[str]:
    """Keys (dotted) whose values differ between two configs, ignoring the keys in ``free``
    (those a resumed run may change: top-level names such as ``"out"`` or dotted ones such as
    ``"train.max_minutes"``) and ``train.epochs``; dict-valued keys in ``leaves`` compare
    whole."""
    free = {*free, "train.epochs"}
    out = []
    for key in sorted(set(new) | set(old)):
        if key in free:
            continue
        a, b = new.get(key), old.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping) and key not in leaves:
            out += [f"{key}.{k}" for k in sorted(set(a) | set(b))
                    if f"{key}.{k}" not in free and plain(a.get(k)) != plain(b.get(k))]
        elif plain(a) != plain(b):
            out.append(key)
    return out


def lr_factor(tc: Mapping[str, Any], step: int, total: int) -> float:
    """Learning-rate multiplier at ``step`` of ``total``: 1, or cosine down to
    ``tc["lr_min_factor"]`` when ``tc["lr_schedule"] == "cosine"``."""
    if tc["lr_schedule"] == "constant" or total <= 1:
        return 1.0
    lo = float(tc["lr_min_factor"])
    return lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total))
