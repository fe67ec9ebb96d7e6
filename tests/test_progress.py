"""Feedback on long work (issue #15 item 9): progress per operator / ensemble run / solver
phase, cache misses and estimates announced, non-convergence at WARNING, Dask quiet."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from torch_awft import _progress
from torch_awft.geometry import precompute as P

TET = (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
       np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))


def _sphere():
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=2)
    return np.array(tm.vertices), np.array(tm.faces)


def _steps(caplog):
    return [r for r in caplog.records if getattr(r, "step", False)]


def test_precompute_announces_a_cache_miss_and_reports_each_operator(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    P.precompute(_sphere(), alphas=[100.0], thetas=[0.0, 1.0], k=8, cache=tmp_path)
    text = caplog.text
    assert "cache miss: computing 3 operators x K=8 (N=162; roughly" in text
    steps = _steps(caplog)
    assert [r.getMessage().split(": ")[-1].split(",")[0] for r in steps] == [
        "1 of 3 operators", "2 of 3 operators", "3 of 3 operators"]
    caplog.clear()
    P.precompute(_sphere(), alphas=[100.0], thetas=[0.0, 1.0], k=8, cache=tmp_path)
    assert "cache miss" not in caplog.text and not _steps(caplog)  # served from the cache


def test_a_large_mesh_gets_its_estimate_as_a_warning(monkeypatch, caplog):
    monkeypatch.setattr(_progress, "LARGE_MESH", 100)
    caplog.set_level(logging.WARNING)
    P.precompute(_sphere(), alphas=[], thetas=[], k=8)
    warn = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warn) == 1 and "no cache: computing 1 operators x K=8 (N=162; roughly" in \
        warn[0].getMessage()


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_serial_collection_reports_each_operator(tmp_path, caplog, jobs):
    """The CLI's describe/precompute path (``client="serial"``) with one process said nothing
    between the estimate and the cache entry: one step line per operator either way, and the
    estimate says on how many workers it counts."""
    import trimesh

    from torch_awft.geometry.config import PrecomputeConfig
    from torch_awft.parallel.collection import precompute_collection

    path = tmp_path / "sphere.ply"
    trimesh.Trimesh(*_sphere(), process=False).export(path)
    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    config = PrecomputeConfig(alphas=(100.0,), thetas_deg=(0.0, 90.0), k=8)
    report = precompute_collection([str(path)], tmp_path / "cache", config, client="serial",
                                   manifest=False, jobs=jobs)
    assert [r.status for r in report.records] == ["done"]
    assert [r.getMessage().split(": ")[-1].split(",")[0] for r in _steps(caplog)] == [
        "1 of 3 operators", "2 of 3 operators", "3 of 3 operators"]
    on = "one core" if jobs == 1 else "2 workers"
    assert f"cache miss: computing 3 operators x K=8 (N=162; roughly 1 s, 1 MB on {on})" \
        in caplog.text


def test_estimate_grows_with_the_mesh():
    s1, b1 = _progress.estimate_precompute(6890, 9, 200)
    s2, b2 = _progress.estimate_precompute(200_000, 9, 200)
    assert 5 < s1 < 120 and s2 > 20 * s1 and 1e9 < b2 < 1e10
    assert _progress.format_estimate(3600, 2.3e9) == "roughly 60 min, 2.3 GB"
    # two workers: nine operators in five rounds, two working sets at once
    s3, b3 = _progress.estimate_precompute(200_000, 9, 200, workers=2)
    assert s3 == s2 * 5 / 9 and b2 < b3 < 2 * b2
    assert _progress.estimate_precompute(200_000, 9, 200, workers=50) == \
        _progress.estimate_precompute(200_000, 9, 200, workers=9)
    assert _progress.format_estimate(0.2, 1e5) == "roughly 1 s, 1 MB"
    # the workers the estimate and the announcement count: never more than the operators
    assert [_progress.operators_in_flight(w, 9) for w in (0, 1, 2, 50)] == [1, 1, 2, 9]
    assert _progress.operators_in_flight(4, 1) == 1


def test_steps_draw_bars_only_inside_progress_bars(caplog):
    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    calls = []

    def factory(iterable, **kw):
        calls.append(kw)
        return iterable

    assert list(_progress.steps(range(3), desc="x", unit="run")) == [0, 1, 2]
    assert not calls and len(_steps(caplog)) == 3
    with _progress.progress_bars(factory):
        list(_progress.steps(iter(range(2)), total=2, desc="y", unit="run"))
    assert calls == [{"total": 2, "desc": "y", "unit": "run"}]
    list(_progress.steps(range(1)))
    assert len(calls) == 1  # the factory is gone after the block


def test_ensemble_reports_each_run(caplog):
    from torch_awft.apps.segmentation import KMeansEnsemble

    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    x = np.random.default_rng(0).standard_normal((30, 4))
    KMeansEnsemble(n_runs=4, max_iter=5)(x, 2, np.random.SeedSequence(0))
    msgs = [r.getMessage() for r in _steps(caplog)]
    assert msgs[-1].startswith("k-means ensemble: 4 of 4 runs")


def test_solver_iteration_cap_is_a_warning(caplog):
    from torch_awft.apps.segmentation import consensus_segmentation

    caplog.set_level(logging.INFO)
    x = np.random.default_rng(0).standard_normal((40, 3))
    res = consensus_segmentation(x, 3, max_iter=1)
    assert not res.converged
    warn = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert any("did not converge: max_iter=1 reached" in r.getMessage() for r in warn)
    assert "consensus solver on" in caplog.text  # the solver phase is announced


def test_cli_shows_phases_unless_quiet(tmp_path, caplog, monkeypatch):
    import trimesh

    from torch_awft.cli.main import main

    path = tmp_path / "s.off"
    trimesh.Trimesh(*_sphere(), process=False).export(path)
    prog = logging.getLogger("torch_awft.progress")
    monkeypatch.setattr(prog, "level", logging.NOTSET)
    monkeypatch.setattr(logging.getLogger(), "level", logging.WARNING)  # as in a plain run
    caplog.handler.setLevel(logging.INFO)
    assert main(["precompute", str(path), "--k", "6", "--cache", str(tmp_path / "c")]) == 0
    assert "s.off: cache miss: computing 9 operators x K=6" in caplog.text
    assert not _steps(caplog)  # per-operator lines only with -v off a terminal
    caplog.clear()
    monkeypatch.setattr(prog, "level", logging.NOTSET)
    assert main(["-q", "precompute", str(path), "--k", "6", "--cache", str(tmp_path / "d")]) == 0
    assert "cache miss" not in caplog.text


@pytest.mark.parametrize("verbose, quiet", [(0, True), (2, False)])
def test_dask_info_lines_only_with_vv(monkeypatch, verbose, quiet):
    pytest.importorskip("distributed")
    import importlib

    from torch_awft.parallel import cluster

    cli = importlib.import_module("torch_awft.cli.main")

    monkeypatch.delenv("DASK_LOGGING__DISTRIBUTED", raising=False)
    sched = logging.getLogger("distributed.scheduler")
    monkeypatch.setattr(sched, "level", logging.INFO)
    monkeypatch.setattr(logging.getLogger("distributed"), "level", logging.INFO)  # Dask's own
    root = logging.getLogger()
    monkeypatch.setattr(root, "level", logging.WARNING - 10 * verbose)
    if quiet:
        cli._quiet_dask(logging.WARNING)
        import os

        assert os.environ["DASK_LOGGING__DISTRIBUTED"] == "warning"  # the workers inherit it
        assert sched.level == logging.WARNING
        assert cluster._dask_log_level() == logging.ERROR
    else:
        assert cluster._dask_log_level() is False  # -vv: Dask's own lines are shown


def test_a_large_mesh_announces_each_long_stage(monkeypatch, tmp_path, caplog):
    """Issue #16 item 4: a 200k-vertex describe said nothing for minutes after the estimate;
    each long stage (operators, eigen-solves, cache entry, functions, transform) is announced."""
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.descriptors import DescriptorPreset, compute_descriptor

    monkeypatch.setattr(_progress, "LARGE_MESH", 100)
    caplog.set_level(logging.INFO, logger="torch_awft.progress")
    preset = DescriptorPreset("tiny", slots=((0.0, 0.0), (100.0, 0.0)),
                              functions=("Constant", "ShapeIndex"), taus=(0.01,), k=8)
    mesh = load_mesh(*_sphere())
    compute_descriptor(mesh, preset, cache=tmp_path)
    phases = [r.getMessage().split(": ", 1)[1] for r in caplog.records
              if not getattr(r, "step", False) and r.levelno == logging.INFO]
    expected = ["curvature, frames and 2 stiffness matrices", "2 eigen-solves, K=8",
                "writing the cache entry", "input functions (Constant, ShapeIndex)",
                "tiny transform, 2 operators x 2 functions x 1 scales on N=162, K=8"]
    assert [next((i for i, p in enumerate(phases) if p.startswith(e)), None)
            for e in expected] == sorted(range(len(expected)))  # all there, in this order
    assert len(_steps(caplog)) == 2  # and one line per eigen-solve
    caplog.clear()
    monkeypatch.setattr(_progress, "LARGE_MESH", 10_000)
    compute_descriptor(load_mesh(*_sphere()), preset, cache=tmp_path / "small")
    assert "eigen-solves, K=8" not in caplog.text and "transform" not in caplog.text
