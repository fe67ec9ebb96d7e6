"""Both trainers resume through one check (:func:`torch_awft.training.checkpoints.resume_config`):
the budget may change on ``--resume`` (``train.epochs``; for the functional-map trainer also
``train.max_minutes``), anything that changes a step is refused with a one-line ConfigError."""

from __future__ import annotations

import pytest
import torch

from torch_awft.errors import ConfigError
from torch_awft.training import fmap, triplet
from torch_awft.training.checkpoints import start_or_resume
from torch_awft.training.common import semantic_diff


def _checkpoint(out, name, cfg):
    out.mkdir(parents=True, exist_ok=True)
    torch.save({"config": cfg, "format": 0}, out / name)


def _fmap_resume(out, config, **changes):
    return start_or_resume(config, out=out, resume=True, overrides=changes,
                           load_config=fmap.load_fmap_config, free=fmap._RESUME_FREE,
                           checkpoint="last.pt", default_out="train_fmap")


def test_fmap_resume_accepts_a_new_time_budget_and_refuses_a_new_model(tmp_path):
    out = tmp_path / "run"
    first, _, _ = _fmap_resume(out, {"train": {"max_minutes": 5.0}})
    _checkpoint(out, "last.pt", first)
    # the budget may grow (and the epochs): the checkpoint is read and returned
    cfg, out_dir, ckpt = _fmap_resume(out, {"train": {"max_minutes": 30.0, "epochs": 20}})
    assert ckpt is not None and ckpt["config"] == first and out_dir == out
    assert cfg["train"]["max_minutes"] == 30.0 and cfg["train"]["epochs"] == 20
    # from the checkpoint's own config, with the command line's overrides
    cfg, _, _ = _fmap_resume(out, None, **{"train.max_minutes": 60.0})
    assert cfg["train"]["max_minutes"] == 60.0 and cfg["model"] == first["model"]
    # a model setting (or anything else that changes a step) is refused, naming the key
    for changed in ({"model": {"width": 64}}, {"train": {"max_minutes": 30.0, "lr": 1e-2}}):
        with pytest.raises(ConfigError, match="differs") as exc:
            _fmap_resume(out, changed)
        key = "model.width" if "model" in changed else "train.lr"
        assert key in str(exc.value) and "\n" not in str(exc.value)
        assert "max_minutes" not in str(exc.value).split(" in ")[1].split(";")[0]
    with pytest.raises(ConfigError, match="model.k"):
        _fmap_resume(out, None, **{"model.k": 20})


def test_triplet_resume_keeps_its_own_free_keys(tmp_path):
    out = tmp_path / "run"
    start = {"train": {"epochs": 2}}
    first, _, ckpt = start_or_resume(start, out=out, resume=True, overrides={},
                                     load_config=triplet.load_training_config,
                                     free=triplet._RESUME_FREE, checkpoint="checkpoint.pt",
                                     default_out="train")
    assert ckpt is None  # nothing to resume from yet
    _checkpoint(out, "checkpoint.pt", first)
    cfg, _, ckpt = start_or_resume({"train": {"epochs": 5}}, out=out, resume=True,
                                   overrides={"threads": 1},
                                   load_config=triplet.load_training_config,
                                   free=triplet._RESUME_FREE, checkpoint="checkpoint.pt",
                                   default_out="train")
    assert ckpt is not None and cfg["train"]["epochs"] == 5 and cfg["threads"] == 1
    with pytest.raises(ConfigError, match="train.lr"):
        start_or_resume({"train": {"lr": 0.5}}, out=out, resume=True, overrides={},
                        load_config=triplet.load_training_config, free=triplet._RESUME_FREE,
                        checkpoint="checkpoint.pt", default_out="train")


def test_semantic_diff_free_keys_top_level_and_dotted():
    old = {"out": "a", "train": {"epochs": 1, "max_minutes": 1.0, "lr": 1.0}}
    new = {"out": "b", "train": {"epochs": 9, "max_minutes": 2.0, "lr": 2.0}}
    assert semantic_diff(new, old, {"out"}) == ["train.lr", "train.max_minutes"]
    assert semantic_diff(new, old, {"out", "train.max_minutes"}) == ["train.lr"]
    assert semantic_diff(new, old, set()) == ["out", "train.lr", "train.max_minutes"]


def test_one_reader_of_torch_files(tmp_path):
    """Every torch file the package reads goes through nn._checkpoint.load_weights: the
    trainers' load_checkpoint (and so every resume) and load_fmap_checkpoint alike."""
    import ast
    import re
    from pathlib import Path

    import torch_awft
    from torch_awft.nn.fmap_net import load_fmap_checkpoint
    from torch_awft.training.checkpoints import load_checkpoint

    def calls_torch_load(path: Path) -> bool:
        return any(isinstance(n, ast.Call) and ast.unparse(n.func) == "torch.load"
                   for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))))

    root = Path(torch_awft.__file__).parent
    readers = sorted(p.relative_to(root).as_posix() for p in root.rglob("*.py")
                     if calls_torch_load(p))
    assert readers == ["nn/_checkpoint.py"]
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    for read, what in ((load_checkpoint, "training checkpoint"),
                       (load_fmap_checkpoint, "functional-map checkpoint")):
        with pytest.raises(ConfigError, match=re.escape(f"{bad}: cannot read {what}")) as exc:
            read(bad)
        assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: cannot read training checkpoint")):
        start_or_resume(None, out=tmp_path, resume=True, overrides={},
                        load_config=fmap.load_fmap_config, free=fmap._RESUME_FREE,
                        checkpoint="bad.pt", default_out="train_fmap")
