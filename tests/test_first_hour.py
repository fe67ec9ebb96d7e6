"""The first hour of a new user (issue #15 item 10): the README quick start runs as pasted,
``load_mesh`` takes what ``precompute`` takes, PyG batches are split or refused, read-only
arrays collate silently, and the CLI explains itself."""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import torch_awft
from torch_awft import load_mesh, precompute
from torch_awft.geometry.bases import MissingOperatorError, OperatorConfig, find_operator

ROOT = Path(__file__).resolve().parents[1]


def test_readme_quick_start_runs_as_pasted(tmp_path, monkeypatch, meshes):
    """The README's Python block, on a small mesh written as ``tr_reg_000.ply``."""
    import trimesh

    text = (ROOT / "README.md").read_text()
    block = text.split("## Quick start (Python)", 1)[1].split("```python", 1)[1].split("```")[0]
    v, f = meshes.bumpy_torus()
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "tr_reg_000.ply")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, "README quick start", "exec"), scope)  # noqa: S102
    assert scope["desc"].shape == (len(v), 80)
    assert scope["out"].shape == (len(v), 2 * 9)
    assert scope["f"].grad is not None


def test_typed_angles_match_exact_operators():
    have = [OperatorConfig(0.0, 0.0), OperatorConfig(100.0, 0.785), OperatorConfig(100.0, 1.571)]
    assert find_operator(have, 100, math.pi / 4) == 1
    assert find_operator(have, 100.0, math.pi / 2) == 2
    assert find_operator(have, 0, 1.0) == 0  # alpha = 0 is the isotropic operator
    exact = [OperatorConfig(100.0, math.pi / 4)]
    assert find_operator(exact, 100, 0.785) == 0  # and the other way round
    with pytest.raises(MissingOperatorError) as info:
        find_operator(exact, 100, 0.7)  # 0.7 is not π/4 to one decimal
    msg = str(info.value)
    assert "nearest: (alpha=100, theta=0.785398 rad = 45 deg)" in msg and "\n" not in msg
    assert isinstance(info.value, KeyError) and isinstance(info.value, torch_awft.ConfigError)
    with pytest.raises(MissingOperatorError):  # the precision of 1e-9 for full-length floats
        find_operator([OperatorConfig(100.0, math.pi / 4 + 1e-6)], 100, math.pi / 4)


def test_load_mesh_takes_what_precompute_takes(meshes):
    v, f = meshes.bumpy_torus(8, 6)
    m = load_mesh((v, f))
    assert m.n_vertices == len(v)
    assert load_mesh(m) is m
    assert load_mesh([v, f]).n_faces == len(f)
    b = precompute((v, f), alphas=[], thetas=[], k=5)
    assert b.n_vertices == len(v)


class _FakeBatch:
    """Duck-typed PyG ``Batch``: merged ``pos``, offset ``face`` (3, F), ``batch`` ids."""

    def __init__(self, meshes):
        self.pos = np.concatenate([v for v, _ in meshes])
        offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
        self.face = np.concatenate([f + o for (_, f), o in zip(meshes, offsets, strict=True)]).T
        self.batch = np.concatenate([np.full(len(v), i) for i, (v, _) in enumerate(meshes)])
        self.num_graphs = len(meshes)


def test_from_pyg_refuses_a_batch_and_from_pyg_batch_splits_it(meshes):
    from torch_awft.errors import MeshError
    from torch_awft.nn.pyg import from_pyg, from_pyg_batch

    a, b = meshes.bumpy_torus(8, 6), meshes.bumpy_torus(10, 6)
    batch = _FakeBatch([a, b])
    with pytest.raises(MeshError, match="a batch of 2 graphs"):
        from_pyg(batch)
    parts = from_pyg_batch(batch)
    assert len(parts) == 2
    for (v, f), (v0, f0) in zip(parts, [a, b], strict=True):
        np.testing.assert_array_equal(v, v0)
        np.testing.assert_array_equal(f, f0)
    one = _FakeBatch([a])
    np.testing.assert_array_equal(from_pyg(one)[1], a[1])


def test_collate_functions_on_read_only_arrays_does_not_warn():
    # torch warns once per process, so a fresh interpreter sees the first (and only) warning
    code = (
        "import warnings, numpy as np\n"
        "warnings.simplefilter('error')\n"
        "from torch_awft.nn.layer import collate_functions\n"
        "a = np.ones((5, 2)); a.flags.writeable = False\n"
        "print(tuple(collate_functions([a, a[:3]]).shape))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "(2, 5, 2)"


# --------------------------------------------------------------------------------------------
# The CLI explains itself
# --------------------------------------------------------------------------------------------


def _walk(parser, name):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _walk(sub, f"{name} {sub_name}")
        else:
            yield name, action


def _all_actions():
    from torch_awft.cli.main import build_parser
    from torch_awft.cli.train_triplet import build_parser as train_parser

    yield from _walk(build_parser(), "torch-awft")
    yield from _walk(train_parser("torch-awft train"), "torch-awft train")


def test_every_cli_option_has_a_help_string():
    missing = [f"{name} {a.option_strings or a.dest}" for name, a in _all_actions()
               if not a.help or a.help == argparse.SUPPRESS]
    assert not missing, missing


def _cli(capsys, *args):
    """``torch-awft ARGS`` in this process: (exit status, stdout, stderr)."""
    from torch_awft.cli.main import main

    try:
        rc = main(list(args))
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_version_and_train_help_and_unknown_option(capsys):
    rc, out, _ = _cli(capsys, "--version")
    assert rc == 0 and out.strip() == f"torch-awft {torch_awft.__version__}"
    rc, out, _ = _cli(capsys, "train", "--help")
    assert rc == 0 and out.startswith("usage: torch-awft train")
    rc, _, err = _cli(capsys, "precompute", "m.off", "--bogus")
    assert rc == 2
    assert re.search(r"^usage: torch-awft precompute", err, re.M), err
    assert "torch-awft precompute: error: unrecognized arguments: --bogus" in err
