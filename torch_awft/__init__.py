"""torch_awft: the Anisotropic Windowed Fourier Transform for deformable 3D shapes."""

from torch_awft.bases import OperatorConfig, SpectralBases, canonical_config
from torch_awft.errors import CacheError, ConfigError, MeshError, SolverError, TorchAWFTError

__version__ = "0.1.0"

__all__ = [
    "CacheError",
    "ConfigError",
    "MeshError",
    "OperatorConfig",
    "SolverError",
    "SpectralBases",
    "TorchAWFTError",
    "canonical_config",
]
