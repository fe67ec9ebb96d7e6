"""The deep functional-map model: the fmap layer (gradcheck, known answers), ground truth,
the coupling loss, a tiny synthetic training run with checkpoint/resume, the inference
contract (:func:`load_fmap_checkpoint`, :func:`predict_map`) and its errors.

Training tests use 4 SyntheticHumans at 602 vertices whose bases and inputs are computed
once per module into a temporary cache (about 20 s on the loaded 2-core machine).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from torch_awft.errors import ConfigError, TorchAWFTError  # noqa: E402
from torch_awft.nn.fmap_net import (  # noqa: E402
    FmapNet,
    FunctionalMapLayer,
    coupling_loss,
    feature_point_map,
    fmap_mask,
    fmap_unsupervised_loss,
    ground_truth_fmap,
    load_fmap_checkpoint,
    point_map_from_fmap,
    predict_map,
    regularized_fmap,
)
from torch_awft.training import fmap as T  # noqa: E402

_SYNTHETIC_CONFIG = ROOT / "configs" / "train_fmap_synthetic.yaml"


def _basis(n: int, k: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A random mass-orthonormal basis: (evecs (n, k), evals (k,) ascending, mass (n,))."""
    g = torch.Generator().manual_seed(seed)
    mass = torch.rand(n, generator=g, dtype=torch.float64) + 0.5
    q, _ = torch.linalg.qr(torch.randn(n, k, generator=g, dtype=torch.float64))
    evecs = q / mass.sqrt().unsqueeze(-1)  # evecsᵀ M evecs = I
    evals = torch.sort(torch.rand(k, generator=g, dtype=torch.float64) * 50).values
    evals[0] = 0.0
    return evecs, evals, mass


def test_basis_helper_is_mass_orthonormal():
    evecs, _, mass = _basis(20, 6, 0)
    gram = evecs.T @ (mass[:, None] * evecs)
    assert torch.allclose(gram, torch.eye(6, dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize("mask", ["resolvent", "difference"])
def test_fmap_layer_gradcheck_float64(mask):
    ex, lx, mx = _basis(12, 4, 1)
    ey, ly, my = _basis(10, 4, 2)
    g = torch.Generator().manual_seed(3)
    fx = torch.randn(12, 5, generator=g, dtype=torch.float64, requires_grad=True)
    fy = torch.randn(10, 5, generator=g, dtype=torch.float64, requires_grad=True)
    layer = FunctionalMapLayer(lam=0.5, mask=mask)

    def fn(a, b):
        return layer(a, b, ex, ey, mx, my, lx, ly)

    assert torch.autograd.gradcheck(fn, (fx, fy), eps=1e-6, atol=1e-6)


def test_regularized_fmap_is_the_least_squares_minimiser():
    """The closed form satisfies the normal equations of the regularised objective."""
    g = torch.Generator().manual_seed(4)
    a_x = torch.randn(2, 5, 9, generator=g, dtype=torch.float64)
    a_y = torch.randn(2, 6, 9, generator=g, dtype=torch.float64)
    mask = torch.rand(2, 6, 5, generator=g, dtype=torch.float64)
    c = regularized_fmap(a_x, a_y, mask, 0.3)
    assert c.shape == (2, 6, 5)
    grad = (c @ a_x - a_y) @ a_x.transpose(-1, -2) + 0.3 * mask * c
    assert grad.abs().max() < 1e-10
    # the penalty pulls masked entries towards zero
    c0 = regularized_fmap(a_x, a_y, mask, 0.0)
    c_big = regularized_fmap(a_x, a_y, mask, 1e4)
    assert (mask * c_big.square()).sum() < (mask * c0.square()).sum()


def test_masks_vanish_on_equal_eigenvalues_and_grow_off_diagonal():
    e = torch.tensor([0.0, 1.0, 4.0, 9.0], dtype=torch.float64)
    for kind in ("resolvent", "difference"):
        m = fmap_mask(e, e, kind)
        assert torch.all(m.diagonal() == 0)
        assert torch.all(m[0, 1:] > 0) and m[0, 3] > m[0, 1]
    with pytest.raises(ValueError, match="mask"):
        fmap_mask(e, e, "nope")


def test_transported_descriptors_recover_the_ground_truth_map():
    """Y is X with permuted vertices and sign-flipped eigenvectors: C_gt = diag(signs), and
    the layer recovers it from transported descriptors; a copy of X gives the identity."""
    n, k = 40, 8
    ex, lx, mx = _basis(n, k, 5)
    g = torch.Generator().manual_seed(6)
    fx = torch.randn(n, 16, generator=g, dtype=torch.float64)
    perm = torch.randperm(n, generator=g)  # vertex r of Y is vertex perm[r] of X
    signs = torch.tensor([1.0, -1, 1, -1, -1, 1, 1, -1], dtype=torch.float64)
    ey, my, fy = ex[perm] * signs, mx[perm], fx[perm]
    layer = FunctionalMapLayer(lam=100.0)
    c_gt = ground_truth_fmap(ex, ey, my, perm, torch.arange(n))
    assert torch.allclose(c_gt, torch.diag(signs), atol=1e-10)
    c = layer(fx, fy, ex, ey, mx, my, lx, lx)
    assert torch.allclose(c, torch.diag(signs), atol=1e-8)
    c_id = layer(fx, fx, ex, ex, mx, mx, lx, lx)
    assert torch.allclose(c_id, torch.eye(k, dtype=torch.float64), atol=1e-8)
    # and a map that is not a transport is not recovered exactly
    c_bad = layer(fx, fy[torch.roll(torch.arange(n), 1)], ex, ey, mx, my, lx, lx)
    assert not torch.allclose(c_bad, torch.diag(signs), atol=1e-2)


def test_point_map_from_the_true_fmap_is_the_true_map():
    n, k = 60, 10
    ex, _, _ = _basis(n, k, 7)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(8))
    signs = torch.where(torch.arange(k) % 3 == 0, -1.0, 1.0).to(torch.float64)
    ey = ex[perm] * signs  # Y vertex r = X vertex perm[r]
    c_yx = torch.diag(signs)  # Y -> X
    p2p = point_map_from_fmap(c_yx, ex.numpy(), ey.numpy())  # X -> Y
    inverse = torch.argsort(perm).numpy()
    assert p2p.dtype == np.int64 and np.array_equal(p2p, inverse)


def test_unsupervised_loss_is_zero_for_a_commuting_isometry():
    e = torch.tensor([0.0, 1.0, 2.0, 3.0], dtype=torch.float64)
    c = torch.diag(torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=torch.float64))
    loss, parts = fmap_unsupervised_loss(c, e, e, c.T)
    assert float(loss) < 1e-20 and set(parts) == {"orth", "lap", "bij"}
    rot = torch.linalg.qr(torch.randn(4, 4, generator=torch.Generator().manual_seed(0),
                                      dtype=torch.float64))[0]
    loss_rot, parts_rot = fmap_unsupervised_loss(rot, e, e, rot)  # rot @ rot != I
    assert parts_rot["orth"] < 1e-20 and parts_rot["lap"] > 0 and parts_rot["bij"] > 0
    assert float(loss_rot) > 0


def test_coupling_loss_vanishes_for_the_true_map_and_sharp_features():
    ex, _, mx = _basis(30, 6, 3)
    perm = torch.randperm(30, generator=torch.Generator().manual_seed(0))
    # Y is X with its vertices permuted: y_i = x_perm[i]
    ey, my = ex[perm], mx[perm]
    c = ground_truth_fmap(ex, ey, my, perm, torch.arange(30))
    feat_x = torch.eye(30, dtype=torch.float64)
    feat_y = feat_x[perm]
    assert float(coupling_loss(feat_x, feat_y, c, ex, ey, my, temperature=1e-3)) < 1e-10
    wrong = coupling_loss(feat_x, feat_y[torch.roll(torch.arange(30), 1)], c, ex, ey, my,
                          temperature=1e-3)
    assert float(wrong) > 1e-2
    rows = torch.arange(0, 30, 2)
    assert float(coupling_loss(feat_x, feat_y, c, ex, ey, my, temperature=1e-3,
                               rows=rows)) < 1e-10
    assert np.array_equal(feature_point_map(feat_y, feat_x), perm.numpy())


def test_fmapnet_errors():
    with pytest.raises(ValueError, match="k_diffusion"):
        FmapNet(4, k=30, k_diffusion=20)
    with pytest.raises(ValueError, match="mask"):
        FunctionalMapLayer(mask="diag")
    with pytest.raises(TorchAWFTError, match="unknown functional-map input"):
        FmapNet(4, input="shot")


# ---------------------------------------------------------------------------------------------
# Training on SyntheticHumans
# ---------------------------------------------------------------------------------------------


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("fmap_cache"))


def cfg(cache: str, **changes) -> dict:
    c = T.load_fmap_config(_SYNTHETIC_CONFIG)
    c["cache"] = cache
    c["synthetic"]["n_poses"] = 2  # 4 shapes: 0, 1 train; 2, 3 validate
    c["shapes"] = {"train": [0, 1], "val": [2, 3]}
    c["val"]["n_pairs"] = 2
    c["train"]["pairs_per_epoch"] = 2
    for key, val in changes.items():
        node = c
        *parents, last = key.split(".")
        for p in parents:
            node = node[p]
        node[last] = val
    return c


@pytest.fixture(scope="module")
def trained(cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("fmap_run")
    return T.train(cfg(cache, **{"train.epochs": 8}), out=out, progress=False)


def test_training_lowers_the_loss_and_the_validation_error(trained):
    m = trained.metrics
    assert [r["epoch"] for r in m] == list(range(9))
    assert m[-1]["loss"] < 0.5 * m[1]["loss"]
    assert {"loss_sup", "loss_couple"} <= set(m[1])
    assert trained.best["val_err"] < m[0]["val_err"]
    assert m[-1]["val_fmap_err"] < m[0]["val_fmap_err"]
    for name in ("last.pt", "best.pt", "metrics.jsonl", "config.yaml", "train.log"):
        assert (trained.out / name).is_file()


def test_checkpoint_reloads_to_identical_outputs_and_predicts_maps(trained, cache, tmp_path,
                                                                  caplog):
    model = load_fmap_checkpoint(trained.out / "best.pt")
    assert not model.training and model.method == "awft" and model.frames == "aligned"
    ds = T.make_dataset(cfg(cache))
    x, y = ds[2], ds[3]
    p2p, c_xy = predict_map(model, x.mesh, y.mesh, cache=cache)
    assert p2p.shape == (x.n_vertices,) and p2p.dtype == np.int64
    assert c_xy.shape == (model.k, model.k)
    again = load_fmap_checkpoint(trained.out / "best.pt")
    p2, c2 = predict_map(again, x.mesh, y.mesh, cache=cache)
    assert np.array_equal(p2p, p2) and np.array_equal(c_xy, c2)
    # the exported (shipped) form loads to the same outputs
    small = T.export_model(trained.out / "best.pt", tmp_path / "small.pt")
    p3, c3 = predict_map(load_fmap_checkpoint(small), x.mesh, y.mesh, cache=cache)
    assert np.array_equal(p2p, p3) and np.allclose(c_xy, c3)
    state = torch.load(small, weights_only=True)
    assert "optimizer_state" not in state and state["code_hash"] and "command" in state
    # a shape matched to itself: nearest features are the identity (up to rare ties)
    p_self, _ = predict_map(model, x.mesh, x.mesh, cache=cache)
    assert np.mean(p_self == np.arange(x.n_vertices)) > 0.95
    pz, cz = predict_map(model, x.mesh, y.mesh, cache=cache, zoomout=True)
    assert pz.shape == (x.n_vertices,) and cz.shape[0] > model.k
    # ZoomOut's size, step and samples are the caller's
    k1 = model.k + 6
    ps, cs = predict_map(model, x.mesh, y.mesh, cache=cache, zoomout=True, zoomout_to=k1,
                         zoomout_step=3, zoomout_samples=200)
    assert cs.shape == (k1, k1) and ps.shape == (x.n_vertices,)
    assert 0 <= ps.min() and ps.max() < y.n_vertices
    # ZoomOut's start: the network's k by default; another start fits C_k0 to the network's
    # point map and refines from there (known answer: the same steps by hand)
    from torch_awft.nn.fmap_net import predict_shapes, shape_for_mesh
    from torch_awft.spectral import fmaps

    sx, sy = (shape_for_mesh(model, s.mesh, cache=cache) for s in (x, y))
    kw = {"zoomout": True, "zoomout_to": k1, "zoomout_step": 3}
    default, _ = predict_shapes(model, sx, sy, **kw)
    same, _ = predict_shapes(model, sx, sy, zoomout_start=model.k, **kw)
    assert np.array_equal(default, same)
    k0 = model.k + 3
    pk, ck = predict_shapes(model, sx, sy, zoomout_start=k0, **kw)
    net, _ = predict_shapes(model, sx, sy)
    phi_x, phi_y = sx.ops.evecs.double().numpy(), sy.ops.evecs.double().numpy()
    mass_x = sx.ops.mass.double().numpy()
    c0 = fmaps.fmap_from_point_map(net, phi_y[:, :k0], phi_x[:, :k0], mass_x)
    c_ref, p_ref = fmaps.zoomout(c0, phi_y, phi_x, mass_x, k_final=k1, step=3)
    assert np.array_equal(pk, p_ref) and np.allclose(ck, c_ref.T) and ck.shape == (k1, k1)
    assert not np.array_equal(pk, default)  # the start changes the refined map
    with pytest.raises(Exception, match="zoomout_start"):
        predict_shapes(model, sx, sy, zoomout_start=0, **kw)
    # the features in ZoomOut's steps: the network's, as unit rows (the same steps by hand)
    pf, cf = predict_shapes(model, sx, sy, zoomout_feature_weight=0.3, **kw)
    with torch.no_grad():
        fx, fy = (torch.nn.functional.normalize(model.features(s), dim=-1).double().numpy()
                  for s in (sx, sy))
    c0 = fmaps.fmap_from_point_map(net, phi_y[:, :model.k], phi_x[:, :model.k], mass_x)
    c_ref, p_ref = fmaps.zoomout(c0, phi_y, phi_x, mass_x, k_final=k1, step=3,
                                 features_src=fy, features_tgt=fx, feature_weight=0.3)
    assert np.array_equal(pf, p_ref) and np.allclose(cf, c_ref.T)
    with pytest.raises(Exception, match="zoomout_feature_weight"):
        predict_shapes(model, sx, sy, zoomout_feature_weight=-1.0, **kw)
    # a size beyond the operators' eigenpairs stops there, and a WARNING says so, once
    import logging

    from torch_awft.nn import fmap_net

    fmap_net._CAPS_SAID.clear()
    kmax = min(sx.ops.evecs.shape[1], sy.ops.evecs.shape[1])
    with caplog.at_level(logging.WARNING, logger="torch_awft.nn.fmap_net"):
        for _ in range(2):
            _, cc = predict_shapes(model, sx, sy, zoomout=True, zoomout_to=10_000,
                                   zoomout_step=1)
    assert cc.shape == (kmax, kmax)
    assert caplog.text.count(f"ZoomOut to 10000 stops at {kmax}") == 1


def test_resume_gives_bit_identical_weights(cache, tmp_path):
    c = cfg(cache, **{"train.epochs": 2})
    full = T.train(c, out=tmp_path / "full", progress=False)
    T.train(c, out=tmp_path / "cut", progress=False, stop_after=1)
    cut = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)
    assert cut["epoch"] == 1
    # a new wall-clock budget is no new config (it is never reached here)
    resumed = T.train(cfg(cache, **{"train.epochs": 2, "train.max_minutes": 600.0}),
                      out=tmp_path / "cut", resume=True, progress=False)
    assert resumed.config["train"]["max_minutes"] == 600.0
    a = full.model.state_dict()
    b = resumed.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["loss"] for r in full.metrics[1:]] == [r["loss"] for r in resumed.metrics[1:]]
    for key, value in (("train.lr", 1e-2), ("model.width", 8)):
        with pytest.raises(ConfigError, match=f"differs .*{key}"):
            T.train(cfg(cache, **{"train.epochs": 2, key: value}), out=tmp_path / "cut",
                    resume=True, progress=False)


def test_unsupervised_training_lowers_its_loss(cache, tmp_path):
    res = T.train(cfg(cache, **{"train.epochs": 4, "train.loss": "unsupervised"}),
                  out=tmp_path / "unsup", progress=False)
    m = res.metrics
    assert {"orth", "lap", "bij"} <= {k.removeprefix("loss_") for k in m[1]}
    assert m[-1]["loss"] < m[1]["loss"] and math.isfinite(m[-1]["val_err"])


@pytest.mark.parametrize("inp", ["xyz", "wks"])
def test_other_inputs_train(cache, tmp_path, inp):
    res = T.train(cfg(cache, **{"train.epochs": 2, "input": inp}), out=tmp_path / inp,
                  progress=False)
    assert res.model.method == inp and all(math.isfinite(r["val_err"]) for r in res.metrics)


def _write_copies(ds, indices, folder: Path) -> None:
    """Each shape of ``indices`` written to ``folder`` with its vertices in a random order and
    its .vts rows carried through (a "remeshing" whose answer is known)."""
    import trimesh

    (folder / "corres").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in indices:
        s = ds[i]
        perm = rng.permutation(s.n_vertices)  # new vertex v is old vertex perm[v]
        inv = np.argsort(perm)
        v, f = np.asarray(s.mesh.vertices), np.asarray(s.mesh.faces)
        trimesh.Trimesh(v[perm], inv[f], process=False).export(folder / f"{s.name}.ply")
        np.savetxt(folder / "corres" / f"{s.name}.vts", inv[s.vts] + 1, fmt="%d")


def test_remeshed_copies_join_training_and_validation(cache, tmp_path):
    ds = T.make_dataset(cfg(cache))
    _write_copies(ds, [0, 1, 2, 3], tmp_path / "copies")
    res = T.train(cfg(cache, **{"train.epochs": 1, "val.n_pairs": 12,
                                "train.augment_remeshed": str(tmp_path / "copies")}),
                  out=tmp_path / "aug", progress=False)
    val = res.metrics[-1]["val"]["pairs"]
    names = {ds[2].name, ds[3].name}
    copies = {f"{n}@remeshed" for n in names}
    # every ordered pair of the 2 validation shapes and their 2 copies, each once
    assert sorted((a, b) for a, b, _ in val) == sorted(
        (a, b) for a in names | copies for b in names | copies if a != b)
    assert all(math.isfinite(e) for *_, e in val)
    # a shape and its own vertex-permuted copy: nearest features find the permutation
    own = [e for a, b, e in val if b == f"{a}@remeshed"]
    assert len(own) == 2 and max(own) < 0.02
    (tmp_path / "copies" / f"{ds[1].name}.ply").unlink()
    with pytest.raises(ConfigError, match=f"augment_remeshed: .* no copy of {ds[1].name}"):
        T.train(cfg(cache, **{"train.augment_remeshed": str(tmp_path / "copies")}),
                out=tmp_path / "aug2", progress=False)
    with pytest.raises(ConfigError, match="augment_remeshed"):
        T.load_fmap_config({"train": {"augment_remeshed": 3}})


def test_config_and_checkpoint_errors(cache, tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'model.widht'"):
        T.load_fmap_config({"model": {"widht": 3}})
    with pytest.raises(ConfigError, match="train.loss"):
        T.load_fmap_config({"train": {"loss": "triplet"}})
    with pytest.raises(ConfigError, match="'input'"):
        T.load_fmap_config({"input": "shot"})
    with pytest.raises(ConfigError, match="shapes.val"):
        T.load_fmap_config({"shapes": {"val": "9-3"}})
    with pytest.raises(ConfigError, match="overlaps"):
        T.train(cfg(cache, shapes={"train": [0, 1], "val": [1, 2]}), out=tmp_path / "o",
                progress=False)


def _one_line(exc: pytest.ExceptionInfo, path) -> None:
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg


def test_corrupt_foreign_and_missing_checkpoints_give_one_line_errors(tmp_path):
    foreign = tmp_path / "head.pt"
    torch.save({"head_state": {}}, foreign)
    with pytest.raises(TorchAWFTError, match="not a functional-map checkpoint") as e:
        load_fmap_checkpoint(foreign)
    _one_line(e, foreign)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"PK\x03\x04 this is not a torch file")
    with pytest.raises(TorchAWFTError, match="cannot read") as e:
        load_fmap_checkpoint(corrupt)
    _one_line(e, corrupt)
    old = tmp_path / "old.pt"
    torch.save({"kind": "fmap_net", "format": 1, "model_config": {}}, old)
    with pytest.raises(TorchAWFTError, match="format 1") as e:
        load_fmap_checkpoint(old)
    _one_line(e, old)
    wrong = tmp_path / "wrong.pt"
    torch.save({"kind": "fmap_net", "format": T_format(), "model_config": {"in_channels": 4},
                "model_state": {"bogus": torch.zeros(1)}}, wrong)
    with pytest.raises(TorchAWFTError, match="does not match") as e:
        load_fmap_checkpoint(wrong)
    _one_line(e, wrong)
    with pytest.raises(TorchAWFTError, match="not found") as e:
        load_fmap_checkpoint(tmp_path / "none.pt")
    with pytest.raises(TorchAWFTError, match="no shipped model of that name") as e:
        load_fmap_checkpoint("no_such_model")
    assert "\n" not in str(e.value)


def T_format() -> int:
    from torch_awft.nn.fmap_net import CHECKPOINT_FORMAT

    return CHECKPOINT_FORMAT


def test_validation_keeps_no_autograd_graph():
    """``validate`` only scores maps: the features of every validation shape are computed
    without gradients (a graph kept for each shape is memory and time for nothing), and the
    model's training flag comes back as it was."""
    from types import SimpleNamespace

    from torch_awft.training.fmap_model import rows_error, validate

    n, k = 6, 2
    weight = torch.nn.Parameter(torch.ones((), dtype=torch.float64))
    grad_enabled = []

    class Stub:
        training = True

        def __init__(self):
            self.k = k

        def eval(self):
            self.training = False

        def train(self, mode=True):
            self.training = mode

        def features(self, shape):
            grad_enabled.append(torch.is_grad_enabled())
            return weight * shape.coords

        def fmap(self, fx, fy, x, y):
            return weight * torch.eye(k, dtype=torch.float64)

    evecs, _, mass = _basis(n, k, seed=0)
    v = np.random.default_rng(0).normal(size=(n, 3))

    def shape(name):
        return SimpleNamespace(name=name, vertices=v, coords=torch.from_numpy(v), area=4.0,
                               vts=torch.arange(n), ops=SimpleNamespace(evecs=evecs, mass=mass))

    model = Stub()
    out = validate(model, {0: shape("a"), 1: shape("b")}, [(0, 1)])
    assert grad_enabled == [False, False] and model.training
    # identical shapes: the nearest feature of each vertex is itself, the error is zero
    assert out["err"] == rows_error(v, 4.0, np.arange(n), np.arange(n), np.arange(n)) == 0.0
