"""The map pipelines (``fmap``, ``fmap+zoomout``, ``fmap+orient…``, ``learned-fmap…``) as
per-pair callables, shared by :func:`~torch_awft.apps.correspondence.run_evaluation` and
:class:`~torch_awft.apps.match.Matcher`.

Layer 5.  Maps follow :mod:`torch_awft.spectral.maps`: ``map[x]`` is the target vertex of ``x``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from torch_awft.errors import ConfigError

log = logging.getLogger(__name__)


def _map_sources(pipes, descriptors, methods, learned, bases, meshes, settings, cache=None,
                 fmaps_out=None):
    """``({label: callable(Pair) -> (n_x,) map}, {label: [seconds]})`` for the map pipelines.

    ``descriptors``, ``bases`` and ``meshes`` (keyed by shape name) are read when a pair is
    mapped, so a caller may add shapes after this call (:class:`torch_awft.apps.match.Matcher`
    does).  With a dict ``fmaps_out`` the functional map ``C_yx`` of every axiomatic pair is
    kept there under ``(label, pair.x, pair.y)``.

    Per-shape spectral quantities (projected descriptors, commutativity and orientation
    operators) are computed once per (descriptor, shape) and reused by every pair and every
    pipeline: the pipelines without the orientation term give it weight 0, which ignores the
    orientation operators.
    """
    from torch_awft.spectral import fmaps

    settings = settings or fmaps.FmapSettings()
    kmax = max(settings.k, settings.zoomout_to)
    orient_any = any("orient" in p.split("+")[1:] for p in pipes)
    shapes: dict[tuple[str, str], Any] = {}

    def shape(desc_name: str, name: str):
        key = (desc_name, name)
        if key not in shapes:
            b = bases[name]
            if b.k < kmax:
                raise ConfigError(f"{name}: {b.k} eigenpairs, the fmap pipeline needs {kmax}")
            m = meshes[name]
            shapes[key] = fmaps.spectral_shape(
                descriptors[desc_name][name], b.evecs[0][:, :kmax], b.evals[0][:kmax], b.mass,
                k=settings.k, commutativity=settings.weights.commutativity > 0,
                orientation=orient_any, vertices=m.vertices, faces=m.faces_oriented)
        return shapes[key]

    maps: dict[str, Any] = {}
    clocks: dict[str, list[float]] = {}
    learned_inputs: dict[str, dict[str, Any]] = {}  # checkpoint -> shape -> (inputs, features)

    def timed(label, fn):
        clocks[label] = [0.0]

        def run(pair):
            t = time.perf_counter()
            p2p = fn(pair)
            clocks[label][0] += time.perf_counter() - t
            return p2p

        maps[label] = run

    method_labels = {m.split(":", 1)[0] for m in methods}
    for pipe in pipes:
        if pipe.startswith("learned-fmap"):
            base, ckpt = pipe.split(":", 1)
            model = learned[pipe]
            zoom = base.endswith("+zoomout")
            inputs = learned_inputs.setdefault(ckpt, {})  # per shape, shared by the pairs

            def learned_fn(pair, model=model, zoom=zoom, inputs=inputs):
                import torch

                from torch_awft.nn.fmap_net import predict_shapes, shape_for_mesh

                for name in (pair.x, pair.y):
                    if name not in inputs:
                        # the isotropic bases at hand serve the isotropic inputs (the same
                        # eigenpairs training used); AWFT inputs load all operators
                        own = None if model.input_name.startswith("awft") else bases[name]
                        s = shape_for_mesh(model, meshes[name], cache=cache, name=name,
                                           bases=own)
                        with torch.no_grad():
                            inputs[name] = (s, model.eval().features(s))
                (sx, fx), (sy, fy) = inputs[pair.x], inputs[pair.y]
                p2p, _ = predict_shapes(model, sx, sy, zoomout=zoom, feat_x=fx, feat_y=fy,
                                        **settings.zoomout_kwargs())
                return p2p

            label = f"{model.method}+{base}"
            if len({p.split(":", 1)[1] for p in pipes if p.startswith("learned-fmap")}) > 1:
                c = Path(ckpt)
                label += f"[{c.parent.name}/{c.stem}]" if c.suffix else f"[{ckpt}]"
            timed(label, learned_fn)
            continue
        tokens = set(pipe.split("+")[1:])
        orient = "orient" in tokens
        weights = settings.weights
        if orient and weights.orientation <= 0:
            from dataclasses import replace

            weights = replace(weights, orientation=1.0)  # pyFM README's w_orient
        elif not orient:
            from dataclasses import replace

            weights = replace(weights, orientation=0.0)
        zoom = settings.zoomout_to if "zoomout" in tokens else None
        learned_only = [n for n in fmaps.LEARNED_ONLY if getattr(settings, n)]  # None/0: unset
        for name in learned_only if zoom is not None else []:
            log.warning("%s: %s=%s is for learned maps; this pipeline's ZoomOut starts from its "
                        "own functional map (k=%d) and aligns the bases only", pipe, name,
                        getattr(settings, name), settings.k)
        for desc_name in descriptors:
            if desc_name.split("[", 1)[0] not in method_labels:
                continue

            def fmap_fn(pair, desc_name=desc_name, weights=weights, zoom=zoom,
                        label=f"{desc_name}+{pipe}"):
                p2p, c_yx = fmaps.match_shapes(
                    shape(desc_name, pair.x), shape(desc_name, pair.y),
                    weights=weights, zoomout_to=zoom, zoomout_step=settings.zoomout_step,
                    method=settings.method, return_fmap=True,
                    zoomout_samples=settings.zoomout_samples)
                if fmaps_out is not None:
                    fmaps_out[(label, pair.x, pair.y)] = c_yx
                return p2p

            timed(f"{desc_name}+{pipe}", fmap_fn)
    return maps, clocks
