"""The triplet trainer's model and objective: the head (or learned window + head), its
embeddings, the triplets of a pair with hard negatives, the triplet / contrastive loss, input
noise, and the checkpoint dict of a model (what :func:`torch_awft.apps.correspondence` loads).

Layer training.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch

from torch_awft.training.checkpoints import module_state, rng_state
from torch_awft.training.common import plain
from torch_awft.training.triplet_config import input_preset, window_operators
from torch_awft.training.triplet_data import ShapeData

__all__ = ["CHECKPOINT_FORMAT", "build_model", "checkpoint_state", "draw_triplets", "embed",
           "head_of", "layer_config", "noisy_inputs", "pair_loss"]

#: Version of the checkpoint dict (:func:`checkpoint_state`); a resumed run checks it.
CHECKPOINT_FORMAT = 1


def build_model(cfg: Mapping[str, Any], in_channels: int) -> torch.nn.Module:
    """A :class:`DescriptorHead`, or :class:`LearnedAWFT` (window + head) for learned_window."""
    from torch_awft.nn.heads import DescriptorHead, LearnedAWFT
    from torch_awft.nn.layer import AWFTLayer

    h = cfg["head"]
    head = DescriptorHead(in_channels, out_channels=int(h["out_channels"]), hidden=h["hidden"],
                          log_input=bool(h["log_input"]), eps=float(h["eps"]),
                          dropout=float(h["dropout"]))
    if cfg["model"] == "head":
        return head
    p, w = input_preset(cfg), cfg["window"]
    layer = AWFTLayer(taus=p.taus, n_eig=p.k, output="twp", normalize=p.normalize,
                      operators=window_operators(p), function_names=list(p.functions),
                      learn_tau=bool(w["learn_tau"]), window=w["window"],
                      n_window_params=int(w["n_window_params"]),
                      checkpoint=bool(w["checkpoint"]))
    return LearnedAWFT(layer, head)


def head_of(model: torch.nn.Module):
    return model.head if hasattr(model, "layer") else model


def embed(model: torch.nn.Module, shape: ShapeData) -> torch.Tensor:
    """Embedding (N, D) of one shape (with autograd when enabled)."""
    if hasattr(model, "layer"):
        return model(shape.functions, shape.bases)
    return model(shape.desc)


def layer_config(layer: Any) -> dict[str, Any]:
    """Constructor arguments of an AWFTLayer built by :func:`build_model`."""
    return {
        "taus": [float(t) for t in layer._init_taus.tolist()], "n_eig": layer.n_eig,
        "output": layer.output, "normalize": layer.normalize,
        "operators": [[float(o.alpha), float(o.theta)] for o in layer.operators],
        "function_names": list(layer.function_names or []), "freq0": layer.freq0,
        "learn_tau": layer.learn_tau, "window": layer.window,
        "n_window_params": layer.n_window_params,
    }


def draw_triplets(
    x: ShapeData,
    y: ShapeData,
    tc: Mapping[str, Any],
    generator: torch.Generator,
    *,
    use_hard: bool,
    emb_x: torch.Tensor | None = None,
    emb_y: torch.Tensor | None = None,
):
    """Triplets of one pair: uniform negatives plus the configured hard-negative fractions."""
    from torch_awft.data.triplets import Triplets, sample_triplets

    n = int(tc["triplets_per_pair"])
    counts: dict[str | None, int] = {}
    if use_hard:
        for kind, frac in tc["hard"].items():
            c = int(round(frac * n))
            if kind == "symmetric" and y.vts_sym is None:
                continue  # no mirrored ground truth: those triplets stay uniform
            if c:
                counts[kind] = c
    counts = {None: n - sum(counts.values()), **counts}
    radius = float(tc["radius"]) * math.sqrt(y.area)
    parts = []
    for kind, c in counts.items():
        if c <= 0:
            continue
        parts.append(sample_triplets(
            x.vts, y.vts, y.n_vertices, c, radius, y.geodesics, hard=kind, hard_fraction=1.0,
            desc_x=emb_x if kind == "descriptor" else None,
            desc_y=emb_y if kind == "descriptor" else None,
            target_sym=y.vts_sym if kind == "symmetric" else None, generator=generator,
        ))
    return Triplets(*(torch.cat([getattr(p, f) for p in parts]) for f in Triplets._fields))


def pair_loss(a: torch.Tensor, p: torch.Tensor, n: torch.Tensor, tc: Mapping[str, Any]):
    """``(loss, active)`` of anchor / positive / negative embeddings (T, D): ``tc["loss"]``
    (triplet margin or contrastive) and the fraction of triplets with a positive loss."""
    from torch_awft.nn.heads import contrastive_loss, triplet_loss

    if tc["loss"] == "contrastive":
        loss = contrastive_loss(a, p, n, margin=float(tc["margin"]))
        with torch.no_grad():
            active = ((a - n).norm(dim=-1) < float(tc["margin"])).float().mean()
    else:
        loss = triplet_loss(a, p, n, margin=float(tc["margin"]))
        with torch.no_grad():
            gap = (a - p).norm(dim=-1) - (a - n).norm(dim=-1) + float(tc["margin"])
            active = (gap > 0).float().mean()
    return loss, float(active)


def noisy_inputs(head, x: torch.Tensor, sigma: float, gen: torch.Generator) -> torch.Tensor:
    """``x`` with N(0, sigma²) noise added after the head's log-standardisation (augmentation).

    The noise is applied in the input domain, ``(x + eps)·exp(sigma·scale·ε) − eps``, so that
    the head itself stays unchanged; with ``log_input=False`` it is ``x + sigma·scale·ε``.
    """
    if sigma <= 0:
        return x
    e = torch.randn(x.shape, generator=gen, dtype=x.dtype) * (sigma * head.scale)
    if head.log_input:
        return (x.clamp_min(0) + head.eps) * torch.exp(e) - head.eps
    return x + e


def checkpoint_state(cfg, model, opt, gen, rng, epoch, step, metrics, best) -> dict[str, Any]:
    """The checkpoint dict of :mod:`torch_awft.training.triplet` (keys listed there)."""
    head = head_of(model)
    state: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "model": cfg["model"],
        "head_config": plain(head.config()),
        "head_state": module_state(head),
        "optimizer_state": opt.state_dict(),
        "epoch": epoch,
        "step": step,
        "rng": rng_state(rng, gen),
        "config": cfg,
        "metrics": plain(metrics),
        "best": best,
        "input": {"preset": cfg["preset"], "frames": cfg["frames"]},
    }
    if hasattr(model, "layer"):
        state["layer_config"] = layer_config(model.layer)
        state["layer_state"] = module_state(model.layer)
    return state


