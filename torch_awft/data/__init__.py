"""Datasets for torch_awft: FAUST, FAUST_r, folders of meshes, synthetic humans; triplets.

Layer 4 (torch: the datasets are :class:`torch.utils.data.Dataset` objects; their arrays are
numpy).  PyTorch-Geometric-like: ``len(ds)``, ``ds[i] -> ShapeSample``, an optional
``transform``, lazy spectral bases through the precompute cache, and pair protocols
``ds.pairs(protocol) -> [(i, j), ...]`` with ``ds.pair(i, j) -> ShapePair``.

* :class:`SyntheticHumans` needs no files (the default of the demo and of the tests).
* :class:`FaustRegistrations`, :class:`FaustR` read licence-gated data from ``root`` or
  ``$AWFT_DATA_ROOT`` and raise :class:`DatasetNotFoundError` (with the expected layout) when
  it is missing; nothing is ever downloaded.
* :class:`MeshFolder` wraps a folder of the user's own meshes (+ optional ``.vts`` files).
* :mod:`~torch_awft.data.symmetry`: left-right maps by reflection + nearest neighbour.
* :mod:`~torch_awft.data.triplets`: (anchor, positive, negative) sampling and
  :class:`PairSampler`.
"""

from torch_awft.data.base import (
    DATA_ROOT_ENV,
    DatasetNotFoundError,
    ShapeDataset,
    ShapePair,
    ShapeSample,
    cache_dir,
    make_pair,
    read_vts,
)
from torch_awft.data.faust import FaustRegistrations, faust_split_ids, faust_symmetry_map
from torch_awft.data.faust_r import FaustR, read_pair_list
from torch_awft.data.folder import MeshFolder
from torch_awft.data.symmetry import (
    SymmetryPlane,
    consensus_symmetry_map,
    fit_symmetry_plane,
    involution_fraction,
    reflect,
    reflection_symmetry_map,
)
from torch_awft.data.synthetic import (
    BONES,
    PoseParams,
    SubjectParams,
    SyntheticHumans,
    synthetic_template,
)
from torch_awft.data.triplets import (
    EdgeGeodesics,
    PairSampler,
    Triplets,
    pair_triplets,
    sample_triplets,
)

__all__ = [
    "BONES",
    "DATA_ROOT_ENV",
    "DatasetNotFoundError",
    "EdgeGeodesics",
    "FaustR",
    "FaustRegistrations",
    "MeshFolder",
    "PairSampler",
    "PoseParams",
    "ShapeDataset",
    "ShapePair",
    "ShapeSample",
    "SubjectParams",
    "SymmetryPlane",
    "SyntheticHumans",
    "Triplets",
    "cache_dir",
    "consensus_symmetry_map",
    "faust_split_ids",
    "faust_symmetry_map",
    "fit_symmetry_plane",
    "involution_fraction",
    "make_pair",
    "pair_triplets",
    "read_pair_list",
    "read_vts",
    "reflect",
    "reflection_symmetry_map",
    "sample_triplets",
    "synthetic_template",
]
