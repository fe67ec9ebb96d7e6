"""Fault tests of precompute_collection (issue 15, items 1 and 3): byte-identical meshes on a
real 2-worker LocalCluster, a truncated cache entry behind the manifest, a mesh edited in place
with the same size and mtime, and two runs sharing one manifest."""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh

from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.parallel.collection import local_client, precompute_collection

pytest.importorskip("distributed")

CONFIG = PrecomputeConfig(alphas=(100.0,), thetas_deg=(0.0, 90.0), k=10)  # 3 operators
N_OPS = 3


def _write(meshes, path: Path, i: int = 0, subdivisions: int = 2) -> str:
    v, f = meshes.bumpy_ellipsoid(i, subdivisions)
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(path)
    return str(path)


@pytest.fixture(scope="module")
def cluster():
    client, cluster = local_client(2)
    yield client
    client.close()
    cluster.close()


@pytest.mark.parametrize("repeat", range(6))
def test_identical_meshes_share_one_computation_and_are_both_served(cluster, tmp_path,
                                                                     repeat, meshes):
    """PSB 243/251: two byte-identical files (and a third copy) in one collection."""
    from distributed import get_task_stream

    first = _write(meshes, tmp_path / "a" / "shape.ply", repeat)
    copies = [str(tmp_path / "b" / "shape.ply"), str(tmp_path / "c" / "other.ply")]
    for c in copies:
        Path(c).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(first, c)
    other = _write(meshes, tmp_path / "d" / "different.ply", repeat + 7)
    items = [first, copies[0], other, copies[1]]
    with get_task_stream(cluster) as ts:
        report = precompute_collection(items, tmp_path / "cache", CONFIG, client=cluster)
    assert not report.failed, report.errors
    assert [r.name for r in report.records] == items
    assert set(report.computed) == set(items)  # computed in this run, all four served
    keys = {r.name: r.key for r in report.records}
    assert keys[first] == keys[copies[0]] == keys[copies[1]] != keys[other]
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    eigen = [t for t in ts.data if str(t["key"]).startswith("awft-eigen-")]
    assert len(eigen) == 2 * N_OPS, "one eigen-solve per operator and distinct shape"
    followers = [r for r in report.records if r.same_as]
    group = {first, *copies}
    (leader,) = {r.same_as for r in followers}  # whichever copy was prepared first
    assert len(followers) == 2 and leader in group
    assert {r.name for r in followers} == group - {leader} and not report[leader].same_as
    shapes = json.loads(report.manifest.read_text())["shapes"]
    assert all(shapes[p]["status"] == "done" for p in items)
    for p in items:  # every shape is served from its (shared) entry
        assert BasesCache(tmp_path / "cache").load(keys[p], CONFIG.k) is not None


def test_identical_meshes_in_one_serial_collection(tmp_path, meshes):
    first = _write(meshes, tmp_path / "a" / "s.ply")
    second = tmp_path / "b" / "s.ply"
    second.parent.mkdir()
    shutil.copyfile(first, second)
    report = precompute_collection([first, str(second)], tmp_path / "cache", CONFIG,
                                   client="serial")
    assert not report.failed
    assert report[first].status == "done" and report[str(second)].status == "done"
    assert report[str(second)].same_as == first
    assert report[first].key == report[str(second)].key


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("damage", ["truncated", "deleted", "garbage"])
def test_damaged_entry_behind_the_manifest_is_recomputed(tmp_path, damage, meshes):
    paths = [_write(meshes, tmp_path / "m" / f"s{i}.ply", i) for i in range(2)]
    report = precompute_collection(paths, tmp_path / "cache", CONFIG, client="serial")
    assert sorted(report.computed) == sorted(paths)
    entry = BasesCache(tmp_path / "cache").path(report[paths[0]].key)
    if damage == "truncated":
        _truncate(entry)
    elif damage == "deleted":
        entry.unlink()
    else:  # right structure and key, wrong values: Φ scaled, no longer A-orthonormal
        with np.load(entry) as z:
            arrays = dict(z)
        arrays["evecs"] = arrays["evecs"] * 4.0
        with open(entry, "wb") as fh:
            np.savez(fh, **arrays)
    with pytest.warns(UserWarning) if damage != "deleted" else _nothing():
        again = precompute_collection(paths, tmp_path / "cache", CONFIG, client="serial")
    assert again[paths[0]].status == "done", "a damaged entry must not be reported cached"
    assert again[paths[1]].status == "cached"
    assert BasesCache(tmp_path / "cache").load(report[paths[0]].key, CONFIG.k) is not None
    shapes = json.loads(again.manifest.read_text())["shapes"]
    assert shapes[paths[0]]["status"] == "done" and shapes[paths[1]]["status"] == "cached"


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_mesh_edited_in_place_with_same_size_and_mtime_is_recomputed(tmp_path):
    path = tmp_path / "s.off"
    s = trimesh.creation.icosphere(subdivisions=2)
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(path)
    first = precompute_collection([str(path)], tmp_path / "cache", CONFIG, client="serial")
    st = path.stat()
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    # swap two vertex lines: same bytes count, another mesh
    lines[2], lines[3] = lines[3], lines[2]
    path.write_text("".join(lines))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    again = precompute_collection([str(path)], tmp_path / "cache", CONFIG, client="serial")
    assert again.records[0].status == "done"
    assert again.records[0].key != first.records[0].key


def test_two_runs_sharing_one_manifest_keep_each_others_records(tmp_path, meshes):
    paths = [_write(meshes, tmp_path / "m" / f"s{i}.ply", i) for i in range(4)]
    manifest = tmp_path / "shared.json"
    errors: list[BaseException] = []

    def run(part: list[str]) -> None:
        try:
            precompute_collection(part, tmp_path / "cache", CONFIG, client="serial",
                                  manifest=manifest, manifest_interval=0.0)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(paths[i::2],)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    shapes = json.loads(manifest.read_text())["shapes"]
    assert set(shapes) == set(paths)
    assert json.loads(manifest.read_text())["counts"]["done"] == 4
    again = precompute_collection(paths, tmp_path / "cache", CONFIG, client="serial",
                                  manifest=manifest)
    assert sorted(again.cached) == sorted(paths)


def test_cli_precompute_with_scheduler_none_honours_the_manifest(tmp_path, capsys, meshes):
    from torch_awft.cli.main import main

    paths = [_write(meshes, tmp_path / "m" / f"s{i}.ply", i) for i in range(2)]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("precompute:\n  alphas: [100]\n  thetas_deg: [0]\n  k: 6\n")
    manifest = tmp_path / "run.json"
    argv = ["precompute", *paths, "--config", str(cfg), "--cache", str(tmp_path / "cache"),
            "--scheduler", "none", "--manifest", str(manifest)]
    assert main(argv) == 0
    doc = json.loads(manifest.read_text())
    assert doc["counts"] == {"done": 2, "cached": 0, "failed": 0}
    assert set(doc["shapes"]) == {str(Path(p).absolute()) for p in paths}
    capsys.readouterr()
    _truncate(next((tmp_path / "cache").glob("*.npz")))
    with pytest.warns(UserWarning, match="corrupt"):
        assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count(": cached") == 1 and out.count(": computed") == 1
    assert main(["precompute", paths[0], "--config", str(cfg), "--manifest",
                 str(tmp_path / "x.json")]) == 2
    assert "--manifest needs --cache" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_structure_verification_still_catches_a_truncated_entry(tmp_path, meshes):
    paths = [_write(meshes, tmp_path / "m" / f"s{i}.ply", i) for i in range(2)]
    report = precompute_collection(paths, tmp_path / "cache", CONFIG, client="serial")
    cache = BasesCache(tmp_path / "cache")
    assert all(cache.probe(r.key, CONFIG.k, r.n_vertices) for r in report.records)
    _truncate(cache.path(report[paths[0]].key))
    assert not cache.probe(report[paths[0]].key, CONFIG.k)
    again = precompute_collection(paths, tmp_path / "cache", CONFIG, client="serial",
                                  verify="structure")
    assert again[paths[0]].status == "done" and again[paths[1]].status == "cached"
    assert any("corrupt" in w for w in again[paths[0]].warnings)  # the worker's read said so


def test_cli_describe_with_scheduler_none_honours_the_manifest(tmp_path, capsys, meshes):
    from torch_awft.cli.main import main

    paths = [_write(meshes, tmp_path / "m" / f"s{i}.ply", i, subdivisions=3) for i in range(2)]
    manifest = tmp_path / "run.json"
    argv = ["describe", *paths, "--preset", "hks", "--cache", str(tmp_path / "cache"),
            "--out", str(tmp_path / "O"), "--scheduler", "none", "--manifest", str(manifest)]
    assert main(argv) == 0
    assert json.loads(manifest.read_text())["counts"] == {"done": 2, "cached": 0, "failed": 0}
    first = {p: np.load(tmp_path / "O" / f"{Path(p).stem}.npy") for p in paths}
    assert main(argv) == 0
    assert json.loads(manifest.read_text())["counts"]["cached"] == 2
    for p in paths:
        np.testing.assert_array_equal(np.load(tmp_path / "O" / f"{Path(p).stem}.npy"),
                                      first[p])


def test_cli_evaluate_with_scheduler_none_honours_the_manifest(tmp_path, capsys, meshes):
    from torch_awft.cli.main import main

    for i in range(2):
        _write(meshes, tmp_path / "ds" / f"s{i}.ply", i, subdivisions=3)
        (tmp_path / "ds" / f"s{i}.vts").write_text("\n".join(map(str, range(1, 643))) + "\n")
    manifest = tmp_path / "run.json"
    argv = ["evaluate", "--dataset", str(tmp_path / "ds"), "--methods", "hks",
            "--limit-pairs", "1", "--geodesic", "dijkstra", "--cache", str(tmp_path / "cache"),
            "--out", str(tmp_path / "R"), "--scheduler", "none", "--manifest", str(manifest)]
    assert main(argv) == 0, capsys.readouterr().err
    assert json.loads(manifest.read_text())["counts"] == {"done": 2, "cached": 0, "failed": 0}
    assert "bases (aligned frames): 2 shapes: 2 computed" in capsys.readouterr().err
