"""Correspondence methods and pipelines by name: validation, descriptor heads, learned models.

Layer 5.  The names are documented in :mod:`torch_awft.apps.correspondence`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from torch_awft.errors import ConfigError

__all__ = ["BASE_METHODS", "PIPELINES", "check_evaluation", "method_preset", "parse_pipelines"]

BASE_METHODS = {
    "hks": "hks", "wks": "wks", "gps": "gps", "wft": "wft", "bmm": "bmm",
    "awft": "paper-awft80", "awft100": "paper-awft",
}


#: Pipeline names accepted by :func:`run_evaluation` (``learned-fmap`` takes ``:CHECKPOINT``).
PIPELINES = ("nn", "fmap", "fmap+zoomout", "fmap+orient", "fmap+orient+zoomout", "learned-fmap",
             "learned-fmap+zoomout")


def parse_pipelines(pipeline: str | Sequence[str]) -> list[str]:
    """Pipeline names from a comma list or a sequence (validated; order kept, duplicates
    dropped)."""
    items = pipeline.split(",") if isinstance(pipeline, str) else list(pipeline)
    out = []
    for p in (x.strip() for x in items):
        if not p:
            continue
        base = p.split(":", 1)[0]
        if base not in PIPELINES:
            raise ConfigError(f"unknown pipeline {p!r}; choose from {', '.join(PIPELINES[:-2])} "
                              "or learned-fmap[+zoomout]:CHECKPOINT")
        if base.startswith("learned-fmap") and ":" not in p:
            raise ConfigError(f"pipeline {base} needs a checkpoint: {base}:PATH")
        if p not in out:
            out.append(p)
    if not out:
        raise ConfigError("no pipeline given")
    return out


def method_preset(method: str) -> str:
    """The descriptor preset behind a method name (``awft+head:...`` uses ``awft``'s)."""
    base = method.split("+", 1)[0]
    if base not in BASE_METHODS:
        raise ConfigError(f"unknown method {method!r}; choose from {sorted(BASE_METHODS)} "
                         "or 'awft+head:CHECKPOINT'")
    return BASE_METHODS[base]


def check_evaluation(methods: Sequence[str], pipeline: str | Sequence[str] = "nn") -> None:
    """ConfigError (one line) for an unknown method or pipeline or an unreadable checkpoint,
    before anything is computed (the CLI calls it first; :func:`run_evaluation` too)."""
    for m in methods:
        method_preset(m)
        if "+head:" in m:
            _load_head(m.split(":", 1)[1])
    for p in parse_pipelines(pipeline):
        if p.startswith("learned-fmap"):
            _load_fmap_model(p.split(":", 1)[1])


def _load_head(path: str):
    from torch_awft.nn._checkpoint import load_weights
    from torch_awft.nn.heads import DescriptorHead

    state = load_weights(path, "head checkpoint")
    if not isinstance(state, dict) or "head_config" not in state:
        raise ConfigError(f"{path}: not a descriptor-head checkpoint (no head_config)")
    if state.get("model", "head") != "head":
        raise ConfigError(f"{path}: a {state['model']!r} checkpoint; 'awft+head:' needs a head "
                          "trained on untrained AWFT descriptors (model: head)")
    head = DescriptorHead(**state["head_config"])
    head.load_state_dict(state["head_state"])
    head.checkpoint = str(path)
    return head.eval()


def _apply_head(head, desc: np.ndarray) -> np.ndarray:
    import torch

    if desc.shape[1] != head.in_channels:
        raise ConfigError(f"{getattr(head, 'checkpoint', 'head')}: the head takes "
                          f"{head.in_channels} channels, the 'awft' descriptor has "
                          f"{desc.shape[1]} (a checkpoint for another input)")
    with torch.no_grad():
        x = torch.as_tensor(desc, dtype=next(head.parameters()).dtype)
        return head(x).to(torch.float64).numpy()


def _load_fmap_model(path: str):
    from torch_awft.errors import TorchAWFTError
    from torch_awft.nn.fmap_net import load_fmap_checkpoint

    try:
        return load_fmap_checkpoint(path)
    except TorchAWFTError as exc:  # one line naming the pipeline and the file
        raise ConfigError(f"learned-fmap: {exc}") from None
