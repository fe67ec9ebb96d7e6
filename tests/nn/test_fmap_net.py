"""The learned functional-map network: the fmap layer (gradcheck, known answers), ground truth,
a tiny synthetic training run with checkpoint/resume, and the point-map interface.

Training tests use 4 SyntheticHumans at 602 vertices whose bases and descriptors are computed
once per module into a temporary cache (about 10-15 s on the loaded 2-core machine).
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
from torch_awft.geometry.bases import OperatorConfig, SpectralBases  # noqa: E402
from torch_awft.nn.fmap_net import (  # noqa: E402
    FmapNet,
    FunctionalMapLayer,
    fmap_mask,
    fmap_unsupervised_loss,
    ground_truth_fmap,
    learned_point_map,
    load_fmap_checkpoint,
    point_map_from_fmap,
    regularized_fmap,
)
from training import train_fmap as T  # noqa: E402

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


def _spectral_bases(n: int, k: int, seed: int) -> SpectralBases:
    evecs, evals, mass = _basis(n, k, seed)
    return SpectralBases(mass.numpy(), float(mass.sum()), [OperatorConfig(0.0, 0.0)],
                         evals.numpy()[None], evecs.numpy()[None].astype(np.float32))


def test_learned_point_map_on_identical_shapes_is_the_identity():
    torch.manual_seed(0)
    net = FmapNet(12, out_channels=16, width=16, n_blocks=1, k=8, k_diffusion=12)
    bases = _spectral_bases(80, 12, 9)
    desc = np.random.default_rng(0).random((80, 12))
    net.fit_normalization(torch.as_tensor(desc, dtype=torch.float32))
    p2p = learned_point_map(net, desc, desc, bases, bases)
    assert p2p.shape == (80,) and p2p.dtype == np.int64
    assert np.array_equal(p2p, np.arange(80))


def test_fmapnet_errors():
    with pytest.raises(ValueError, match="k_diffusion"):
        FmapNet(4, k=30, k_diffusion=20)
    with pytest.raises(ValueError, match="mask"):
        FunctionalMapLayer(mask="diag")
    net = FmapNet(4, k=4, k_diffusion=6, n_blocks=1)
    ev, lv, mv = _basis(10, 5, 0)
    with pytest.raises(ValueError, match="eigenpairs"):
        net.features(torch.rand(10, 4), ev, lv, mv)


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
    assert trained.best["val_err"] < m[0]["val_err"]
    assert m[-1]["val_fmap_err"] < m[0]["val_fmap_err"]
    for name in ("last.pt", "best.pt", "metrics.jsonl", "config.yaml", "train.log"):
        assert (trained.out / name).is_file()


def test_checkpoint_reloads_and_matches_a_shape_to_itself(trained, cache):
    from torch_awft.apps.correspondence import describe_samples

    model = load_fmap_checkpoint(trained.out / "best.pt")
    assert not model.training and model.method == "awft" and model.frames == "aligned"
    ds = T.make_dataset(cfg(cache))
    s = ds[2]
    desc = describe_samples([s], ["awft"], progress=False)["awft"][s.name]
    p2p = learned_point_map(model, desc, desc, s.bases, s.bases)
    assert p2p.shape == (s.n_vertices,)
    wrong = np.flatnonzero(p2p != np.arange(s.n_vertices))
    assert wrong.size <= 0.01 * s.n_vertices
    # the remaining "errors" are ties: vertices with the same spectral embedding
    emb = np.asarray(s.bases.evecs[0][:, : model.k], np.float64)
    assert np.abs(emb[wrong] - emb[p2p[wrong]]).max(initial=0.0) < 1e-6 * np.abs(emb).max()


def test_resume_gives_bit_identical_weights(cache, tmp_path):
    c = cfg(cache, **{"train.epochs": 2})
    full = T.train(c, out=tmp_path / "full", progress=False)
    T.train(c, out=tmp_path / "cut", progress=False, stop_after=1)
    cut = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)
    assert cut["epoch"] == 1
    resumed = T.train(c, out=tmp_path / "cut", resume=True, progress=False)
    a = full.model.state_dict()
    b = resumed.model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["loss"] for r in full.metrics[1:]] == [r["loss"] for r in resumed.metrics[1:]]
    with pytest.raises(ConfigError, match="differs"):
        T.train(cfg(cache, **{"train.epochs": 2, "train.lr": 1e-2}), out=tmp_path / "cut",
                resume=True, progress=False)


def test_unsupervised_training_lowers_its_loss(cache, tmp_path):
    res = T.train(cfg(cache, **{"train.epochs": 4, "train.loss": "unsupervised"}),
                  out=tmp_path / "unsup", progress=False)
    m = res.metrics
    assert {"loss_orth", "loss_lap", "loss_bij"} <= set(m[1])
    assert m[-1]["loss"] < m[1]["loss"] and math.isfinite(m[-1]["val_err"])


def test_config_and_checkpoint_errors(cache, tmp_path):
    with pytest.raises(ConfigError, match="unknown key 'model.widht'"):
        T.load_fmap_config({"model": {"widht": 3}})
    with pytest.raises(ConfigError, match="train.loss"):
        T.load_fmap_config({"train": {"loss": "triplet"}})
    with pytest.raises(ConfigError, match="shapes.val"):
        T.load_fmap_config({"shapes": {"val": "9-3"}})
    with pytest.raises(ConfigError, match="overlaps"):
        T.train(cfg(cache, shapes={"train": [0, 1], "val": [1, 2]}), out=tmp_path / "o",
                progress=False)
    bogus = tmp_path / "head.pt"
    torch.save({"head_state": {}}, bogus)
    with pytest.raises(TorchAWFTError, match="not a functional-map checkpoint"):
        load_fmap_checkpoint(bogus)
