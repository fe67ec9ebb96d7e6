"""YAML-backed configuration of the precompute stage (layer 1: stdlib, numpy, PyYAML).

A YAML file maps onto :class:`PrecomputeConfig`; an unknown key or an out-of-range value raises
:class:`~torch_awft.errors.ConfigError` naming the file, the key and what is allowed.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from torch_awft._validation import Boolean, Interval, ListOf, Options, register, validate
from torch_awft.errors import ConfigError

__all__ = ["PRECOMPUTE_CONSTRAINTS", "PrecomputeConfig", "load_config"]

_FRAMES = ("aligned", "reference")
_METHODS = ("auto", "eigsh", "dense", "fast", "fast-v1")
_DTYPES = ("float32", "float64")

#: Constraints of the precompute parameters, shared by :class:`PrecomputeConfig`, its YAML
#: files, :func:`torch_awft.precompute` (θ there in radians) and the CLI.
PRECOMPUTE_CONSTRAINTS = {
    "alphas": [ListOf(Interval(float, 0, None))],
    "thetas_deg": [ListOf(Interval(float, None, None))],
    "k": [Interval(int, 1, None)],
    "frames": [Options(_FRAMES)],
    "include_isotropic": [Boolean()],
    "smoothing": [Interval(int, 0, None)],
    "eigen_method": [Options(_METHODS)],
    "sigma": [Interval(float, None, 0, closed="neither")],  # W is negative semidefinite
    "cache_dtype": [Options(_DTYPES)],
}


@dataclass(frozen=True)
class PrecomputeConfig:
    """Parameters of :func:`torch_awft.precompute`.

    Attributes
    ----------
    alphas : anisotropy values α ≥ 0 (0 = isotropic)
    thetas_deg : frame rotations in degrees (θ and θ+180° are the same operator)
    k : eigenpairs per operator
    frames : "aligned" (sign-robust) or "reference" (the authors' sign-dependent average)
    include_isotropic : also compute the isotropic operator (first in the list)
    smoothing : passes of 1-ring smoothing of the curvature tensor (authors: 10)
    eigen_method : "auto", "eigsh", "dense", "fast" or "fast-v1" (see
        :mod:`torch_awft.geometry.eigen`)
    sigma : shift of the eigen-solve (authors: −1e-5, absolute)
    cache_dtype : storage precision of eigenvectors in the cache
    """

    alphas: tuple[float, ...] = (100.0, 300.0)
    thetas_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0)
    k: int = 200
    frames: str = "aligned"
    include_isotropic: bool = True
    smoothing: int = 10
    eigen_method: str = "auto"
    sigma: float = -1e-5
    cache_dtype: str = "float32"
    source: str = field(default="<defaults>", compare=False)

    def __post_init__(self) -> None:
        validate({f.name: getattr(self, f.name) for f in fields(self)}, PRECOMPUTE_CONSTRAINTS,
                 "PrecomputeConfig" if self.source == "<defaults>" else self.source)
        object.__setattr__(self, "alphas", tuple(float(a) for a in self.alphas))
        object.__setattr__(self, "thetas_deg", tuple(float(t) for t in self.thetas_deg))
        object.__setattr__(self, "k", int(self.k))
        object.__setattr__(self, "smoothing", int(self.smoothing))

    @property
    def thetas(self) -> tuple[float, ...]:
        """Frame rotations in radians."""
        return tuple(math.radians(t) for t in self.thetas_deg)

    def replace(self, **changes: Any) -> PrecomputeConfig:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update({k: v for k, v in changes.items() if v is not None})
        return PrecomputeConfig(**values)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("source")
        d["alphas"], d["thetas_deg"] = list(self.alphas), list(self.thetas_deg)
        return d


#: The configs shipped as package data (also the repository's top-level ``configs/``).
SHIPPED_CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def shipped_configs() -> list[str]:
    """Names of the configs shipped with the package (``torch-awft train --config NAME``)."""
    return sorted(p.stem for p in SHIPPED_CONFIGS.glob("*.yaml"))


def resolve_config(path: str | Path) -> Path:
    """``path`` itself when it exists, else the shipped config of that name (``train_faust`` or
    ``train_faust.yaml``), so that shipped configs work after a non-editable install.

    Raises
    ------
    ConfigError
        Neither a file nor a shipped config; the message lists the shipped names.
    """
    path = Path(path)
    if path.exists():
        return path
    shipped = SHIPPED_CONFIGS / (path.name if path.suffix == ".yaml" else f"{path.name}.yaml")
    if shipped.is_file() and (len(path.parts) == 1 or path.parts[0] == "configs"):
        return shipped
    raise ConfigError(f"{path}: no such config file (shipped configs: "
                      f"{', '.join(shipped_configs())})")


def read_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """The top-level mapping of a YAML file (empty file: ``{}``).

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or a top level that is not a mapping (names the file).
    """
    path = resolve_config(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys to values")
    return data


def load_config(path: str | Path) -> PrecomputeConfig:
    """Read a :class:`PrecomputeConfig` from YAML (keys as the dataclass fields)."""
    path = Path(path)
    data = read_yaml_mapping(path)
    data = dict(data.get("precompute", data))
    known = {f.name for f in fields(PrecomputeConfig)} - {"source"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    try:
        return PrecomputeConfig(**data, source=str(path))
    except TypeError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _yaml_factory(name: str, value: Any) -> PrecomputeConfig:
    """A :class:`PrecomputeConfig` read from a YAML file that sets ``name: value``."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bad.yaml"
        path.write_text(yaml.safe_dump({name: value}))
        return load_config(path)


register("PrecomputeConfig", PRECOMPUTE_CONSTRAINTS,
         lambda name, value: PrecomputeConfig(**{name: value}))
register("precompute YAML", PRECOMPUTE_CONSTRAINTS, _yaml_factory)
