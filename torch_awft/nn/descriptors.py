"""Descriptor presets: the paper's AWFT/WFT descriptors and the classical baselines.

Layer 4 (torch).  Every preset is data (:class:`DescriptorPreset`): which operators, in which
channel order, which input functions, which window scales, how many frequencies and which
output mode.  :func:`compute_descriptor` turns a mesh (or precomputed bases) into an
``(N, C)`` float64 array in the preset's channel order plus the channel names.

Presets
-------
``paper-awft``
    The authors' ``compute_AWFTdesc`` demo (spec §1, §11): functions geovec3, geovec4,
    ShapeIndex, Fiedler, Constant; τ ∈ {0.002, 0.05}; operator slots iso (listed α=100),
    iso (listed α=300), then 45°, 90°, 135°, 180° (≡ 0°) × α ∈ {100, 300}; K = 200; TWP with
    per-channel unit L2 norm.  100 channels, channel = 50·iτ + 10·iangle + 5·iα + ifunction,
    the isotropic block twice, exactly as the authors' code lays it out.
``paper-awft80``
    The paper's 80 channels (§12 item 8): the same without the isotropic blocks.
``paper-wft``
    The authors' ``compute_WFTdesc`` demo (spec §10): 10 functions × 5 τ on the isotropic basis.
``wft``
    Isotropic WFT with the AWFT preset's functions and τ (10 channels): the fair isotropic
    counterpart of ``paper-awft80``.
``bmm``
    The BMM descriptor of the paper's Figure 7: the first 20 WFT coefficients of five geometry
    vectors (geovec1, 3, 4, 5, 6) at τ ∈ {0.002, 0.05}, 200 channels.  Raw coefficients
    change sign with the eigenvectors, so their absolute values are used (``mode="abs"``).
``segmentation``
    f = 1, τ = 0.002, α ∈ {100, 300} × θ ∈ {0, 45°, 90°, 135°}, K = 50, squared coefficients:
    400 columns, unnormalised (protocols §1.1(b); column scaling belongs to the clustering).
``saliency``
    f = log(1 + |H|/ε), ε = 1e-3·mean|H| (protocols §2.1's default), α = 300, θ = lπ/12 (l = 0..11),
    τ ∈ {0.0002, 0.0007, 0.001, 0.0015, 0.0055}, TWP, unnormalised: 60 maps.
``hks``, ``wks``, ``gps``
    Heat and wave kernel signatures (protocols §3.4 defaults, unit-area) and the Global Point
    Signature (d = 20, protocols §1.1(a)) on the isotropic basis.
``wks128``, ``hks16``
    The same signatures with 128 energies (ULRSSM's DiffusionNet input) and 16 times.
``paper-awft80-eq``
    ``paper-awft80`` computed with the paper's formula, Eqs. (10)–(12): no division of the
    translated windows by their norms (spec §12 item 6; ``window_norm=False``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torch_awft._progress import is_large, phase
from torch_awft.errors import ConfigError
from torch_awft.geometry import functions as fn
from torch_awft.geometry.bases import SpectralBases, canonical_config, operator_label
from torch_awft.geometry.cache import mesh_key
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.laplacian import lumped_mass
from torch_awft.geometry.mesh import Mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.nn.layer import AWFTLayer
from torch_awft.nn.transform import channel_labels, normalize_channels

__all__ = [
    "PRESETS",
    "DescriptorPreset",
    "compute_descriptor",
    "gps",
    "preset_config",
    "preset_functions",
    "preset_layer",
]

_MATCHING_SLOTS_DEG = [(0, 0), (0, 0)] + [(a, t) for t in (45, 90, 135, 180) for a in (100, 300)]


@dataclass(frozen=True)
class DescriptorPreset:
    """A descriptor recipe.

    Attributes
    ----------
    name : preset name
    kind : "transform" (WFT/AWFT) or one of "hks", "wks", "gps"
    slots : operators in channel order, ``(alpha, theta_deg)``, repeats allowed
    functions : input function names (see :data:`torch_awft.geometry.functions.FUNCTION_NAMES`)
    taus : window scales τ (unit-area units)
    k : eigenpairs used (window, modulation and TWP)
    mode : "twp", "abs", "squared" or "coeffs"
    n_freq : frequencies kept for coefficient modes (None = all k)
    normalize : divide each channel by its L2 norm over vertices
    window_norm : divide each translated window by its norm (the authors' code); False is
        the paper's Eq. (10)
    n_out : channels of an ``hks`` / ``wks`` signature (times / energies; None: 100)
    """

    name: str
    kind: str = "transform"
    slots: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    functions: tuple[str, ...] = ()
    taus: tuple[float, ...] = ()
    k: int = 200
    mode: str = "twp"
    n_freq: int | None = None
    normalize: bool = True
    window_norm: bool = True
    n_out: int | None = None

    @property
    def operators(self) -> list[tuple[float, float]]:
        """Distinct ``(alpha, theta_radians)`` the preset needs, isotropic included."""
        out = [canonical_config(0.0, 0.0)]
        for a, t in self.slots:
            c = canonical_config(a, math.radians(t))
            if c not in out:
                out.append(c)
        return out


_AWFT_FUNCS = ("geovec3", "geovec4", "ShapeIndex", "Fiedler", "Constant")
_WFT_FUNCS = ("geovec1", "geovec3", "geovec4", "geovec5", "geovec6", "Constant", "Fiedler",
              "ShapeIndex", "HKS", "WKS")

PRESETS: dict[str, DescriptorPreset] = {
    p.name: p
    for p in [
        DescriptorPreset("paper-awft", slots=tuple(_MATCHING_SLOTS_DEG), functions=_AWFT_FUNCS,
                         taus=(0.002, 0.05)),
        DescriptorPreset("paper-awft80", slots=tuple(_MATCHING_SLOTS_DEG[2:]),
                         functions=_AWFT_FUNCS, taus=(0.002, 0.05)),
        DescriptorPreset("paper-wft", functions=_WFT_FUNCS,
                         taus=(0.001, 0.005, 0.01, 0.05, 0.1)),
        DescriptorPreset("wft", functions=_AWFT_FUNCS, taus=(0.002, 0.05)),
        DescriptorPreset("bmm", functions=("geovec1", "geovec3", "geovec4", "geovec5", "geovec6"),
                         taus=(0.002, 0.05), mode="abs", n_freq=20, normalize=False),
        DescriptorPreset("segmentation",
                         slots=tuple((a, t) for t in (0, 45, 90, 135) for a in (100, 300)),
                         functions=("Constant",), taus=(0.002,), k=50, mode="squared",
                         normalize=False),
        DescriptorPreset("saliency", slots=tuple((300, 15 * i) for i in range(12)),
                         functions=("logH",), taus=(0.0002, 0.0007, 0.001, 0.0015, 0.0055),
                         normalize=False),
        DescriptorPreset("hks", kind="hks", k=200),
        DescriptorPreset("wks", kind="wks", k=200),
        DescriptorPreset("gps", kind="gps", k=200),
        DescriptorPreset("wks128", kind="wks", k=200, n_out=128),
        DescriptorPreset("hks16", kind="hks", k=200, n_out=16),
        DescriptorPreset("paper-awft80-eq", slots=tuple(_MATCHING_SLOTS_DEG[2:]),
                         functions=_AWFT_FUNCS, taus=(0.002, 0.05), window_norm=False),
    ]
}


def preset_config(preset: str | DescriptorPreset, frames: str = "aligned") -> PrecomputeConfig:
    """The :class:`PrecomputeConfig` whose bases serve ``preset``."""
    p = _preset(preset)
    ops = p.operators[1:]
    alphas = sorted({c.alpha for c in ops})
    thetas = sorted({round(math.degrees(c.theta), 9) for c in ops})
    full = {(a, t) for a in alphas for t in thetas}
    if full != {(c.alpha, round(math.degrees(c.theta), 9)) for c in ops}:
        raise ConfigError(f"preset {p.name}: operators are not an α × θ grid")
    return PrecomputeConfig(alphas=tuple(alphas), thetas_deg=tuple(thetas), k=p.k,
                            frames=frames, source=f"<preset {p.name}>")


def _preset(preset: str | DescriptorPreset) -> DescriptorPreset:
    if isinstance(preset, DescriptorPreset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ConfigError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}") from None


def preset_functions(preset: str | DescriptorPreset, mesh: Mesh, bases: SpectralBases,
                     frames: str = "aligned") -> np.ndarray:
    """Input functions (N, F) float64 of a transform preset, in its order, from the
    isotropic basis and raw-face curvature (§9)."""
    p = _preset(preset)
    evals, evecs = bases.basis(0.0, 0.0)
    evecs = np.asarray(evecs, np.float64)
    need_curv = any(f in ("ShapeIndex", "Cmean", "Cgauss", "logH") for f in p.functions)
    curv = None
    if need_curv:
        # The authors use the raw faces (spec §3, §9.4); the robust path uses the repaired ones,
        # so that flipped faces do not corrupt the dihedral angles.
        if frames == "reference":
            curv = principal_curvature(mesh.vertices, mesh.faces, 10, mode="reference")
        else:
            curv = principal_curvature(mesh.vertices, mesh.faces_oriented, 10, mode="robust")
    # one input_functions call for all of them: what they share (the geometry vectors of
    # geovec3 and geovec4) is computed once
    names = [name for name in p.functions if name != "logH"]
    table = {}
    if names:
        values = fn.input_functions(
            names, evals=evals, evecs=evecs, mass=bases.mass,
            kmin=None if curv is None else curv.kmin,
            kmax=None if curv is None else curv.kmax,
            normals=None if curv is None else curv.normal, vertices=mesh.vertices,
        )
        table = {name: values[:, i] for i, name in enumerate(names)}
    if "logH" in p.functions:  # the saliency input function (default offset, protocols §2.1)
        table["logH"] = fn.log_curvature(np.abs(curv.mean))
    return np.stack([table[name] for name in p.functions], axis=1)


def _names(p: DescriptorPreset, n_freq: int) -> list[str]:
    """Channel names ``tau=…|iso or a…_t…(degrees)|function[|k=…]``, in the layer's order."""
    configs = [(a, math.radians(t)) for a, t in p.slots]
    labels = channel_labels(p.taus, configs, list(p.functions),
                            None if p.mode == "twp" else n_freq)
    names = []
    for d in labels:
        op = operator_label(d["alpha"], d["theta"])
        names.append(f"tau={d['tau']:g}|{op}|{d['function']}"
                     + (f"|k={d['k']}" if "k" in d else ""))
    return names


def compute_descriptor(
    mesh: Mesh,
    preset: str | DescriptorPreset,
    *,
    frames: str = "aligned",
    cache: Any = None,
    bases: SpectralBases | None = None,
    dtype: torch.dtype = torch.float64,
    device: Any = None,
    jobs: int = 1,
) -> tuple[np.ndarray, list[str]]:
    """Descriptor of one mesh in the preset's channel order.

    Parameters
    ----------
    mesh : Mesh (from :func:`torch_awft.load_mesh`)
    preset : a name from :data:`PRESETS` or a :class:`DescriptorPreset`
    frames : "aligned" or "reference" (the authors' frames; with ``paper-awft`` this
        reproduces ``compute_AWFTdesc``)
    cache : a precompute cache folder or :class:`~torch_awft.geometry.cache.BasesCache`
    bases : precomputed bases holding (at least) the preset's operators and ``k`` pairs
    dtype, device : torch working precision and device of the transform

    Returns
    -------
    desc : ndarray of shape (N, C), float64
    names : list of C channel names
    """
    p = _preset(preset)
    if bases is None:
        bases = precompute(mesh, config=preset_config(p, frames), cache=cache, jobs=jobs)
    else:
        _check_bases_belong(mesh, bases)
    if bases.k < p.k:
        raise ConfigError(f"preset {p.name} needs {p.k} eigenpairs, bases hold {bases.k}")
    bases = bases.truncate(p.k)
    if p.kind != "transform":
        return _spectral_signature(p, bases)

    large = is_large(mesh.n_vertices)
    if large:
        phase("%s: input functions (%s)", mesh.source, ", ".join(p.functions))
    f = preset_functions(p, mesh, bases, frames)
    layer = preset_layer(p).to(device=device, dtype=dtype)
    if large:
        phase("%s: %s transform, %d operators x %d functions x %d scales on N=%d, K=%d",
              mesh.source, p.name, len(p.operators), len(p.functions), len(p.taus),
              mesh.n_vertices, p.k)
    with torch.no_grad():
        out = layer(torch.as_tensor(f, dtype=dtype, device=device), bases)
    n_freq = 1
    if p.mode != "twp":
        n_freq = p.n_freq or p.k
        n = out.shape[0]
        out = out.reshape(n, -1, p.k)[..., :n_freq].reshape(n, -1)
        if p.normalize:
            out = normalize_channels(out, dim=0)
    return out.to(torch.float64).cpu().numpy(), _names(p, n_freq)


def _check_bases_belong(mesh: Mesh, bases: SpectralBases) -> None:
    """ConfigError unless ``bases`` were computed on ``mesh``: same content key when the bases
    carry one, else same vertex count and lumped mass (bases built by hand)."""
    theirs = bases.meta.get("source") or "<bases>"
    if bases.mesh_key is not None:
        ok = bases.mesh_key == mesh_key(mesh.vertices, mesh.faces)
    else:
        ok = bases.n_vertices == mesh.n_vertices and np.allclose(
            bases.mass, lumped_mass(mesh.vertices, mesh.faces_oriented), rtol=1e-6, atol=0)
    if not ok:
        raise ConfigError(f"bases of {theirs} (N={bases.n_vertices}) do not belong to mesh "
                          f"{mesh.source} (N={mesh.n_vertices}): different mesh content")


def preset_layer(preset: str | DescriptorPreset, *, learn_tau: bool = False) -> AWFTLayer:
    """The untrained :class:`~torch_awft.nn.layer.AWFTLayer` that computes a transform preset
    (with ``learn_tau``: the same layer with learnable window scales, initialised there).

    Coefficient presets with ``n_freq`` are normalised after slicing, so the layer itself
    is built without normalisation for them.
    """
    p = _preset(preset)
    if p.kind != "transform":
        raise ConfigError(f"preset {p.name} is a spectral signature, not an AWFT layer")
    return AWFTLayer(
        taus=p.taus,
        n_eig=p.k,
        output=p.mode,
        normalize=p.normalize and p.mode == "twp",
        operators=[(a, math.radians(t)) for a, t in p.slots],
        function_names=list(p.functions),
        window_norm=p.window_norm,
        learn_tau=learn_tau,
    )


def _spectral_signature(p: DescriptorPreset, bases: SpectralBases) -> tuple[np.ndarray, list]:
    evals, evecs = bases.basis(0.0, 0.0)
    evecs = np.asarray(evecs, np.float64)
    n_out = {} if p.n_out is None else {"n_times" if p.kind == "hks" else "n_energies": p.n_out}
    if p.kind == "hks":
        d = fn.hks(evals, evecs, mass=bases.mass, **n_out)
    elif p.kind == "wks":
        d = fn.wks(evals, evecs, mass=bases.mass, **n_out)
    elif p.kind == "gps":
        d = gps(evals, evecs, bases.mass)
    else:
        raise ConfigError(f"unknown descriptor kind {p.kind!r}")
    d = np.asarray(d, np.float64)
    return d, [f"{p.kind}:{j}" for j in range(d.shape[1])]


def gps(evals: np.ndarray, evecs: np.ndarray, mass: np.ndarray, d: int = 20) -> np.ndarray:
    """Global Point Signature φ_k/√λ_k, k = 2..d+1, on the unit-area shape, (N, d) float64.

    Signs follow the eigenvectors (arbitrary); use it within one shape (segmentation).
    """
    area = float(mass.sum())
    lam = evals[1 : d + 1] * area
    phi = evecs[:, 1 : d + 1] * math.sqrt(area)
    return phi / np.sqrt(np.maximum(lam, 1e-300))
