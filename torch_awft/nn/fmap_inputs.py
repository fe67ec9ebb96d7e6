"""Per-shape inputs of the learned functional-map model: channel sets, arrays, shapes.

Layer nn (torch).  :data:`INPUTS` names the input channel sets of
:class:`~torch_awft.nn.fmap_net.FmapNet`; :func:`shape_arrays` computes everything the model
needs of one mesh as numpy arrays (what training caches on disk) and :func:`make_shape` turns
them into an :class:`FmapShape`.  All inputs are computed from the bases of
:func:`input_precompute_config`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from torch_awft.errors import TorchAWFTError
from torch_awft.nn.diffusion_net import SurfaceOperators

__all__ = ["INPUTS", "FmapShape", "input_precompute_config", "make_shape", "shape_arrays"]

#: Input channel sets of :class:`~torch_awft.nn.fmap_net.FmapNet` → the descriptor presets
#: behind them (:mod:`torch_awft.nn.descriptors`); ``xyz`` and ``awft-learn`` are computed here.
INPUTS: dict[str, tuple[str, ...]] = {
    "xyz": (),
    "wks": ("wks128",),
    "hks": ("hks16",),
    "awft": ("paper-awft80",),
    "awft-eq": ("paper-awft80-eq",),
    "awft+wks": ("paper-awft80", "wks128"),
    "awft-learn": ("paper-awft80",),
}


def _check_input(name: str) -> None:
    if name not in INPUTS:
        raise TorchAWFTError(f"unknown functional-map input {name!r}; choose from "
                             f"{sorted(INPUTS)}")


def input_precompute_config(name: str, frames: str = "aligned"):
    """The :class:`~torch_awft.geometry.config.PrecomputeConfig` whose bases serve input ``name``.

    ``xyz``, ``wks``, ``hks`` need the isotropic operator only (K = 200); the AWFT inputs the
    nine operators of ``paper-awft``.  Bases with more operators serve any input (training
    uses the ``paper-awft`` bases for all of them).
    """
    from torch_awft.nn.descriptors import preset_config

    _check_input(name)
    return preset_config("paper-awft" if name.startswith("awft") else "wks128", frames)


@dataclass(eq=False)
class FmapShape:
    """One shape as :class:`~torch_awft.nn.fmap_net.FmapNet` consumes it.

    Attributes
    ----------
    name : shape name
    ops : :class:`~torch_awft.nn.diffusion_net.SurfaceOperators` (isotropic eigenpairs,
        mass, tangent gradients)
    desc : (N, C) float tensor, the input channels; for ``awft-learn`` the AWFT input
        functions (N, F) that the model's :class:`~torch_awft.nn.layer.AWFTLayer` transforms
    bases : the shape's :class:`~torch_awft.geometry.bases.SpectralBases` (``awft-learn`` only)
    vertices : (N, 3) float64, optional (validation)
    vts : (R,) int64 correspondence rows, optional (ground truth)
    area : total area
    """

    name: str
    ops: SurfaceOperators
    desc: Tensor
    bases: Any = None
    vertices: NDArray[np.float64] | None = None
    vts: Tensor | None = None
    area: float = 1.0


def shape_arrays(mesh: Any, name: str, bases: Any, *, k_diffusion: int = 128,
                 frames: str = "aligned") -> dict[str, NDArray]:
    """Everything :class:`~torch_awft.nn.fmap_net.FmapNet` needs of one mesh, as numpy arrays
    (to cache on disk).

    Parameters
    ----------
    mesh : :class:`~torch_awft.geometry.mesh.Mesh`
    name : an input of :data:`INPUTS`
    bases : :class:`~torch_awft.geometry.bases.SpectralBases` of :func:`input_precompute_config`
        (or a superset), with ≥ ``k_diffusion`` isotropic eigenpairs
    k_diffusion : isotropic eigenpairs kept
    frames : frames mode of the AWFT descriptors

    Returns
    -------
    dict with ``desc`` (N, C) float32, ``evecs`` (N, k_diffusion) float32, ``evals``
    (k_diffusion,) float32, ``mass`` (N,) float32, ``grad_rows``, ``grad_cols`` (E,) int64 and
    ``grad_vals`` (E,) float32 (the (2N × N) stacked tangent gradient, COO), ``area`` () float64
    """
    from torch_awft.geometry.gradients import gradient_operator
    from torch_awft.nn.descriptors import compute_descriptor, preset_functions

    _check_input(name)
    evals, evecs = bases.basis(0.0, 0.0)
    if evecs.shape[1] < k_diffusion:
        raise TorchAWFTError(f"{mesh.source if hasattr(mesh, 'source') else 'mesh'}: "
                             f"{evecs.shape[1]} eigenpairs, the model needs {k_diffusion}")
    mass = np.asarray(bases.mass, np.float64)
    v = np.asarray(mesh.vertices, np.float64)
    if name == "xyz":
        # centred on the centre of mass, unit area: rotations are left to the augmentation
        desc = (v - (mass[:, None] * v).sum(0) / mass.sum()) / math.sqrt(mass.sum())
    elif name == "awft-learn":
        desc = preset_functions("paper-awft80", mesh, bases, frames)
    else:
        desc = np.concatenate([compute_descriptor(mesh, p, frames=frames, bases=bases)[0]
                               for p in INPUTS[name]], axis=1)
    gx, gy, _ = gradient_operator(v, mesh.faces_oriented)
    gx, gy = gx.tocoo(), gy.tocoo()
    n = v.shape[0]
    return {
        "desc": np.asarray(desc, np.float32),
        "evecs": np.array(evecs[:, :k_diffusion], np.float32),
        "evals": np.asarray(evals[:k_diffusion], np.float32),
        "mass": mass.astype(np.float32),
        "grad_rows": np.concatenate([gx.row, gy.row + n]).astype(np.int64),
        "grad_cols": np.concatenate([gx.col, gy.col]).astype(np.int64),
        "grad_vals": np.concatenate([gx.data, gy.data]).astype(np.float32),
        "area": np.asarray(float(mass.sum())),
    }


def make_shape(arrays: Mapping[str, NDArray], *, name: str = "", bases: Any = None,
               vertices: NDArray | None = None, vts: NDArray | None = None,
               dtype: torch.dtype = torch.float32) -> FmapShape:
    """A :class:`FmapShape` from the arrays of :func:`shape_arrays`."""
    ops = SurfaceOperators.from_coo(arrays["evecs"], arrays["evals"], arrays["mass"],
                                    arrays["grad_rows"], arrays["grad_cols"],
                                    arrays["grad_vals"], dtype=dtype)
    return FmapShape(name=name, ops=ops, desc=torch.as_tensor(arrays["desc"], dtype=dtype),
                     bases=bases, vertices=None if vertices is None else np.asarray(vertices),
                     vts=None if vts is None else torch.as_tensor(np.asarray(vts, np.int64)),
                     area=float(arrays["area"]))

