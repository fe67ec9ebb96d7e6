"""Tests of training/train.py on tiny synthetic humans (602 vertices, one torch thread).

The bases (K = 50 instead of the preset's 200, to keep the suite fast) and the input
descriptors of the 9 shapes are computed once per module into a temporary cache (about 10 s);
every training run after that takes a few seconds.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from torch_awft.errors import ConfigError  # noqa: E402
from torch_awft.training import triplet as T  # noqa: E402

#: 2 training subjects x 3 poses; validation: held-out subject 2 in the training poses.
BASE = {
    "dataset": "synthetic",
    "synthetic": {"n_subjects": 2, "n_poses": 3, "resolution": 1, "seed": 0},
    "synthetic_val": {"n_subjects": 3, "seed": 0},
    "threads": 1,
    "k": 50,
    "head": {"out_channels": 32, "hidden": [128, 128]},
    "train": {
        "epochs": 3, "pairs_per_epoch": 30, "triplets_per_pair": 256, "lr": 3.0e-3,
        "hard": {"descriptor": 0.5, "symmetric": 0.25},
    },
    "val": {"pairs": [["synth_s02_p00", "synth_s02_p01"], ["synth_s02_p00", "synth_s02_p02"]],
            "n_pairs": None},
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("train_cache"))


def cfg(cache: str, **changes) -> dict:
    c = copy.deepcopy(BASE)
    c["cache"] = cache
    for key, val in changes.items():
        d = c
        parts = key.split(".")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = val
    return c


@pytest.fixture(scope="module")
def trained(cache, tmp_path_factory):
    """A 6-epoch head run over all 30 training pairs (the reference for several tests)."""
    out = tmp_path_factory.mktemp("run")
    return T.train(cfg(cache, **{"train.epochs": 6}), out=out, progress=False)


def test_training_lowers_the_loss_and_beats_the_untrained_awft(trained):
    m = trained.metrics
    assert [r["epoch"] for r in m] == list(range(7))
    losses = [r["loss"] for r in m[1:]]
    assert all(np.isfinite(losses))
    assert losses[-1] < losses[0]
    base = trained.baseline["cmc1"]
    assert 0.0 < base < 1.0
    # held-out subject, training poses: the head clearly improves on the untrained AWFT
    # (measured: 0.250 -> 0.316 with seeds 0 and 1)
    assert trained.best["val_cmc1"] > base + 0.03
    assert m[-1]["val_cmc1"] > base


def test_outputs_on_disk(trained):
    out = trained.out
    for name in ("config.yaml", "metrics.jsonl", "checkpoint.pt", "best.pt", "train.log"):
        assert (out / name).is_file(), name
    lines = [json.loads(s) for s in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == list(range(7))
    assert lines[0]["val_cmc1"] == pytest.approx(trained.baseline["cmc1"])
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["train"]["epochs"] == 6 and resolved["preset"] == "paper-awft80"
    ck = T.load_checkpoint(out / "checkpoint.pt")  # weights_only=True
    for key in ("head_config", "head_state", "optimizer_state", "epoch", "rng", "config",
                "metrics"):
        assert key in ck
    assert ck["epoch"] == 6
    best = T.load_checkpoint(out / "best.pt")
    assert best["epoch"] == trained.best["epoch"]
    assert best["metrics"][-1]["val_cmc1"] == pytest.approx(trained.best["val_cmc1"])
    assert list((out).glob("*.tmp")) == []


def test_checkpoint_reloads_through_correspondence(trained, cache, monkeypatch):
    import dataclasses

    from torch_awft.apps.correspondence import _apply_head, _load_head, describe_samples
    from torch_awft.data.synthetic import SyntheticHumans
    from torch_awft.nn import descriptors
    from torch_awft.nn.descriptors import preset_config

    path = trained.out / "checkpoint.pt"
    head = _load_head(str(path))
    pc = preset_config("paper-awft80").replace(k=50)
    ds = SyntheticHumans(n_subjects=3, n_poses=3, resolution=1, seed=0, cache=cache,
                         precompute_config=pc)
    sample = ds[6]  # synth_s02_p00, a validation shape
    # describe_samples runs the full preset (K = 200) on the sample's bases: give it K = 50
    p50 = dataclasses.replace(descriptors.PRESETS["paper-awft80"], k=50)
    monkeypatch.setitem(descriptors.PRESETS, "paper-awft80", p50)
    out = describe_samples([sample], ["awft", f"awft+head:{path}"], progress=False)
    desc = out["awft"][sample.name]
    got = out[f"awft+head:{path}"][sample.name]
    trained.model.eval()
    with torch.no_grad():
        want = trained.model(torch.as_tensor(desc, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(_apply_head(head, desc), want, atol=1e-6)
    assert got.shape == (sample.n_vertices, 32)


def test_resume_gives_the_same_weights(cache, tmp_path):
    c = cfg(cache, **{"train.epochs": 3, "train.pairs_per_epoch": 5})
    T.train(c, out=tmp_path / "full", progress=False)
    part = T.train(c, out=tmp_path / "part", progress=False, stop_after=1)
    assert part.metrics[-1]["epoch"] == 1
    assert T.load_checkpoint(tmp_path / "part" / "checkpoint.pt")["epoch"] == 1
    # the resumed leg goes through the command line, with the resolved config from disk
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(c))
    rc = T.main(["--config", str(path), "--out", str(tmp_path / "part"), "--resume",
                 "--no-progress", "-q"])
    assert rc == 0
    a = T.load_checkpoint(tmp_path / "full" / "checkpoint.pt")
    b = T.load_checkpoint(tmp_path / "part" / "checkpoint.pt")
    assert b["epoch"] == 3 and b["step"] == a["step"]
    for k, v in a["head_state"].items():
        assert torch.equal(v, b["head_state"][k]), k
    assert [m.get("loss") for m in a["metrics"]] == [m.get("loss") for m in b["metrics"]]
    lines = (tmp_path / "part" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(s)["epoch"] for s in lines] == [0, 1, 2, 3]
    # a different config is refused on resume
    with pytest.raises(ConfigError, match="train.lr"):
        T.train(cfg(cache, **{"train.epochs": 3, "train.pairs_per_epoch": 5, "train.lr": 1e-2}),
                out=tmp_path / "part", resume=True, progress=False)


def test_learned_window_runs_and_moves_tau(cache, tmp_path):
    c = cfg(cache, model="learned_window",
            **{"train.epochs": 1, "train.pairs_per_epoch": 3, "train.triplets_per_pair": 128})
    res = T.train(c, out=tmp_path, progress=False)
    taus = res.model.layer.taus.detach()
    init = torch.tensor([0.002, 0.05], dtype=taus.dtype)
    assert not torch.allclose(taus, init, rtol=1e-6, atol=0)
    assert res.model.layer.window_weights.detach().abs().sum() > 0
    ck = T.load_checkpoint(tmp_path / "checkpoint.pt")
    assert ck["model"] == "learned_window" and "log_tau" in ck["layer_state"]
    assert res.metrics[-1]["taus"] == pytest.approx(taus.tolist())
    assert np.isfinite(res.metrics[-1]["loss"])


def test_config_errors(cache, tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'train.epoch'"):
        T.load_training_config({"train": {"epoch": 3}})
    with pytest.raises(ConfigError, match="dataset"):
        T.load_training_config({"dataset": "faust2"})
    with pytest.raises(ConfigError, match="train.hard"):
        T.load_training_config({"train": {"hard": {"descriptor": 0.8, "symmetric": 0.5}}})
    with pytest.raises(ConfigError, match="training shapes"):
        T.train(cfg(cache, **{"val.pairs": [["synth_s00_p00", "synth_s01_p01"]]}),
                out=tmp_path, progress=False)
    assert T.main(["--epochs", "1"]) == 2  # neither --config nor --resume
