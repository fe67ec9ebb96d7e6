"""A dataset of the user's own meshes in a folder, with optional ``.vts`` correspondences.

Layer 4 (a :class:`torch.utils.data.Dataset`; the arrays are numpy).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torch_awft.data.base import (
    ShapeDataset,
    ShapeSample,
    read_vts,
    rows_to_vertex_map,
)
from torch_awft.errors import TorchAWFTError
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = ["MeshFolder"]


class MeshFolder(ShapeDataset):
    """Every mesh in a folder matching ``pattern``, in sorted order.

    Parameters
    ----------
    root : str or os.PathLike
        The folder.
    pattern : str
        Glob pattern(s) separated by ``|`` (default ``"*.ply|*.off|*.obj"``).
    vts : bool
        Attach correspondences: ``<stem>.vts`` (1-based vertex ids, one per line) looked up
        next to the mesh, then in ``<root>/corres/``; likewise ``<stem>.sym.vts``.  A shape
        without a file gets ``vts = None``.  Shapes whose ``.vts`` files have the same number
        of rows correspond row by row (:meth:`pair`).
    recursive : bool
        Match the pattern in sub-folders too (names are then relative paths without suffix).
    repair : bool
        Passed to :func:`~torch_awft.load_mesh` (remove degenerate / duplicate faces).
    transform, cache, precompute_config
        As in the other datasets.

    Samples
    -------
    ``name`` the path relative to ``root`` without suffix; ``vts`` / ``vts_sym`` (R,) int64
    0-based or None; ``sym`` (N,) int64 from the rows (``-1`` where unknown) or None;
    ``gt``, ``subject``, ``pose`` None.

    Raises
    ------
    TorchAWFTError
        ``root`` is not a folder or nothing matches.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        pattern: str = "*.ply|*.off|*.obj",
        vts: bool = True,
        transform: Callable[[ShapeSample], Any] | None = None,
        cache: BasesCache | str | os.PathLike | None = None,
        precompute_config: PrecomputeConfig | None = None,
        *,
        recursive: bool = False,
        repair: bool = False,
    ) -> None:
        super().__init__(transform, cache, precompute_config)
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise TorchAWFTError(f"MeshFolder: {self.root} is not a folder")
        self.pattern = pattern
        self.use_vts = vts
        self.repair = repair
        found: set[Path] = set()
        for pat in (p.strip() for p in pattern.split("|")):
            if pat:
                found.update(self.root.rglob(pat) if recursive else self.root.glob(pat))
        files = sorted(p for p in found if p.is_file())
        if not files:
            raise TorchAWFTError(f"MeshFolder: no files matching {pattern!r} in {self.root}")
        self._files = files
        self._names = [str(p.relative_to(self.root).with_suffix("")) for p in files]
        self._subject_ids = [None] * len(files)

    def path(self, idx: int | str) -> Path:
        """Mesh file of shape ``idx``."""
        return self._files[self._index(idx)]

    def has_vts(self, idx: int | str) -> bool:
        """Whether shape ``idx`` has a ``.vts`` correspondence file (without loading it)."""
        return self.use_vts and self._find(self.path(idx), ".vts") is not None

    def _find(self, mesh_path: Path, suffix: str) -> Path | None:
        for cand in (
            mesh_path.with_suffix(suffix),
            self.root / "corres" / (mesh_path.stem + suffix),
        ):
            if cand.is_file():
                return cand
        return None

    def get(self, idx: int) -> ShapeSample:
        """The untransformed sample ``idx``."""
        path = self._files[idx]
        mesh = load_mesh(path, repair=self.repair)
        n = mesh.n_vertices
        vts = vts_sym = sym = None
        if self.use_vts:
            p = self._find(path, ".vts")
            if p is not None:
                vts = read_vts(p, n)
                ps = self._find(path, ".sym.vts")
                if ps is not None:
                    vts_sym = read_vts(ps, n)
                    if vts_sym.shape != vts.shape:
                        raise ValueError(f"{ps}: {vts_sym.shape[0]} rows, {p} has {vts.shape[0]}")
                    sym = rows_to_vertex_map(vts, vts_sym, n)
        return ShapeSample(
            name=self._names[idx],
            mesh=mesh,
            sym=sym,
            vts=vts,
            vts_sym=vts_sym,
            index=idx,
            source=str(path),
            _bases_fn=self._bases_fn(),
        )

    def __repr__(self) -> str:
        return f"MeshFolder({len(self)}, root={str(self.root)!r}, pattern={self.pattern!r})"
