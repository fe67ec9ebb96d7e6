"""What a non-editable ``pip install .`` carries: every module, the shipped configs and the
pretrained models, and a ``torch-awft train`` that finds both trainers' shipped configs.

A package-data entry missing from ``pyproject.toml`` (a new data folder, a new file type) or a
sub-package that setuptools would not find passes every other test in a checkout and fails only
after ``pip install .``; these tests fail instead.
"""

from __future__ import annotations

import fnmatch
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torch_awft"


def _package_files() -> set[str]:
    """Every file of the package in the source tree, as ``torch_awft/...`` posix paths."""
    return {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"}


def test_every_package_file_is_a_module_or_declared_package_data():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    setuptools_cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = [f"torch_awft/{pattern}" for pattern in setuptools_cfg["package-data"]["torch_awft"]]
    data = {f for f in _package_files() if not f.endswith(".py")}
    undeclared = sorted(f for f in data if not any(fnmatch.fnmatch(f, p) for p in patterns))
    assert not undeclared, f"package files no package-data pattern ships: {undeclared}"
    # the patterns the README and the CLI rely on match something
    assert any(f.startswith("torch_awft/configs/") for f in data)
    assert any(f.startswith("torch_awft/pretrained/") for f in data)


def test_shipped_configs_mirror_the_checkout_configs():
    """``configs/`` of a checkout and the package's ``torch_awft/configs/`` hold the same files,
    byte for byte (the checkout paths in the docs and the shipped names name one config)."""
    checkout = {p.name: p.read_bytes() for p in (ROOT / "configs").glob("*.yaml")}
    shipped = {p.name: p.read_bytes() for p in (PACKAGE / "configs").glob("*.yaml")}
    assert sorted(checkout) == sorted(shipped)
    assert [name for name in checkout if checkout[name] != shipped[name]] == []


@pytest.mark.parametrize(("argv", "trainer"), [
    (["--config", "train_synthetic", "--epochs", "1"], "triplet"),
    (["--config", "train_faust"], "triplet"),
    (["--config", "train_fmap_synthetic", "--max-minutes", "1"], "fmap"),
    (["--config=train_fmap"], "fmap"),
    (["--export", "best.pt", "--to", "small.pt"], "fmap"),
    (["--config", "no_such_config"], "triplet"),  # whose error lists the shipped configs
])
def test_train_picks_the_trainer_from_the_config(argv, trainer):
    from torch_awft.cli.train import trainer_for

    assert trainer_for(argv) == trainer


def test_train_resume_picks_the_trainer_of_the_run(tmp_path):
    import yaml

    from torch_awft.cli.train import trainer_for
    from torch_awft.geometry.config import read_yaml_mapping

    for name, trainer in (("train_fmap_synthetic", "fmap"), ("train_synthetic", "triplet")):
        out = tmp_path / name
        out.mkdir()
        (out / "config.yaml").write_text(yaml.safe_dump(read_yaml_mapping(name)))
        assert trainer_for(["--resume", "--out", str(out)]) == trainer


def test_train_fmap_config_reaches_the_fmap_trainer(capsys):
    """Before the dispatch the head trainer refused the shipped fmap config ("unknown key
    'input'"); now the fmap trainer's parser answers (``--help`` exits before any work)."""
    from torch_awft.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["train", "--config", "train_fmap_synthetic", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: torch-awft train") and "--max-minutes" in out


def test_train_hands_the_options_to_the_chosen_trainer(monkeypatch):
    """``torch-awft [-q] train ARGS`` calls that trainer's ``main`` with ARGS, ``--quiet`` from
    the top-level ``-q`` and ``--no-progress`` off a terminal (pytest's stderr is no tty)."""
    from torch_awft.cli import train_fmap, train_triplet
    from torch_awft.cli.main import main

    calls = []
    for module in (train_fmap, train_triplet):
        monkeypatch.setattr(module, "main", lambda argv, prog=None, name=module.__name__:
                            calls.append((name.rsplit("_", 1)[1], argv, prog)) or 0)
    assert main(["-q", "train", "--config", "train_synthetic", "--epochs", "1"]) == 0
    assert main(["train", "--", "--config", "train_fmap_synthetic", "--max-minutes", "1"]) == 0
    assert calls == [
        ("triplet", ["--config", "train_synthetic", "--epochs", "1", "--quiet", "--no-progress"],
         "torch-awft train"),
        ("fmap", ["--config", "train_fmap_synthetic", "--max-minutes", "1", "--no-progress"],
         "torch-awft train"),
    ]


@pytest.mark.slow
def test_the_wheel_carries_every_module_config_and_pretrained_model(tmp_path):
    """Build the wheel as ``pip install .`` does (PEP 517 via setuptools, no isolation: the
    build needs no network) from a copy of the sources, so that no ``build/`` folder is left
    in the checkout and no stale ``build/lib`` of an earlier build leaks into the wheel."""
    pytest.importorskip("setuptools")
    pytest.importorskip("pip")
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(PACKAGE, src / "torch_awft",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "--no-index", "-q", "-w", str(tmp_path / "dist"),
                          str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    (wheel,) = (tmp_path / "dist").glob("torch_awft-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        entry_points = next(zf.read(n).decode() for n in names
                            if n.endswith(".dist-info/entry_points.txt"))
    in_wheel = {n for n in names if n.startswith("torch_awft/")}
    missing = sorted(_package_files() - in_wheel)
    assert not missing, f"files of torch_awft/ the wheel leaves out: {missing}"
    assert not sorted(in_wheel - _package_files()), "the wheel carries files not in the source"
    assert "torch-awft = torch_awft.cli:main" in entry_points
