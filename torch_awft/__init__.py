"""torch_awft: the Anisotropic Windowed Fourier Transform for deformable 3D shapes.

Geometry core (numpy/scipy, no torch import): :func:`load_mesh` → :func:`precompute` →
:class:`SpectralBases`.  The torch side (``AWFTLayer``, descriptor presets) is imported lazily
so that ``import torch_awft`` stays light for the geometry core.
"""

from torch_awft import _compat
from torch_awft._version import __version__ as __version__
from torch_awft.errors import CacheError, ConfigError, MeshError, SolverError, TorchAWFTError
from torch_awft.geometry.bases import OperatorConfig, SpectralBases, canonical_config
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig, load_config
from torch_awft.geometry.curvature import PrincipalCurvature, principal_curvature
from torch_awft.geometry.eigen import eigenpairs, eigenpairs_many
from torch_awft.geometry.functions import FUNCTION_NAMES, input_functions
from torch_awft.geometry.mesh import (
    ManifoldCut,
    Mesh,
    MeshReport,
    MeshWarning,
    load_mesh,
    manifold_cut,
    orient_faces,
    validate_mesh,
)
from torch_awft.geometry.precompute import operator_configs, precompute
from torch_awft.parallel.collection import CollectionReport, ShapeRecord, precompute_collection

_compat.install()

_LAZY = {
    "AWFTLayer": "torch_awft.nn.layer",
    "BatchedBases": "torch_awft.nn.batching",
    "collate_bases": "torch_awft.nn.batching",
    "collate_functions": "torch_awft.nn.batching",
    "split_batch": "torch_awft.nn.batching",
    "from_pyg": "torch_awft.nn.pyg",
    "from_pyg_batch": "torch_awft.nn.pyg",
    "compute_descriptor": "torch_awft.nn.descriptors",
    "PRESETS": "torch_awft.nn.descriptors",
    "DescriptorHead": "torch_awft.nn.heads",
    "match": "torch_awft.apps.match",
    "Correspondence": "torch_awft.apps.match",
    "SyntheticHumans": "torch_awft.data",
    "FaustRegistrations": "torch_awft.data",
    "FaustR": "torch_awft.data",
    "MeshFolder": "torch_awft.data",
    "ShapeSample": "torch_awft.data",
    "ShapePair": "torch_awft.data",
    "DatasetNotFoundError": "torch_awft.data",
}


def __getattr__(name):  # PEP 562: torch only when the layer is asked for
    import importlib

    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if f"torch_awft.{name}" in _compat.MOVED:
        # `import torch_awft.mesh; torch_awft.mesh.load_mesh`: the old flat module as an
        # attribute (the import system does not set it when the alias was pre-registered).
        # Facade names that are also old module names (`precompute`) are real attributes and
        # never reach this line.
        return importlib.import_module(f"torch_awft.{name}")
    raise AttributeError(f"module 'torch_awft' has no attribute {name!r}")


__all__ = [
    "FUNCTION_NAMES",
    "BasesCache",
    "CacheError",
    "CollectionReport",
    "ConfigError",
    "ManifoldCut",
    "Mesh",
    "MeshError",
    "MeshReport",
    "MeshWarning",
    "OperatorConfig",
    "PrecomputeConfig",
    "PrincipalCurvature",
    "ShapeRecord",
    "SolverError",
    "SpectralBases",
    "TorchAWFTError",
    "canonical_config",
    "eigenpairs",
    "eigenpairs_many",
    "input_functions",
    "load_config",
    "load_mesh",
    "manifold_cut",
    "operator_configs",
    "orient_faces",
    "precompute",
    "precompute_collection",
    "principal_curvature",
    "validate_mesh",
    *_LAZY,
]
