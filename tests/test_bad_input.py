"""Bad-input corpus (issue 15): every bad or unlucky input gives a one-line ``error:`` (exit 2
when found before any computation, 1 when some meshes failed and the others went on) or the
documented recovery, and nothing is written or overwritten.

Covered here: output and cache folders that are files, under a file, read-only or virtual
(``/proc``, ``/sys``) for every command that writes; outputs of one run that share a name;
unknown datasets, methods and pipelines; missing, corrupt and foreign checkpoints; an
unreachable scheduler; the broken mesh files of the mesh tests; a cache entry that is a folder;
an unwritable output among good ones; a corrupt manifest; bases of another shape.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from torch_awft.cli.main import main
from torch_awft.errors import ConfigError
from torch_awft.geometry.bases import SpectralBases
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.nn.descriptors import compute_descriptor

CFG = "precompute:\n  alphas: [100]\n  thetas_deg: [0]\n  k: 6\n"


def _mesh(meshes, path: Path, i: int = 0, subdivisions: int = 3) -> str:
    v, f = meshes.bumpy_ellipsoid(i, subdivisions)
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(v, f, process=False).export(path)
    return str(path)


def _tree(root: Path) -> dict[str, tuple]:
    """Every file and folder under ``root``: (kind, size, mtime, sha256) by relative path."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_dir():
            out[str(p.relative_to(root))] = ("dir",)
        else:
            st = p.stat()
            out[str(p.relative_to(root))] = ("file", st.st_size, st.st_mtime_ns,
                                             hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def _errors(err: str) -> list[str]:
    """The ``error:`` lines of stderr (progress bars redraw with carriage returns)."""
    assert "Traceback" not in err, err
    lines = err.replace("\r", "\n").splitlines()
    return [ln[ln.index("error:"):] for ln in lines if "error:" in ln]


def _assert_one_line(err: str, *needles: str) -> None:
    lines = _errors(err)
    assert lines, f"no error line in {err!r}"
    assert any(all(n in ln for n in needles) for ln in lines), (needles, lines)


@pytest.fixture
def work(tmp_path, monkeypatch, meshes):
    """A folder with one good mesh and a config; cwd there; an untouched snapshot taker."""
    monkeypatch.chdir(tmp_path)
    _mesh(meshes, tmp_path / "meshes" / "good.ply")
    (tmp_path / "cfg.yaml").write_text(CFG)
    (tmp_path / "afile").write_text("precious\n")
    return tmp_path


# --------------------------------------------------------------------- folders (rc 2, nothing)

_WRITERS = {
    "describe": ["describe", "meshes/good.ply", "--preset", "hks"],
    "saliency": ["saliency", "meshes/good.ply", "--k", "20"],
    "segment": ["segment", "meshes/good.ply", "--segments", "3", "--runs", "2"],
}
_BAD_FOLDERS = {
    "a file": "afile",
    "under a file": "afile/sub",
    "under /proc": "/proc/awft-out",
    "on read-only /sys": "/sys/awft-out",
}


@pytest.mark.parametrize("kind", list(_BAD_FOLDERS))
@pytest.mark.parametrize("command", list(_WRITERS))
def test_bad_out_folder_is_refused_before_computing(work, capsys, command, kind):
    before = _tree(work)
    rc = main([*_WRITERS[command], "--out", _BAD_FOLDERS[kind]])
    assert rc == 2
    _assert_one_line(capsys.readouterr().err, "--out", _BAD_FOLDERS[kind])
    assert _tree(work) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through permission bits")
@pytest.mark.parametrize("command", list(_WRITERS))
def test_read_only_out_folder_is_refused(work, capsys, command):
    ro = work / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main([*_WRITERS[command], "--out", "ro"]) == 2
        _assert_one_line(capsys.readouterr().err, "--out", "not writable")
        assert not list(ro.iterdir())
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("kind", ["a file", "under a file", "under /proc"])
@pytest.mark.parametrize("command", ["precompute", *_WRITERS])
def test_bad_cache_folder_is_refused_before_computing(work, capsys, command, kind):
    argv = (["precompute", "meshes/good.ply", "--config", "cfg.yaml"] if command == "precompute"
            else [*_WRITERS[command], "--out", "o"])
    before = _tree(work)
    assert main([*argv, "--cache", _BAD_FOLDERS[kind]]) == 2
    _assert_one_line(capsys.readouterr().err, "--cache", _BAD_FOLDERS[kind])
    assert _tree(work) == before


# ---------------------------------------------------------------- outputs that share a name


@pytest.mark.parametrize("command", list(_WRITERS))
def test_outputs_that_would_collide_are_refused_before_computing(work, capsys, command):
    trimesh.load(work / "meshes" / "good.ply", process=False).export(work / "meshes" / "good.off")
    before = _tree(work)
    argv = [_WRITERS[command][0], "meshes/good.ply", "meshes/good.off", *_WRITERS[command][2:]]
    assert main([*argv, "--out", "o"]) == 2
    _assert_one_line(capsys.readouterr().err, "good.ply", "good.off", "would both write")
    assert _tree(work) == before


def test_describe_mirrors_relative_paths_when_names_clash(work, capsys, meshes):
    _mesh(meshes, work / "S1" / "s.off", 1)
    _mesh(meshes, work / "S2" / "s.off", 2)
    assert main(["describe", "S1/s.off", "S2/s.off", "--preset", "hks", "--out", "O"]) == 0
    a, b = np.load(work / "O" / "S1" / "s.npy"), np.load(work / "O" / "S2" / "s.npy")
    assert a.shape == b.shape and not np.allclose(a, b)  # two results, none overwritten
    assert not (work / "O" / "s.npy").exists()


def test_same_mesh_listed_twice_is_described_once(work, capsys):
    assert main(["describe", "meshes/good.ply", "./meshes/good.ply", "--preset", "hks",
                 "--out", "O"]) == 0
    assert capsys.readouterr().out.count("-> ") == 1
    assert sorted(p.name for p in (work / "O").iterdir()) == ["good.json", "good.npy"]


def test_one_unwritable_output_does_not_stop_the_others(work, capsys, meshes):
    _mesh(meshes, work / "meshes" / "other.ply", 3)
    (work / "O" / "good.npy").mkdir(parents=True)  # a folder where a result goes
    rc = main(["describe", "meshes/good.ply", "meshes/other.ply", "--preset", "hks",
               "--out", "O"])
    assert rc == 1
    _assert_one_line(capsys.readouterr().err, "good.npy", "cannot write")
    assert (work / "O" / "good.npy").is_dir() and not list((work / "O" / "good.npy").iterdir())
    assert np.load(work / "O" / "other.npy").shape[0] == 642


# ------------------------------------------------------------------------ broken mesh files

_BROKEN = {
    "zero-area.off": ("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n", "zero area"),
    "nan.off": ("OFF\n4 1 0\n0 0 0\n1 0 0\nnan 1 0\n0 0 1\n3 0 1 2\n", "non-finite"),
    "index.off": ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "face index"),
    "empty.off": ("", "cannot read mesh file"),
    "junk.ply": ("\x00\x13garbage\xff" * 20, "cannot read mesh file"),
    "mesh.xyz123": ("1 2 3\n", "not supported"),
    "folder.off": (None, "is a directory"),
    "missing.off": (False, "not found"),
}


@pytest.mark.parametrize("name", list(_BROKEN))
def test_broken_mesh_is_one_line_and_writes_nothing(work, capsys, name):
    content, needle = _BROKEN[name]
    path = work / "bad" / name
    path.parent.mkdir()
    if content is None:
        path.mkdir()
    elif content is not False:
        path.write_text(content)
    rc = main(["describe", f"bad/{name}", "--preset", "hks", "--cache", "C", "--out", "O"])
    assert rc == 1
    _assert_one_line(capsys.readouterr().err, name, needle)
    assert not (work / "O").exists() and not list(work.glob("C/*.npz"))


def test_a_bad_mesh_among_good_ones_is_reported_and_the_rest_computed(work, capsys):
    (work / "bad.off").write_text(_BROKEN["zero-area.off"][0])
    rc = main(["precompute", "meshes/good.ply", "bad.off", "--config", "cfg.yaml",
               "--cache", "C", "--scheduler", "none"])
    assert rc == 1
    _assert_one_line(capsys.readouterr().err, "bad.off", "zero area")
    assert len(list((work / "C").glob("*.npz"))) == 1


# ------------------------------------------------------------- cache, manifest, scheduler


def test_cache_entry_that_is_a_folder_fails_that_mesh_only(work, capsys, meshes):
    mesh = load_mesh(work / "meshes" / "good.ply")
    from torch_awft.geometry.config import load_config

    key = precompute(mesh, config=load_config(work / "cfg.yaml")).meta["key"]
    (work / "C" / f"{key}.npz").mkdir(parents=True)
    _mesh(meshes, work / "meshes" / "other.ply", 3)
    rc = main(["precompute", "meshes/good.ply", "meshes/other.ply", "--config",
               "cfg.yaml", "--cache", "C", "--scheduler", "none"])
    assert rc == 1
    _assert_one_line(capsys.readouterr().err, f"{key}.npz", "cannot write cache entry")
    assert (work / "C" / f"{key}.npz").is_dir()
    assert len(list((work / "C").glob("*.npz"))) == 2  # the folder and other's entry


def test_corrupt_manifest_is_ignored_with_a_warning_and_rewritten(work, capsys):
    (work / "m.json").write_text("{not json")
    with pytest.warns(UserWarning, match="unreadable manifest"):
        rc = main(["precompute", "meshes/good.ply", "--config", "cfg.yaml", "--cache", "C",
                   "--manifest", "m.json", "--scheduler", "none"])
    assert rc == 0
    import json

    assert json.loads((work / "m.json").read_text())["counts"]["done"] == 1


def test_manifest_without_cache_is_refused(work, capsys):
    before = _tree(work)
    assert main(["precompute", "meshes/good.ply", "--manifest", "m.json"]) == 2
    _assert_one_line(capsys.readouterr().err, "--manifest needs --cache")
    assert _tree(work) == before


@pytest.mark.parametrize("argv", [
    ["precompute", "meshes/good.ply", "--config", "cfg.yaml", "--cache", "C"],
    ["describe", "meshes/good.ply", "--preset", "hks", "--cache", "C", "--out", "O"],
], ids=["precompute", "describe"])
def test_unreachable_scheduler_is_one_line(work, capsys, argv):
    import dask
    import distributed  # noqa: F401 - its config defaults must exist outside the `set` below

    before = _tree(work)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main([*argv, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    _assert_one_line(capsys.readouterr().err, "tcp://127.0.0.1:9", "unreachable")
    assert _tree(work) == before


@pytest.mark.parametrize("argv, needle", [
    (["precompute"], "no meshes given"),
    (["precompute", "--mesh-list", "nowhere.txt"], "cannot read mesh list"),
], ids=["no meshes", "missing mesh list"])
def test_missing_inputs_are_one_line(work, capsys, argv, needle):
    before = _tree(work)
    assert main(argv) == 2
    _assert_one_line(capsys.readouterr().err, needle)
    assert _tree(work) == before


# ---------------------------------------------------------------- evaluate: names and files


def _checkpoints(work: Path) -> None:
    (work / "corrupt.pt").write_bytes(b"\x80\x04garbage" * 10)
    torch.save({"unrelated": torch.zeros(2)}, work / "foreign.pt")


@pytest.mark.parametrize("extra, needles", [
    (["--dataset", "nowhere"], ("unknown dataset", "nowhere")),
    (["--methods", "hks,sift"], ("unknown method", "sift")),
    (["--methods", "awft+head:missing.pt"], ("missing.pt", "No such file")),
    (["--methods", "awft+head:corrupt.pt"], ("corrupt.pt", "cannot read head checkpoint")),
    (["--methods", "awft+head:foreign.pt"], ("foreign.pt", "not a descriptor-head")),
    (["--pipeline", "fmap+magic"], ("unknown pipeline", "fmap+magic")),
    (["--pipeline", "learned-fmap:missing.pt"], ("missing.pt", "not found")),
    (["--pipeline", "learned-fmap:corrupt.pt"], ("corrupt.pt", "cannot read")),
    (["--out", "afile"], ("--out", "afile", "is a file")),
    (["--dataset", "meshes"], ("meshes", "gives no pairs", "1 shapes")),
    (["--dataset", "two"], ("two", "no ground truth", "a-b")),
    (["--manifest", "m.json"], ("--manifest needs --cache",)),
], ids=["dataset", "method", "head missing", "head corrupt", "head foreign",
        "pipeline", "fmap missing", "fmap corrupt", "out is a file", "one shape",
        "folder without vts",
        "manifest without cache"])
def test_evaluate_refuses_bad_names_and_checkpoints_before_computing(work, capsys, extra,
                                                                     needles):
    _checkpoints(work)
    (work / "two").mkdir()
    shutil.copyfile(work / "meshes" / "good.ply", work / "two" / "a.ply")
    shutil.copyfile(work / "meshes" / "good.ply", work / "two" / "b.ply")
    (work / "two" / "a.vts").write_text("1\n2\n")  # b has none
    before = _tree(work)
    argv = ["evaluate", "--methods", "hks", "--limit-pairs", "1", "--out", "R"]
    assert main([*argv, *extra]) == 2
    _assert_one_line(capsys.readouterr().err, *needles)
    assert _tree(work) == before


# ------------------------------------------------------------- bases of another shape (API)


def test_bases_of_another_shape_with_the_same_vertex_count_are_refused(work, meshes):
    a = load_mesh(_mesh(meshes, work / "a.ply", 1))
    b = load_mesh(_mesh(meshes, work / "b.ply", 2))
    assert a.n_vertices == b.n_vertices
    bases = precompute(b, alphas=[], thetas=[], k=200)
    assert bases.mesh_key is not None
    with pytest.raises(ConfigError) as info:
        compute_descriptor(a, "hks", bases=bases)
    msg = str(info.value)
    assert "\n" not in msg and "a.ply" in msg and "b.ply" in msg
    d, _ = compute_descriptor(b, "hks", bases=bases)  # its own bases are fine
    assert d.shape[0] == b.n_vertices


def test_hand_built_bases_are_checked_by_their_mass(work, meshes):
    a = load_mesh(_mesh(meshes, work / "a.ply", 1))
    b = load_mesh(_mesh(meshes, work / "b.ply", 2))
    own = precompute(b, alphas=[], thetas=[], k=200)
    bare = SpectralBases(own.mass, own.area, own.configs, own.evals, own.evecs, {})
    assert bare.mesh_key is None
    with pytest.raises(ConfigError, match="do not belong"):
        compute_descriptor(a, "hks", bases=bare)
    compute_descriptor(b, "hks", bases=bare)


def test_cached_bases_carry_the_mesh_key(work, meshes):
    b = load_mesh(_mesh(meshes, work / "b.ply", 2))
    first = precompute(b, alphas=[], thetas=[], k=20, cache=work / "C")
    again = precompute(b, alphas=[], thetas=[], k=20, cache=work / "C")
    assert "cache_path" in again.meta and again.mesh_key == first.mesh_key
    assert again.truncate(5).mesh_key == first.mesh_key


def test_segment_unknown_preset_is_refused_before_reading_a_mesh(work, capsys):
    before = _tree(work)
    assert main(["segment", "meshes/good.ply", "--segments", "3", "--preset", "sift",
                 "--out", "o"]) == 2
    _assert_one_line(capsys.readouterr().err, "unknown preset", "sift")
    assert _tree(work) == before


@pytest.mark.parametrize("argv", [
    ["saliency", "meshes/good.ply", "--method", "sift", "--out", "o"],
    ["describe", "meshes/good.ply", "--preset", "sift", "--out", "o"],
], ids=["saliency method", "describe preset"])
def test_unknown_choice_is_a_usage_error(work, capsys, argv):
    before = _tree(work)
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "invalid choice: 'sift'" in err
    assert _tree(work) == before


@pytest.mark.parametrize("command, blocked", [
    (["segment", "--segments", "3", "--runs", "2", "--preset", "hks"], "good.seg"),
    (["saliency", "--method", "mean_curvature", "--k", "20"], "good_points.txt"),
], ids=["segment", "saliency"])
def test_one_unwritable_output_does_not_stop_the_others_segment_saliency(work, capsys,
                                                                         meshes, command,
                                                                         blocked):
    _mesh(meshes, work / "meshes" / "other.ply", 3)
    (work / "O" / blocked).mkdir(parents=True)
    rc = main([command[0], "meshes/good.ply", "meshes/other.ply", *command[1:], "--out", "O"])
    assert rc == 1
    _assert_one_line(capsys.readouterr().err, blocked)
    assert not list((work / "O" / blocked).iterdir())
    assert (work / "O" / blocked.replace("good", "other")).is_file()
