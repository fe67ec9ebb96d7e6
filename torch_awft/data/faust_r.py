"""FAUST_r: the FAUST registrations remeshed independently to about 5k vertices (Ren et al. 2018).

Layer 4 (a :class:`torch.utils.data.Dataset`; the arrays are numpy).  FAUST_r is derived from
MPI-FAUST, so the FAUST licence applies (research use only, no redistribution; registration at
https://faust.is.tue.mpg.de); torch_awft never downloads it.  Expected layout ::

    <root>/FAUST_r/off/tr_reg_000.ply ... tr_reg_099.ply    (.ply or .off)
    <root>/FAUST_r/corres/tr_reg_XXX.vts                    1-based, 5000 lines
    <root>/FAUST_r/corres/tr_reg_XXX.sym.vts                1-based, 5000 lines
    <root>/FAUST_r/corres/sampleID.vts                      1-based template ids (optional)
    <root>/FAUST_r/test_pairs.txt                           the dataset's 300 pairs (optional)
    <root>/FAUST_r/test_pairs_80-99.txt                     the 380 ordered pairs (optional)

Correspondences: line r of ``<name>.vts`` is the vertex of that shape matching template sample
r (``sampleID[r]`` on the FAUST template), so the ground truth between X and Y is
``X.vts[r] - 1 <-> Y.vts[r] - 1``; ``<name>.sym.vts`` gives the vertex matching the left-right
mirror of sample r (the orientation-reversing ground truth).  Shapes have different
connectivity and are rescaled individually to a height of about 1.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.data.base import (
    DatasetNotFoundError,
    ShapeDataset,
    ShapeSample,
    _check_split,
    _trailing_int,
    read_vts,
    resolve_root,
    rows_to_vertex_map,
)
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = ["FaustR", "read_pair_list"]

log = logging.getLogger(__name__)

_SPLITS = ("train", "test", "all")
_MESH_SUFFIXES = (".ply", ".off")
_LICENCE = (
    "FAUST_r is derived from MPI-FAUST (licence-gated, research use only, no redistribution; "
    "see https://faust.is.tue.mpg.de); obtain it yourself (e.g. the vtx_5k shapes of the BCICP "
    "dataset, Ren et al. 2018) and arrange it as <root>/FAUST_r/off/tr_reg_XXX.{ply,off}, "
    "<root>/FAUST_r/corres/tr_reg_XXX.vts and tr_reg_XXX.sym.vts (1-based); then pass "
    "root=<root> or set $AWFT_DATA_ROOT=<root>. torch_awft never downloads it."
)
#: Pair-list protocols read from files: name -> file name in the FAUST_r folder.
PAIR_FILES = {"80-99": "test_pairs_80-99.txt", "dataset": "test_pairs.txt"}


def read_pair_list(path: str | os.PathLike) -> list[tuple[str, str]]:
    """Read a pair list: two shape names per line (tab or space separated)."""
    path = Path(path)
    out = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise ValueError(f"{path}:{k}: expected two shape names, got {line!r}")
        out.append((parts[0], parts[1]))
    return out


def _faust_r_dir(root: str | os.PathLike | None) -> Path:
    base = resolve_root(root, "FaustR")
    for cand in (base / "FAUST_r", base):
        if (cand / "off").is_dir():
            return cand
    raise DatasetNotFoundError(
        f"FAUST_r not found: no folder {base / 'FAUST_r' / 'off'}. {_LICENCE}"
    )


class FaustR(ShapeDataset):
    """FAUST_r (remeshed FAUST, ~5k vertices, a different connectivity per shape).

    Parameters
    ----------
    root : str or os.PathLike, optional
        Data root holding ``FAUST_r/`` (``$AWFT_DATA_ROOT`` when omitted).
    split : {"test", "train", "all"}
        ``test`` = ids 80–99, ``train`` = 0–79 (the usual protocol), ``all`` = every shape.
    transform : callable, optional
        Applied to each :class:`ShapeSample`.
    cache : BasesCache or folder, optional
        Precompute cache for the lazy ``sample.bases``.
    precompute_config : PrecomputeConfig, optional
        Enables ``sample.bases``.

    Samples
    -------
    ``vts`` (5000,) int64 and ``vts_sym`` (5000,) int64: the 0-based ``.vts`` / ``.sym.vts``
    rows; ``gt`` (N,) int64: template vertex id (``sampleID``) of each vertex hit by a sample
    (first row wins), ``-1`` elsewhere (about 30% of the vertices); ``sym`` (N,) int64: per
    vertex ``vts_sym[r]`` for the first row ``r`` with ``vts[r]`` = that vertex, ``-1``
    elsewhere; ``extras["template_ids"]`` (5000,) int64 the 0-based ``sampleID`` (when the file
    exists); ``subject = id // 10``, ``pose = id % 10``.

    Raises
    ------
    DatasetNotFoundError
        Mesh folder or correspondence files missing (the message gives the layout).
    """

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        split: str = "test",
        transform: Callable[[ShapeSample], Any] | None = None,
        cache: BasesCache | str | os.PathLike | None = None,
        precompute_config: PrecomputeConfig | None = None,
    ) -> None:
        super().__init__(transform, cache, precompute_config)
        _check_split(split, _SPLITS, "FaustR")
        self.split = split
        self.folder = _faust_r_dir(root)
        self.mesh_dir = self.folder / "off"
        self.corres_dir = self.folder / "corres"
        files: dict[str, Path] = {}
        for p in sorted(self.mesh_dir.iterdir()):
            if p.suffix.lower() in _MESH_SUFFIXES and p.is_file():
                # prefer .ply over .off for the same stem
                if p.stem not in files or p.suffix.lower() == ".ply":
                    files[p.stem] = p
        names = sorted(files)
        ids = {n: _trailing_int(n) for n in names}
        if split == "test":
            names = [n for n in names if ids[n] is not None and ids[n] >= 80]
        elif split == "train":
            names = [n for n in names if ids[n] is not None and ids[n] < 80]
        if not names:
            raise DatasetNotFoundError(
                f"FAUST_r: no {split!r} meshes (*.ply / *.off) in {self.mesh_dir}. {_LICENCE}"
            )
        missing = [n for n in names if not (self.corres_dir / f"{n}.vts").is_file()]
        if missing:
            raise DatasetNotFoundError(
                f"FAUST_r: {len(missing)} correspondence files missing in {self.corres_dir} "
                f"(first: {missing[0]}.vts). {_LICENCE}"
            )
        self._files = [files[n] for n in names]
        self._names = names
        self._ids = [ids[n] for n in names]
        self._subject_ids = [None if i is None else i // 10 for i in self._ids]
        sid = self.corres_dir / "sampleID.vts"
        self.template_ids: NDArray[np.int64] | None = read_vts(sid) if sid.is_file() else None

    def path(self, idx: int | str) -> Path:
        """Mesh file of shape ``idx``."""
        return self._files[self._index(idx)]

    def get(self, idx: int) -> ShapeSample:
        """The untransformed sample ``idx``."""
        name = self._names[idx]
        path = self._files[idx]
        mesh = load_mesh(path)
        n = mesh.n_vertices
        vts = read_vts(self.corres_dir / f"{name}.vts", n)
        sym_path = self.corres_dir / f"{name}.sym.vts"
        vts_sym = read_vts(sym_path, n) if sym_path.is_file() else None
        if vts_sym is not None and vts_sym.shape != vts.shape:
            raise ValueError(f"{sym_path}: {vts_sym.shape[0]} rows, {name}.vts has {vts.shape[0]}")
        extras: dict[str, Any] = {"id": self._ids[idx]}
        gt = np.full(n, -1, dtype=np.int64)
        if self.template_ids is not None and self.template_ids.shape == vts.shape:
            gt = rows_to_vertex_map(vts, self.template_ids, n)
            extras["template_ids"] = self.template_ids
        sym = None if vts_sym is None else rows_to_vertex_map(vts, vts_sym, n)
        sid = self._ids[idx]
        return ShapeSample(
            name=name,
            mesh=mesh,
            gt=gt,
            sym=sym,
            vts=vts,
            vts_sym=vts_sym,
            subject=None if sid is None else sid // 10,
            pose=None if sid is None else sid % 10,
            index=idx,
            source=str(path),
            extras=extras,
            _bases_fn=self._bases_fn(),
        )

    def pairs(self, protocol: str = "80-99") -> list[tuple[int, int]]:
        """Index pairs ``(i, j)`` into this dataset.

        ``"80-99"`` (default): the 380 ordered pairs among 80–99 (``test_pairs_80-99.txt``,
        generated when the file is absent); ``"dataset"``: the dataset's own 300-pair list
        ``test_pairs.txt`` (drawn from all 100 shapes: needs ``split="all"``);
        ``"80_to_rest"``: tr_reg_080 to 081–099; plus the generic ``"all_ordered"``,
        ``"first_to_rest"``, ``"intra_subject"``, ``"inter_subject"``.

        Raises
        ------
        ValueError
            A listed pair uses a shape outside this split (the message names the split to use).
        """
        if protocol in PAIR_FILES:
            path = self.folder / PAIR_FILES[protocol]
            if path.is_file():
                named = read_pair_list(path)
            elif protocol == "80-99":
                ids = [f"tr_reg_{i:03d}" for i in range(80, 100)]
                named = [(a, b) for a in ids for b in ids if a != b]
            else:
                raise DatasetNotFoundError(f"FAUST_r: pair list {path} not found. {_LICENCE}")
            where = {n: i for i, n in enumerate(self._names)}
            outside = sorted({n for p in named for n in p if n not in where})
            if outside:
                raise ValueError(
                    f"FaustR(split={self.split!r}): pair list {PAIR_FILES[protocol]} uses "
                    f"{len(outside)} shapes outside this split (first: {outside[0]}); use "
                    f"split='all'"
                )
            return [(where[a], where[b]) for a, b in named]
        if protocol == "80_to_rest":
            where = {n: i for i, n in enumerate(self._names)}
            if "tr_reg_080" not in where:
                raise ValueError(
                    f"FaustR(split={self.split!r}) does not contain tr_reg_080; use "
                    f"split='test' or 'all' for protocol '80_to_rest'"
                )
            return [
                (where["tr_reg_080"], where[f"tr_reg_{j:03d}"])
                for j in range(81, 100)
                if f"tr_reg_{j:03d}" in where
            ]
        return super().pairs(protocol)

    def _protocols(self) -> set[str]:
        return super()._protocols() | set(PAIR_FILES) | {"80_to_rest"}

    def __repr__(self) -> str:
        return f"FaustR({len(self)}, split={self.split!r})"
