"""A dataset of the user's own meshes in a folder: the user's own benchmark.

Layer 4 (a :class:`torch.utils.data.Dataset`; the arrays are numpy).

Ground truth, in either of two layouts (both may be present; a pair's own file wins):

``.vts`` rows (FAUST_r, SCAPE_r style)
    ``<stem>.vts`` next to the mesh or in ``<root>/corres/``: one 1-based vertex id per line;
    row ``r`` of every shape is the same reference point, so shapes correspond row by row.
    ``<stem>.sym.vts`` (optional): the mirrored point of each row.
Per-pair maps (SHREC'19 style)
    ``<gt>/<A>_<B>.txt``: one 1-based vertex of B per line, for every vertex of A; or, when a
    per-shape index file ``<gt>/<A>.idx`` (1-based vertex ids of A, one per line) exists, for
    those vertices of A only, in that order.  ``<gt_sym>/<A>_<B>.txt`` (optional, same layout):
    the mirrored ground truth.

Pairs come from :meth:`ShapeDataset.pairs` or from a pairs file (:meth:`MeshFolder.read_pairs`,
``A B`` per line, names as in :attr:`names`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.data.base import (
    ShapeDataset,
    ShapePair,
    ShapeSample,
    make_pair,
    read_vts,
    rows_to_vertex_map,
)
from torch_awft.errors import TorchAWFTError
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = ["MeshFolder", "read_pair_lines"]


def read_pair_lines(path: str | os.PathLike) -> list[tuple[str, str, str]]:
    """``[(a, b, "FILE:LINE")]`` from a pairs file: two names per line, separated by spaces,
    tabs or a comma; ``#`` starts a comment.

    Raises
    ------
    TorchAWFTError
        Unreadable file, a line without exactly two names, or no pairs.
    """
    pf = Path(path)
    try:
        lines = pf.read_text().splitlines()
    except OSError as exc:
        raise TorchAWFTError(f"{pf}: cannot read pairs file ({exc.strerror})") from None
    out = []
    for i, line in enumerate(lines, 1):
        names = line.split("#", 1)[0].replace(",", " ").split()
        if not names:
            continue
        if len(names) != 2:
            raise TorchAWFTError(f"{pf}:{i}: expected two names 'A B', got {line.strip()!r}")
        out.append((names[0], names[1], f"{pf}:{i}"))
    if not out:
        raise TorchAWFTError(f"{pf}: no pairs")
    return out


def _read_ids(path: Path, what: str) -> NDArray[np.int64]:
    """1-based integer ids, one per line (extra columns ignored) -> 0-based (R,) int64."""
    try:
        a = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise TorchAWFTError(f"{path}: cannot read {what} ({exc})") from None
    ids = a[:, 0] if a.size else np.zeros(0)
    if not np.all(ids == np.round(ids)):
        raise TorchAWFTError(f"{path}: {what} ids must be integers")
    return ids.astype(np.int64) - 1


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
    gt : str or os.PathLike, optional
        Folder of per-pair ground-truth maps (module docstring); default ``<root>/gt`` when it
        exists.
    gt_sym : str or os.PathLike, optional
        Folder of the mirrored per-pair maps.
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
        gt: str | os.PathLike | None = None,
        gt_sym: str | os.PathLike | None = None,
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
        self.gt_dir = Path(gt).expanduser() if gt is not None else self.root / "gt"
        if gt is not None and not self.gt_dir.is_dir():
            raise TorchAWFTError(f"MeshFolder: ground-truth folder {self.gt_dir} not found")
        self.gt_sym_dir = Path(gt_sym).expanduser() if gt_sym is not None else None
        if self.gt_sym_dir is not None and not self.gt_sym_dir.is_dir():
            raise TorchAWFTError(f"MeshFolder: ground-truth folder {self.gt_sym_dir} not found")

    def read_pairs(self, path: str | os.PathLike) -> list[tuple[int, int]]:
        """Index pairs ``(i, j)`` of a pairs file (:func:`read_pair_lines`) naming shapes of
        this folder (by :attr:`names`, or by file name with suffix).

        Raises
        ------
        TorchAWFTError
            A name that is not a shape of the folder (naming the file and line).
        """
        index = {n: i for i, n in enumerate(self._names)}
        index.update({str(p.relative_to(self.root)): i for i, p in enumerate(self._files)})
        out = []
        for a, b, where in read_pair_lines(path):
            for n in (a, b):
                if n not in index:
                    raise TorchAWFTError(f"{where}: no shape {n!r} in {self.root}")
            out.append((index[a], index[b]))
        return out

    def _pair_file(self, folder: Path | None, x: ShapeSample, y: ShapeSample) -> Path | None:
        if folder is None:
            return None
        p = folder / f"{Path(x.name).name}_{Path(y.name).name}.txt"
        return p if p.is_file() else None

    def sample_pair(self, x: ShapeSample, y: ShapeSample) -> ShapePair:
        """The :class:`ShapePair` of two samples: from the per-pair map ``<gt>/<X>_<Y>.txt``
        when there is one (restricted to ``<gt>/<X>.idx`` when that exists), else from the
        ``.vts`` rows (:func:`~torch_awft.data.base.make_pair`).

        Raises
        ------
        TorchAWFTError
            Ground truth of the wrong length or with ids out of range (naming the file).
        """
        p = self._pair_file(self.gt_dir, x, y)
        if p is None:
            return make_pair(x, y)
        nx, ny = x.n_vertices, y.n_vertices
        idx_file = self.gt_dir / f"{Path(x.name).name}.idx"
        if idx_file.is_file():
            query = _read_ids(idx_file, "index")
            if query.size and (query.min() < 0 or query.max() >= nx):
                raise TorchAWFTError(f"{idx_file}: vertex ids must lie in 1..{nx} "
                                     f"({x.name} has {nx} vertices)")
        else:
            query = np.arange(nx, dtype=np.int64)

        def targets(path: Path) -> NDArray[np.int64]:
            t = _read_ids(path, "ground-truth map")
            if t.shape != query.shape:
                want = f"{query.size} (the lines of {idx_file.name})" if idx_file.is_file() \
                    else f"{nx} (one per vertex of {x.name})"
                raise TorchAWFTError(f"{path}: {t.size} lines, expected {want}")
            if t.size and (t.min() < 0 or t.max() >= ny):
                bad = int(t.min() if t.min() < 0 else t.max()) + 1
                raise TorchAWFTError(f"{path}: target vertex {bad} out of range 1..{ny} "
                                     f"({y.name} has {ny} vertices)")
            return t

        ps = self._pair_file(self.gt_sym_dir, x, y)
        return ShapePair(x, y, query, targets(p), None if ps is None else targets(ps))

    def path(self, idx: int | str) -> Path:
        """Mesh file of shape ``idx``."""
        return self._files[self._index(idx)]

    def has_ground_truth(self, i: int, j: int) -> bool:
        """Whether pair (i, j) has ground truth: a per-pair map ``<gt>/<X>_<Y>.txt`` or
        ``.vts`` rows for both shapes (without loading anything)."""
        per_pair = self.gt_dir / f"{Path(self.names[i]).name}_{Path(self.names[j]).name}.txt"
        return per_pair.is_file() or (self.has_vts(i) and self.has_vts(j))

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
