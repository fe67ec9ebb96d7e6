"""The learned functional-map model: DiffusionNet features → regularised functional maps
(GeomFmaps / ULRSSM style), with selectable input channels.

Layer 4 (torch).  For a pair of shapes X (N_x vertices) and Y (N_y vertices)::

    input (N, C) ─standardise─▶ DiffusionNet ─▶ feat (N, D) ──Φᵀ M──▶ A (K, D)
    A_x, A_y, λ_x, λ_y ──FunctionalMapLayer──▶ C_xy (K, K)  (and C_yx: bidirectional)
    feat_x, feat_y ──softmax(⟨f̂_y, f̂_x⟩ / T)──▶ soft point map Π_yx (coupled to C_xy)
    test time: point map X → Y by nearest features (optionally refined by ZoomOut)

* :func:`regularized_fmap` / :class:`FunctionalMapLayer` (:mod:`torch_awft.nn.fmap_layer`):
  the regularised least squares ``C = argmin ‖C A_x − A_y‖² + λ Σ_ij M_ij C_ij²`` with a mask
  ``M`` of eigenvalue differences (resolvent mask of ULRSSM), solved row by row in closed form
  with one batched :func:`torch.linalg.solve` (differentiable; passes ``gradcheck`` in
  float64); point maps from a functional map or from features.
* :class:`FmapNet`: input stage (per-channel standardisation, log for positive signatures)
  and :class:`~torch_awft.nn.diffusion_net.DiffusionNet` (width 128, 4 blocks, output 256 by
  default, as in ULRSSM), then the functional-map layer.
* Inputs (:data:`INPUTS`, :mod:`torch_awft.nn.fmap_inputs`): ``xyz`` (coordinates, random
  rotations in training), ``wks`` (128 energies), ``hks`` (16 times), ``awft`` (the untrained
  ``paper-awft80``), ``awft-eq`` (the same by the paper's formula, no window normalisation),
  ``awft+wks`` and ``awft-learn`` (the AWFT computed inside the model by
  :class:`~torch_awft.nn.layer.AWFTLayer` with learnable τ, trained end to end).  All are
  computed from the cached bases of the ``paper-awft`` operators
  (:func:`input_precompute_config`).
* Losses (:mod:`torch_awft.nn.fmap_losses`): :func:`fmap_supervised_loss`
  (``‖C − C_gt‖²``), :func:`fmap_unsupervised_loss` (orthogonality, Laplacian commutativity,
  bijectivity) and :func:`coupling_loss` (the spatial–spectral coupling of ULRSSM between C and
  the soft point map).
* Inference: :func:`load_fmap_checkpoint` (a file or the name of a shipped model such as
  ``"faust_r"``) and :func:`predict_map` (meshes in, point map and functional map out).

Conventions: ``C_xy`` has shape ``(K_y, K_x)`` and maps the spectral coefficients of a function
on X to those of its transport on Y (``Φ_y C_xy a ≈ f∘T`` for ``f = Φ_x a``).  Eigenvalues are
divided by the larger of the two shapes' largest eigenvalue before building masks or
commutativity terms, so that ``lam`` does not depend on the shapes' scale.

This module defines the model and the inference interface and is the one import path of every
public name of the learned functional maps.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from torch_awft._validation import validate
from torch_awft.errors import TorchAWFTError
from torch_awft.nn._checkpoint import load_weights
from torch_awft.nn.diffusion_net import DiffusionNet
from torch_awft.nn.fmap_inputs import (
    INPUTS,
    FmapShape,
    _check_input,
    input_precompute_config,
    make_shape,
    shape_arrays,
)
from torch_awft.nn.fmap_layer import (
    FunctionalMapLayer,
    feature_point_map,
    fmap_mask,
    point_map_from_fmap,
    regularized_fmap,
    spectral_coefficients,
)
from torch_awft.nn.fmap_losses import (
    coupling_loss,
    fmap_supervised_loss,
    fmap_unsupervised_loss,
    ground_truth_fmap,
)
from torch_awft.nn.heads import DescriptorHead

__all__ = [
    "CHECKPOINT_FORMAT",
    "INPUTS",
    "FmapNet",
    "FmapShape",
    "FunctionalMapLayer",
    "coupling_loss",
    "feature_point_map",
    "fmap_mask",
    "fmap_supervised_loss",
    "fmap_unsupervised_loss",
    "ground_truth_fmap",
    "input_precompute_config",
    "load_fmap_checkpoint",
    "make_shape",
    "point_map_from_fmap",
    "predict_map",
    "regularized_fmap",
    "shape_arrays",
    "spectral_coefficients",
]

#: Version of the checkpoint dictionary written by :mod:`torch_awft.training.fmap`
#: (2: DiffusionNet features; format 1 was the two-block "lite" network, no longer loadable).
CHECKPOINT_FORMAT = 2

log = logging.getLogger(__name__)
_CAPS_SAID: set[tuple[int, int]] = set()  # (asked, capped) ZoomOut sizes already warned of


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------


class FmapNet(nn.Module):
    """Deep functional maps on DiffusionNet features, for one of the :data:`INPUTS`.

    Parameters
    ----------
    in_channels : C, channels of the input (80 for ``awft``, 128 for ``wks``, 3 for ``xyz``;
        for ``awft-learn`` the number of channels the AWFT layer outputs, 80)
    input : name of the input (:data:`INPUTS`)
    out_channels : D, the feature size (256, ULRSSM)
    width, n_blocks, dropout : DiffusionNet width (128), blocks (4), MLP dropout
    k : eigenpairs of the functional map (30)
    k_diffusion : isotropic eigenpairs of the diffusion (128, DiffusionNet's default)
    lam, mask, gamma : :class:`FunctionalMapLayer` settings
    temperature : of the soft point map (:func:`coupling_loss`)
    frames : frames mode of the AWFT inputs ("aligned")

    Shapes
    ------
    ``features(shape)`` → (N, D); ``fmap(feat_x, feat_y, x, y)`` → C_xy (k, k).
    The input stage standardises every channel with statistics frozen from training shapes
    (:meth:`fit_normalization`), after ``log`` for the positive signatures (all but ``xyz``).
    """

    def __init__(self, in_channels: int, *, input: str = "awft", out_channels: int = 256,
                 width: int = 128, n_blocks: int = 4, k: int = 30, k_diffusion: int = 128,
                 lam: float = 100.0, mask: str = "resolvent", gamma: float = 0.5,
                 dropout: float = 0.0, temperature: float = 0.07,
                 frames: str = "aligned") -> None:
        super().__init__()
        _check_input(input)
        if k_diffusion < k:
            raise ValueError(f"FmapNet: k_diffusion ({k_diffusion}) must be >= k ({k})")
        self.input_name, self.frames = str(input), str(frames)
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.k, self.k_diffusion = int(k), int(k_diffusion)
        self.temperature = float(temperature)
        self.awft = None
        if input == "awft-learn":
            from torch_awft.nn.descriptors import preset_layer

            self.awft = preset_layer("paper-awft80", learn_tau=True)
        self.input = DescriptorHead(in_channels, width, hidden=(), log_input=input != "xyz",
                                    normalize_output=False)
        self.net = DiffusionNet(width, out_channels, width, n_blocks, dropout=dropout,
                                k_eig=k_diffusion)
        self.fmap_layer = FunctionalMapLayer(lam=lam, mask=mask, gamma=gamma)

    @property
    def method(self) -> str:
        """The input name (what the evaluation reports the model as)."""
        return self.input_name

    def _dtype(self) -> torch.dtype:
        return self.input.mlp[0].weight.dtype

    def input_channels(self, shape: FmapShape, desc: Tensor | None = None) -> Tensor:
        """The (N, C) input channels of a shape (``desc`` overrides ``shape.desc``, e.g. a
        rotated copy of the coordinates)."""
        d = shape.desc if desc is None else desc
        if self.awft is not None:
            if shape.bases is None:
                raise ValueError(f"{shape.name}: input awft-learn needs the shape's bases")
            return self.awft(d.to(self._dtype()), shape.bases)
        return d.to(self._dtype())

    @torch.no_grad()
    def fit_normalization(self, shapes: Sequence[FmapShape]) -> FmapNet:
        """Freeze the input standardisation from training shapes."""
        self.input.fit_normalization([self.input_channels(s) for s in shapes])
        return self

    def features(self, shape: FmapShape, desc: Tensor | None = None) -> Tensor:
        """Per-vertex features (N, D)."""
        return self.net(self.input(self.input_channels(shape, desc)), shape.ops)

    def fmap(self, feat_x: Tensor, feat_y: Tensor, x: FmapShape, y: FmapShape) -> Tensor:
        """C_xy (k, k) from the features of X and Y (first ``k`` eigenpairs)."""
        dt, k = self._dtype(), self.k
        return self.fmap_layer(feat_x, feat_y, x.ops.evecs[:, :k].to(dt),
                               y.ops.evecs[:, :k].to(dt), x.ops.mass.to(dt), y.ops.mass.to(dt),
                               x.ops.evals[:k].to(dt), y.ops.evals[:k].to(dt))

    def config(self) -> dict[str, Any]:
        """Constructor arguments; ``FmapNet(**net.config())`` rebuilds the same layout."""
        return {
            "in_channels": self.in_channels, "input": self.input_name,
            "out_channels": self.out_channels, "width": self.net.width,
            "n_blocks": self.net.n_blocks, "k": self.k, "k_diffusion": self.k_diffusion,
            "lam": self.fmap_layer.lam, "mask": self.fmap_layer.mask,
            "gamma": self.fmap_layer.gamma, "dropout": self.net.dropout,
            "temperature": self.temperature, "frames": self.frames,
        }


# ---------------------------------------------------------------------------------------------
# Inference interface
# ---------------------------------------------------------------------------------------------


def _pretrained_dir() -> Path:
    from importlib import resources

    return Path(str(resources.files("torch_awft") / "pretrained"))


def _resolve_checkpoint(path_or_name: str | os.PathLike) -> Path:
    p = Path(path_or_name)
    if p.is_file():
        return p
    s = str(path_or_name)
    if "/" not in s and os.sep not in s and not s.endswith(".pt"):
        cand = _pretrained_dir() / f"{s}.pt"
        if cand.is_file():
            return cand
        shipped = sorted(q.stem for q in _pretrained_dir().glob("*.pt"))
        raise TorchAWFTError(f"{s}: no such checkpoint file and no shipped model of that name "
                             f"(shipped: {', '.join(shipped) or 'none'})")
    raise TorchAWFTError(f"{p}: functional-map checkpoint not found")


def load_fmap_checkpoint(path_or_name: str | os.PathLike) -> FmapNet:
    """The :class:`FmapNet` of a checkpoint, in eval mode on CPU.

    Parameters
    ----------
    path_or_name : a checkpoint file (written by :mod:`torch_awft.training.fmap`), or the name
        of a model shipped with the package (``"faust_r"``: AWFT input, ``"faust_r_wks"``:
        WKS input; files ``torch_awft/pretrained/<name>.pt``)

    Raises
    ------
    TorchAWFTError
        Missing, unreadable or corrupt file, or not a checkpoint of this model (one line,
        naming the file).
    """
    path = _resolve_checkpoint(path_or_name)
    state = load_weights(path, "functional-map checkpoint")
    if not isinstance(state, Mapping) or state.get("kind") != "fmap_net":
        raise TorchAWFTError(f"{path}: not a functional-map checkpoint (written by "
                             "torch_awft.training.fmap)")
    if state.get("format") != CHECKPOINT_FORMAT:
        raise TorchAWFTError(f"{path}: checkpoint format {state.get('format')!r}, this version "
                             f"reads format {CHECKPOINT_FORMAT} (retrain or update torch_awft)")
    try:
        model = FmapNet(**state["model_config"])
        model.load_state_dict(state["model_state"])
    except (KeyError, TypeError, ValueError, RuntimeError, TorchAWFTError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TorchAWFTError(f"{path}: functional-map checkpoint does not match this model "
                             f"({msg[:200]})") from None
    return model.float().eval()


def shape_for_mesh(model: FmapNet, mesh: Any, *, cache: Any = None, name: str = "",
                   bases: Any = None) -> FmapShape:
    """The :class:`FmapShape` of a mesh for ``model``: bases (through the precompute
    ``cache``, unless ``bases`` are given), input channels and operators."""
    if bases is None:
        from torch_awft.geometry.precompute import precompute

        bases = precompute(mesh, config=input_precompute_config(model.input_name, model.frames),
                           cache=cache)
    arrays = shape_arrays(mesh, model.input_name, bases, k_diffusion=model.k_diffusion,
                          frames=model.frames)
    return make_shape(arrays, name=name, bases=bases if model.awft is not None else None)


@torch.no_grad()
def predict_shapes(model: FmapNet, x: FmapShape, y: FmapShape, *, zoomout: bool = False,
                   zoomout_to: int = 100, zoomout_step: int = 5, feat_x: Tensor | None = None,
                   feat_y: Tensor | None = None, zoomout_samples: int | None = None,
                   zoomout_start: int | None = None, zoomout_feature_weight: float = 0.0
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """:func:`predict_map` on prepared shapes (:func:`shape_for_mesh`); ``feat_x`` /
    ``feat_y`` are the shapes' features when already computed (``model.features``, eval
    mode), so that many pairs share them."""
    from torch_awft.spectral import fmaps

    validate({"zoomout_to": zoomout_to, "zoomout_step": zoomout_step,
              "zoomout_samples": zoomout_samples, "zoomout_start": zoomout_start,
              "zoomout_feature_weight": zoomout_feature_weight},
             fmaps.SETTINGS_CONSTRAINTS, "predict_shapes")
    was = model.training
    model.eval()
    try:
        fx = model.features(x) if feat_x is None else feat_x
        fy = model.features(y) if feat_y is None else feat_y
        c_xy = model.fmap(fx, fy, x, y).double().numpy()
        p2p = feature_point_map(fx, fy)
    finally:
        model.train(was)
    if zoomout:
        kmax = min(x.ops.evecs.shape[1], y.ops.evecs.shape[1])
        k0 = min(zoomout_start or model.k, kmax)
        k1 = k0 + max(0, (min(zoomout_to, kmax) - k0) // zoomout_step) * zoomout_step
        if k1 < zoomout_to and (zoomout_to, k1) not in _CAPS_SAID:  # once per process
            _CAPS_SAID.add((zoomout_to, k1))
            log.warning("ZoomOut to %d stops at %d: the shapes' operators hold %d eigenpairs "
                        "(the model's k_diffusion) and ZoomOut grows from %d in steps of %d",
                        zoomout_to, k1, kmax, k0, zoomout_step)
        phi_x = x.ops.evecs.double().numpy()
        phi_y = y.ops.evecs.double().numpy()
        mass_x = x.ops.mass.double().numpy()
        c_yx = fmaps.fmap_from_point_map(p2p, phi_y[:, :k0], phi_x[:, :k0], mass_x)
        if k1 > k0:
            samples = fmaps.sample_vertices(phi_x.shape[0], zoomout_samples)
            feats = {}
            if zoomout_feature_weight > 0:  # cosine similarity: unit rows
                unit = [nn.functional.normalize(f, dim=-1).double().numpy() for f in (fy, fx)]
                feats = {"features_src": unit[0], "features_tgt": unit[1],
                         "feature_weight": zoomout_feature_weight}
            c_yx, p2p = fmaps.zoomout(c_yx, phi_y, phi_x, mass_x, k_final=k1, step=zoomout_step,
                                      samples=samples, **feats)
        c_xy = np.ascontiguousarray(c_yx.T)  # adjoint: C is orthogonal for an isometry
    return np.asarray(p2p, np.int64), c_xy


def predict_map(model: FmapNet, mesh_x: Any, mesh_y: Any, *, cache: Any = None,
                zoomout: bool = False, zoomout_to: int = 100, zoomout_step: int = 5,
                zoomout_samples: int | None = None, zoomout_start: int | None = None,
                zoomout_feature_weight: float = 0.0
                ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Match two meshes with a trained model; computes the bases and inputs it needs.

    Parameters
    ----------
    model : :class:`FmapNet` (:func:`load_fmap_checkpoint`)
    mesh_x, mesh_y : :class:`~torch_awft.geometry.mesh.Mesh`
    cache : bases cache folder or :class:`~torch_awft.geometry.cache.BasesCache` (None: none)
    zoomout : refine the map from the features by ZoomOut (k → ``zoomout_to`` in steps of
        ``zoomout_step``), on the shapes' operators: capped at the model's ``k_diffusion``
        eigenpairs (128 for the shipped models; a WARNING says so once per process)
    zoomout_samples : ZoomOut iterates on this many vertices of X when X has more (as
        :attr:`~torch_awft.spectral.fmaps.FmapSettings.zoomout_samples`; None: every vertex)
    zoomout_start : ZoomOut starts from the map of this size fitted to the network's point
        map (None: the network's ``k``; capped at the eigenpairs of the bases)
    zoomout_feature_weight : weight of the network's features (unit rows) in ZoomOut's
        point-map steps (:func:`~torch_awft.spectral.zoomout.zoomout`; 0: spectral only)

    Returns
    -------
    map_xy : (N_x,) int64, ``map_xy[i]`` = the vertex of Y matched to vertex i of X (nearest
        features, or ZoomOut's map)
    C_xy : (K_y, K_x) float64 functional map X → Y: the network's (k × k) without ZoomOut;
        with it, the adjoint of ZoomOut's final map (``zoomout_to`` square)
    """
    x = shape_for_mesh(model, mesh_x, cache=cache, name="x")
    y = shape_for_mesh(model, mesh_y, cache=cache, name="y")
    return predict_shapes(model, x, y, zoomout=zoomout, zoomout_to=zoomout_to,
                          zoomout_step=zoomout_step, zoomout_samples=zoomout_samples,
                          zoomout_start=zoomout_start,
                          zoomout_feature_weight=zoomout_feature_weight)
