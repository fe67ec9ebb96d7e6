"""Model, loss, validation and checkpoint state of the deep functional-map trainer.

Layer training.  :func:`build_model` makes the :class:`~torch_awft.nn.fmap_net.FmapNet` of a
config, :func:`pair_loss` is the loss of one ordered training pair (supervised or
unsupervised, plus the coupling term), :func:`validate` scores the test-time map
(:func:`rows_error` on each pair), and
:func:`checkpoint_state` is the dictionary that ``last.pt`` / ``best.pt`` hold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from torch_awft.training.common import plain
from torch_awft.training.fmap_data import model_code_hash

__all__ = ["build_model", "checkpoint_state", "pair_loss", "rows_error", "validate"]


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


def rows_error(y_vertices: np.ndarray, y_area: float, p2p: np.ndarray, vts_x: np.ndarray,
               vts_y: np.ndarray) -> float:
    """The validation error of one map: the mean Euclidean distance on Y between the mapped
    and the true vertices of the corresponding rows, divided by √area(Y).

    ``y_vertices (N_y, 3)``, ``p2p (N_x,)`` int (vertex of Y for each vertex of X), ``vts_x``
    and ``vts_y (R,)`` int: the vertices of the R corresponding rows on X and on Y.
    """
    d = np.linalg.norm(y_vertices[p2p[vts_x]] - y_vertices[vts_y], axis=1)
    return float(d.mean() / math.sqrt(y_area))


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
        errs.append(rows_error(y.vertices, y.area, p2p, x.vts.numpy(), y.vts.numpy()))
        ferrs.append(float((c_xy - _gt_fmap(x, y, model.k).to(c_xy)).square().sum()))
    model.train(was)
    return {"err": float(np.mean(errs)), "fmap_err": float(np.mean(ferrs)),
            "pairs": [[shapes[i].name, shapes[j].name, e]
                      for (i, j), e in zip(pairs, errs, strict=True)]}


def checkpoint_state(cfg, model, opt, rng, gen, epoch, step, metrics, best, command, seconds):
    """The dictionary of ``last.pt`` / ``best.pt`` (keys in :mod:`torch_awft.training.fmap`):
    weights and optimiser, counters, the three generators (``rng``: torch global, numpy and the
    step generator ``gen``), config, metrics, code hash, command and training seconds."""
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

