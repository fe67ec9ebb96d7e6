"""Saliency ground truth: point files, the annotators' marks and the voting ground truth of
Dutagaci et al. (protocols §2.2), and the single-annotator BIM proxy (§2.3).

Layer 3 (numpy / scipy only, no torch).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.eval.saliency.metrics import MeshGeodesics
from torch_awft.spectral.neighbours import nearest_rows

__all__ = [
    "GroundTruth",
    "build_ground_truth",
    "close_pairs",
    "load_annotations",
    "load_proxy_ground_truth",
    "read_point_file",
]

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground-truth interest points of one model.

    Attributes
    ----------
    points : (G,) int64
        0-based vertex ids.
    votes : (G,) int64
        ``n_i``, the number of distinct annotators behind each point (1 for the proxy).
    n_annotators : int
    source : str
        Where it came from (for messages and reports).
    meta : dict
        Parameters (``sigma``, ``min_votes``, merge distance, …).
    """

    points: NDArray[np.int64]
    votes: NDArray[np.int64]
    n_annotators: int
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def build_ground_truth(
    annotations: Sequence[ArrayLike],
    solver: MeshGeodesics,
    *,
    diameter: float | None = None,
    sigma: float = 0.03,
    min_votes: int | Literal["majority"] = 2,
    merge_factor: float | None = 2.0,
    source: str = "",
) -> GroundTruth:
    """Voting ground truth from several annotators' marks (protocols §2.2, Dutagaci et al.).

    1. For each mark, gather the marks within ``sigma·D_M`` (geodesic); each annotator counts
       once.
    2. With at least ``min_votes`` distinct annotators the region is a candidate; its
       representative is the mark with the smallest total distance to the region's other marks.
    3. Candidates closer than ``merge_factor·sigma·D_M`` are merged, keeping the one with more
       votes (ties: smaller total distance, then lower vertex id). ``merge_factor=None`` keeps
       all (the single-annotator proxy default of §2.3).

    Parameters
    ----------
    annotations : sequence of (P_s,) int arrays
        One array of 0-based vertex ids per annotator.
    solver : MeshGeodesics
    diameter : float, optional
        ``D_M`` (default ``solver.diameter()``).
    sigma : float
        Region radius as a fraction of ``D_M``.
    min_votes : int or "majority"
        ``n``; ``"majority"`` = ⌈annotators / 2⌉.
    merge_factor : float or None

    Returns
    -------
    GroundTruth
    """
    n_sub = len(annotations)
    if n_sub == 0:
        raise ValueError("no annotations given")
    nmin = int(np.ceil(n_sub / 2)) if min_votes == "majority" else int(min_votes)
    if diameter is None:
        diameter = solver.diameter()
    marks = [np.atleast_1d(np.asarray(a, dtype=np.int64)) for a in annotations]
    ids = np.concatenate(marks) if marks else np.zeros(0, np.int64)
    who = np.concatenate([np.full(m.size, s) for s, m in enumerate(marks)])
    meta = {"sigma": sigma, "min_votes": nmin, "merge_factor": merge_factor}
    if ids.size == 0:
        return GroundTruth(np.zeros(0, np.int64), np.zeros(0, np.int64), n_sub, source, meta)
    rad = sigma * diameter
    dm = solver.distances(ids)[:, ids]  # (P, P)
    dm = np.minimum(dm, dm.T)
    reps: list[tuple[int, float, int]] = []  # (votes, total distance, vertex)
    for i in range(ids.size):
        region = np.nonzero(dm[i] <= rad)[0]
        votes = np.unique(who[region]).size
        if votes < nmin:
            continue
        tot = dm[np.ix_(region, region)].sum(axis=1)
        j = region[int(np.argmin(tot))]
        reps.append((votes, float(tot.min()), int(ids[j])))
    # unique representatives, strongest first
    uniq: dict[int, tuple[int, float]] = {}
    for v, t, x in reps:
        if x not in uniq or (v, -t) > (uniq[x][0], -uniq[x][1]):
            uniq[x] = (v, t)
    order = sorted(uniq.items(), key=lambda kv: (-kv[1][0], kv[1][1], kv[0]))
    pts = np.asarray([x for x, _ in order], dtype=np.int64)
    vts = np.asarray([v for _, (v, _) in order], dtype=np.int64)
    if merge_factor is not None and pts.size > 1:
        dp = solver.distances(pts)[:, pts]
        dp = np.minimum(dp, dp.T)
        keep: list[int] = []
        for i in range(pts.size):
            if all(dp[i, j] >= merge_factor * rad for j in keep):
                keep.append(i)
        pts, vts = pts[keep], vts[keep]
    meta["merge_distance"] = None if merge_factor is None else merge_factor * rad
    return GroundTruth(pts, vts, n_sub, source, meta)


def close_pairs(points: ArrayLike, solver: MeshGeodesics, threshold: float) -> int:
    """Number of unordered pairs of ``points`` closer than ``threshold`` (absolute distance)."""
    p = np.atleast_1d(np.asarray(points, dtype=np.int64))
    if p.size < 2:
        return 0
    d = solver.distances(p)[:, p]
    iu = np.triu_indices(p.size, 1)
    return int(np.sum(d[iu] < threshold))


# --------------------------------------------------------------------------------------------
# Loaders
# --------------------------------------------------------------------------------------------

_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _snap(xyz: NDArray[np.float64], vertices: NDArray[np.float64]) -> NDArray[np.int64]:
    """The nearest mesh vertex of every annotated point ``(P, 3)`` → ``(P,) int64``."""
    return nearest_rows(xyz, vertices, method="kdtree")


def _ids_from_table(
    table: NDArray[np.float64],
    vertices: NDArray[np.float64] | None,
    n_vertices: int | None,
    index_base: int | Literal["auto"],
    source: str,
) -> NDArray[np.int64]:
    """Vertex ids from a table: ``(P,)``/``(P,1)`` ids, ``(P,3)`` xyz or ``(P,4)`` id + xyz."""
    t = np.atleast_2d(np.asarray(table, dtype=np.float64))
    if t.shape[0] == 1 and t.shape[1] not in (3, 4):
        t = t.T  # a row vector of ids
    if t.size == 0:
        return np.zeros(0, np.int64)
    cols = t.shape[1]
    if cols == 3 or (cols >= 3 and not np.allclose(t[:, 0], np.round(t[:, 0]))):
        if vertices is None:
            raise ValueError(f"{source}: coordinates need the mesh vertices to be snapped")
        return _snap(t[:, -3:] if cols != 3 else t, vertices)
    ids = t[:, 0]
    if not np.allclose(ids, np.round(ids)):
        raise ValueError(f"{source}: the id column holds non-integers")
    ids = np.round(ids).astype(np.int64)
    n = vertices.shape[0] if vertices is not None else n_vertices
    base = index_base
    if base == "auto":
        if cols >= 4 and vertices is not None:  # decide by the coordinates
            err = [
                np.abs(vertices[np.clip(ids - b, 0, len(vertices) - 1)] - t[:, 1:4]).max()
                for b in (0, 1)
            ]
            base = int(np.argmin(err))
        elif ids.min() == 0:
            base = 0
        elif n is not None and ids.max() == n:
            base = 1
        else:
            base = 0
            if ids.min() >= 1:
                log.debug("%s: no id 0 and max < N; reading the ids as 0-based", source)
    ids = ids - int(base)
    if n is not None and (ids.min() < 0 or ids.max() >= n):
        raise ValueError(f"{source}: vertex ids outside [0, {n}) after index base {base}")
    return ids


def read_point_file(
    path: str | os.PathLike,
    *,
    vertices: ArrayLike | None = None,
    n_vertices: int | None = None,
    index_base: int | Literal["auto"] = "auto",
    variable: str | None = None,
) -> NDArray[np.int64]:
    """Interest points of one annotator (or one ground truth) as 0-based vertex ids.

    Accepted contents:

    * text, one point per line: ``id`` (0- or 1-based), ``id x y z`` (the BIM layout; the base
      is decided by the coordinates), or ``x y z`` (snapped to the nearest vertex); blank lines
      and ``#`` comments are skipped;
    * a MATLAB ``.mat`` file: ``variable`` or the first numeric array among ``GT_MODEL``,
      ``points``, ``ids``, ``IP`` (then any numeric array), read as above.

    ``index_base="auto"``: 0-based when an id 0 occurs, 1-based when the id ``N`` occurs,
    otherwise 0-based (the layout of ``shared/data/PSB/points``). Pass 0 or 1 to force it.

    Returns
    -------
    (P,) int64
    """
    p = Path(path)
    src = str(path)
    v = None if vertices is None else np.asarray(vertices, dtype=np.float64)
    if not p.is_file():
        raise FileNotFoundError(f"{src}: file not found")
    if p.suffix.lower() == ".mat":
        from scipy.io import loadmat

        data = loadmat(str(p))
        names = [variable] if variable else ["GT_MODEL", "points", "ids", "IP"]
        arr = next((data[k] for k in names if k in data), None)
        if arr is None:
            arr = next(
                (
                    a
                    for k, a in data.items()
                    if not k.startswith("__")
                    and isinstance(a, np.ndarray)
                    and a.dtype.kind in "iuf"
                    and a.size
                ),
                None,
            )
        if arr is None:
            raise ValueError(f"{src}: no numeric point array found")
        return _ids_from_table(np.asarray(arr, np.float64), v, n_vertices, index_base, src)
    rows = []
    for line in p.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        nums = [float(x) for x in _NUM.findall(line)]
        if nums:
            rows.append(nums)
    if not rows:
        return np.zeros(0, np.int64)
    width = {len(r) for r in rows}
    if len(width) != 1:
        raise ValueError(f"{src}: lines have different numbers of values {sorted(width)}")
    return _ids_from_table(np.asarray(rows), v, n_vertices, index_base, src)


_POINT_EXT = (".txt", ".vts", ".pts", ".mat", ".csv")


def _find_model_file(folder: Path, model: str) -> Path | None:
    for ext in _POINT_EXT:
        cand = folder / f"{model}{ext}"
        if cand.is_file():
            return cand
    return None


def load_annotations(
    root: str | os.PathLike,
    model: str | int,
    *,
    vertices: ArrayLike | None = None,
    n_vertices: int | None = None,
    index_base: int | Literal["auto"] = "auto",
) -> dict[str, NDArray[np.int64]]:
    """All annotators' marks of one model, ``{annotator: (P,) int64 vertex ids}``.

    Layouts searched, in order (``<model>`` with any of ``.txt .vts .pts .mat .csv``):

    1. ``root/<model>/<annotator>.<ext>`` — one file per annotator in a model folder;
    2. ``root/<annotator>/<model>.<ext>`` — one folder per annotator (the Dutagaci user data);
    3. ``root/points/<model>.txt`` or ``root/<model>.<ext>`` — a single annotator (the proxy
       layout of ``shared/data/PSB``), returned under the name ``"0"``.

    Raises ``FileNotFoundError`` naming ``root`` and ``model`` when nothing is found.
    """
    base = Path(root)
    name = str(model)
    kw = {"vertices": vertices, "n_vertices": n_vertices, "index_base": index_base}
    out: dict[str, NDArray[np.int64]] = {}
    mdir = base / name
    if mdir.is_dir():
        for f in sorted(mdir.iterdir()):
            if f.is_file() and f.suffix.lower() in _POINT_EXT:
                out[f.stem] = read_point_file(f, **kw)
        if out:
            return out
    if base.is_dir():
        for sub in sorted(d for d in base.iterdir() if d.is_dir() and d.name != name):
            f = _find_model_file(sub, name)
            if f is not None and sub.name != "points":
                out[sub.name] = read_point_file(f, **kw)
    if out:
        return out
    for folder in (base / "points", base):
        f = _find_model_file(folder, name)
        if f is not None:
            return {"0": read_point_file(f, **kw)}
    raise FileNotFoundError(f"no interest points for model {name!r} under {base}")


def load_proxy_ground_truth(
    data_root: str | os.PathLike, model: str | int, n_vertices: int | None = None
) -> GroundTruth:
    """The BIM landmarks of ``PSB/points/<model>.txt`` as a single-annotator ground truth.

    ``data_root`` is either ``shared/data`` or ``shared/data/PSB``. Ids are 0-based
    (``shared/data/README.md`` §3b); every landmark is one point with ``n_i = 1`` and none are
    merged (protocols §2.3 open choice). This is a PROXY, not the Dutagaci ground truth.
    """
    root = Path(data_root)
    if (root / "PSB" / "points").is_dir():
        root = root / "PSB"
    path = root / "points" / f"{model}.txt"
    pts = read_point_file(path, n_vertices=n_vertices, index_base=0)
    return GroundTruth(
        pts,
        np.ones(pts.size, np.int64),
        1,
        str(path),
        {"proxy": "BIM landmarks (Kim et al. 2011), one annotator", "merge_factor": None},
    )
