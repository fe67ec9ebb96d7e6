"""Distributed data-parallel training (training/train.py under torchrun), 2 CPU ranks, gloo.

* :func:`training.train.train_step` — the step function of real training — on a tiny
  hand-made pair (float64): after each step both ranks hold identical weights, and the
  all-reduced loss, the averaged gradient and the updated weights equal those of one process
  on the same global batch (51 triplets: the ranks' shards are unequal).
* ``training/train.py`` end to end as two processes with the torchrun environment
  (``RANK``, ``WORLD_SIZE``, ``MASTER_ADDR``, ``MASTER_PORT``) against a single-process run.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
import yaml

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from torch_awft.training import triplet as T  # noqa: E402

WORLD = 2


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun_env(rank: int, port: int) -> dict[str, str]:
    return {"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "RANK": str(rank),
            "LOCAL_RANK": str(rank), "WORLD_SIZE": str(WORLD), "LOCAL_WORLD_SIZE": str(WORLD)}


# ---------------------------------------------------------------------------------------------
# One step of train_step
# ---------------------------------------------------------------------------------------------


def _tiny_pair() -> tuple[T.ShapeData, T.ShapeData]:
    """Shapes X (40 vertices) and Y (48) with 6 random positive channels, a random ground
    truth, a mirror map and Euclidean distances of random points as Y's geodesics."""
    rng = np.random.default_rng(7)
    n_x, n_y, channels = 40, 48, 6
    points = rng.normal(size=(n_y, 3))
    geodesics = np.linalg.norm(points[:, None] - points[None], axis=-1)  # (n_y, n_y)
    x = T.ShapeData(name="x", n_vertices=n_x, area=1.0, vts=np.arange(n_x), vts_sym=None,
                    subject=0, desc=torch.as_tensor(rng.random((n_x, channels))))
    y = T.ShapeData(name="y", n_vertices=n_y, area=1.0, vts=rng.integers(0, n_y, n_x),
                    vts_sym=rng.permutation(n_y)[:n_x], subject=1,
                    desc=torch.as_tensor(rng.random((n_y, channels))), geodesics=geodesics)
    return x, y


def _steps(dist: T.DistContext, n_steps: int = 2) -> list[dict]:
    """``n_steps`` real training steps (uniform + descriptor-mined + symmetric negatives,
    input noise, gradient clipping); after each: loss, active, gradients and weights."""
    from torch_awft.nn.heads import DescriptorHead

    torch.set_num_threads(1)
    x, y = _tiny_pair()
    tc = T.load_training_config({"train": {
        "triplets_per_pair": 51, "radius": 0.5, "input_noise": 0.1, "grad_clip": 0.5,
        "hard": {"descriptor": 0.4, "symmetric": 0.2},
    }})["train"]
    torch.manual_seed(0)
    head = DescriptorHead(6, out_channels=4, hidden=[16]).double()
    head.fit_normalization([x.desc, y.desc])
    opt = torch.optim.AdamW(head.parameters(), lr=1e-2)
    gen = torch.Generator().manual_seed(0)
    net = T.wrap_ddp(head, dist)
    out = []
    for _ in range(n_steps):
        loss, active = T.train_step(head, opt, x, y, tc, gen, True, True, net=net, dist=dist)
        out.append({
            "loss": loss, "active": active,
            "grads": {k: p.grad.detach().clone() for k, p in head.named_parameters()},
            "weights": {k: v.detach().clone() for k, v in head.state_dict().items()},
        })
    return out


def _step_worker(rank: int, port: int, out_dir: str) -> None:
    os.environ.update(_torchrun_env(rank, port))
    ctx = T.dist_from_env()
    created = T.init_distributed(ctx)
    try:
        torch.save(_steps(ctx), Path(out_dir) / f"rank{rank}.pt")
    finally:
        if created:
            torch.distributed.destroy_process_group()


def test_dist_from_env():
    assert not T.dist_from_env({}).enabled
    assert not T.dist_from_env({"WORLD_SIZE": "1", "RANK": "0"}).enabled
    ctx = T.dist_from_env({"WORLD_SIZE": "2", "RANK": "1", "LOCAL_RANK": "1"})
    assert (ctx.rank, ctx.world_size, ctx.local_rank, ctx.is_main) == (1, 2, 1, False)
    assert ctx.shard(5).tolist() == [1, 3]
    assert T.DistContext(rank=0, world_size=2).shard(5).tolist() == [0, 2, 4]
    with pytest.raises(T.ConfigError, match="RANK=2"):
        T.dist_from_env({"WORLD_SIZE": "2", "RANK": "2"})
    with pytest.raises(T.ConfigError, match="WORLD_SIZE='two'"):
        T.dist_from_env({"WORLD_SIZE": "two"})


def test_ddp_step_matches_single_process(tmp_path):
    mp.spawn(_step_worker, args=(_free_port(), str(tmp_path)), nprocs=WORLD, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(WORLD)]
    single = _steps(T.SINGLE_PROCESS)
    for step, ref in enumerate(single):
        r0, r1 = ranks[0][step], ranks[1][step]
        for name, w in r0["weights"].items():  # DDP keeps the replicas bit-identical
            assert torch.equal(w, r1["weights"][name]), (step, name)
        assert r0["loss"] == r1["loss"] and r0["active"] == r1["active"]
        # the all-reduced loss is the single-process loss of the same global batch ...
        assert r0["loss"] == pytest.approx(ref["loss"], rel=1e-9, abs=1e-12)
        assert r0["active"] == pytest.approx(ref["active"], abs=1e-7)  # float32 fractions
        assert 0 < ref["active"] < 1  # a non-trivial batch: some triplets active, some not
        # ... the averaged gradient its gradient, and the updated weights its weights
        for name, g in ref["grads"].items():
            assert g.abs().max() > 0, name
            torch.testing.assert_close(r0["grads"][name], g, rtol=1e-9, atol=1e-12)
        for name, w in ref["weights"].items():
            torch.testing.assert_close(r0["weights"][name], w, rtol=1e-9, atol=1e-12)
    # the step moved the weights (a vacuous comparison otherwise)
    moved = [not torch.equal(single[0]["weights"][k], single[1]["weights"][k])
             for k in single[0]["weights"] if "mlp" in k]
    assert all(moved)


# ---------------------------------------------------------------------------------------------
# training/train.py end to end
# ---------------------------------------------------------------------------------------------


def _tiny_config(cache: Path) -> dict:
    return {
        "dataset": "synthetic",
        "synthetic": {"n_subjects": 2, "n_poses": 2, "resolution": 1, "seed": 0},
        "synthetic_val": {"n_subjects": 3, "seed": 0},  # held-out subject 2
        "cache": str(cache), "threads": 1, "k": 50,
        "head": {"out_channels": 16, "hidden": [32]},
        "train": {"epochs": 2, "pairs_per_epoch": 4, "triplets_per_pair": 63,
                  "hard": {"descriptor": 0.5, "symmetric": 0.25}},
        # three pairs on two ranks (one repeated): rank 0 scores two, rank 1 one
        "val": {"pairs": [["synth_s02_p00", "synth_s02_p01"], ["synth_s02_p01", "synth_s02_p00"],
                          ["synth_s02_p00", "synth_s02_p01"]], "n_pairs": None},
    }


def test_torchrun_style_run_matches_single_process(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(_tiny_config(tmp_path / "cache")))
    ddp_out, single_out = tmp_path / "ddp", tmp_path / "single"
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE")}
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch_awft.cli.train_triplet", "--config", str(config),
           "--out", str(ddp_out), "--no-progress"]
    procs = [subprocess.Popen(cmd, env={**env, **_torchrun_env(r, port)}, cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for r in range(WORLD)]
    try:
        logs = [p.communicate(timeout=180)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for r, p in enumerate(procs):
        assert p.returncode == 0, f"rank {r}:\n{logs[r][-3000:]}"
    # rank 0 alone reports and writes
    assert "val CMC@1: untrained" in logs[0] and "val CMC@1" not in logs[1]
    assert "distributed: 2 ranks (gloo" in (ddp_out / "train.log").read_text()
    for name in ("config.yaml", "metrics.jsonl", "checkpoint.pt", "best.pt"):
        assert (ddp_out / name).is_file(), name
    assert list(ddp_out.glob("*.tmp")) == []

    ref = T.train(str(config), out=single_out, progress=False)
    got = [json.loads(s) for s in (ddp_out / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in got] == [0, 1, 2]
    for g, r in zip(got, ref.metrics, strict=True):
        def cmc(m):
            return [q[k] for q in m["val"]["pairs"] for k in ("cmc1", "cmc10")]

        assert cmc(g) == pytest.approx(cmc(r), abs=2e-3), g["epoch"]
        if g["epoch"]:
            assert g["loss"] == pytest.approx(r["loss"], rel=1e-4)
            assert g["step"] == r["step"]
    a = T.load_checkpoint(ddp_out / "checkpoint.pt")
    for name, w in ref.head.state_dict().items():
        torch.testing.assert_close(a["head_state"][name], w, rtol=1e-4, atol=1e-5)
