"""Datasets (FAUST, FAUST_r, MeshFolder), symmetry maps, triplet and pair sampling.

Tests of the research datasets read ``$AWFT_DATA_ROOT`` (never a copy in the repository) and
are skipped with a reason when it is unset.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.sparse.csgraph import dijkstra

from torch_awft.data import (
    DatasetNotFoundError,
    EdgeGeodesics,
    FaustR,
    FaustRegistrations,
    MeshFolder,
    PairSampler,
    SyntheticHumans,
    faust_symmetry_map,
    fit_symmetry_plane,
    involution_fraction,
    make_pair,
    pair_triplets,
    read_pair_list,
    read_vts,
    reflect,
    reflection_symmetry_map,
    sample_triplets,
)
from torch_awft.errors import TorchAWFTError

torch.set_num_threads(1)


# --------------------------------------------------------------------------------------------
# Missing data
# --------------------------------------------------------------------------------------------


def test_missing_faust_root_gives_layout_licence_and_no_download(tmp_path):
    with pytest.raises(DatasetNotFoundError) as info:
        FaustRegistrations(root=tmp_path)
    msg = str(info.value)
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, TorchAWFTError)
    assert "MPI-FAUST/training/registrations/tr_reg_000.ply" in msg
    assert "faust.is.tue.mpg.de" in msg and "never downloads" in msg
    assert "AWFT_DATA_ROOT" in msg


def test_unset_root_and_env_names_the_variable(monkeypatch):
    monkeypatch.delenv("AWFT_DATA_ROOT", raising=False)
    with pytest.raises(DatasetNotFoundError, match="AWFT_DATA_ROOT"):
        FaustRegistrations()
    with pytest.raises(DatasetNotFoundError, match="AWFT_DATA_ROOT"):
        FaustR()


def test_missing_faust_r_root(tmp_path):
    with pytest.raises(DatasetNotFoundError, match=r"FAUST_r.*off.*never downloads"):
        FaustR(root=tmp_path)
    (tmp_path / "FAUST_r" / "off").mkdir(parents=True)
    with pytest.raises(DatasetNotFoundError, match="no 'test' meshes"):
        FaustR(root=tmp_path)


def test_bad_split():
    with pytest.raises(ValueError, match="split"):
        FaustRegistrations(root="/nonexistent", split="val")


# --------------------------------------------------------------------------------------------
# .vts files and MeshFolder (own meshes, written to tmp_path)
# --------------------------------------------------------------------------------------------


def _write_vts(path: Path, ids_0based: np.ndarray) -> None:
    path.write_text("".join(f"{i + 1}\n" for i in ids_0based))


def test_read_vts_one_based_and_validation(tmp_path):
    p = tmp_path / "a.vts"
    _write_vts(p, np.array([0, 5, 2]))
    assert np.array_equal(read_vts(p, 6), [0, 5, 2])
    p.write_text("0\n1\n")
    with pytest.raises(ValueError, match="1-based"):
        read_vts(p)
    p.write_text("7\n")
    with pytest.raises(ValueError, match="exceeds"):
        read_vts(p, 6)


def test_read_pair_list(tmp_path):
    p = tmp_path / "pairs.txt"
    p.write_text("a\tb\nc d\n\n")
    assert read_pair_list(p) == [("a", "b"), ("c", "d")]
    p.write_text("a b c\n")
    with pytest.raises(ValueError, match="two shape names"):
        read_pair_list(p)


def test_mesh_folder_with_vts(tmp_path):
    import trimesh

    ds = SyntheticHumans(1, 3, resolution=0)
    rng = np.random.default_rng(0)
    rows = rng.choice(ds[0].n_vertices, 40, replace=False)
    for k, fmt in enumerate(("ply", "off", "obj")):
        s = ds[k]
        tm = trimesh.Trimesh(s.mesh.vertices, s.mesh.faces, process=False)
        tm.export(tmp_path / f"shape{k}.{fmt}")
        if k < 2:
            _write_vts(tmp_path / f"shape{k}.vts", rows)
            _write_vts(tmp_path / f"shape{k}.sym.vts", s.sym[rows])
    (tmp_path / "notes.txt").write_text("not a mesh")
    folder = MeshFolder(tmp_path)
    assert len(folder) == 3 and folder.names == ["shape0", "shape1", "shape2"]
    s0 = folder[0]
    assert s0.n_vertices == ds[0].n_vertices
    assert np.allclose(s0.mesh.vertices, ds[0].mesh.vertices, atol=1e-5)
    assert np.array_equal(s0.vts, rows) and np.array_equal(s0.vts_sym, ds[0].sym[rows])
    assert s0.sym[rows[0]] == ds[0].sym[rows[0]] and (s0.sym == -1).sum() == s0.n_vertices - 40
    assert folder[2].vts is None
    pair = folder.pair(0, 1)
    assert np.array_equal(pair.query, rows) and np.array_equal(pair.target, rows)
    with pytest.raises(ValueError, match="no correspondence rows"):
        folder.pair(0, 2)
    assert len(MeshFolder(tmp_path, pattern="*.off|*.obj")) == 2
    assert MeshFolder(tmp_path, vts=False)[0].vts is None
    with pytest.raises(TorchAWFTError, match="no files matching"):
        MeshFolder(tmp_path, pattern="*.stl")
    with pytest.raises(TorchAWFTError, match="not a folder"):
        MeshFolder(tmp_path / "missing")


# --------------------------------------------------------------------------------------------
# Generic symmetry code
# --------------------------------------------------------------------------------------------


def test_reflection_map_recovers_exact_mirror_of_symmetric_shape():
    t = SyntheticHumans(1, 1).template()
    v, perm = t.mesh.vertices, t.sym
    plane = fit_symmetry_plane(v)  # no hint: the principal axes are tried
    assert abs(abs(plane.normal[0]) - 1.0) < 1e-9 and abs(plane.offset) < 1e-9
    assert np.array_equal(reflection_symmetry_map(v), perm)
    # a rigid motion and a little noise: still (almost) the exact mirror map
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = v @ q.T + [0.3, -0.2, 0.1] + rng.normal(scale=1e-4, size=v.shape)
    s = reflection_symmetry_map(moved, faces=t.mesh.faces, normal_hint=q[:, 0])
    assert np.mean(s == perm) > 0.95 and involution_fraction(s) > 0.95
    assert np.allclose(reflect(reflect(moved, plane), plane), moved)


def test_involution_fraction():
    assert involution_fraction(np.array([1, 0, 2, 4, 3])) == 1.0
    assert involution_fraction(np.array([1, 2, 0])) == 0.0
    assert involution_fraction(np.array([1, 0, -1, 2])) == 0.5


# --------------------------------------------------------------------------------------------
# Triplets and pairs (synthetic: no files)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def synth_pair():
    ds = SyntheticHumans(1, 2, resolution=1)
    return ds.pair(0, 1)


def _full_distances(mesh) -> np.ndarray:
    return dijkstra(EdgeGeodesics(mesh).graph, directed=False)


def test_triplets_positives_equal_gt_negatives_beyond_radius(synth_pair):
    pair = synth_pair
    radius = 0.1 * np.sqrt(pair.y.mesh.area)
    tri = pair_triplets(pair, 300, 0.1, generator=0)
    a, p, n = tri
    assert a.dtype == p.dtype == n.dtype == torch.long and a.shape == (300,)
    assert len(set(a.tolist())) == 300  # rows without replacement when T <= R
    # positives are the ground truth of the anchors (identity here, through the rows)
    lookup = dict(zip(pair.query.tolist(), pair.target.tolist(), strict=True))
    assert all(lookup[i] == j for i, j in zip(a.tolist(), p.tolist(), strict=True))
    d = _full_distances(pair.y.mesh)
    assert np.all(d[p.numpy(), n.numpy()] > radius)
    # deterministic given the seed; numpy generators and int seeds both work
    again = pair_triplets(pair, 300, 0.1, generator=0)
    assert all(torch.equal(x, y) for x, y in zip(tri, again, strict=True))
    other = pair_triplets(pair, 300, 0.1, generator=np.random.default_rng(5))
    assert not torch.equal(other.anchor, tri.anchor)


def test_triplet_geodesics_inputs_agree(synth_pair):
    pair = synth_pair
    y = pair.y.mesh
    d = _full_distances(y)
    radius = 0.2
    kw = dict(n_triplets=200, radius=radius, generator=3)
    base = sample_triplets(pair.query, pair.target, y.n_vertices, geodesics=None,
                           target_vertices=y.vertices, target_faces=y.faces, **kw)  # fmt: skip
    for geo in (d, torch.as_tensor(d), lambda src: d[src], EdgeGeodesics(y)):
        got = sample_triplets(pair.query, pair.target, y.n_vertices, geodesics=geo, **kw)
        assert all(torch.equal(x, z) for x, z in zip(base, got, strict=True))
    with pytest.raises(ValueError, match="covers all of Y"):
        sample_triplets(pair.query, pair.target, y.n_vertices, 10, 100.0, d)
    with pytest.raises(ValueError, match="hard"):
        sample_triplets(pair.query, pair.target, y.n_vertices, 10, 0.1, d, hard="mirror")


def test_hard_negatives(synth_pair):
    pair = synth_pair
    y = pair.y.mesh
    d = _full_distances(y)
    radius = 0.05
    tri = sample_triplets(
        pair.query, pair.target, y.n_vertices, 400, radius, d,
        hard="symmetric", hard_fraction=0.5, target_sym=pair.target_sym, generator=1,
    )  # fmt: skip
    a, p, n = (t.numpy() for t in tri)
    sym = pair.target_sym[a[:200]]  # identity rows: row = anchor id
    far = d[p[:200], sym] > radius
    assert far.mean() > 0.8 and np.array_equal(n[:200][far], sym[far])
    assert np.all(d[p, n] > radius)
    # descriptor-hard: the nearest descriptor outside the ball
    g = torch.Generator().manual_seed(0)
    dx = torch.randn(pair.x.n_vertices, 6, generator=g)
    dy = torch.randn(y.n_vertices, 6, generator=g)
    tri = sample_triplets(pair.query, pair.target, y.n_vertices, 50, radius, d,
                          hard="descriptor", desc_x=dx, desc_y=dy, generator=2)  # fmt: skip
    a, p, n = (t.numpy() for t in tri)
    dist = torch.cdist(dx[a], dy).numpy()
    dist[d[p] <= radius] = np.inf
    assert np.array_equal(n, dist.argmin(axis=1))


def test_pair_sampler_epochs():
    ds = SyntheticHumans(2, 2, resolution=0)
    sampler = PairSampler(ds, "all_ordered", seed=1)
    assert len(sampler) == 12
    first = sampler.order()
    assert sorted(first) == sorted(ds.pairs())
    assert sampler.order() == first
    sampler.set_epoch(1)
    assert sampler.order() != first
    sub = PairSampler(ds, [(0, 1), (2, 3), (1, 0)], shuffle=False, pairs_per_epoch=2)
    got = list(sub)
    assert len(sub) == 2 and [(p.x.name, p.y.name) for p in got] == [
        ("synth_s00_p00", "synth_s00_p01"),
        ("synth_s01_p00", "synth_s01_p01"),
    ]
    with pytest.raises(ValueError, match="out of range"):
        PairSampler(ds, [(0, 9)])


# --------------------------------------------------------------------------------------------
# Research datasets on $AWFT_DATA_ROOT
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def faust_root(data_root) -> Path:
    if not (data_root / "MPI-FAUST" / "training" / "registrations").is_dir():
        pytest.skip(f"MPI-FAUST registrations not under AWFT_DATA_ROOT={data_root}")
    return data_root


@pytest.fixture(scope="module")
def faust_r_root(data_root) -> Path:
    if not (data_root / "FAUST_r" / "off").is_dir():
        pytest.skip(f"FAUST_r not under AWFT_DATA_ROOT={data_root}")
    return data_root


@pytest.fixture(scope="module")
def faust_sym(faust_root, tmp_path_factory):
    """The FAUST template symmetry map, computed once per session (about 5 s) in a tmp dir
    (or read from ``$AWFT_CACHE_DIR`` when set)."""
    where = os.environ.get("AWFT_CACHE_DIR") or tmp_path_factory.mktemp("awft_cache")
    return faust_symmetry_map(faust_root, where, return_info=True)


@pytest.mark.data
def test_faust_lengths_splits_and_samples(faust_root):
    train, test = FaustRegistrations(faust_root), FaustRegistrations(faust_root, "test")
    assert len(train) == 80 and len(test) == 20
    assert len(FaustRegistrations(faust_root, "all", symmetry=False)) == 100
    assert test.names[0] == "tr_reg_080" and train.names[-1] == "tr_reg_079"
    s = FaustRegistrations(faust_root, "test", symmetry=False)[13]
    assert s.name == "tr_reg_093" and (s.subject, s.pose) == (9, 3)
    assert s.mesh.vertices.shape == (6890, 3) and s.mesh.faces.shape == (13776, 3)
    assert np.array_equal(s.gt, np.arange(6890)) and s.sym is None
    assert len(test.pairs()) == 380 and len(test.pairs("80_to_rest")) == 19
    assert test.pairs("80_to_rest")[0] == (0, 1)
    assert len(test.pairs("intra_subject")) == 180 and len(test.pairs("inter_subject")) == 200
    with pytest.raises(ValueError, match="tr_reg_080"):
        train.pairs("80_to_rest")
    with pytest.raises(DatasetNotFoundError, match="80 of 80 files missing"):
        FaustRegistrations(faust_root / "MPI-FAUST" / "training")  # wrong level: not found


@pytest.mark.data
def test_faust_symmetry_map(faust_root, faust_sym):
    sym, info = faust_sym
    assert sym.shape == (6890,) and sym.dtype == np.int64
    assert involution_fraction(sym) > 0.9 and info["involution_fraction"] > 0.9
    assert Path(info["path"]).is_file() and not str(info["path"]).startswith(
        str(Path(__file__).resolve().parents[2])
    )  # never inside the repository
    v = FaustRegistrations(faust_root, symmetry=False)[0].mesh.vertices  # canonical pose
    plane = fit_symmetry_plane(v, (1.0, 0.0, 0.0))
    x = v @ plane.normal - plane.offset  # signed distance to the sagittal plane
    for side in (1.0, -1.0):
        hand = side * x > 0.8 * np.abs(x).max()  # one hand (the arms are spread)
        assert hand.sum() > 20
        assert np.mean(-side * x[sym[hand]] > 0.7 * np.abs(x).max()) > 0.95
        assert np.abs(x[sym[hand]] + x[hand]).mean() < 0.03  # mirrored distance to the plane
    # served from the file on a second call
    assert np.array_equal(faust_symmetry_map(faust_root, Path(info["path"]).parent), sym)


@pytest.mark.data
def test_faust_samples_carry_the_symmetry_map(faust_root, faust_sym):
    sym, info = faust_sym
    ds = FaustRegistrations(faust_root, "test", cache=Path(info["path"]).parent)
    s = ds[0]
    assert np.array_equal(s.sym, sym) and np.array_equal(s.vts_sym, sym)
    pair = ds.pair(0, 5)
    assert np.array_equal(pair.target_sym, sym) and pair.query.shape == (6890,)


@pytest.mark.data
def test_faust_r_lengths_samples_and_pairs(faust_r_root):
    test = FaustR(faust_r_root)
    assert len(test) == 20 and len(FaustR(faust_r_root, "train")) == 80
    full = FaustR(faust_r_root, "all")
    assert len(full) == 100
    s = test[0]
    n = s.n_vertices
    assert s.name == "tr_reg_080" and 4990 <= n <= 5010 and (s.subject, s.pose) == (8, 0)
    assert s.vts.shape == (5000,) and s.vts_sym.shape == (5000,)
    assert s.vts.min() >= 0 and s.vts.max() < n and s.vts_sym.max() < n
    tid = s.extras["template_ids"]
    assert tid.shape == (5000,) and tid.max() < 6890
    hit = s.gt >= 0
    assert 0.6 < hit.mean() < 0.8
    first = np.unique(s.vts, return_index=True)[1]
    assert np.array_equal(s.gt[s.vts[first]], tid[first])
    assert np.array_equal(s.sym[s.vts[first]], s.vts_sym[first])
    assert len(test.pairs()) == 380 and test.pairs()[0] == (0, 1)
    assert len(test.pairs("80_to_rest")) == 19
    assert len(full.pairs("dataset")) == 300
    with pytest.raises(ValueError, match="split='all'"):
        test.pairs("dataset")
    pair = test.pair(0, 1)
    assert np.array_equal(pair.query, s.vts)
    y = test[1]
    assert np.array_equal(pair.target, y.vts) and np.array_equal(pair.target_sym, y.vts_sym)


def _similarity_fit(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Scale and translation (FAUST_r has no rotation) mapping a onto b."""
    am, bm = a - a.mean(0), b - b.mean(0)
    s = float((am * bm).sum() / (am * am).sum())
    return s, b.mean(0) - s * a.mean(0)


@pytest.mark.data
def test_faust_r_rows_agree_with_the_registrations(faust_root, faust_r_root, faust_sym):
    sym, _ = faust_sym
    reg = FaustRegistrations(faust_root, "test", symmetry=False)
    rem = FaustR(faust_r_root, "test")
    for k in (0, 11):
        x, r = rem[k], reg[k]
        assert x.name == r.name
        tid = x.extras["template_ids"]
        a, b = r.mesh.vertices[tid], x.mesh.vertices[x.vts]
        s, t = _similarity_fit(a, b)
        f = x.mesh.faces
        edge = np.linalg.norm(x.mesh.vertices[f[:, 0]] - x.mesh.vertices[f[:, 1]], axis=1).mean()
        res = np.linalg.norm(s * a + t - b, axis=1) / edge
        assert np.median(res) < 0.6  # README: 0.39–0.43 mean edge lengths
        # the shipped .sym.vts rows and our template symmetry map agree (coarsely)
        mirrored = s * r.mesh.vertices[sym[tid]] + t
        res_sym = np.linalg.norm(mirrored - x.mesh.vertices[x.vts_sym], axis=1)
        assert np.median(res_sym / edge) < 2.5 and np.mean(res_sym / edge > 5) < 0.02


@pytest.mark.data
def test_faust_r_triplets(faust_r_root):
    ds = FaustR(faust_r_root)
    pair = ds.pair(0, 1)
    tri = pair_triplets(pair, 256, 0.05, generator=0)
    # positives are the .vts rows of Y; the anchors are .vts rows of X
    assert set(tri.anchor.tolist()) <= set(pair.query.tolist())
    assert set(tri.positive.tolist()) <= set(pair.target.tolist())
    d = EdgeGeodesics(pair.y.mesh)(tri.positive.numpy())
    radius = 0.05 * np.sqrt(pair.y.mesh.area)
    assert np.all(d[np.arange(256), tri.negative.numpy()] > radius)
    assert make_pair(pair.x, pair.y).query.shape == (5000,)
