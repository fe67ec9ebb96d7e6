"""``torch_awft.match`` and ``torch-awft match``: exact maps on permuted copies, no flips on a
mirrored symmetric human with AWFT, the direction convention, map files, pairs runs, bad input,
and a user's own benchmark (per-pair ground truth, SHREC'19 style) scored exactly."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from torch_awft.apps.match import Correspondence, Matcher, load_map, match
from torch_awft.cli.main import main
from torch_awft.data import MeshFolder, SyntheticHumans
from torch_awft.errors import ConfigError, TorchAWFTError
from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.nn.descriptors import preset_config
from torch_awft.spectral.fmaps import FmapSettings
from torch_awft.spectral.maps import fmap_to_map, map_to_fmap

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def write_off(path, v, f):
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(v)} {len(f)} 0\n")
        np.savetxt(fh, v, fmt="%.17g")
        np.savetxt(fh, np.c_[np.full(len(f), 3), f], fmt="%d")
    return str(path)


@pytest.fixture(scope="module")
def humans():
    return SyntheticHumans(n_subjects=1, n_poses=1, resolution=1)


@pytest.fixture(scope="module")
def posed(humans):
    return humans[0].mesh


@pytest.fixture(scope="module")
def permuted(posed):
    """A randomly renumbered copy of the posed human and ``inv``: vertex x is ``inv[x]``."""
    v, f = np.asarray(posed.vertices), np.asarray(posed.faces)
    perm = np.random.default_rng(7).permutation(len(v))
    inv = np.argsort(perm)
    return load_mesh(v[perm], inv[f], source="permuted.off"), inv


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("bases"))


@pytest.mark.parametrize("pipeline", ["nn", "fmap+zoomout"])
def test_permuted_copy_gives_the_exact_permutation(posed, permuted, cache, pipeline):
    m2, inv = permuted
    c = match(posed, m2, "awft", pipeline, cache=cache)
    assert isinstance(c, Correspondence) and c.map.dtype == np.int64
    np.testing.assert_array_equal(c.map, inv)
    assert set(c.timings) == {"load", "bases", "describe", "map", "total"}
    assert c.settings["frames"] == "aligned" and c.method == "awft" and c.pipeline == pipeline


def test_mirrored_symmetric_human_is_not_flipped_by_awft(humans, cache):
    """The mirror image of the (exactly symmetric) T-pose: vertex i of the copy sits where
    vertex sym[i] of the original is.  The orientation-preserving map is x -> sym[x] (left
    hand to the left hand of the picture); the flip is x -> x.  AWFT's anisotropic channels
    see the orientation; WKS does not, and nearest neighbours flip about half the vertices."""
    tpl = humans.template().mesh
    v, f = np.asarray(tpl.vertices), np.asarray(tpl.faces)
    mirror = load_mesh(v * [-1.0, 1.0, 1.0], f[:, ::-1], source="mirror.off")
    sym = humans.symmetry_map()

    def flipped(c):
        here = np.linalg.norm(mirror.vertices[c.map] - v, axis=1)
        there = np.linalg.norm(mirror.vertices[c.map] - v[sym], axis=1)
        return float(np.mean(there < here))

    for pipeline in ("nn", "fmap+zoomout"):
        c = match(tpl, mirror, "awft", pipeline, cache=cache)
        assert flipped(c) < 0.02, pipeline
        assert np.mean(c.map == sym) > 0.9
    wks = match(tpl, mirror, "wks", "nn", cache=cache)
    assert 0.2 < flipped(wks) < 0.8  # what the README reports


def test_isotropic_bases_are_the_evaluations(posed):
    """match computes only the isotropic operator for the isotropic methods: the same
    eigenpairs as inside the AWFT bases the evaluation uses, hence the same map."""
    iso = precompute(posed, config=preset_config("wks"))
    full = precompute(posed, config=preset_config("paper-awft")).select([(0.0, 0.0)])
    np.testing.assert_array_equal(iso.evals[0], full.evals[0])
    np.testing.assert_array_equal(iso.evecs[0], full.evecs[0])


def test_fmap_follows_the_convention(posed, permuted):
    m2, inv = permuted
    for pipeline in ("fmap", "fmap+zoomout"):
        c = match(posed, m2, "wks", pipeline)
        bx = precompute(posed, config=preset_config("wks"))
        by = precompute(m2, config=preset_config("wks"))
        kx, ky = c.fmap.shape
        assert (kx, ky) == ((30, 30) if pipeline == "fmap" else (100, 100))
        # the map is the nearest-neighbour map of its fmap C_yx, and C_yx its projection
        np.testing.assert_array_equal(fmap_to_map(c.fmap, bx.evecs[0], by.evecs[0]), c.map)
    c2 = map_to_fmap(inv, bx.evecs[0][:, :20], by.evecs[0][:, :20], bx.mass)
    assert np.abs(np.abs(np.diag(c2)) - 1).max() < 1e-6  # a permutation: C = ±I


def test_learned_zoomout_options_are_said_to_be_for_learned_maps(posed, permuted, caplog):
    """The axiomatic pipeline starts ZoomOut from its own k: a zoomout_start there is named in
    a warning, not silently dropped, and the map is the one without it."""
    import logging

    m2, _ = permuted
    plain = match(posed, m2, "wks", "fmap+zoomout")
    with caplog.at_level(logging.WARNING, logger="torch_awft.apps.correspondence.maps"):
        c = match(posed, m2, "wks", "fmap+zoomout", fmap_settings=FmapSettings(zoomout_start=50))
    assert "zoomout_start=50 is for learned maps" in caplog.text
    np.testing.assert_array_equal(c.map, plain.map)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="torch_awft.apps.correspondence.maps"):
        c = match(posed, m2, "wks", "fmap+zoomout",
                  fmap_settings=FmapSettings(zoomout_feature_weight=0.33))
    assert "zoomout_feature_weight=0.33 is for learned maps" in caplog.text
    np.testing.assert_array_equal(c.map, plain.map)


def test_bad_methods_and_checkpoints(tmp_path, posed):
    with pytest.raises(ConfigError, match="unknown method 'sift'"):
        match(posed, posed, "sift")
    with pytest.raises(ConfigError, match="unknown pipeline 'zoom'"):
        Matcher("awft", "zoom")
    with pytest.raises(ConfigError, match=r"nope\.pt: cannot read head checkpoint \(No such file"):
        Matcher("awft+head", checkpoint=tmp_path / "nope.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ConfigError, match=r"junk\.pt: cannot read head checkpoint"):
        Matcher(f"awft+head:{junk}")
    with pytest.raises(ConfigError, match="needs a checkpoint"):
        Matcher("learned")


def test_head_for_another_input(tmp_path, posed):
    import torch

    from torch_awft.nn.heads import DescriptorHead

    head = DescriptorHead(in_channels=12, out_channels=4)
    ckpt = tmp_path / "head12.pt"
    torch.save({"model": "head", "head_config": {"in_channels": 12, "out_channels": 4},
                "head_state": head.state_dict()}, ckpt)
    with pytest.raises(ConfigError, match=r"head12\.pt: the head takes 12 channels, the 'awft' "
                                          r"descriptor has 80"):
        match(posed, posed, f"awft+head:{ckpt}", "nn")


def test_learned_wiring(monkeypatch, posed, permuted):
    from torch_awft.nn import fmap_net

    m2, inv = permuted
    calls = {}

    def fake_load(name):
        calls["load"] = name
        return "model"

    def fake_predict(model, mx, my, *, cache=None, zoomout=False, zoomout_to=100,
                     zoomout_step=5, zoomout_samples=None, zoomout_start=None,
                     zoomout_feature_weight=0.0):
        calls["predict"] = (model, mx.n_vertices, my.n_vertices, zoomout)
        calls["zoomout"] = (zoomout_to, zoomout_step, zoomout_samples, zoomout_start,
                            zoomout_feature_weight)
        return inv.copy(), np.eye(5)

    monkeypatch.setattr(fmap_net, "load_fmap_checkpoint", fake_load)
    monkeypatch.setattr(fmap_net, "predict_map", fake_predict, raising=False)
    c = match(posed, m2, "learned:faust_r", "fmap+zoomout")
    np.testing.assert_array_equal(c.map, inv)
    assert calls == {"load": "faust_r", "predict": ("model", 602, 602, True),
                     "zoomout": (100, 5, None, None, 0.0)}
    assert c.fmap is None and c.extras["C_xy"].shape == (5, 5)
    # the user's ZoomOut settings reach the network's refinement
    match(posed, m2, "learned:faust_r", "fmap+zoomout",
          fmap_settings=FmapSettings(zoomout_to=60, zoomout_step=3, zoomout_samples=400,
                                     zoomout_start=50, zoomout_feature_weight=0.33))
    assert calls["zoomout"] == (60, 3, 400, 50, 0.33)
    c = match(posed, m2, "learned-fmap:x.pt", "fmap")
    assert calls["load"] == "x.pt" and calls["predict"][3] is False
    monkeypatch.setattr(fmap_net, "predict_map", lambda *a, **k: (inv[:10], None))
    with pytest.raises(TorchAWFTError, match=r"y\.pt: the network returned a map of shape"):
        match(posed, m2, "learned:y.pt", "fmap")
    with pytest.raises(ConfigError, match="pipeline fmap or fmap\\+zoomout"):
        Matcher("learned:y.pt", "nn")
    monkeypatch.delattr(fmap_net, "predict_map")
    with pytest.raises(TorchAWFTError, match="need torch_awft.nn.fmap_net.predict_map"):
        match(posed, m2, "learned:faust_r")


# --------------------------------------------------------------------------------------------
# torch-awft match
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def files(tmp_path_factory, posed, permuted):
    d = tmp_path_factory.mktemp("meshes")
    m2, inv = permuted
    a = write_off(d / "a.off", posed.vertices, posed.faces)
    b = write_off(d / "b.off", m2.vertices, m2.faces)
    return d, a, b, inv


def test_cli_one_based_round_trip_and_png(files, tmp_path, capsys):
    d, a, b, inv = files
    out = tmp_path / "out"
    args = ["match", a, b, "--method", "wks", "--pipeline", "nn", "--out", str(out)]
    assert main([*args, "--one-based", "--png"]) == 0
    txt = out / "a__b.map.txt"
    assert np.loadtxt(txt, dtype=int).min() == 1  # 1-based on disk
    back = load_map(txt, one_based=True, n_target=602)
    np.testing.assert_array_equal(back, np.load(out / "a__b.npy"))
    np.testing.assert_array_equal(back, match(a, b, "wks", "nn").map)
    np.testing.assert_array_equal(back, inv)
    meta = json.loads((out / "a__b.json").read_text())
    assert meta["n_source"] == 602 and meta["one_based_txt"] and meta["method"] == "wks"
    assert (out / "a__b.png").stat().st_size > 5000
    stamp = txt.stat().st_mtime_ns
    assert main([*args, "--one-based", "--png"]) == 0  # nothing silently overwritten
    assert "skipped" in capsys.readouterr().out and txt.stat().st_mtime_ns == stamp
    with pytest.raises(TorchAWFTError, match="out of range"):
        load_map(txt, one_based=False, n_target=inv.max())


def test_cli_pairs_with_one_broken_pair(files, tmp_path, capsys):
    d, a, b, inv = files
    (d / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")  # truncated
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("# source target\na b\nb broken\nb a.off\nmissing a\n")
    out = tmp_path / "maps"
    rc = main(["match", "--pairs", str(pairs), "--root", str(d), "--method", "wks",
               "--pipeline", "fmap", "--out", str(out), "--scheduler", "none"])
    err = capsys.readouterr().err
    assert rc == 1
    assert sorted(p.name for p in out.glob("*.map.txt")) == ["a__b.map.txt", "b__a.map.txt"]
    assert "pairs.txt:3: " in err and "broken.off" in err
    assert "pairs.txt:5: " in err and "missing" in err
    assert "2 of 4 pairs failed: b__broken, missing__a" in err
    np.testing.assert_array_equal(np.load(out / "b__a.npy")[inv], np.arange(602))


def test_cli_bad_pairs_file(tmp_path, capsys):
    p = tmp_path / "p.txt"
    p.write_text("a b c\n")
    assert main(["match", "--pairs", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "p.txt:1: expected two names" in capsys.readouterr().err


def test_cli_repair_on_a_mesh_with_a_duplicate_face(files, tmp_path, capsys):
    d, a, b, _ = files
    m = load_mesh(a)
    f = np.vstack([m.faces, m.faces[[3]]])
    dup = write_off(tmp_path / "dup.off", m.vertices, f)
    args = ["match", dup, b, "--method", "wks", "--pipeline", "nn", "--out", str(tmp_path)]
    assert main(args) == 1
    assert "duplicate face" in capsys.readouterr().err
    assert main([*args, "--repair"]) == 0


# --------------------------------------------------------------------------------------------
# the user's own benchmark
# --------------------------------------------------------------------------------------------


def _shrec_folder(root, files, subset):
    d, a, b, inv = files
    root.mkdir()
    for name, src in (("a", a), ("b", b)):
        (root / f"{name}.off").write_text(open(src).read())
    (root / "gt").mkdir()
    (root / "gt" / "a.idx").write_text("\n".join(str(i + 1) for i in subset))
    np.savetxt(root / "gt" / "a_b.txt", inv[subset] + 1, fmt="%d")
    np.savetxt(root / "gt" / "b_a.txt", np.argsort(inv) + 1, fmt="%d")  # every vertex of b
    (root / "pairs.txt").write_text("a b\nb a\n")
    return root


def test_shrec_style_ground_truth_scores_a_known_map_exactly(files, tmp_path):
    from torch_awft.apps.correspondence import evaluation_pairs
    from torch_awft.eval.report import evaluate_maps

    subset = np.arange(0, 602, 7)
    root = _shrec_folder(tmp_path / "bench", files, subset)
    _, _, _, inv = files
    ds = MeshFolder(root)
    pairs = ds.read_pairs(root / "pairs.txt")
    assert pairs == [(0, 1), (1, 0)]
    samples = [ds[0], ds[1]]
    ep = evaluation_pairs(samples, pairs, pair_fn=ds.sample_pair)
    by = {(p.x, p.y): p for p in ep}
    np.testing.assert_array_equal(by[("a", "b")].queries, subset)
    truth = {"a": inv, "b": np.argsort(inv)}
    shift = {"a": np.roll(inv, 1), "b": np.argsort(inv)}  # a -> b off by one vertex
    res = evaluate_maps({"truth": lambda p: truth[p.x], "shifted": lambda p: shift[p.x]}, ep,
                        progress=False)
    rec = {(r.method, r.x): r.metrics for r in res.records}
    assert rec[("truth", "a")]["mean_error"] == 0.0 and rec[("truth", "b")]["mean_error"] == 0.0
    assert rec[("truth", "a")]["n_queries"] == subset.size
    assert rec[("truth", "a")]["cqc@0"] == 1.0
    # the shifted map's error, from the same geodesics, computed here
    p = by[("a", "b")]
    d = p.geodesic.pairwise(inv[subset], np.roll(inv, 1)[subset])
    np.testing.assert_allclose(rec[("shifted", "a")]["mean_error"], np.mean(d) / p.normaliser,
                               rtol=1e-9)
    assert rec[("shifted", "a")]["mean_error"] > 0 and rec[("shifted", "b")]["mean_error"] == 0


def test_evaluate_cli_on_a_folder_with_pairs(files, tmp_path, capsys):
    root = _shrec_folder(tmp_path / "bench", files, np.arange(0, 602, 5))
    out = tmp_path / "report"
    rc = main(["-q", "evaluate", "--dataset", str(root), "--pairs", str(root / "pairs.txt"),
               "--methods", "wks", "--pipeline", "nn,fmap", "--out", str(out),
               "--scheduler", "none"])
    assert rc == 0
    import csv

    rows = list(csv.DictReader(open(out / "pairs.csv")))
    got = {(r["method"], r["x"], r["y"]): float(r["mean_error"]) for r in rows}
    assert got[("wks", "a", "b")] == 0.0 and got[("wks+fmap", "b", "a")] == 0.0


@pytest.mark.parametrize("bad, pattern", [
    ("short", r"a_b\.txt: 3 lines, expected 121 \(the lines of a\.idx\)"),
    ("range", r"a_b\.txt: target vertex 603 out of range 1\.\.602"),
    ("idx", r"a\.idx: vertex ids must lie in 1\.\.602"),
    ("pair", r"pairs\.txt:2: no shape 'c'"),
])
def test_bad_ground_truth(files, tmp_path, bad, pattern):
    root = _shrec_folder(tmp_path / "bench", files, np.arange(0, 602, 5))
    if bad == "short":
        (root / "gt" / "a_b.txt").write_text("1\n2\n3\n")
    elif bad == "range":
        t = np.loadtxt(root / "gt" / "a_b.txt", dtype=int)
        t[4] = 603
        np.savetxt(root / "gt" / "a_b.txt", t, fmt="%d")
    elif bad == "idx":
        (root / "gt" / "a.idx").write_text("0\n")
    else:
        (root / "pairs.txt").write_text("a b\nc a\n")
    ds = MeshFolder(root)
    with warnings.catch_warnings(), pytest.raises(TorchAWFTError, match=pattern) as info:
        ds.sample_pair(ds[0], ds[1])
        ds.read_pairs(root / "pairs.txt")
    assert "\n" not in str(info.value)
