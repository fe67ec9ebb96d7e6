"""Metric learning on AWFT channels: a :class:`~torch_awft.nn.heads.DescriptorHead` trained with
triplets on shape pairs with known correspondence (or, with ``model: learned_window``, the AWFT
window and a head end to end).  CPU only; one process, or several under ``torchrun``.

Run::

    python training/train.py --config configs/train_synthetic.yaml --out out/train_syn
    python training/train.py --config configs/train_faust.yaml --data-root /path/to/data \\
        --out out/train_faust [--epochs N] [--seed S] [--resume]

or ``torch-awft train ...`` (the CLI calls :func:`main`).  From Python: :func:`train`.

What it does
------------
1. Datasets from the config (``dataset: synthetic | faust | faust_r``): the training split and
   a few validation pairs of the test split (FAUST: tr_reg_080 → 081 …).
2. Input descriptors: the untrained AWFT (``preset``, default ``paper-awft80``, 80 channels)
   of every shape, computed once from bases served by the precompute cache (``cache``) and
   kept in memory (``model: learned_window`` also keeps each shape's bases and its input
   functions).
3. A :class:`~torch_awft.nn.heads.DescriptorHead` whose input standardisation is fitted on the
   training descriptors.  Each step takes one training pair and draws ``triplets_per_pair``
   triplets (:func:`~torch_awft.data.triplets.sample_triplets`: positive = ground truth,
   negatives farther than ``radius``·√area(Y) along the edges; optionally a fraction of hard
   negatives, ``"descriptor"`` = nearest in the current embedding outside the ball and/or
   ``"symmetric"`` = the mirrored ground truth); loss = triplet margin (or contrastive);
   AdamW with a constant or cosine learning rate.
4. After each epoch: validation CMC@1 (also CMC@10 and the symmetry-aware CMC@1) with the
   evaluation package's matcher (:func:`~torch_awft.eval.matching.match_statistics`,
   ``normalize: column_l2`` like every method in the benchmarks); the untrained AWFT is scored
   once before training as the baseline ("epoch 0").

Outputs in ``OUT``
------------------
``config.yaml``
    The resolved configuration (defaults filled in, paths resolved).
``metrics.jsonl``
    One JSON object per epoch (epoch 0 = the AWFT baseline): ``loss``, ``active`` (fraction
    of triplets with a positive loss), ``val_cmc1``, ``val`` (all validation numbers), ``lr``,
    ``seconds``; ``taus`` for the learned window.
``checkpoint.pt``
    Written atomically (temporary file + :func:`os.replace`) after every epoch: a
    :func:`torch.save` dict with ``head_config``, ``head_state`` (what
    :func:`torch_awft.apps.correspondence._load_head` reads, i.e. ``awft+head:OUT/best.pt``),
    ``optimizer_state``, ``epoch``, ``step``, ``rng`` (torch generator, torch global and numpy
    states), ``config``, ``metrics``, ``best``, ``model`` and for ``learned_window`` also
    ``layer_config`` / ``layer_state`` (the head of such a checkpoint expects the *learned*
    layer's channels, not the untrained AWFT).  Loadable with ``weights_only=True``.
``best.pt``
    The same dict at the epoch with the best validation CMC@1.
``train.log``
    The log.

Distributed data parallel
-------------------------
Under ``torchrun`` (``WORLD_SIZE`` > 1 in the environment)::

    python -m torch.distributed.run --standalone --nproc-per-node 2 \
        training/train.py --config configs/train_synthetic.yaml --out out/train_syn_ddp

every rank joins a process group (gloo on CPU; :func:`init_distributed` picks nccl for a
CUDA device, but training itself runs on the CPU), loads the same shapes and wraps the model
in :class:`~torch.nn.parallel.DistributedDataParallel`.  The generators stay identical on all
ranks, so each step draws the single-process global batch of ``triplets_per_pair``
triplets; rank r keeps rows ``r::W`` and weights its loss so that the averaged gradient is
the single-process gradient (:func:`train_step`).  Validation pairs are split over the ranks
and the per-pair numbers gathered, so every rank sees the same validation result and picks
the same best epoch.  Rank 0 alone writes ``OUT`` (checkpoints, metrics, log) and shows
progress; its checkpoint resumes under any number of ranks.  Each rank uses ``threads``
torch/BLAS threads, or cores // ranks when ``threads`` is null.  With a cache, rank 0
computes missing bases and descriptors first while the others wait.  The embeddings for
hard-negative mining are computed row-split over the ranks and all-gathered.  Not split:
triplet sampling, the optimizer step and (``learned_window``) the layer's forward pass run
in full on every rank, and with ``head.dropout`` > 0 each rank draws its dropout masks from
the same seeded generator (statistically not the single-process masks).  Without
``WORLD_SIZE`` (or with 1) nothing of this happens.

Determinism: every random draw comes from the seeded torch generator (triplets), the seeded
numpy generator (pair order) or the torch global generator seeded once (initialisation,
dropout); ``--resume`` restores all three, the optimizer and the step counter, so a resumed
run ends with the same weights as an uninterrupted one (same thread count).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import functools
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from torch_awft._atomic import atomic_write
from torch_awft._validation import Boolean, Interval, ListOf, Options, Satisfies, register
from torch_awft._validation import validate as validate_options
from torch_awft.errors import ConfigError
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

__all__ = [
    "DEFAULTS", "DistContext", "ShapeData", "TrainResult", "dist_from_env", "init_distributed",
    "load_training_config", "main", "train", "train_step", "wrap_ddp",
]

log = logging.getLogger("torch_awft.training")

CHECKPOINT_FORMAT = 1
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


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Distributed data parallel (torchrun)
# ---------------------------------------------------------------------------------------------

#: How long a rank waits in a collective (e.g. for rank 0 filling a cold bases cache).
DIST_TIMEOUT = datetime.timedelta(hours=2)


@dataclass(frozen=True)
class DistContext:
    """This process's place in a ``torchrun`` job; ``world_size == 1`` is a plain run.

    Every rank holds the whole data set and draws the *same* global batch of triplets (the
    generators are seeded alike and advanced alike); :meth:`shard` picks this rank's rows.
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the only rank that writes files, logs and shows progress bars."""
        return self.rank == 0

    def shard(self, n: int) -> torch.Tensor | None:
        """Rows ``rank, rank + W, …`` of a global batch of ``n`` (int64); None: all rows."""
        if not self.enabled:
            return None
        return torch.arange(self.rank, n, self.world_size)

    def all_reduce_sum(self, values: Sequence[float]) -> list[float]:
        """Element-wise sum over the ranks (float64)."""
        if not self.enabled:
            return [float(v) for v in values]
        import torch.distributed as dist

        buf = torch.tensor([float(v) for v in values], dtype=torch.float64)
        dist.all_reduce(buf)
        return buf.tolist()

    def all_gather(self, obj: Any) -> list[Any]:
        """``obj`` of every rank (picklable), in rank order."""
        if not self.enabled:
            return [obj]
        import torch.distributed as dist

        out: list[Any] = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def barrier(self) -> None:
        if self.enabled:
            import torch.distributed as dist

            dist.barrier()


SINGLE_PROCESS = DistContext()


def dist_from_env(env: Mapping[str, str] | None = None) -> DistContext:
    """The :class:`DistContext` that ``torchrun`` describes in ``WORLD_SIZE``, ``RANK``,
    ``LOCAL_RANK`` and ``LOCAL_WORLD_SIZE``; a single process when ``WORLD_SIZE`` is unset or 1.

    Raises
    ------
    ConfigError
        A variable that is not an integer, or a rank outside ``[0, WORLD_SIZE)``.
    """
    env = os.environ if env is None else env
    values: dict[str, int] = {}
    for key, default in (("WORLD_SIZE", 1), ("RANK", 0), ("LOCAL_RANK", None),
                         ("LOCAL_WORLD_SIZE", None)):
        raw = env.get(key)
        if raw is None or raw == "":
            values[key] = default if default is not None else -1
            continue
        try:
            values[key] = int(raw)
        except ValueError:
            raise ConfigError(f"environment: {key}={raw!r} is not an integer") from None
    world, rank = values["WORLD_SIZE"], values["RANK"]
    if world <= 1:
        return SINGLE_PROCESS
    if not 0 <= rank < world:
        raise ConfigError(f"environment: RANK={rank} outside [0, WORLD_SIZE={world})")
    local_rank = rank if values["LOCAL_RANK"] < 0 else values["LOCAL_RANK"]
    local_world = world if values["LOCAL_WORLD_SIZE"] < 0 else values["LOCAL_WORLD_SIZE"]
    return DistContext(rank=rank, world_size=world, local_rank=local_rank,
                       local_world_size=local_world)


def init_distributed(ctx: DistContext, device: str | torch.device = "cpu") -> bool:
    """Join the process group of ``ctx`` (``env://``: ``MASTER_ADDR``, ``MASTER_PORT``).

    Backend gloo on CPU, nccl when ``device`` is CUDA.  Returns True when this call created
    the group (the caller then destroys it), False for a single process or a group that
    already exists (e.g. made by a test harness).
    """
    if not ctx.enabled:
        return False
    import torch.distributed as dist

    if dist.is_initialized():
        if dist.get_world_size() != ctx.world_size or dist.get_rank() != ctx.rank:
            raise ConfigError(
                f"a process group (rank {dist.get_rank()} of {dist.get_world_size()}) exists "
                f"but the environment says rank {ctx.rank} of {ctx.world_size}")
        return False
    missing = [k for k in ("MASTER_ADDR", "MASTER_PORT") if not os.environ.get(k)]
    if missing:
        raise ConfigError(f"environment: WORLD_SIZE={ctx.world_size} but {missing} unset; "
                          "start the run with torchrun (python -m torch.distributed.run)")
    backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
    dist.init_process_group(backend, rank=ctx.rank, world_size=ctx.world_size,
                            timeout=DIST_TIMEOUT)
    log.debug("rank %d/%d joined the %s process group", ctx.rank, ctx.world_size, backend)
    return True


def wrap_ddp(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """``model`` in :class:`~torch.nn.parallel.DistributedDataParallel` (itself when single).

    Buffers are not broadcast at every forward: the head's input standardisation is fitted
    on the same data on every rank and then frozen.
    """
    if not ctx.enabled:
        return model
    import inspect

    from torch.nn.parallel import DistributedDataParallel

    # newer torch renamed broadcast_buffers (and warns about the old name)
    params = inspect.signature(DistributedDataParallel).parameters
    key = "forward_sync_buffers" if "forward_sync_buffers" in params else "broadcast_buffers"
    return DistributedDataParallel(model, **{key: False})


def _pin_threads(ctx: DistContext, threads: int | None):
    """Torch and BLAS threads of one rank: ``threads`` or cores // ranks on this node.

    Returns the threadpoolctl limiter (restore with ``.restore_original_limits()``) or None.
    """
    if not ctx.enabled:
        return None
    from threadpoolctl import threadpool_limits

    n = int(threads) if threads is not None else max(
        1, (os.cpu_count() or 1) // max(1, ctx.local_world_size))
    torch.set_num_threads(n)
    return threadpool_limits(limits=n)


# ---------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------


@dataclass(eq=False)
class ShapeData:
    """What training keeps of one shape (no mesh, no bases unless the window is learned).

    ``desc`` (N, C) float32 is the untrained AWFT; ``geodesics`` the edge-graph Dijkstra of
    training shapes; ``functions`` (N, F) float32 and ``bases`` (a one-shape
    :class:`~torch_awft.nn.layer.BatchedBases`) only for ``model: learned_window``.
    """

    name: str
    n_vertices: int
    area: float
    vts: np.ndarray
    vts_sym: np.ndarray | None
    subject: int | None
    desc: torch.Tensor
    geodesics: Any = None
    functions: torch.Tensor | None = None
    bases: Any = None


def _preset(cfg: Mapping[str, Any]):
    from torch_awft.nn.descriptors import PRESETS

    if cfg["preset"] not in PRESETS:
        raise ConfigError(f"unknown preset {cfg['preset']!r}; choose from {sorted(PRESETS)}")
    p = PRESETS[cfg["preset"]]
    if p.kind != "transform" or p.mode != "twp":
        raise ConfigError(f"preset {p.name!r} is not a TWP transform preset (AWFT/WFT)")
    if cfg["k"] is not None:
        p = dataclasses.replace(p, k=int(cfg["k"]))
    return p


def _datasets(cfg: Mapping[str, Any]):
    """(training dataset, validation dataset) with lazy bases through the cache."""
    from torch_awft.nn.descriptors import preset_config

    pc = preset_config(_preset(cfg), cfg["frames"])
    cache = resolve_cache(cfg["cache"])
    kw = {"cache": None if cache is None else str(cache), "precompute_config": pc}
    if cfg["dataset"] == "synthetic":
        from torch_awft.data.synthetic import SyntheticHumans

        syn = dict(cfg["synthetic"])
        val = {**syn, **{k: v for k, v in cfg["synthetic_val"].items() if v is not None}}
        return SyntheticHumans(**syn, **kw), SyntheticHumans(**val, **kw)
    root = cfg["data_root"]
    if cfg["dataset"] == "faust":
        from torch_awft.data.faust import FaustRegistrations as cls
    else:
        from torch_awft.data.faust_r import FaustR as cls
    return (cls(root, split=cfg["train"]["split"], **kw),
            cls(root, split=cfg["val"]["split"], **kw))


def _index_pairs(dataset: Any, spec: Any, n: int | None = None) -> list[tuple[int, int]]:
    if isinstance(spec, str):
        pairs = dataset.pairs(spec)
    else:
        pairs = []
        for p in spec:
            if len(p) != 2:
                raise ConfigError(f"pairs: each entry must be [i, j], got {p!r}")
            pairs.append(tuple(dataset._index(q) for q in p))
    if not pairs:
        raise ConfigError(f"no pairs from {spec!r} in {dataset!r}")
    return pairs[:n] if n is not None else pairs


def _check_disjoint(cfg: Mapping[str, Any], train_ds: Any, train_idx: Sequence[int],
                    val_ds: Any, val_idx: Sequence[int]) -> None:
    """Refuse validation shapes that are training shapes."""
    if cfg["dataset"] == "synthetic":
        a, b = train_ds, val_ds
        same = (a.seed, a.resolution, a.pose_scale) == (b.seed, b.resolution, b.pose_scale)
        if not same:
            return
        train_names = {a.names[i] for i in train_idx}
    else:
        train_names = {train_ds.names[i] for i in train_idx}
    both = sorted(train_names & {val_ds.names[i] for i in val_idx})
    if both:
        raise ConfigError(f"validation pairs use training shapes {both[:4]}; choose other "
                          "val.pairs (or synthetic_val subjects / seed)")


def _descriptor_key(sample: Any, cfg: Mapping[str, Any], preset: Any) -> str:
    """Content key of a cached input descriptor: mesh bytes, preset, precompute parameters
    and the source of the modules that compute it (so that a code change misses)."""
    from torch_awft.geometry.cache import cache_key
    from torch_awft.nn.descriptors import preset_config

    params = {
        "what": "training-input-descriptor", "version": 1, "frames": cfg["frames"],
        "preset": plain(dataclasses.asdict(preset)),
        "precompute": preset_config(preset, cfg["frames"]).to_dict(),
        "code": descriptor_code_hash(),
    }
    return cache_key(sample.mesh.vertices, sample.mesh.faces, params)


def _window_operators(preset: Any) -> list[tuple[float, float]]:
    return [(float(a), math.radians(t)) for a, t in preset.slots]


def prepare_shapes(
    dataset: Any,
    indices: Sequence[int],
    cfg: Mapping[str, Any],
    *,
    geodesics: bool,
    progress: bool = True,
    desc: str = "shapes",
) -> dict[int, ShapeData]:
    """Compute (or read) each shape's bases once and keep what training needs."""
    from tqdm import tqdm

    from torch_awft.data.triplets import EdgeGeodesics
    from torch_awft.nn.descriptors import _functions, compute_descriptor
    from torch_awft.nn.layer import collate_bases

    preset = _preset(cfg)
    window = cfg["model"] == "learned_window"
    cache = resolve_cache(cfg["cache"])
    dcache = cache / "descriptors" if cache is not None and cfg["descriptor_cache"] else None
    out: dict[int, ShapeData] = {}
    indices = list(indices)
    t0 = time.perf_counter()
    for n, i in enumerate(tqdm(indices, desc=desc, unit="shape", disable=not progress,
                               file=sys.stderr)):
        if not progress and n and n % 10 == 0:
            log.info("%s: %d/%d (%.0f s)", desc, n, len(indices), time.perf_counter() - t0)
        s = dataset[i]
        if s.vts is None:
            raise ConfigError(f"{s.name}: no correspondence rows (vts); cannot train on it")
        d = bases = None
        path = None
        if dcache is not None:
            path = dcache / f"{_descriptor_key(s, cfg, preset)}.npy"
            if path.is_file():
                try:
                    d = np.load(path, allow_pickle=False)
                    if d.shape[0] != s.n_vertices or not np.isfinite(d).all():
                        d = None
                except (OSError, ValueError):
                    d = None
        if d is None or window:
            bases = s.bases.truncate(preset.k)
        if d is None:
            d, _ = compute_descriptor(s.mesh, preset, frames=cfg["frames"], bases=bases)
            d = np.asarray(d, np.float32)
            if path is not None:
                _atomic_npy(path, d)
        rec = ShapeData(
            name=s.name, n_vertices=s.n_vertices, area=float(s.mesh.area),
            vts=np.asarray(s.vts, np.int64),
            vts_sym=None if s.vts_sym is None else np.asarray(s.vts_sym, np.int64),
            subject=s.subject, desc=torch.as_tensor(d, dtype=torch.float32),
        )
        if geodesics:
            rec.geodesics = EdgeGeodesics(s.mesh)
        if window:
            assert bases is not None
            f = _functions(preset, s.mesh, bases, cfg["frames"])
            rec.functions = torch.as_tensor(f, dtype=torch.float32)
            rec.bases = collate_bases([bases], operators=_window_operators(preset),
                                      n_eig=preset.k, dtype=torch.float32)
        out[int(i)] = rec
    return out


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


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
    p, w = _preset(cfg), cfg["window"]
    layer = AWFTLayer(taus=p.taus, n_eig=p.k, output="twp", normalize=p.normalize,
                      operators=_window_operators(p), function_names=list(p.functions),
                      learn_tau=bool(w["learn_tau"]), window=w["window"],
                      n_window_params=int(w["n_window_params"]),
                      checkpoint=bool(w["checkpoint"]))
    return LearnedAWFT(layer, head)


def _head(model: torch.nn.Module):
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


# ---------------------------------------------------------------------------------------------
# Triplets, loss, validation
# ---------------------------------------------------------------------------------------------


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


def _loss(a: torch.Tensor, p: torch.Tensor, n: torch.Tensor, tc: Mapping[str, Any]):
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
    mine = [pairs[k] for k in range(dist.rank, len(pairs), dist.world_size)]
    per_pair: list[dict[str, Any]] = []
    if mine:
        emb = embed_shapes({i: shapes[i] for i in sorted({i for p in mine for i in p})})
        per_pair = validate(emb, shapes, mine, vc)["pairs"]
    parts = dist.all_gather(per_pair)
    merged = [parts[k % dist.world_size][k // dist.world_size] for k in range(len(pairs))]
    return _summarize_validation(merged)


def _descriptor_embeddings(shapes: Mapping[int, ShapeData]) -> dict:
    return {i: s.desc.to(torch.float64).numpy() for i, s in shapes.items()}


def _val_embeddings(model: torch.nn.Module, shapes: Mapping[int, ShapeData]) -> dict:
    was = model.training
    model.eval()
    with torch.no_grad():
        out = {i: embed(model, s).to(torch.float64).numpy() for i, s in shapes.items()}
    model.train(was)
    return out


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------


def _atomic_npy(path: Path, array: np.ndarray) -> None:
    with atomic_write(path) as fh:  # a file object: np.save would append ".npy" to a name
        np.save(fh, array, allow_pickle=False)


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """A training checkpoint (``weights_only=True``: plain tensors and containers only); an
    unreadable file is a one-line ConfigError."""
    from torch_awft.nn._checkpoint import load_weights

    return load_weights(path, "training checkpoint")


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    model: torch.nn.Module
    out: Path
    metrics: list[dict[str, Any]]
    baseline: dict[str, Any]
    best: dict[str, Any] | None
    seconds: float
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def head(self):
        return _head(self.model)


def train(
    config: str | os.PathLike | Mapping[str, Any] | None = None,
    *,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = True,
    stop_after: int | None = None,
) -> TrainResult:
    """Train as configured; see the module docstring.

    Parameters
    ----------
    config : YAML path or mapping (None: the defaults; with ``resume``, the checkpoint's)
    out : output folder (overrides ``config["out"]``)
    resume : continue from ``OUT/checkpoint.pt`` when it exists (else start afresh)
    overrides : dotted keys, e.g. ``{"train.epochs": 3, "seed": 1, "data_root": ...}``
    progress : tqdm bars on stderr
    stop_after : stop after this epoch (an interruption, for tests); resume later
    """
    t_start = time.perf_counter()
    overrides = dict(overrides or {})
    if out is not None:
        overrides["out"] = str(out)
    cfg = load_training_config(config, overrides)
    if cfg["out"] is None:
        cfg["out"] = str(Path("out") / "train" / (cfg["name"] or cfg["dataset"]))
    out_dir = Path(cfg["out"]).expanduser()
    ckpt_path, best_path = out_dir / "checkpoint.pt", out_dir / "best.pt"

    ckpt = None
    if resume and ckpt_path.is_file():
        ckpt = load_checkpoint(ckpt_path)
        old = load_training_config(ckpt["config"])
        if config is None:  # the checkpoint's config, with the command line's overrides
            cfg = load_training_config(old, overrides)
        diff = semantic_diff(cfg, old, _RESUME_FREE, leaves=("hard",))
        if diff:
            raise ConfigError(
                f"--resume: the config differs from {ckpt_path}'s in {diff}; use the same "
                f"config (only train.epochs and {sorted(_RESUME_FREE)} may change) or start "
                "a new run without --resume"
            )
    elif resume and dist_from_env().is_main:
        log.info("--resume: no %s yet, starting a new run", ckpt_path)
    cfg["out"] = str(out_dir)
    cfg["cache"] = None if resolve_cache(cfg["cache"]) is None else str(resolve_cache(cfg["cache"]))
    cfg = plain(cfg)

    dist = dist_from_env()
    if dist.enabled and int(cfg["train"]["triplets_per_pair"]) < dist.world_size:
        raise ConfigError(f"train.triplets_per_pair ({cfg['train']['triplets_per_pair']}) must "
                          f"be at least the number of ranks ({dist.world_size})")
    created = init_distributed(dist)
    limiter = handler = None
    level = log.level
    try:
        if dist.enabled:
            limiter = _pin_threads(dist, cfg["threads"])
        elif cfg["threads"] is not None:
            torch.set_num_threads(int(cfg["threads"]))
        if dist.is_main:
            out_dir.mkdir(parents=True, exist_ok=True)
            handler = attach_log_file(log, out_dir)
            if dist.enabled:
                log.info("distributed: %d ranks (%s), %d torch threads each", dist.world_size,
                         _backend_name(), torch.get_num_threads())
        else:  # rank 0 alone logs (and writes, and shows progress)
            log.setLevel(logging.WARNING)
        return _run(cfg, out_dir, ckpt, ckpt_path, best_path, progress, stop_after, t_start,
                    dist)
    finally:
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        if not dist.is_main:
            log.setLevel(level)
        if limiter is not None:
            limiter.restore_original_limits()
        if created:
            from torch import distributed as torch_dist

            torch_dist.destroy_process_group()


def _backend_name() -> str:
    from torch import distributed as torch_dist

    return str(torch_dist.get_backend()) if torch_dist.is_initialized() else "-"


def _run(cfg, out_dir, ckpt, ckpt_path, best_path, progress, stop_after, t_start,
         dist: DistContext = SINGLE_PROCESS) -> TrainResult:
    from tqdm import tqdm

    tc, vc = cfg["train"], cfg["val"]
    main = dist.is_main
    progress = progress and main
    if main:
        atomic_text(out_dir / "config.yaml", yaml.safe_dump(cfg, sort_keys=False))
    log.info("training %s (%s, model=%s) -> %s", cfg["name"] or "", cfg["dataset"],
             cfg["model"], out_dir)
    log.info("bases cache: %s", cfg["cache"] or "none")

    # -- data -----------------------------------------------------------------------------
    t0 = time.perf_counter()
    train_ds, val_ds = _datasets(cfg)
    train_pairs = _index_pairs(train_ds, tc["pairs"])
    val_pairs = _index_pairs(val_ds, vc["pairs"], vc["n_pairs"])
    train_idx = sorted({i for p in train_pairs for i in p})
    val_idx = sorted({i for p in val_pairs for i in p})
    _check_disjoint(cfg, train_ds, train_idx, val_ds, val_idx)
    # with a cache, rank 0 fills it first and the other ranks then read it (no duplicate
    # eigensolves); without one every rank computes its own copy
    rank0_first = dist.enabled and cfg["cache"] is not None
    if rank0_first and not main:
        dist.barrier()
    shapes = prepare_shapes(train_ds, train_idx, cfg, geodesics=True, progress=progress,
                            desc="train shapes")
    val_shapes = prepare_shapes(val_ds, val_idx, cfg, geodesics=False, progress=progress,
                                desc="val shapes")
    if rank0_first and main:
        dist.barrier()
    t_data = time.perf_counter() - t0
    log.info("%d training shapes (%d pairs), %d validation pairs over %d shapes; "
             "descriptors in %.1f s", len(shapes), len(train_pairs), len(val_pairs),
             len(val_shapes), t_data)

    # -- model, optimiser, generators -------------------------------------------------------
    seed = int(cfg["seed"])
    torch.manual_seed(seed)
    in_channels = next(iter(shapes.values())).desc.shape[1]
    model = build_model(cfg, in_channels)
    head = _head(model)
    head.fit_normalization([s.desc for s in shapes.values()])
    groups = [{"params": list(head.parameters()), "lr": float(tc["lr"]),
               "weight_decay": float(tc["weight_decay"])}]
    if hasattr(model, "layer"):
        groups.append({"params": list(model.layer.parameters()),
                       "lr": float(cfg["window"]["lr"]), "weight_decay": 0.0})
    for g in groups:
        g["base_lr"] = g["lr"]
    opt = torch.optim.AdamW(groups)
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_per_epoch = min(len(train_pairs), tc["pairs_per_epoch"] or len(train_pairs))
    total_steps = int(tc["epochs"]) * n_per_epoch * int(tc["steps_per_pair"])

    metrics: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    epoch, step = 0, 0
    if ckpt is not None:
        if ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ConfigError(f"{ckpt_path}: unknown checkpoint format {ckpt.get('format')!r}")
        head.load_state_dict(ckpt["head_state"])
        if hasattr(model, "layer"):
            model.layer.load_state_dict(ckpt["layer_state"])
        opt.load_state_dict(ckpt["optimizer_state"])
        gen.set_state(ckpt["rng"]["torch_generator"])
        torch.set_rng_state(ckpt["rng"]["torch_global"])
        rng.bit_generator.state = ckpt["rng"]["numpy"]
        epoch, step = int(ckpt["epoch"]), int(ckpt["step"])
        metrics, best = list(ckpt["metrics"]), ckpt["best"]
        log.info("resumed from %s at epoch %d (step %d)", ckpt_path, epoch, step)
        if main:
            write_metrics(out_dir, metrics)
    # DDP after the checkpoint is loaded: its constructor broadcasts rank 0's (equal) state
    net = wrap_ddp(model, dist)
    baseline = metrics[0].get("val", {}) if metrics else {}
    if not metrics:
        baseline = validate_sharded(_descriptor_embeddings, val_shapes, val_pairs, vc, dist)
        metrics.append({"epoch": 0, "model": f"untrained {cfg['preset']}",
                        "val_cmc1": baseline["cmc1"], "val": baseline})
        if main:
            write_metrics(out_dir, metrics)
        log.info("baseline (untrained %s): val CMC@1 %.4f  CMC@10 %.4f  sym CMC@1 %s",
                 cfg["preset"], baseline["cmc1"], baseline["cmc10"],
                 _fmt(baseline.get("cmc1_sym")))

    # -- epochs -----------------------------------------------------------------------------
    model.train()
    while epoch < int(tc["epochs"]):
        epoch += 1
        t_ep = time.perf_counter()
        order = rng.permutation(len(train_pairs))[:n_per_epoch]
        use_hard = bool(tc["hard"]) and epoch >= int(tc["hard_start_epoch"])
        mine = use_hard and tc["hard"].get("descriptor", 0) > 0
        losses, actives = [], []
        bar = tqdm(order, desc=f"epoch {epoch}/{tc['epochs']}", unit="pair",
                   disable=not progress, file=sys.stderr, leave=False)
        for k in bar:
            x, y = shapes[train_pairs[k][0]], shapes[train_pairs[k][1]]
            for _ in range(int(tc["steps_per_pair"])):
                f = lr_factor(tc, step, total_steps)
                for g in opt.param_groups:
                    g["lr"] = g["base_lr"] * f
                loss, active = train_step(model, opt, x, y, tc, gen, use_hard, mine,
                                          net=net, dist=dist)
                losses.append(loss)
                actives.append(active)
                step += 1
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.4f}")
        bar.close()
        t_train = time.perf_counter() - t_ep
        val = validate_sharded(functools.partial(_val_embeddings, model), val_shapes,
                               val_pairs, vc, dist)
        rec: dict[str, Any] = {
            "epoch": epoch, "step": step, "loss": float(np.mean(losses)),
            "active": float(np.mean(actives)), "val_cmc1": val["cmc1"], "val": val,
            "lr": float(opt.param_groups[0]["lr"]), "hard": use_hard,
            "seconds_train": round(t_train, 3),
            "seconds": round(time.perf_counter() - t_ep, 3),
        }
        if hasattr(model, "layer"):
            rec["taus"] = [float(t) for t in model.layer.taus.detach().tolist()]
        metrics.append(rec)
        improved = best is None or val["cmc1"] > best["val_cmc1"]
        if improved:
            best = {"epoch": epoch, "val_cmc1": val["cmc1"]}
        if main:  # every rank holds the same state (weights, optimiser, generators)
            state = _checkpoint(cfg, model, opt, gen, rng, epoch, step, metrics, best)
            atomic_torch(ckpt_path, state)
            if improved:
                atomic_torch(best_path, state)
            write_metrics(out_dir, metrics)
        log.info("epoch %d/%d  loss %.4f  active %.3f  val CMC@1 %.4f  CMC@10 %.4f  "
                 "sym CMC@1 %s  best %.4f @%d  %.1f s%s", epoch, tc["epochs"], rec["loss"],
                 rec["active"], val["cmc1"], val["cmc10"], _fmt(val.get("cmc1_sym")),
                 best["val_cmc1"], best["epoch"], rec["seconds"],
                 f"  taus {rec['taus']}" if "taus" in rec else "")
        if stop_after is not None and epoch >= stop_after and epoch < int(tc["epochs"]):
            log.info("stopping after epoch %d as asked (resume with --resume)", epoch)
            break
    dist.barrier()  # no rank leaves (and tears the group down) before rank 0 has written
    seconds = time.perf_counter() - t_start
    if best is not None:
        log.info("done in %.1f s: val CMC@1 %.4f (untrained %s) -> %.4f (best, epoch %d); "
                 "best checkpoint %s", seconds, baseline.get("cmc1", float("nan")),
                 cfg["preset"], best["val_cmc1"], best["epoch"], best_path)
    return TrainResult(model=model, out=out_dir, metrics=metrics, baseline=baseline, best=best,
                       seconds=seconds, config=cfg)


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


def train_step(
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    x: ShapeData,
    y: ShapeData,
    tc: Mapping[str, Any],
    gen: torch.Generator,
    use_hard: bool,
    mine: bool,
    *,
    net: torch.nn.Module | None = None,
    dist: DistContext = SINGLE_PROCESS,
) -> tuple[float, float]:
    """One optimisation step on the triplets of pair (x, y); returns the global (loss, active).

    ``model`` is the plain module (hard-negative mining, attributes), ``net`` the module that
    computes the loss (its :func:`wrap_ddp` wrapper under torchrun; default ``model``).

    Distributed: every rank draws the same global batch of T triplets (and input noise) from
    identically advanced generators and keeps rows ``rank::W``.  Its mean loss over those
    ``n_r`` rows is scaled by ``W·n_r/T`` before the backward pass, so the gradient that DDP
    averages over the ranks is the gradient of the global mean loss — the single-process
    gradient — also when W does not divide T.  The embeddings for descriptor-mined negatives
    are computed row-split and all-gathered (:func:`_embed_rows_sharded`).  The returned
    numbers are all-reduced.
    """
    net = model if net is None else net
    window = hasattr(model, "layer")
    if window:  # the whole shapes go through the layer anyway
        ex, ey = net(x.functions, x.bases), net(y.functions, y.bases)
        mx, my = ex.detach(), ey.detach()
    else:
        mx = my = None
        if mine:
            model.eval()
            with torch.no_grad():
                if dist.enabled:
                    mx, my = _embed_rows_sharded(model, [x.desc, y.desc], dist)
                else:
                    mx, my = model(x.desc), model(y.desc)
            model.train()
    t = draw_triplets(x, y, tc, gen, use_hard=use_hard, emb_x=mx, emb_y=my)
    n_global = t.anchor.numel()
    rows = dist.shard(n_global)
    if window:
        anchor, positive, negative = t.anchor, t.positive, t.negative
        if rows is not None:
            anchor, positive, negative = anchor[rows], positive[rows], negative[rows]
        a, p, n = ex[anchor], ey[positive], ey[negative]
    else:
        sigma = float(tc["input_noise"])
        xa = _noisy(model, x.desc[t.anchor], sigma, gen)
        xpn = _noisy(model, y.desc[torch.cat([t.positive, t.negative])], sigma, gen)
        if rows is not None:  # the noise above was drawn for the global batch
            xa, xpn = xa[rows], torch.cat([xpn[rows], xpn[n_global + rows]])
        a = net(xa)
        pn = net(xpn)
        p, n = pn[: xa.shape[0]], pn[xa.shape[0]:]
    loss, active = _loss(a, p, n, tc)
    opt.zero_grad(set_to_none=True)
    if rows is None:
        loss.backward()
        value = float(loss.detach())
    else:
        share = rows.numel() / n_global
        (loss * (share * dist.world_size)).backward()  # DDP divides the summed gradient by W
        value, active = dist.all_reduce_sum([float(loss.detach()) * share, active * share])
    if tc["grad_clip"] is not None:  # on the averaged gradient: the same on every rank
        torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
    opt.step()
    return value, active


def _embed_rows_sharded(
    head: torch.nn.Module, descs: Sequence[torch.Tensor], dist: DistContext
) -> list[torch.Tensor]:
    """``[head(d) for d in descs]`` (each (N_i, C) → (N_i, D)) with the rows of all of them
    split into W contiguous blocks, one per rank, and all-gathered: every rank gets the same
    full embeddings for a W-th of the forward cost.  The head is a per-row map, so the result
    is the single-process one up to the rounding of differently sized matrix products."""
    import torch.distributed as tdist

    rows = torch.cat(list(descs))
    blocks = torch.tensor_split(torch.arange(rows.shape[0]), dist.world_size)
    local = head(rows[blocks[dist.rank]])
    width = max(b.numel() for b in blocks)  # all_gather wants equal sizes: pad the short ones
    padded = local.new_zeros((width, local.shape[1]))
    padded[: local.shape[0]] = local
    gathered = [torch.empty_like(padded) for _ in range(dist.world_size)]
    tdist.all_gather(gathered, padded)
    emb = torch.cat([g[: b.numel()] for g, b in zip(gathered, blocks, strict=True)])
    return list(torch.split(emb, [d.shape[0] for d in descs]))


def _noisy(head, x: torch.Tensor, sigma: float, gen: torch.Generator) -> torch.Tensor:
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


def _checkpoint(cfg, model, opt, gen, rng, epoch, step, metrics, best) -> dict[str, Any]:
    head = _head(model)
    state: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "model": cfg["model"],
        "head_config": plain(head.config()),
        "head_state": {k: v.detach().clone() for k, v in head.state_dict().items()},
        "optimizer_state": opt.state_dict(),
        "epoch": epoch,
        "step": step,
        "rng": {"torch_generator": gen.get_state(), "torch_global": torch.get_rng_state(),
                "numpy": plain(rng.bit_generator.state)},
        "config": cfg,
        "metrics": plain(metrics),
        "best": best,
        "input": {"preset": cfg["preset"], "frames": cfg["frames"]},
    }
    if hasattr(model, "layer"):
        state["layer_config"] = layer_config(model.layer)
        state["layer_state"] = {k: v.detach().clone()
                                for k, v in model.layer.state_dict().items()}
    return state


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog,
        description="Train a descriptor head on AWFT channels with triplet losses (CPU).",
    )
    p.add_argument("--config", help="training YAML (e.g. configs/train_synthetic.yaml); "
                                    "optional with --resume (the checkpoint's is used)")
    p.add_argument("--data-root", help="folder holding MPI-FAUST/ or FAUST_r/ "
                                       "(default $AWFT_DATA_ROOT)")
    p.add_argument("--out", help="output folder (default: the config's 'out', else "
                                 "out/train/<config name>)")
    p.add_argument("--epochs", type=int, help="total epochs (overrides train.epochs)")
    p.add_argument("--seed", type=int, help="training seed (overrides 'seed')")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.pt (starts afresh if there is none)")
    p.add_argument("--cache", help="bases cache folder (overrides 'cache'; 'none' disables)")
    p.add_argument("--model", choices=_MODELS, help="overrides 'model'")
    p.add_argument("--threads", type=int, help="torch threads (overrides 'threads')")
    p.add_argument("--stop-after", type=int, metavar="N",
                   help="stop after epoch N (as if interrupted; continue with --resume)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings")
    return p


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:  # `torch-awft train -- --config ...` passes the separator along
        argv = argv[1:]
    args = build_parser(prog).parse_args(argv)
    console_logging(log, args.quiet)
    if args.config is None and not args.resume:
        print("error: --config is required (or --resume with --out)", file=sys.stderr)
        return 2
    if args.config is None and args.out is None:
        print("error: --resume without --config needs --out", file=sys.stderr)
        return 2
    overrides = {"data_root": args.data_root, "train.epochs": args.epochs, "seed": args.seed,
                 "cache": args.cache, "model": args.model, "threads": args.threads}
    from torch_awft.errors import TorchAWFTError

    try:
        res = train(args.config, out=args.out, resume=args.resume, overrides=overrides,
                    progress=not args.no_progress, stop_after=args.stop_after)
    except (TorchAWFTError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ConfigError) else 1  # 2: usage/config, as torch-awft
    if not args.quiet and dist_from_env().is_main:
        b = res.best or {}
        print(f"val CMC@1: untrained {res.baseline.get('cmc1', float('nan')):.4f} -> "
              f"trained {b.get('val_cmc1', float('nan')):.4f} (epoch {b.get('epoch')}); "
              f"{res.seconds:.1f} s; checkpoints in {res.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
