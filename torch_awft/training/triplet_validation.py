"""The triplet trainer's validation: CMC@1, CMC@10 and the symmetry-aware CMC@1 of embeddings
on the validation pairs (the evaluation package's matcher), optionally split over the ranks.

Layer training.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from torch_awft.training.distributed import SINGLE_PROCESS, DistContext, map_round_robin
from torch_awft.training.triplet_data import ShapeData
from torch_awft.training.triplet_model import embed

__all__ = ["descriptor_embeddings", "model_embeddings", "validate", "validate_sharded"]


@torch.no_grad()
def validate(
    embeddings: Mapping[int, np.ndarray],
    shapes: Mapping[int, ShapeData],
    pairs: Sequence[tuple[int, int]],
    vc: Mapping[str, Any],
) -> dict[str, Any]:
    """CMC@1, CMC@10 and the symmetry-aware CMC@1 averaged over ``pairs``."""
    from torch_awft.eval.matching import match_statistics

    per_pair = []
    for i, j in pairs:
        x, y = shapes[i], shapes[j]
        rows = np.arange(x.vts.size)
        if vc["n_queries"] is not None and vc["n_queries"] < rows.size:
            rng = np.random.default_rng([int(vc["seed"]), i, j])
            rows = np.sort(rng.choice(rows.size, int(vc["n_queries"]), replace=False))
        gt_sym = None
        if y.vts_sym is not None:
            gt_sym = y.vts_sym[rows]
            gt_sym = np.where(gt_sym >= 0, gt_sym, y.vts[rows])
        st = match_statistics(embeddings[i], embeddings[j], y.vts[rows], queries=x.vts[rows],
                              gt_sym=gt_sym, normalize=vc["normalize"], negatives=None)
        r = st.ranks
        rec = {"x": x.name, "y": y.name, "cmc1": float(np.mean(r == 1)),
               "cmc10": float(np.mean(r <= 10))}
        if st.ranks_mirror is not None:
            rec["cmc1_sym"] = float(np.mean(np.minimum(r, st.ranks_mirror) == 1))
        per_pair.append(rec)
    return _summarize_validation(per_pair)


def _summarize_validation(per_pair: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {
        key: float(np.mean([p[key] for p in per_pair]))
        for key in ("cmc1", "cmc10", "cmc1_sym") if all(key in p for p in per_pair)
    }
    out["pairs"] = list(per_pair)
    return out


def validate_sharded(
    embed_shapes: Callable[[Mapping[int, ShapeData]], dict[int, np.ndarray]],
    shapes: Mapping[int, ShapeData],
    pairs: Sequence[tuple[int, int]],
    vc: Mapping[str, Any],
    dist: DistContext = SINGLE_PROCESS,
) -> dict[str, Any]:
    """:func:`validate` of ``embed_shapes(shapes) -> {index: (N, D) float64}``, the pairs
    split round-robin over the ranks; every rank returns the same, complete result (the
    per-pair numbers are gathered and averaged in the original pair order, as in a single
    process), so that all ranks agree on the best epoch."""
    if not dist.enabled:
        return validate(embed_shapes(shapes), shapes, pairs, vc)

    def per_pair(mine: list[tuple[int, int]]) -> list[dict[str, Any]]:
        emb = embed_shapes({i: shapes[i] for i in sorted({i for p in mine for i in p})})
        return validate(emb, shapes, mine, vc)["pairs"]

    return _summarize_validation(map_round_robin(per_pair, pairs, dist))


def descriptor_embeddings(shapes: Mapping[int, ShapeData]) -> dict:
    """The untrained descriptors as embeddings, ``{index: (N, C) float64}`` (the baseline)."""
    return {i: s.desc.to(torch.float64).numpy() for i, s in shapes.items()}


def model_embeddings(model: torch.nn.Module, shapes: Mapping[int, ShapeData]) -> dict:
    """``{index: (N, D) float64}`` of ``model`` in eval mode (its mode is restored)."""
    was = model.training
    model.eval()
    with torch.no_grad():
        out = {i: embed(model, s).to(torch.float64).numpy() for i, s in shapes.items()}
    model.train(was)
    return out

