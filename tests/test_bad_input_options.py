"""Bad-input corpus, part B (issue #15): invalid options and CLI misuse.

Every case — Python API, YAML file or command line — ends in one line that names the
parameter, what is allowed and what was received (:class:`ConfigError`; exit status 2 on the
command line), before any work starts, and nothing is written.  The mesh, file-system and cache
kinds are in ``tests/test_bad_input.py``; the generated per-parameter sweep of every options
object is ``tests/test_validation.py``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from torch_awft.errors import ConfigError

TET = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
       np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
ONE_LINE = re.compile(r"^(.+: )?'[\w.\-]+' must be .+, got .+$")


def _precompute(**kw):
    from torch_awft import precompute

    return precompute(TET, **kw)


def _config(**kw):
    from torch_awft import PrecomputeConfig

    return PrecomputeConfig(**kw)


def _layer(**kw):
    from torch_awft.nn.layer import AWFTLayer

    return AWFTLayer(**kw)


def _fmap(**kw):
    from torch_awft.spectral.fmaps import FmapSettings

    return FmapSettings(**kw)


def _ensemble(**kw):
    from torch_awft.apps.segmentation import KMeansEnsemble

    return KMeansEnsemble(**kw)


def _segment(**kw):
    from torch_awft.apps.segmentation import segment_mesh

    return segment_mesh(TET, **kw)


def _saliency(**kw):
    from torch_awft.apps.saliency import detect_salient_points

    return detect_salient_points(TET, **kw)


def _training(**overrides):
    from torch_awft.training.triplet import load_training_config

    return load_training_config(overrides=overrides)


API = [
    ("include_isotropic", _config, {"include_isotropic": "no"}),
    ("k", _config, {"k": True}),
    ("k", _config, {"k": 2.5}),
    ("alphas", _config, {"alphas": ["abc"]}),
    ("alphas", _config, {"alphas": {"a": 1}}),
    ("sigma", _config, {"sigma": math.nan}),
    ("sigma", _precompute, {"sigma": math.nan}),
    ("smoothing", _precompute, {"smoothing": -1}),
    ("jobs", _precompute, {"jobs": -1}),
    ("k", _precompute, {"k": 2.5}),
    ("include_isotropic", _precompute, {"include_isotropic": "yes"}),
    ("taus", _layer, {"taus": []}),
    ("normalize", _layer, {"normalize": "no"}),
    ("k", _fmap, {"k": 0}),
    ("jobs", _ensemble, {"jobs": 0}),
    ("n_segments", _segment, {"n_segments": 0}),
    ("jobs", _segment, {"n_segments": 2, "jobs": -1}),
    ("level", _saliency, {"level": 1.5}),
    ("setting", _saliency, {"setting": "awft3"}),
    ("train.lr", _training, {"train.lr": -1.0}),
    ("k", _training, {"k": 2.5}),
    ("head.log_input", _training, {"head.log_input": "no"}),
]


@pytest.mark.parametrize("param, make, kw", API,
                         ids=[f"api-{make.__name__[1:]}-{p}={kw[p]!r}" for p, make, kw in API])
def test_api_rejects_invalid_option(param, make, kw):
    with pytest.raises(ConfigError) as info:
        make(**kw)
    msg = str(info.value)
    assert ONE_LINE.match(msg), msg
    assert f"'{param}' must be" in msg and f"got {kw[param]!r}" in msg


YAML = [
    ("include_isotropic", {"include_isotropic": "no"}),
    ("k", {"k": True}),
    ("k", {"k": 2.5}),
    ("alphas", {"alphas": ["abc"]}),
    ("alphas", {"alphas": {"a": 1}}),
    ("sigma", {"sigma": math.nan}),
    ("frames", {"frames": "refrence"}),
]


@pytest.mark.parametrize("param, data", YAML, ids=[f"yaml-{p}={d[p]!r}" for p, d in YAML])
def test_yaml_rejects_invalid_option(tmp_path, param, data):
    from torch_awft import load_config

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: '{param}' must be") and "\n" not in msg


def test_yaml_unknown_key_names_the_allowed_ones(tmp_path):
    from torch_awft import load_config

    path = tmp_path / "bad.yaml"
    path.write_text("alpha: [100]\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['alpha'\]; allowed: \["):
        load_config(path)


def test_training_yaml_fractions_and_fmap_shape_ranges(tmp_path):
    import torch_awft.training.fmap as tf
    from torch_awft.training.triplet import load_training_config

    path = tmp_path / "t.yaml"
    path.write_text("train:\n  hard: {descriptor: 2.0}\n")
    with pytest.raises(ConfigError, match=r"'train.hard' must be a mapping .*, got \{'descriptor"):
        load_training_config(path)
    path.write_text("shapes:\n  train: 5-2\n")
    with pytest.raises(ConfigError, match=r"'shapes.train' must be 'a-b' with a <= b"):
        tf.load_fmap_config(path)


# --------------------------------------------------------------------------------------------
# The command line: exit status 2, one line on stderr, nothing written
# --------------------------------------------------------------------------------------------


@pytest.fixture
def mesh_file(tmp_path):
    import trimesh

    path = tmp_path / "m.off"
    trimesh.Trimesh(*TET, process=False).export(path)
    return path


def _run(capsys, argv):
    from torch_awft.cli.main import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    return rc, capsys.readouterr().err


CLI = [
    ("precompute --jobs -1", ["precompute", "{mesh}", "--jobs", "-1", "--cache", "{out}"],
     "'--jobs' must be an int in [1, inf), got -1"),
    ("precompute --k 0", ["precompute", "{mesh}", "--k", "0", "--cache", "{out}"],
     "'--k' must be an int in [1, inf) or None, got 0"),
    ("precompute --workers 0", ["precompute", "{mesh}", "--workers", "0", "--cache", "{out}"],
     "'--workers' must be an int in [1, inf) or None, got 0"),
    ("describe --jobs 0", ["describe", "{mesh}", "--preset", "hks", "--jobs", "0", "--out",
                           "{out}"], "'--jobs' must be an int in [1, inf), got 0"),
    ("segment --segments 0", ["segment", "{mesh}", "--segments", "0", "--out", "{out}"],
     "'--segments' must be an int in [1, inf) or None, got 0"),
    ("segment --runs 0", ["segment", "{mesh}", "--segments", "2", "--runs", "0", "--out",
                          "{out}"], "'--runs' must be an int in [1, inf), got 0"),
    ("saliency --final-threshold 1.5", ["saliency", "{mesh}", "--final-threshold", "1.5",
                                        "--out", "{out}"],
     "'--final-threshold' must be a number in [0, 1), got 1.5"),
    ("saliency --nms-radius -1", ["saliency", "{mesh}", "--nms-radius", "-1", "--out", "{out}"],
     "'--nms-radius' must be a number in (0, inf) or None, got -1.0"),
    ("evaluate --fmap-k 0", ["evaluate", "--fmap-k", "0", "--out", "{out}"],
     "'--fmap-k' must be an int in [1, inf), got 0"),
    ("evaluate --limit-pairs 0", ["evaluate", "--limit-pairs", "0", "--out", "{out}"],
     "'--limit-pairs' must be an int in [1, inf) or None, got 0"),
    ("evaluate --zoomout-samples 0", ["evaluate", "--zoomout-samples", "0", "--out", "{out}"],
     "'--zoomout-samples' must be an int in [1, inf) or None, got 0"),
    ("match --zoomout-samples 0", ["match", "{mesh}", "{mesh}", "--zoomout-samples", "0",
                                   "--out", "{out}"],
     "'--zoomout-samples' must be an int in [1, inf) or None, got 0"),
    ("match --zoomout-feature-weight -1", ["match", "{mesh}", "{mesh}",
                                           "--zoomout-feature-weight", "-1", "--out", "{out}"],
     "'--zoomout-feature-weight' must be a number in [0, inf), got -1.0"),
    ("precompute --config (include_isotropic: no)",
     ["precompute", "{mesh}", "--config", "{yaml}", "--cache", "{out}"],
     "'include_isotropic' must be a bool (true or false), got 'no'"),
]


@pytest.mark.parametrize("argv, expected", [c[1:] for c in CLI], ids=[c[0] for c in CLI])
def test_cli_rejects_invalid_option_before_work(capsys, tmp_path, mesh_file, argv, expected):
    out = tmp_path / "out"
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text('include_isotropic: "no"\n')
    argv = [a.format(mesh=mesh_file, out=out, yaml=bad_yaml) for a in argv]
    rc, err = _run(capsys, argv)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], err
    assert not out.exists() or not any(out.iterdir())  # nothing written


ARGPARSE = [
    ("precompute --k 2.5", ["precompute", "{mesh}", "--k", "2.5"],
     "torch-awft precompute: error: argument --k: invalid int value: '2.5'"),
    ("describe --preset bogus", ["describe", "{mesh}", "--preset", "bogus", "--out", "{out}"],
     "torch-awft describe: error: argument --preset: invalid choice: 'bogus'"),
    ("precompute --bogus", ["precompute", "{mesh}", "--bogus"],
     "torch-awft precompute: error: unrecognized arguments: --bogus"),
    ("segment --mode fast", ["segment", "{mesh}", "--segments", "2", "--mode", "fast"],
     "torch-awft segment: error: argument --mode: invalid choice: 'fast'"),
]


@pytest.mark.parametrize("argv, expected", [c[1:] for c in ARGPARSE],
                         ids=[c[0] for c in ARGPARSE])
def test_cli_misuse_shows_the_subcommand_usage(capsys, tmp_path, mesh_file, argv, expected):
    out = tmp_path / "out"
    rc, err = _run(capsys, [a.format(mesh=mesh_file, out=out) for a in argv])
    assert rc == 2
    sub = expected.split(":")[0]
    assert re.search(rf"^usage: {sub}", err, re.M), err
    assert expected in err
    assert not out.exists()


def test_train_cli_rejects_invalid_yaml_in_one_line(capsys, tmp_path):
    from torch_awft.training.triplet import main

    path = tmp_path / "bad.yaml"
    path.write_text("k: true\n")
    out = tmp_path / "run"
    rc = main(["--config", str(path), "--out", str(out), "--no-progress", "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and f"{path}: 'k' must be an int in [1, inf) or None, got True" in err[0]
    assert not Path(out).exists()
