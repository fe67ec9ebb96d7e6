"""Match any two meshes: :func:`match` → :class:`Correspondence`, map files and pictures.

Layer 6 (glue over geometry, descriptors and the evaluation pipelines).  The map is computed
by the very code :func:`torch_awft.apps.correspondence.run_evaluation` uses — the descriptors
of :func:`~torch_awft.apps.correspondence.describe_samples`, the nearest neighbours of
:func:`torch_awft.eval.matching.nearest_neighbours` and the functional-map pipelines of
:func:`~torch_awft.apps.correspondence._map_sources` — so a pair matched here gets the same map
as in an evaluation.  The direction convention is that of :mod:`torch_awft.spectral.maps`:
``map[x]`` is the target vertex of source vertex ``x``.

Methods
-------
``hks``, ``wks``, ``gps``, ``wft``, ``bmm``, ``awft``, ``awft100``
    A descriptor, turned into a map by ``pipeline``: ``nn`` (nearest neighbours in descriptor
    space), ``fmap``, ``fmap+zoomout``, ``fmap+orient``, ``fmap+orient+zoomout``.
``awft+head:CKPT`` (or ``method="awft+head", checkpoint=CKPT``)
    ``awft`` through a trained :class:`~torch_awft.nn.heads.DescriptorHead`.
``learned:NAME`` / ``learned:PATH`` / ``learned-fmap:PATH``
    A learned functional-map network (:mod:`torch_awft.nn.fmap_net`): ``NAME`` is a shipped
    pretrained model; ``pipeline`` ``fmap`` or ``fmap+zoomout``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft._atomic import atomic_write
from torch_awft.errors import ConfigError, TorchAWFTError
from torch_awft.geometry.mesh import Mesh, load_mesh

__all__ = ["Correspondence", "Matcher", "MatchPipelines", "load_map", "match", "map_colors",
           "render_correspondence"]

log = logging.getLogger(__name__)

#: Pipelines for descriptor methods (learned networks take ``fmap`` or ``fmap+zoomout``).
MatchPipelines = ("nn", "fmap", "fmap+zoomout", "fmap+orient", "fmap+orient+zoomout")
_LEARNED = ("learned", "learned-fmap")


@dataclass(frozen=True, eq=False)
class Correspondence:
    """A vertex map from a source mesh X to a target mesh Y (:mod:`torch_awft.spectral.maps`).

    Attributes
    ----------
    map : (N_x,) int64
        For every source vertex its target vertex (0-based).
    fmap : (K_x, K_y) float64 or None
        ``C_yx``, the functional map of ``map`` (``Φ_x C ≈ Φ_y[map]``): the solved (or
        ZoomOut-refined) map of the ``fmap`` pipelines; None for ``nn`` and learned networks
        (whose ``C_xy`` (K_y, K_x), target-ward, is in ``extras["C_xy"]``).
    source, target : str
        Where the meshes came from (file names or ``"<array>"``).
    method, pipeline : str
        As requested (``checkpoint`` folded into ``method``).
    timings : dict of str to float
        Seconds per stage: ``load``, ``bases``, ``describe``, ``map``, ``total`` (stages served
        from a :class:`Matcher`'s memory count 0).
    settings : dict
        Frames mode, functional-map settings, cache folder.
    extras : dict
        ``C_xy`` of learned networks.
    """

    map: NDArray[np.int64]
    fmap: NDArray[np.float64] | None
    source: str
    target: str
    method: str
    pipeline: str
    n_target: int
    timings: dict[str, float] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def n_source(self) -> int:
        """Number of source vertices N_x."""
        return int(self.map.shape[0])

    def transfer(self, values: ArrayLike) -> NDArray:
        """Carry per-vertex values of the target ``(N_y, ...)`` to the source: ``values[map]``."""
        v = np.asarray(values)
        if v.shape[:1] != (self.n_target,):
            raise ValueError(f"values have {v.shape[:1]} rows, the target {self.n_target}")
        return v[self.map]

    def save(self, out: str | os.PathLike, stem: str | None = None, *,
             one_based: bool = False) -> tuple[Path, Path]:
        """Write ``OUT/<stem>.map.txt`` (one target vertex per source vertex, 0-based or
        ``one_based``) and ``OUT/<stem>.npy`` ((N_x,) int64, always 0-based), atomically.

        ``stem`` defaults to ``<source stem>__<target stem>``.  Returns both paths.
        """
        out = Path(out)
        stem = stem or pair_stem(self.source, self.target)
        txt, npy = out / f"{stem}.map.txt", out / f"{stem}.npy"
        with atomic_write(txt, "w") as fh:
            np.savetxt(fh, self.map + int(one_based), fmt="%d")
        with atomic_write(npy) as fh:
            np.save(fh, self.map, allow_pickle=False)
        return txt, npy


def pair_stem(source: str, target: str) -> str:
    """``<source stem>__<target stem>``: the file stem of a pair's outputs."""
    return f"{Path(source).stem}__{Path(target).stem}"


def load_map(path: str | os.PathLike, *, one_based: bool = False,
             n_target: int | None = None) -> NDArray[np.int64]:
    """Read a map written by :meth:`Correspondence.save` (``.npy`` or text) as 0-based int64.

    Raises
    ------
    TorchAWFTError
        Unreadable file, non-integers, ids out of range (``< 0``, or ``>= n_target``).
    """
    p = Path(path)
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        else:
            a = np.loadtxt(p, dtype=np.float64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise TorchAWFTError(f"{p}: cannot read map ({exc})") from None
    if a.ndim != 1 or not np.all(a == np.round(a)):
        raise TorchAWFTError(f"{p}: a map is one integer per line")
    a = a.astype(np.int64) - (int(one_based) if p.suffix != ".npy" else 0)
    if a.size and (a.min() < 0 or (n_target is not None and a.max() >= n_target)):
        bad = a.min() if a.min() < 0 else a.max()
        raise TorchAWFTError(f"{p}: vertex id {bad + int(one_based)} out of range"
                             + (f" (target has {n_target} vertices)" if n_target else ""))
    return a


def _parse_method(method: str, checkpoint: str | os.PathLike | None) -> tuple[str, str | None]:
    """``(kind, checkpoint)``: kind ``"descriptor"``, ``"learned"``; validates the name."""
    from torch_awft.apps.correspondence import BASE_METHODS

    base, _, ckpt = method.partition(":")
    ckpt = ckpt or (str(checkpoint) if checkpoint is not None else None)
    if base in _LEARNED:
        if not ckpt:
            raise ConfigError(f"method {method!r} needs a checkpoint: learned:NAME or "
                              "learned:PATH (or checkpoint=...)")
        return "learned", ckpt
    if base == "awft+head":
        if not ckpt:
            raise ConfigError("method 'awft+head' needs a checkpoint: awft+head:PATH")
        return "head", ckpt
    if base not in BASE_METHODS or ckpt:
        raise ConfigError(f"unknown method {method!r}; choose from {', '.join(BASE_METHODS)}, "
                          "awft+head:CKPT, learned:NAME or learned:PATH")
    return "descriptor", None


class Matcher:
    """Matches pairs with one method and pipeline, each shape loaded, described and projected
    once (a ``--pairs`` run shares the work of shapes that occur in several pairs).

    Parameters are those of :func:`match`; call ``matcher(source, target)``.
    """

    def __init__(
        self,
        method: str = "awft",
        pipeline: str = "fmap+zoomout",
        *,
        checkpoint: str | os.PathLike | None = None,
        cache: Any = None,
        frames: str = "aligned",
        fmap_settings: Any = None,
        repair: bool = False,
    ) -> None:
        from torch_awft.spectral.fmaps import FmapSettings

        self.kind, self.checkpoint = _parse_method(method, checkpoint)
        base = method.partition(":")[0]
        self.method = f"{base}:{self.checkpoint}" if self.checkpoint else base
        if self.kind == "learned":
            if pipeline not in ("fmap", "fmap+zoomout"):
                raise ConfigError(f"a learned functional map takes pipeline fmap or "
                                  f"fmap+zoomout, got {pipeline!r}")
        elif pipeline not in MatchPipelines:
            raise ConfigError(f"unknown pipeline {pipeline!r}; choose from "
                              f"{', '.join(MatchPipelines)}")
        if frames not in ("aligned", "reference"):
            raise ConfigError(f"frames must be 'aligned' or 'reference', got {frames!r}")
        self.pipeline, self.frames, self.repair = pipeline, frames, repair
        self.cache = cache
        self.fmap_settings = fmap_settings or FmapSettings()
        self._shapes: dict[Any, SimpleNamespace] = {}
        # the evaluation's per-shape state, filled as shapes come (read by _map_sources)
        self._desc: dict[str, dict[str, np.ndarray]] = {}
        self._bases: dict[str, Any] = {}
        self._meshes: dict[str, Mesh] = {}
        self._fmaps: dict[tuple, np.ndarray] = {}
        self._map_fn: Callable | None = None
        self._model = None
        if self.kind == "learned":
            self._model = _load_learned(self.checkpoint)
        elif self.kind == "head":
            from torch_awft.apps.correspondence import _load_head

            _load_head(self.checkpoint)  # a bad checkpoint fails here, before any work

    @property
    def label(self) -> str:
        """The descriptor's report label (``awft``, ``awft+head``; :func:`run_evaluation`'s)."""
        return self.method.split(":", 1)[0]

    def settings(self) -> dict[str, Any]:
        from dataclasses import asdict

        out = {"frames": self.frames, "repair": self.repair,
               "cache": None if self.cache is None else str(getattr(self.cache, "root",
                                                                    self.cache))}
        if self.pipeline != "nn":
            out["fmap"] = asdict(self.fmap_settings)
        return out

    # -- per shape --------------------------------------------------------------------------

    def _key(self, mesh: Any) -> Any:
        if isinstance(mesh, (str, os.PathLike)):
            return ("path", str(Path(mesh).expanduser().resolve()))
        return ("object", id(mesh))

    def _shape(self, mesh: Any, clock: dict[str, float]) -> SimpleNamespace:
        key = self._key(mesh)
        if key in self._shapes:
            return self._shapes[key]
        t = time.perf_counter()
        m = _as_mesh(mesh, self.repair)
        clock["load"] += time.perf_counter() - t
        name = f"shape{len(self._shapes)}"
        rec = SimpleNamespace(name=name, mesh=m, keep=mesh)  # keep: the id stays unique
        if self.kind != "learned":
            self._describe(rec, clock)
        self._shapes[key] = rec
        return rec

    def _describe(self, rec: SimpleNamespace, clock: dict[str, float]) -> None:
        from torch_awft.apps.correspondence import (
            _isotropic_bases,
            describe_samples,
            method_preset,
        )
        from torch_awft.data.base import ShapeSample
        from torch_awft.geometry.precompute import precompute
        from torch_awft.nn.descriptors import preset_config

        t = time.perf_counter()
        # the AWFT methods need every operator; the others the isotropic one only (the same
        # operator and eigen-solve as inside the AWFT bases, so the same eigenpairs)
        preset = "paper-awft" if self.label.startswith("awft") else method_preset(self.label)
        bases = precompute(rec.mesh, config=preset_config(preset, self.frames),
                           cache=self.cache)
        sample = ShapeSample(name=rec.name, mesh=rec.mesh, _bases=bases)
        t1 = time.perf_counter()
        clock["bases"] += t1 - t
        got = describe_samples([sample], [self.method], frames=self.frames, cache=self.cache,
                               progress=False)
        self._desc.setdefault(self.label, {})[rec.name] = got[self.method][rec.name]
        clock["describe"] += time.perf_counter() - t1
        if self.pipeline != "nn":
            t2 = time.perf_counter()
            self._bases[rec.name] = _isotropic_bases(sample, self.frames, self.cache)
            self._meshes[rec.name] = rec.mesh
            clock["bases"] += time.perf_counter() - t2

    def mesh(self, source: Any) -> Mesh:
        """The (validated) mesh of ``source``, loaded once."""
        clock = dict.fromkeys(("load", "bases", "describe"), 0.0)
        return self._shape(source, clock).mesh

    # -- per pair ---------------------------------------------------------------------------

    def _fmap_fn(self) -> Callable:
        if self._map_fn is None:
            from torch_awft.apps.correspondence import _map_sources

            maps, _ = _map_sources([self.pipeline], self._desc, [self.method], {}, self._bases,
                                   self._meshes, self.fmap_settings, fmaps_out=self._fmaps)
            self._map_fn = maps[f"{self.label}+{self.pipeline}"]
        return self._map_fn

    def __call__(self, source: Any, target: Any) -> Correspondence:
        t0 = time.perf_counter()
        clock = {"load": 0.0, "bases": 0.0, "describe": 0.0, "map": 0.0}
        x = self._shape(source, clock)
        y = self._shape(target, clock)
        t = time.perf_counter()
        fmap = None
        extras: dict[str, Any] = {}
        if self.kind == "learned":
            p2p, c_xy = _predict_learned(self._model, self.checkpoint, x.mesh, y.mesh,
                                         self.cache, "zoomout" in self.pipeline,
                                         self.fmap_settings)
            extras["C_xy"] = c_xy
        elif self.pipeline == "nn":
            from torch_awft.eval.matching import nearest_neighbours

            d = self._desc[self.label]
            p2p = nearest_neighbours(d[x.name], d[y.name])
        else:
            pair = SimpleNamespace(x=x.name, y=y.name)
            p2p = self._fmap_fn()(pair)
            fmap = self._fmaps.pop((f"{self.label}+{self.pipeline}", x.name, y.name))
        clock["map"] = time.perf_counter() - t
        clock["total"] = time.perf_counter() - t0
        p2p = np.ascontiguousarray(p2p, dtype=np.int64)
        return Correspondence(map=p2p, fmap=fmap, source=x.mesh.source, target=y.mesh.source,
                              method=self.method, pipeline=self.pipeline,
                              n_target=y.mesh.n_vertices,
                              timings={k: round(v, 4) for k, v in clock.items()},
                              settings=self.settings(), extras=extras)


def _as_mesh(mesh: Any, repair: bool) -> Mesh:
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, tuple) and len(mesh) == 2:
        return load_mesh(mesh[0], mesh[1], repair=repair)
    return load_mesh(mesh, repair=repair)


def _load_learned(checkpoint: str):
    try:
        from torch_awft.nn import fmap_net
    except ImportError as exc:  # pragma: no cover - torch is a dependency
        raise TorchAWFTError(f"learned functional maps need torch_awft.nn.fmap_net ({exc})") \
            from None
    if not hasattr(fmap_net, "predict_map"):
        raise TorchAWFTError("learned functional maps need torch_awft.nn.fmap_net.predict_map, "
                             "which this version of torch_awft lacks")
    return fmap_net.load_fmap_checkpoint(checkpoint)


def _predict_learned(model, checkpoint, mesh_x, mesh_y, cache, zoomout, settings):
    from torch_awft.nn.fmap_net import predict_map

    # the network gives the initial map (its own k); ZoomOut follows the user's settings
    p2p, c_xy = predict_map(model, mesh_x, mesh_y, cache=cache, zoomout=zoomout,
                            **settings.zoomout_kwargs())
    p2p = np.asarray(p2p)
    if p2p.shape != (mesh_x.n_vertices,) or p2p.min() < 0 or p2p.max() >= mesh_y.n_vertices:
        raise TorchAWFTError(f"{checkpoint}: the network returned a map of shape {p2p.shape} "
                             f"for {mesh_x.n_vertices} -> {mesh_y.n_vertices} vertices")
    return p2p, None if c_xy is None else np.asarray(c_xy, dtype=np.float64)


def match(
    source: Any,
    target: Any,
    method: str = "awft",
    pipeline: str = "fmap+zoomout",
    checkpoint: str | os.PathLike | None = None,
    cache: Any = None,
    *,
    frames: str = "aligned",
    fmap_settings: Any = None,
    repair: bool = False,
) -> Correspondence:
    """The correspondence of two meshes: for every vertex of ``source`` its vertex on ``target``.

    Parameters
    ----------
    source, target : a mesh file path, a :class:`~torch_awft.Mesh`, a ``trimesh.Trimesh`` or
        ``(vertices (N, 3), faces (F, 3))``
    method : ``hks``, ``wks``, ``gps``, ``wft``, ``bmm``, ``awft``, ``awft100``,
        ``awft+head:CKPT``, ``learned:NAME``, ``learned:PATH`` (see the module docstring)
    pipeline : ``nn``, ``fmap``, ``fmap+zoomout`` (default), ``fmap+orient``,
        ``fmap+orient+zoomout``
    checkpoint : the checkpoint of ``awft+head`` / ``learned`` when not given after ``:``
    cache : a precompute cache folder (or :class:`~torch_awft.BasesCache`): the spectral bases
        are the expensive part, and a second match of the same shape reads them back
    frames : ``"aligned"`` (default) or ``"reference"`` (the authors' frames)
    fmap_settings : :class:`~torch_awft.spectral.fmaps.FmapSettings` (defaults: k = 30,
        ZoomOut to 100 in steps of 5, pyFM's weights)
    repair : remove degenerate and duplicate faces (:func:`~torch_awft.load_mesh`)

    Returns
    -------
    Correspondence

    Raises
    ------
    TorchAWFTError
        Unreadable or invalid meshes, unknown method or pipeline, unusable checkpoint (one
        line naming the file).
    """
    return Matcher(method, pipeline, checkpoint=checkpoint, cache=cache, frames=frames,
                   fmap_settings=fmap_settings, repair=repair)(source, target)


# --------------------------------------------------------------------------------------------
# Pictures
# --------------------------------------------------------------------------------------------


def map_colors(vertices: ArrayLike) -> NDArray[np.float64]:
    """A smooth colour (N, 3) in [0, 1] of each vertex's position: the coordinates along the
    shape's principal axes, rescaled (so left and right, front and back differ)."""
    v = np.asarray(vertices, dtype=np.float64)
    c = v - v.mean(axis=0)
    _, _, axes = np.linalg.svd(c, full_matrices=False)
    p = c @ axes.T
    p /= np.maximum(np.abs(p).max(axis=0), 1e-300)
    return 0.05 + 0.9 * (0.5 + 0.5 * p)


def _pushed_colors(colors_x: NDArray, map_xy: NDArray, vertices_y: NDArray) -> NDArray:
    """Target colours (N_y, 3): the mean colour of the source vertices mapped to each target
    vertex; vertices no source vertex reaches take their nearest reached vertex's colour."""
    from torch_awft.spectral.neighbours import nearest_rows

    n_y = vertices_y.shape[0]
    count = np.bincount(map_xy, minlength=n_y).astype(np.float64)
    out = np.stack([np.bincount(map_xy, colors_x[:, i], minlength=n_y) for i in range(3)], 1)
    hit = count > 0
    out[hit] /= count[hit, None]
    if not hit.all():
        reached = np.flatnonzero(hit)
        nearest = nearest_rows(vertices_y[~hit], vertices_y[reached], method="kdtree")
        out[~hit] = out[reached[nearest]]
    return out


def render_correspondence(
    rows: list[tuple[str, NDArray[np.int64]]],
    source: Mesh,
    target: Mesh,
    path: str | os.PathLike,
    *,
    views: tuple[tuple[float, float], ...] = ((10.0, -90.0), (10.0, 90.0)),
    up: str = "y",
    dpi: int = 64,
    panel_size: float = 2.6,
) -> Path:
    """A PNG of maps ``source -> target``: per row the source coloured by :func:`map_colors`
    and the target coloured through the map, side by side, from each of ``views``.

    Parameters
    ----------
    rows : ``[(label, map (N_x,) int)]``, one picture row each (e.g. AWFT and WKS)
    source, target : the meshes
    path : the ``.png`` to write (atomically)
    views : ``(elevation, azimuth)`` in degrees
    up : the shapes' up axis (``"y"`` for FAUST, ``"z"``); the picture is drawn z-up
    """
    from torch_awft.apps.render import draw_mesh, new_figure, panel_grid, save_figure

    swap = {"x": [1, 2, 0], "y": [0, 2, 1], "z": [0, 1, 2]}[up]
    vx = np.asarray(source.vertices)[:, swap]
    vy = np.asarray(target.vertices)[:, swap]
    if up == "y":
        vx[:, 1] *= -1  # keep a right-handed frame after swapping y and z
        vy[:, 1] *= -1
    cx = map_colors(source.vertices)
    fx = source.faces
    fy = target.faces
    ncol = 2 * len(views)
    fig = new_figure(panel_size * ncol, panel_size * 1.25 * len(rows), dpi)
    axes = panel_grid(fig, len(rows), ncol)
    for r, (label, p2p) in enumerate(rows):
        p2p = np.asarray(p2p, dtype=np.int64)
        cy = _pushed_colors(cx, p2p, np.asarray(target.vertices))
        for j, (elev, azim) in enumerate(views):
            ax_s, ax_t = axes[r * ncol + 2 * j], axes[r * ncol + 2 * j + 1]
            draw_mesh(ax_s, vx, fx, cx[fx].mean(axis=1), elev=elev, azim=azim)
            draw_mesh(ax_t, vy, fy, cy[fy].mean(axis=1), elev=elev, azim=azim)
            if j == 0:
                ax_s.set_title(f"{label}: source", fontsize=8)
                ax_t.set_title("target", fontsize=8)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.93, wspace=0, hspace=0.05)
    return save_figure(fig, path)
