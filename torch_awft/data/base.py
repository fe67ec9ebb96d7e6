"""Shared pieces of the datasets: :class:`ShapeSample`, :class:`ShapePair`, the base class.

Layer 4 (torch: the datasets are :class:`torch.utils.data.Dataset` objects).  Every array a
sample carries is numpy (the geometry core's side of the boundary); the triplet samplers of
:mod:`torch_awft.data.triplets` turn indices into tensors.

Correspondence convention (shared by every dataset)
---------------------------------------------------
Each shape carries ``vts`` (R,) int64: row r is the 0-based vertex of *this* shape that
corresponds to a common reference point r (a template vertex, a FAUST_r sample, a landmark).
The ground truth between shapes X and Y is then ``X.vts[r] <-> Y.vts[r]`` for every r, and
``vts_sym[r]`` is the vertex matching the left-right mirror of reference point r.

* MPI-FAUST registrations and :class:`~torch_awft.data.synthetic.SyntheticHumans`: R = N,
  ``vts = arange(N)`` (identity ground truth) and ``vts_sym = sym``.
* FAUST_r: the ``corres/<name>.vts`` rows minus one (R = 5000), ``vts_sym`` from ``.sym.vts``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from torch.utils.data import Dataset

from torch_awft._atomic import atomic_write
from torch_awft.errors import ConfigError, TorchAWFTError
from torch_awft.geometry.bases import SpectralBases
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import Mesh

__all__ = [
    "DATA_ROOT_ENV",
    "DatasetNotFoundError",
    "ShapeDataset",
    "ShapePair",
    "ShapeSample",
    "cache_dir",
    "make_pair",
    "read_vts",
    "resolve_root",
    "rows_to_vertex_map",
]

#: Environment variable naming the folder that holds ``MPI-FAUST/``, ``FAUST_r/``, ...
DATA_ROOT_ENV = "AWFT_DATA_ROOT"
#: Environment variable naming the folder for small derived files (e.g. the FAUST symmetry map)
CACHE_DIR_ENV = "AWFT_CACHE_DIR"


class DatasetNotFoundError(TorchAWFTError, FileNotFoundError):
    """The files of a licence-gated dataset are not where they must be (never downloaded)."""


def resolve_root(root: str | os.PathLike | None, dataset: str) -> Path:
    """The data root: ``root`` if given, else ``$AWFT_DATA_ROOT``.

    Raises
    ------
    DatasetNotFoundError
        Neither is set (the message says how to set it).
    """
    if root is None:
        env = os.environ.get(DATA_ROOT_ENV)
        if not env:
            raise DatasetNotFoundError(
                f"{dataset}: no data root given; pass root=... or set ${DATA_ROOT_ENV} to the "
                f"folder that holds the dataset (see the class docstring for the layout)"
            )
        root = env
    return Path(root).expanduser()


def cache_dir(cache: BasesCache | str | os.PathLike | None = None) -> Path:
    """Folder for small derived files: next to the bases cache if given, else a user cache dir.

    Order: the root of ``cache`` (a :class:`BasesCache` or a folder), ``$AWFT_CACHE_DIR``,
    ``$XDG_CACHE_HOME/torch_awft``, ``~/.cache/torch_awft``.  Never inside the repository:
    what is stored there may be derived from licensed data.
    """
    if isinstance(cache, BasesCache):
        return cache.root
    if cache is not None:
        return Path(cache)
    env = os.environ.get(CACHE_DIR_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "torch_awft"


def atomic_save_npy(path: str | os.PathLike, array: NDArray) -> Path:
    """Write ``array`` to ``path`` (.npy) via a temporary file and :func:`os.replace`."""
    with atomic_write(path) as fh:
        np.save(fh, np.asarray(array), allow_pickle=False)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file and :func:`os.replace`."""
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def read_vts(path: str | os.PathLike, n_vertices: int | None = None) -> NDArray[np.int64]:
    """Read a 1-based ``.vts`` file (one integer per line; extra columns ignored).

    Returns
    -------
    (R,) int64
        0-based vertex ids.

    Raises
    ------
    ValueError
        Unreadable file, an id < 1, or an id > ``n_vertices`` (when given); names the file.
    """
    path = Path(path)
    try:
        a = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read .vts file ({exc})") from None
    if a.size == 0:
        return np.zeros(0, dtype=np.int64)
    ids = a[:, 0]
    if not np.all(ids == np.round(ids)):
        raise ValueError(f"{path}: .vts ids must be integers")
    ids = ids.astype(np.int64) - 1
    if ids.min() < 0:
        raise ValueError(f"{path}: .vts ids are 1-based, found {ids.min() + 1}")
    if n_vertices is not None and ids.max() >= n_vertices:
        raise ValueError(
            f"{path}: .vts id {ids.max() + 1} exceeds the mesh's {n_vertices} vertices"
        )
    return ids


def rows_to_vertex_map(
    vts: NDArray[np.int64], values: NDArray[np.int64], n_vertices: int
) -> NDArray[np.int64]:
    """Per-vertex map from correspondence rows: ``out[vts[r]] = values[r]``.

    When several rows hit one vertex the first row wins; vertices no row hits get ``-1``.

    Parameters
    ----------
    vts : (R,) int64
        Vertex of each row.
    values : (R,) int64
        Value of each row.
    n_vertices : int

    Returns
    -------
    (N,) int64
    """
    hit, first_row = np.unique(vts, return_index=True)
    out = np.full(n_vertices, -1, dtype=np.int64)
    out[hit] = values[first_row]
    return out


@dataclass(eq=False)
class ShapeSample:
    """One shape of a dataset.

    Attributes
    ----------
    name : str
        Shape name, e.g. ``"tr_reg_080"``.
    mesh : Mesh
        Validated mesh: ``vertices (N, 3) float64``, ``faces (F, 3) int64``.
    gt : (N,) int64 or None
        Ground-truth map to the dataset's template: template vertex id of each vertex, ``-1``
        where unknown (FAUST_r: vertices no sample hits).  Identity for FAUST / synthetic.
    sym : (N,) int64 or None
        Left-right symmetry map of this shape (vertex -> its mirror vertex), ``-1`` where
        unknown.  FAUST: the template map of :func:`~torch_awft.data.faust.faust_symmetry_map`;
        synthetic: the exact mirror permutation.
    vts : (R,) int64 or None
        Correspondence rows (see the module docstring); ``arange(N)`` for identity data.
    vts_sym : (R,) int64 or None
        Vertex of this shape matching the mirror of reference point r.
    subject, pose : int or None
        Subject and pose ids (FAUST: ``id // 10``, ``id % 10``).
    index : int
        Position in the dataset.
    source : str
        File the mesh came from (or a generator description).
    extras : dict
        Dataset-specific additions (e.g. FAUST_r ``template_ids``).

    ``bases`` (property) is the :class:`~torch_awft.SpectralBases`, computed (or read from the
    precompute cache) on first access when the dataset was given a ``precompute_config``.
    """

    name: str
    mesh: Mesh
    gt: NDArray[np.int64] | None = None
    sym: NDArray[np.int64] | None = None
    vts: NDArray[np.int64] | None = None
    vts_sym: NDArray[np.int64] | None = None
    subject: int | None = None
    pose: int | None = None
    index: int = -1
    source: str = ""
    extras: dict[str, Any] = field(default_factory=dict)
    _bases: SpectralBases | None = field(default=None, repr=False)
    _bases_fn: Callable[[Mesh], SpectralBases] | None = field(default=None, repr=False)

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return self.mesh.n_vertices

    @property
    def has_bases(self) -> bool:
        """Whether :attr:`bases` can be produced (already computed or a config was given)."""
        return self._bases is not None or self._bases_fn is not None

    @property
    def bases(self) -> SpectralBases:
        """Spectral bases (lazy: computed or read from the cache on first access).

        Raises
        ------
        TorchAWFTError
            The dataset was built without ``precompute_config``.
        """
        if self._bases is None:
            if self._bases_fn is None:
                raise TorchAWFTError(
                    f"{self.name}: no spectral bases; build the dataset with "
                    f"precompute_config=PrecomputeConfig(...) (and cache=folder to reuse them)"
                )
            self._bases = self._bases_fn(self.mesh)
        return self._bases

    @bases.setter
    def bases(self, value: SpectralBases) -> None:
        self._bases = value
        if value is not None:  # set by hand: the recipe no longer says where they came from
            self._bases_fn = None

    @property
    def bases_recipe(self) -> LazyBases | None:
        """The :class:`LazyBases` (config and cache) that :attr:`bases` come from, without
        computing them; None when the bases were set by hand or cannot be produced (what the
        descriptor cache keys on, :func:`torch_awft.nn.descriptor_cache.descriptor_key`)."""
        return self._bases_fn if isinstance(self._bases_fn, LazyBases) else None

    def __repr__(self) -> str:
        return (
            f"ShapeSample(name={self.name!r}, n_vertices={self.n_vertices}, "
            f"n_faces={self.mesh.n_faces}, subject={self.subject}, pose={self.pose})"
        )


@dataclass(eq=False)
class ShapePair:
    """Two shapes and their ground truth.

    Attributes
    ----------
    x, y : ShapeSample
    query : (R,) int64
        Vertex ids on X (``x.vts``).
    target : (R,) int64
        Ground-truth vertex on Y of each query (``y.vts``).
    target_sym : (R,) int64 or None
        The mirrored ground truth on Y (``y.vts_sym``), for symmetry-aware measures.
    """

    x: ShapeSample
    y: ShapeSample
    query: NDArray[np.int64]
    target: NDArray[np.int64]
    target_sym: NDArray[np.int64] | None = None

    def __repr__(self) -> str:
        return f"ShapePair({self.x.name!r} -> {self.y.name!r}, {self.query.shape[0]} rows)"


def make_pair(x: ShapeSample, y: ShapeSample) -> ShapePair:
    """The :class:`ShapePair` of two samples from their ``vts`` rows.

    Raises
    ------
    ConfigError (a ValueError)
        A sample has no ``vts`` or the row counts differ.
    """
    if x.vts is None or y.vts is None:
        missing = x.name if x.vts is None else y.name
        raise ConfigError(f"{missing}: no correspondence rows (vts); cannot form a pair")
    if x.vts.shape != y.vts.shape:
        raise ConfigError(
            f"{x.name} has {x.vts.shape[0]} correspondence rows, {y.name} has "
            f"{y.vts.shape[0]}; they must refer to the same reference points"
        )
    return ShapePair(x, y, x.vts, y.vts, y.vts_sym)


class LazyBases:
    """Picklable ``mesh -> SpectralBases`` through :func:`~torch_awft.precompute` and a cache.

    Samples keep one of these instead of a closure, so that they can cross
    :class:`torch.utils.data.DataLoader` worker processes.
    """

    def __init__(self, config: PrecomputeConfig, cache: BasesCache | None) -> None:
        self.config = config
        self.cache = cache

    def __call__(self, mesh: Mesh) -> SpectralBases:
        from torch_awft.geometry.precompute import precompute

        return precompute(mesh, config=self.config, cache=self.cache)


_ID_RE = re.compile(r"(\d+)(?!.*\d)")


def _trailing_int(name: str) -> int | None:
    m = _ID_RE.search(name)
    return int(m.group(1)) if m else None


class ShapeDataset(Dataset):
    """Base class: a list of shapes with ``__len__``, ``__getitem__`` and pair protocols.

    Subclasses implement :meth:`names` (via ``self._names``) and :meth:`get` (the untransformed
    sample).  ``__getitem__`` applies ``transform`` (PyTorch-Geometric style).

    Parameters
    ----------
    transform : callable, optional
        Applied to each :class:`ShapeSample` on access.
    cache : BasesCache or folder, optional
        Precompute cache for the lazy ``bases``.
    precompute_config : PrecomputeConfig, optional
        Parameters of the lazy ``bases``; without it ``sample.bases`` raises.
    """

    def __init__(
        self,
        transform: Callable[[ShapeSample], Any] | None = None,
        cache: BasesCache | str | os.PathLike | None = None,
        precompute_config: PrecomputeConfig | None = None,
    ) -> None:
        self.transform = transform
        if cache is not None and not isinstance(cache, BasesCache):
            dtype = precompute_config.cache_dtype if precompute_config else "float32"
            cache = BasesCache(cache, dtype=dtype)
        self.cache = cache
        self.precompute_config = precompute_config
        self._names: list[str] = []
        self._subject_ids: list[int | None] = []

    # -- to implement ---------------------------------------------------------------------
    def get(self, idx: int) -> ShapeSample:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- common ---------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Shape names in dataset order."""
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def _index(self, idx: int | str) -> int:
        if isinstance(idx, str):
            try:
                return self._names.index(idx)
            except ValueError:
                raise KeyError(f"{type(self).__name__}: no shape named {idx!r}") from None
        n = len(self)
        i = int(idx)
        if not -n <= i < n:
            raise IndexError(f"{type(self).__name__}: index {idx} out of range for {n} shapes")
        return i % n

    def __getitem__(self, idx: int | str) -> Any:
        sample = self.get(self._index(idx))
        return self.transform(sample) if self.transform is not None else sample

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def _bases_fn(self) -> Callable[[Mesh], SpectralBases] | None:
        if self.precompute_config is None:
            return None
        return LazyBases(self.precompute_config, self.cache)

    def pair(self, i: int | str, j: int | str) -> ShapePair:
        """The :class:`ShapePair` of shapes ``i`` and ``j`` (indices or names).

        The samples pass through ``transform``, which must then return a :class:`ShapeSample`.
        """
        return make_pair(self[i], self[j])

    def pairs(self, protocol: str = "all_ordered") -> list[tuple[int, int]]:
        """Index pairs ``(i, j)`` into this dataset.

        Protocols: ``"all_ordered"`` (every ordered pair, i ≠ j), ``"first_to_rest"``
        (shape 0 to every other), ``"intra_subject"`` / ``"inter_subject"`` (the ordered pairs
        with equal / different subject ids).
        """
        n = len(self)
        allp = [(i, j) for i in range(n) for j in range(n) if i != j]
        if protocol == "all_ordered":
            return allp
        if protocol == "first_to_rest":
            return [(0, j) for j in range(1, n)]
        if protocol in ("intra_subject", "inter_subject"):
            subj = self._subjects()
            same = protocol == "intra_subject"
            return [(i, j) for i, j in allp if (subj[i] == subj[j]) == same]
        raise ValueError(
            f"{type(self).__name__}.pairs: unknown protocol {protocol!r}; allowed: "
            f"{sorted(self._protocols())}"
        )

    def _protocols(self) -> set[str]:
        return {"all_ordered", "first_to_rest", "intra_subject", "inter_subject"}

    def _subjects(self) -> list[int | None]:
        if len(self._subject_ids) != len(self):
            self._subject_ids = [self.get(i).subject for i in range(len(self))]
        return self._subject_ids

    def __repr__(self) -> str:
        return f"{type(self).__name__}({len(self)})"


def _check_split(split: str, allowed: Sequence[str], owner: str) -> None:
    if split not in allowed:
        raise ValueError(f"{owner}: split must be one of {tuple(allowed)}, got {split!r}")
