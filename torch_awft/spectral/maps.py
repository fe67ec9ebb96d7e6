"""The one direction convention of correspondences in torch_awft, and its conversions.

Layer 3 (numpy only).  Every map the library returns — :func:`torch_awft.match`, the
evaluation pipelines of :mod:`torch_awft.apps.correspondence`, ``torch-awft match`` — follows
this convention:

Point map
    ``map_xy`` of shape ``(N_x,)`` int64, 0-based: for **every source vertex** ``x`` its
    target vertex ``map_xy[x]`` on Y.  A function ``g`` on the target (``(N_y, ...)``) is
    carried to the source by indexing, ``g[map_xy]`` (the pull-back ``g ∘ T``).  Written to
    text files one line per source vertex (0-based, or 1-based for MATLAB with
    ``--one-based``).

Functional map
    ``C_yx`` of shape ``(K_x, K_y)`` float64: the functional map *of* ``map_xy`` in the sense
    of pyFM and of Ovsjanikov et al. 2012 — it carries spectral coefficients of a function on
    the target to the source, ``Φ_x C_yx ≈ Π_xy Φ_y`` (``Π_xy`` the 0/1 matrix of
    ``map_xy``).  Nearest neighbours of the rows of ``Φ_x`` among those of ``Φ_y C_yxᵀ`` give
    ``map_xy`` back (:func:`fmap_to_map`), and ``map_xy`` gives ``C_yx`` by projection
    (:func:`map_to_fmap`).  In pyFM's names, ``map_xy`` is ``p2p_21`` and ``C_yx`` is
    ``FM_12`` with mesh 1 = target, mesh 2 = source.

Learned networks (:mod:`torch_awft.nn.fmap_net`) also compute ``C_xy`` (K_y, K_x), which
carries functions from the source to the target; it is *not* the functional map of
``map_xy`` and is kept under that name only.

The solvers live in :mod:`torch_awft.spectral.fmaps`, the point-map code in
:mod:`torch_awft.spectral.pointmaps`, whose ``point_map(c, evecs_src, evecs_tgt)`` is phrased
from the functional map's point of view ("source" = the shape whose functions ``c`` takes);
the two functions here are that code with the arguments in the order of the convention
above.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.spectral.pointmaps import fmap_from_point_map, point_map

__all__ = ["fmap_to_map", "map_to_fmap"]


def fmap_to_map(c_yx: ArrayLike, evecs_x: ArrayLike, evecs_y: ArrayLike, *,
                dtype: type = np.float32) -> NDArray[np.int64]:
    """``map_xy`` (N_x,) int64 from ``C_yx`` (K_x, K_y) by nearest neighbours.

    Parameters
    ----------
    c_yx : (K_x, K_y) float
    evecs_x : (N_x, ≥K_x) float, evecs_y : (N_y, ≥K_y) float
    dtype : precision of the nearest-neighbour search (:func:`.neighbours.nearest_rows`)
    """
    return point_map(c_yx, evecs_y, evecs_x, dtype=dtype)


def map_to_fmap(map_xy: ArrayLike, evecs_x: ArrayLike, evecs_y: ArrayLike,
                mass_x: ArrayLike) -> NDArray[np.float64]:
    """``C_yx = Φ_xᵀ M_x Π_xy Φ_y`` (K_x, K_y) float64 of a point map (N_x,) int.

    Parameters
    ----------
    map_xy : (N_x,) int, target vertex of every source vertex
    evecs_x : (N_x, K_x) float, M_x-orthonormal; evecs_y : (N_y, K_y) float
    mass_x : (N_x,) float
    """
    return fmap_from_point_map(map_xy, evecs_y, evecs_x, mass_x)
