"""precompute_collection on a 2-worker Dask LocalCluster: serial parity, the manifest and
cache reuse, bad meshes, a worker killed mid-run, Ctrl-C, and the CLI's --scheduler."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from threadpoolctl import threadpool_limits

from torch_awft.cli.main import main
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.parallel.collection import local_client, precompute_collection

pytest.importorskip("distributed")

CONFIG = PrecomputeConfig(alphas=(100.0,), thetas_deg=(0.0, 90.0), k=10)  # 3 operators


def _ellipsoid(i: int, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy ellipsoid, different for each ``i`` (so every shape has its own cache key)."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.array([1.0, 0.6 + 0.05 * i, 0.45])
    v = v * (1 + 0.08 * np.sin((2 + i % 3) * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return v, np.asarray(s.faces)


def _write_shapes(folder: Path, n: int, subdivisions: int = 2) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        v, f = _ellipsoid(i, subdivisions)
        path = folder / f"shape_{i:02d}.ply"
        trimesh.Trimesh(v, f, process=False).export(path)
        paths.append(str(path))
    return paths


def _write_broken(folder: Path) -> str:
    path = folder / "broken.off"  # a single zero-area triangle: MeshError at validation
    path.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n")
    return str(path)


def _serial(paths, config, root: Path):
    """Reference: precompute() shape after shape on one BLAS thread (as the workers run)."""
    with threadpool_limits(1):
        return {p: precompute(p, config=config, cache=root) for p in paths}


def _assert_cache_equals(paths, config, cache_root: Path, reference) -> None:
    cache = BasesCache(cache_root, dtype=config.cache_dtype)
    for p in paths:
        got = precompute(p, config=config, cache=cache)
        assert "cache_path" in got.meta, f"{p} missing from the cache"
        np.testing.assert_array_equal(got.mass, reference[p].mass)
        np.testing.assert_array_equal(got.evals, reference[p].evals)
        np.testing.assert_array_equal(got.evecs, reference[p].evecs)


@pytest.fixture(scope="module")
def cluster():
    client, cluster = local_client(2)
    yield client, cluster
    client.close()
    cluster.close()


def test_parallel_equals_serial_and_rerun_is_served_from_the_cache(cluster, tmp_path):
    client, _ = cluster
    paths = _write_shapes(tmp_path / "meshes", 5)
    reference = _serial(paths, CONFIG, tmp_path / "serial")
    report = precompute_collection(paths, tmp_path / "cache", CONFIG, client=client)
    assert sorted(report.computed) == sorted(paths) and not report.failed
    assert report.n_workers == 2
    _assert_cache_equals(paths, CONFIG, tmp_path / "cache", reference)
    assert not list((tmp_path / "cache").glob(".*.tmp"))

    manifest = json.loads(report.manifest.read_text())
    assert report.manifest.parent == tmp_path / "cache"
    assert manifest["counts"] == {"done": 5, "cached": 0, "failed": 0}
    entry = manifest["shapes"][paths[0]]
    assert entry["key"] == reference[paths[0]].meta["key"]
    assert entry["seconds"]["eigen"] > 0 and entry["n_vertices"] == 162

    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.npz")}
    again = precompute_collection(paths, tmp_path / "cache", CONFIG, client=client)
    assert sorted(again.cached) == sorted(paths) and not again.computed
    assert json.loads(again.manifest.read_text())["counts"]["cached"] == 5
    # without the manifest the workers find the entries by key (validated reads)
    third = precompute_collection(paths, tmp_path / "cache", CONFIG, client=client,
                                  manifest=False)
    assert sorted(third.cached) == sorted(paths)
    assert mtimes == {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.npz")}


def test_serial_scheduler_and_mesh_objects_give_the_same_entries(tmp_path):
    meshes = [load_mesh(*_ellipsoid(i), source=f"ellipsoid {i}") for i in range(3)]
    report = precompute_collection(meshes, tmp_path / "cache", CONFIG, client="serial")
    assert report.computed == [f"ellipsoid {i}" for i in range(3)]
    with threadpool_limits(1):
        for m in meshes:
            ref = precompute(m, config=CONFIG)
            got = precompute(m, config=CONFIG, cache=BasesCache(tmp_path / "cache"))
            assert "cache_path" in got.meta
            np.testing.assert_array_equal(got.evals, ref.evals)
            np.testing.assert_array_equal(got.evecs, ref.evecs.astype(np.float32))
    # a changed setting is a different manifest and different entries
    more = precompute_collection(meshes, tmp_path / "cache", CONFIG.replace(k=12),
                                 client="serial")
    assert len(more.computed) == 3 and more.manifest != report.manifest


def test_broken_mesh_is_reported_and_the_rest_finish(cluster, tmp_path):
    client, _ = cluster
    paths = _write_shapes(tmp_path / "meshes", 3)
    broken = _write_broken(tmp_path / "meshes")
    missing = str(tmp_path / "meshes" / "nowhere.ply")
    items = [paths[0], broken, paths[1], missing, paths[2]]
    report = precompute_collection(items, tmp_path / "cache", CONFIG, client=client)
    assert sorted(report.computed) == sorted(paths)
    assert sorted(report.failed) == sorted([broken, missing])
    assert [r.name for r in report.records] == items  # input order
    assert "zero area" in report.errors[broken] and "broken.off" in report.errors[broken]
    assert "nowhere.ply" in report.errors[missing]
    shapes = json.loads(report.manifest.read_text())["shapes"]
    assert shapes[broken]["status"] == "failed" and "zero area" in shapes[broken]["error"]
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 3

    rerun = precompute_collection(items, tmp_path / "cache", CONFIG, client=client)
    assert sorted(rerun.cached) == sorted(paths) and sorted(rerun.failed) == [broken, missing]


def test_worker_killed_mid_run_still_gives_a_complete_valid_cache(tmp_path):
    # bigger shapes (2562 vertices) so that each eigen task runs long enough to be hit
    config = PrecomputeConfig(alphas=(100.0,), thetas_deg=(0.0, 90.0), k=20)
    paths = _write_shapes(tmp_path / "meshes", 3, subdivisions=4)
    client, cluster = local_client(2)
    try:
        pids = client.run(os.getpid)  # worker address -> worker process id
        assert len(pids) == 2 and os.getpid() not in pids.values()
        outcome: dict = {}

        def run() -> None:
            try:
                outcome["report"] = precompute_collection(paths, tmp_path / "cache", config,
                                                          client=client)
            except BaseException as exc:  # pragma: no cover - reported by the assert below
                outcome["error"] = exc

        thread = threading.Thread(target=run)
        thread.start()
        victim = None
        deadline = time.monotonic() + 60
        while victim is None and thread.is_alive() and time.monotonic() < deadline:
            for addr, keys in client.processing().items():
                if addr in pids and any(str(k).startswith("awft-eigen-") for k in keys):
                    victim = addr
                    break
            else:
                time.sleep(0.01)
        assert victim is not None, "no eigen task was seen running"
        alive_at_kill = thread.is_alive()
        os.kill(pids[victim], signal.SIGKILL)
        thread.join(timeout=120)
        assert not thread.is_alive() and "error" not in outcome, outcome.get("error")
        report = outcome["report"]
        assert alive_at_kill  # the kill happened in the middle of the run
        assert sorted(report.computed) == sorted(paths) and not report.failed
        assert pids[victim] not in client.run(os.getpid).values()  # it really died
    finally:
        client.close()
        cluster.close()
    reference = _serial(paths, config, tmp_path / "serial")
    _assert_cache_equals(paths, config, tmp_path / "cache", reference)


def test_interrupt_leaves_a_consistent_cache_and_the_rerun_finishes(cluster, tmp_path):
    client, _ = cluster
    paths = _write_shapes(tmp_path / "meshes", 6)
    seen: list[str] = []

    def stop_after_first(record) -> None:
        seen.append(record.name)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        precompute_collection(paths, tmp_path / "cache", CONFIG, client=client,
                              on_result=stop_after_first)
    assert len(seen) == 1
    cache = BasesCache(tmp_path / "cache")
    entries = list((tmp_path / "cache").glob("*.npz"))
    assert 1 <= len(entries) < len(paths)
    for e in entries:  # every entry on disk is complete and valid
        assert cache.load(e.stem, CONFIG.k) is not None
    manifests = list((tmp_path / "cache").glob("manifest-*.json"))
    assert len(manifests) == 1
    assert set(json.loads(manifests[0].read_text())["shapes"]) == set(seen)

    rest = precompute_collection(paths, tmp_path / "cache", CONFIG, client=client)
    assert not rest.failed and set(rest.cached) >= set(seen)
    assert len(rest.computed) + len(rest.cached) == len(paths)


def test_cli_precompute_and_describe_on_a_scheduler(cluster, tmp_path, capsys):
    _, cl = cluster
    address = cl.scheduler_address
    paths = _write_shapes(tmp_path / "meshes", 2, subdivisions=3)
    broken = _write_broken(tmp_path / "meshes")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("precompute:\n  alphas: [100]\n  thetas_deg: [0]\n  k: 8\n")
    cache = tmp_path / "cache"
    manifest = tmp_path / "run.json"
    argv = ["precompute", *paths, broken, "--config", str(cfg), "--cache", str(cache),
            "--scheduler", address, "--manifest", str(manifest)]
    assert main(argv) == 1
    io = capsys.readouterr()
    assert "broken.off" in io.err and "1 of 3 meshes failed" in io.err
    assert io.out.count(": computed, 2 operators x K=8") == 2
    assert json.loads(manifest.read_text())["counts"] == {"done": 2, "cached": 0, "failed": 1}
    listing = tmp_path / "meshes.txt"
    listing.write_text("# the good ones\n" + "\n".join(paths) + "\n")
    assert main(["precompute", "--mesh-list", str(listing), *argv[4:]]) == 0
    assert capsys.readouterr().out.count(": cached") == 2

    out = tmp_path / "desc"
    rc = main(["describe", *paths, "--preset", "segmentation", "--cache", str(cache),
               "--out", str(out), "--scheduler", address])
    assert rc == 0, capsys.readouterr().err
    for p in paths:
        desc = np.load(out / f"{Path(p).stem}.npy")
        assert desc.shape == (642, 400) and np.isfinite(desc).all()
        assert json.loads((out / f"{Path(p).stem}.json").read_text())["shape"] == [642, 400]


def test_cli_rejects_an_unknown_scheduler(tmp_path, capsys):
    rc = main(["precompute", "x.off", "--cache", str(tmp_path), "--scheduler", "cluster"])
    assert rc == 2 and "--scheduler" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_evaluate_precomputes_the_bases_on_a_scheduler(cluster, tmp_path, capsys):
    _, cl = cluster
    cache = tmp_path / "cache"
    rc = main(["evaluate", "--dataset", "synthetic", "--methods", "hks", "--limit-pairs", "1",
               "--cache", str(cache), "--out", str(tmp_path / "report"),
               "--scheduler", cl.scheduler_address])
    assert rc == 0
    err = capsys.readouterr().err
    assert "bases (aligned frames): 2 shapes: 2 computed" in err
    assert len(list(cache.glob("*.npz"))) == 2
    assert (tmp_path / "report" / "summary.csv").exists()
