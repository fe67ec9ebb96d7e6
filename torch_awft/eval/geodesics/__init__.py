"""Geodesic distances on triangle meshes: the one solver of the matching evaluation
(protocols §3.5), the saliency evaluation (§2.2) and the triplet sampler.

Layer 3 (numpy / scipy on plain arrays; potpourri3d for the heat method and edge flips,
tvb-gdist optional for exact distances; no torch).

Methods (``method=``)
---------------------
``"heat"`` (default)
    The heat method of Crane, Weischedel & Wardetzky (2013) as implemented by potpourri3d
    (``MeshHeatMethodDistanceSolver``, intrinsic-Delaunay "robust" Laplacian, ``t = t_coef·h²``).
    Factored once per mesh; one row (all N distances from a source) costs two sparse
    back-solves (about 3 ms on a 6890-vertex FAUST shape, so the full matrix takes ~25 s).
    Smooth approximation: on FAUST the median relative error against exact polyhedral
    geodesics is about 2 %, larger within a few edges of the source.
``"exact"``
    Exact polyhedral geodesics (MMP algorithm) from the optional package ``tvb-gdist``
    (``import gdist``). About 0.3 s per row on FAUST: use it for a few sources or small meshes.
``"edgeflip"``
    potpourri3d's ``EdgeFlipGeodesicSolver`` (FlipOut, Sharp & Crane 2020): the length of the
    geodesic path obtained by straightening the Dijkstra path with edge flips. Exact for the
    polyhedral metric as long as the locally shortest path it converges to is the shortest
    one (almost always). One path per *pair*: use :meth:`GeodesicSolver.pairwise`; rows are
    computed pair by pair and are slow.
``"dijkstra"``
    Shortest paths on the edge graph (:func:`dijkstra_distances`, ``scipy.sparse.csgraph``).
    No extra dependency; over-estimates (about 5 % median on FAUST, up to ~15 % along
    directions that zig-zag across the triangulation).

Entry points, by sub-module
---------------------------
:mod:`~torch_awft.eval.geodesics.solver` — :class:`GeodesicSolver`
    Factor once per shape, then ``rows(sources)`` on demand (in memory and, with a
    ``cache``, on disk), ``pairwise(a, b)`` for the d(a_i, b_i) the CQC needs, and
    ``distances(sources, limit)`` for uncached float64 balls (saliency, triplets).
    :class:`~torch_awft.eval.saliency.MeshGeodesics` and
    :class:`~torch_awft.data.triplets.EdgeGeodesics` are this class with their uses' defaults.
:func:`geodesic_matrix`
    One-shot ``(S, N)`` rows (all pairs when ``sources=None``).
:mod:`~torch_awft.eval.geodesics.graph` — :func:`dijkstra_distances`, :func:`edge_graph`
    Graph distances on the length-weighted edge graph of
    :func:`~torch_awft.geometry.mesh.topology.edge_length_graph`.
:mod:`~torch_awft.eval.geodesics.cache` — :class:`GeodesicRows`
    Wrap a precomputed matrix (e.g. one a dataset ships) in the same lookup interface.
:class:`GeodesicCache`
    The on-disk cache: ``.npy`` files keyed by a SHA-256 of the mesh bytes, the method and its
    parameters (and the source set), written atomically (temporary file + ``os.replace``).
:func:`surface_area`, :func:`normaliser`, :func:`geodesic_diameter`
    The error normalisers Z_Y: ``"sqrt_area"`` (default, √A_Y) or ``"diameter"`` (D_Y).

Memory: a full FAUST matrix is 6890² float32 = 190 MB. Rows are float32 by default
(``dtype=``); :meth:`GeodesicSolver.pairwise` returns float64.
"""

from torch_awft.eval.geodesics.cache import (
    CACHE_FORMAT,
    GeodesicCache,
    GeodesicLookup,
    GeodesicRows,
    as_geodesic,
)
from torch_awft.eval.geodesics.graph import dijkstra_distances, edge_graph, graph_rows
from torch_awft.eval.geodesics.solver import (
    DIAMETER_MODES,
    GEODESIC_METHODS,
    NORMALISERS,
    GeodesicSolver,
    geodesic_diameter,
    geodesic_matrix,
    normaliser,
    surface_area,
)

__all__ = [
    "CACHE_FORMAT",
    "DIAMETER_MODES",
    "GEODESIC_METHODS",
    "NORMALISERS",
    "GeodesicCache",
    "GeodesicLookup",
    "GeodesicRows",
    "GeodesicSolver",
    "as_geodesic",
    "dijkstra_distances",
    "edge_graph",
    "geodesic_diameter",
    "geodesic_matrix",
    "graph_rows",
    "normaliser",
    "surface_area",
]
