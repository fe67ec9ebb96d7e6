"""MPI-FAUST registrations (Bogo et al., CVPR 2014) and the template's left-right symmetry map.

Layer 4 (a :class:`torch.utils.data.Dataset`; the arrays are numpy).  The data is licence-gated
(research use only, registration at https://faust.is.tue.mpg.de): torch_awft never downloads
or redistributes it.  Put it under a data root with the layout ::

    <root>/MPI-FAUST/training/registrations/tr_reg_000.ply ... tr_reg_099.ply

and pass ``root=<root>`` or set ``$AWFT_DATA_ROOT=<root>``.  All 100 registrations share the
6890-vertex SMPL-topology template, so the ground truth between any two is the identity; shape
``k`` is subject ``k // 10`` in pose ``k % 10``.  Standard split: 0–79 train, 80–99 test.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.data.base import (
    DatasetNotFoundError,
    ShapeDataset,
    ShapeSample,
    _check_split,
    atomic_save_npy,
    atomic_write_text,
    cache_dir,
    resolve_root,
)
from torch_awft.data.symmetry import (
    DEFAULT_SCHEDULE,
    consensus_symmetry_map,
    fit_symmetry_plane,
    involution_fraction,
)
from torch_awft.geometry.cache import BasesCache
from torch_awft.geometry.config import PrecomputeConfig
from torch_awft.geometry.mesh import load_mesh

__all__ = [
    "FAUST_N_VERTICES",
    "FaustRegistrations",
    "faust_split_ids",
    "faust_symmetry_map",
]

log = logging.getLogger(__name__)

FAUST_N_VERTICES = 6890
_N_SHAPES = 100
_REL = Path("MPI-FAUST") / "training" / "registrations"
_FILE = "tr_reg_{:03d}.ply"
_SPLITS = {"train": range(0, 80), "test": range(80, 100), "all": range(0, 100)}
_LICENCE = (
    "MPI-FAUST is licence-gated (research use only, no redistribution): register at "
    "https://faust.is.tue.mpg.de, download it yourself and unpack it so that the files are "
    "<root>/MPI-FAUST/training/registrations/tr_reg_000.ply ... tr_reg_099.ply; then pass "
    "root=<root> or set $AWFT_DATA_ROOT=<root>. torch_awft never downloads it."
)
#: Version of the symmetry-map algorithm; part of the cache file name.
SYMMETRY_VERSION = 1
#: Lateral axis of the FAUST canonical frame (y up, the subject faces +z, its left is +x).
FAUST_LATERAL_AXIS = (1.0, 0.0, 0.0)


def faust_split_ids(split: str) -> list[int]:
    """Shape ids of a split: ``"train"`` 0–79, ``"test"`` 80–99, ``"all"`` 0–99."""
    _check_split(split, tuple(_SPLITS), "FAUST")
    return list(_SPLITS[split])


def _registrations_dir(root: str | os.PathLike | None) -> Path:
    base = resolve_root(root, "FaustRegistrations")
    for cand in (base / _REL, base / "training" / "registrations", base):
        if (cand / _FILE.format(0)).is_file() or (cand / _FILE.format(80)).is_file():
            return cand
    return base / _REL


def _check_files(folder: Path, ids: Sequence[int]) -> None:
    missing = [i for i in ids if not (folder / _FILE.format(i)).is_file()]
    if missing:
        raise DatasetNotFoundError(
            f"FAUST registrations not found: {len(missing)} of {len(ids)} files missing in "
            f"{folder} (first: {_FILE.format(missing[0])}). {_LICENCE}"
        )


def _read_vertices(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    import trimesh

    tm = trimesh.load(path, process=False, force="mesh")
    return np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64)


def faust_symmetry_map(
    root: str | os.PathLike | None = None,
    cache: BasesCache | str | os.PathLike | None = None,
    *,
    shape_ids: Sequence[int] | None = None,
    n_select: int = 30,
    schedule: Sequence[int] = DEFAULT_SCHEDULE,
    recompute: bool = False,
    return_info: bool = False,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], dict[str, Any]]:
    """Left-right symmetry map of the FAUST template, computed once and cached on disk.

    Method: fit a sagittal plane to each registration in ``shape_ids`` (initial normal: the
    canonical lateral axis +x), keep the ``n_select`` shapes whose rigid reflection residual
    (median nearest-neighbour distance over mean edge length) is lowest (the most symmetric
    poses), compute each one's reflection + non-rigid nearest-neighbour map and take the
    symmetric vote (:func:`~torch_awft.data.symmetry.consensus_symmetry_map`).  Only the
    training shapes 0–79 are used by default.

    The result is stored as ``faust_template_sym_v<version>_<hash>.npy`` (plus a ``.json``
    with statistics) in :func:`~torch_awft.data.base.cache_dir` (``cache``'s folder, else
    ``$AWFT_CACHE_DIR``, else ``~/.cache/torch_awft``), never in the repository, because it is
    derived from licensed data.

    Parameters
    ----------
    root : data root (``$AWFT_DATA_ROOT`` when omitted)
    cache : bases cache or folder whose folder also holds this file
    shape_ids : registrations to choose from; default: the training shapes 0–79 that are
        present (the test shapes 80–99 only when no training shape is)
    n_select : how many of them vote
    schedule : smoothing passes of the non-rigid refinement
    recompute : ignore an existing file
    return_info : also return the statistics dict (involution fraction, chosen shapes, time)

    Returns
    -------
    (6890,) int64
        ``sym[i]`` is the mirror vertex of template vertex ``i``; it is an involution on
        ``info["involution_fraction"]`` of the vertices (0.974 on MPI-FAUST).
    """
    folder = _registrations_dir(root)
    if shape_ids is None:
        ids = [i for i in range(80) if (folder / _FILE.format(i)).is_file()]
        if not ids:
            ids = [i for i in range(80, 100) if (folder / _FILE.format(i)).is_file()]
            if ids:
                log.warning("FAUST symmetry map: no training shapes found, using test shapes")
    else:
        ids = [int(i) for i in shape_ids]
    _check_files(folder, ids or list(range(80)))
    n_select = max(1, min(int(n_select), len(ids)))
    v0, f0 = _read_vertices(folder / _FILE.format(ids[0]))
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(v0, "<f8").tobytes())
    h.update(np.ascontiguousarray(f0, "<i8").tobytes())
    params = {"ids": ids, "n_select": n_select, "schedule": list(map(int, schedule))}
    h.update(json.dumps({"version": SYMMETRY_VERSION, **params}, sort_keys=True).encode())
    out_dir = cache_dir(cache)
    path = out_dir / f"faust_template_sym_v{SYMMETRY_VERSION}_{h.hexdigest()[:16]}.npy"
    info_path = path.with_suffix(".json")
    if path.is_file() and not recompute:
        try:
            sym = np.load(path, allow_pickle=False)
            if sym.shape == (v0.shape[0],) and sym.min() >= 0 and sym.max() < v0.shape[0]:
                info = json.loads(info_path.read_text()) if info_path.is_file() else {}
                info["path"] = str(path)
                return (sym.astype(np.int64), info) if return_info else sym.astype(np.int64)
        except (OSError, ValueError) as exc:
            log.warning("%s: unreadable symmetry map (%s); recomputing", path, exc)
    t0 = time.perf_counter()
    shapes, scores, planes = [], [], []
    for i in ids:
        v, f = _read_vertices(folder / _FILE.format(i))
        if not np.array_equal(f, f0):
            raise ValueError(f"{folder / _FILE.format(i)}: faces differ from the template's")
        plane = fit_symmetry_plane(v, FAUST_LATERAL_AXIS)
        edge = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
        shapes.append(v)
        planes.append(plane)
        scores.append(plane.residual / edge)
    order = np.argsort(scores, kind="stable")[:n_select]
    chosen = [ids[k] for k in order]
    sym = consensus_symmetry_map(
        [shapes[k] for k in order],
        f0,
        schedule=schedule,
        planes=[planes[k] for k in order],
    )
    info = {
        **params,
        "chosen": chosen,
        "rigid_residual_edges": [round(float(scores[k]), 4) for k in order],
        "involution_fraction": involution_fraction(sym),
        "fixed_points": int(np.count_nonzero(sym == np.arange(sym.size))),
        "seconds": round(time.perf_counter() - t0, 2),
    }
    atomic_save_npy(path, sym)
    atomic_write_text(info_path, json.dumps(info, indent=1))
    log.info(
        "FAUST symmetry map: involution on %.3f of the vertices, %.1f s -> %s",
        info["involution_fraction"],
        info["seconds"],
        path,
    )
    info["path"] = str(path)
    return (sym, info) if return_info else sym


class FaustRegistrations(ShapeDataset):
    """The 100 MPI-FAUST training registrations (6890 vertices, identical connectivity).

    Parameters
    ----------
    root : str or os.PathLike, optional
        Data root holding ``MPI-FAUST/training/registrations/`` (``$AWFT_DATA_ROOT`` when
        omitted).  See the module docstring for the layout and the licence.
    split : {"train", "test", "all"}
        ``train`` = 0–79, ``test`` = 80–99, ``all`` = 0–99.
    transform : callable, optional
        Applied to each :class:`ShapeSample`.
    cache : BasesCache or folder, optional
        Precompute cache for the lazy ``sample.bases`` (its folder also keeps the symmetry map).
    precompute_config : PrecomputeConfig, optional
        Enables ``sample.bases``.
    symmetry : bool
        Attach the template symmetry map (``sample.sym``, ``sample.vts_sym``); computed on the
        first access (about 5 s) and cached, see :func:`faust_symmetry_map`.

    Samples
    -------
    ``name`` ``"tr_reg_XXX"``; ``gt = vts = arange(6890)``; ``sym = vts_sym`` the template
    symmetry map (6890,) int64; ``subject = id // 10``; ``pose = id % 10``;
    ``extras["id"]`` the shape id.

    Raises
    ------
    DatasetNotFoundError
        Files missing (the message gives the layout, the licence and the download site).
    """

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        split: str = "train",
        transform: Callable[[ShapeSample], Any] | None = None,
        cache: BasesCache | str | os.PathLike | None = None,
        precompute_config: PrecomputeConfig | None = None,
        symmetry: bool = True,
    ) -> None:
        super().__init__(transform, cache, precompute_config)
        _check_split(split, tuple(_SPLITS), "FaustRegistrations")
        self.split = split
        self.folder = _registrations_dir(root)
        self.ids = faust_split_ids(split)
        _check_files(self.folder, self.ids)
        self._names = [f"tr_reg_{i:03d}" for i in self.ids]
        self._subject_ids = [i // 10 for i in self.ids]
        self._root = root
        self.symmetry = symmetry
        self._sym: NDArray[np.int64] | None = None

    def symmetry_map(self) -> NDArray[np.int64]:
        """The template symmetry map ``(6890,) int64`` (see :func:`faust_symmetry_map`)."""
        if self._sym is None:
            self._sym = faust_symmetry_map(self._root, self.cache)  # type: ignore[assignment]
            self._sym.setflags(write=False)
        return self._sym

    def path(self, idx: int | str) -> Path:
        """File of shape ``idx``."""
        return self.folder / _FILE.format(self.ids[self._index(idx)])

    def get(self, idx: int) -> ShapeSample:
        """The untransformed sample ``idx`` (a position in this split)."""
        sid = self.ids[idx]
        path = self.folder / _FILE.format(sid)
        mesh = load_mesh(path)
        n = mesh.n_vertices
        ident = np.arange(n, dtype=np.int64)
        sym = self.symmetry_map() if self.symmetry else None
        return ShapeSample(
            name=self._names[idx],
            mesh=mesh,
            gt=ident,
            sym=sym,
            vts=ident,
            vts_sym=sym,
            subject=sid // 10,
            pose=sid % 10,
            index=idx,
            source=str(path),
            extras={"id": sid},
            _bases_fn=self._bases_fn(),
        )

    def pairs(self, protocol: str = "all_ordered") -> list[tuple[int, int]]:
        """Index pairs ``(i, j)`` into this dataset.

        ``"all_ordered"``: every ordered pair (the 380 pairs among 80–99 for ``split="test"``,
        §3.6); ``"80_to_rest"``: tr_reg_080 to each of 081–099 (needs shape 80 in the split);
        ``"intra_subject"`` / ``"inter_subject"``: the ordered pairs of the same / different
        subjects (180 / 200 on the test split); ``"first_to_rest"``.
        """
        if protocol == "80_to_rest":
            if 80 not in self.ids:
                raise ValueError(
                    f"FaustRegistrations(split={self.split!r}) does not contain tr_reg_080; "
                    f"use split='test' or 'all' for protocol '80_to_rest'"
                )
            i80 = self.ids.index(80)
            return [(i80, self.ids.index(j)) for j in range(81, 100) if j in self.ids]
        return super().pairs(protocol)

    def _protocols(self) -> set[str]:
        return super()._protocols() | {"80_to_rest"}

    def __repr__(self) -> str:
        return f"FaustRegistrations({len(self)}, split={self.split!r})"
