"""Shared test fixtures: small analytic meshes and the locations of reference data.

Mesh fixtures return a fresh :class:`MeshArrays` ``(vertices (N,3) float64, faces (F,3) int64)``
each time, so tests may modify them. All closed meshes are consistently oriented with outward
normals (right-hand rule on the stored vertex order).

``meshes`` gives the builders themselves (``meshes.icosphere(subdivisions=1)``), including a
non-orientable ``meshes.mobius(n)``.

Data locations:

* ``reference_root``: ``<repo>/../shared/reference`` (the authors' outputs, spec §14.3);
  tests using it are skipped with a reason when it is absent.
* ``data_root``: ``$AWFT_DATA_ROOT`` (research datasets, never copied into the repository);
  skipped when unset or missing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

REFERENCE_ROOT = Path(__file__).resolve().parents[2] / "shared" / "reference"


class MeshArrays(NamedTuple):
    """``vertices (N, 3) float64`` and ``faces (F, 3) int64`` (0-based)."""

    vertices: np.ndarray
    faces: np.ndarray


def make_tetrahedron() -> MeshArrays:
    """Regular-ish tetrahedron, 4 vertices, 4 outward faces."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return MeshArrays(v, f)


def make_cube() -> MeshArrays:
    """Unit cube [0,1]³, 8 vertices, 12 outward triangles (two per side)."""
    v = np.array(
        [[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)]
    )  # vertex id = 4x + 2y + z
    quads = [
        (0, 1, 3, 2),  # x = 0
        (4, 6, 7, 5),  # x = 1
        (0, 4, 5, 1),  # y = 0
        (2, 3, 7, 6),  # y = 1
        (0, 2, 6, 4),  # z = 0
        (1, 5, 7, 3),  # z = 1
    ]
    f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], dtype=np.int64)
    return MeshArrays(v, f)


def make_icosphere(subdivisions: int = 2, radius: float = 1.0) -> MeshArrays:
    """Icosphere centred at the origin (subdivisions=2: 162 vertices, 320 faces)."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return MeshArrays(np.array(tm.vertices, dtype=np.float64), np.array(tm.faces, dtype=np.int64))


def make_flat_grid(n: int = 5, size: float = 1.0) -> MeshArrays:
    """Flat n×n vertex grid in the z = 0 plane (an open square with boundary), normals +z.

    ``2 (n-1)²`` faces, ``4 (n-1)`` boundary edges.
    """
    t = np.linspace(0.0, size, n)
    x, y = np.meshgrid(t, t, indexing="xy")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="xy")
    a = (j * n + i).ravel()  # lower-left corner of each cell
    f = np.concatenate(
        [np.stack([a, a + 1, a + n + 1], axis=1), np.stack([a, a + n + 1, a + n], axis=1)]
    ).astype(np.int64)
    return MeshArrays(v, f)


def make_two_components() -> MeshArrays:
    """Two disjoint outward tetrahedra (8 vertices, 8 faces); the second shifted by x + 3."""
    v, f = make_tetrahedron()
    return MeshArrays(np.concatenate([v, v + [3.0, 0.0, 0.0]]), np.concatenate([f, f + 4]))


def make_mobius(n: int = 12) -> MeshArrays:
    """A Möbius strip (non-orientable): ``n`` quads split into ``2n`` triangles.

    Top vertices 0..n-1, bottom n..2n-1; the last quad joins top to bottom (half twist).
    """
    u = 2 * np.pi * np.arange(n) / n
    rings = []
    for s in (1.0, -1.0):
        r = 1 + 0.25 * s * np.cos(u / 2)
        rings.append(np.stack([r * np.cos(u), r * np.sin(u), 0.25 * s * np.sin(u / 2)], axis=1))
    v = np.concatenate(rings)
    top, bot = np.arange(n), np.arange(n) + n
    top_next, bot_next = np.roll(top, -1), np.roll(bot, -1)
    top_next[-1], bot_next[-1] = bot[0], top[0]  # the half twist
    f = np.concatenate([np.stack([top, bot, top_next], 1), np.stack([top_next, bot, bot_next], 1)])
    return MeshArrays(v, f.astype(np.int64))


def make_bumpy_ellipsoid(i: int = 0, subdivisions: int = 2) -> MeshArrays:
    """A bumpy ellipsoid, a different shape for each ``i`` (subdivisions=2: 162 vertices,
    3: 642), closed and outward; for tests that need several distinct shapes of one size."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.array([1.0, 0.6 + 0.05 * i, 0.45])
    v = v * (1 + 0.08 * np.sin((2 + i % 3) * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return MeshArrays(np.asarray(v, np.float64), np.asarray(s.faces, np.int64))


def make_bumpy_torus(nu: int = 16, nv: int = 14, size: float = 1.0) -> MeshArrays:
    """A seeded bumpy elliptic torus of ``nu·nv`` vertices (16·14 = 224, just above the
    presets' K = 200): generic, so no eigenspace is degenerate. ``size`` scales it."""
    u, w = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv,
                       indexing="ij")
    r = 0.4 * (1.0 + 0.1 * np.random.default_rng(0).standard_normal(u.shape))
    v = np.stack([(1 + r * np.cos(w)) * np.cos(u), 0.8 * (1 + r * np.cos(w)) * np.sin(u),
                  r * np.sin(w)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return MeshArrays(v * size, f.astype(np.int64))


class MeshFactory:
    """The ``make_*`` builders as a fixture (``meshes.cube()``, ``meshes.flat_grid(6)``, ...).

    Test modules should use this fixture instead of importing from ``conftest`` (another
    ``conftest`` module, e.g. ``tests/parity/conftest.py``, can shadow that name).
    """

    tetrahedron = staticmethod(make_tetrahedron)
    cube = staticmethod(make_cube)
    icosphere = staticmethod(make_icosphere)
    flat_grid = staticmethod(make_flat_grid)
    two_components = staticmethod(make_two_components)
    mobius = staticmethod(make_mobius)
    bumpy_ellipsoid = staticmethod(make_bumpy_ellipsoid)
    bumpy_torus = staticmethod(make_bumpy_torus)


@pytest.fixture
def one_torch_thread():
    """One torch thread for the training tests (CI runs them on 2 shared cores)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def meshes() -> MeshFactory:
    return MeshFactory()


@pytest.fixture
def tetrahedron() -> MeshArrays:
    return make_tetrahedron()


@pytest.fixture
def cube() -> MeshArrays:
    return make_cube()


@pytest.fixture
def icosphere() -> MeshArrays:
    return make_icosphere()


@pytest.fixture
def flat_grid() -> MeshArrays:
    return make_flat_grid()


@pytest.fixture
def two_components() -> MeshArrays:
    return make_two_components()


@pytest.fixture(scope="session")
def reference_root() -> Path:
    """``shared/reference`` next to the repository; skip when absent."""
    if not REFERENCE_ROOT.is_dir():
        pytest.skip(f"reference outputs not found at {REFERENCE_ROOT}")
    return REFERENCE_ROOT


@pytest.fixture(scope="session")
def data_root() -> Path:
    """``$AWFT_DATA_ROOT``; skip when unset or not a directory."""
    root = os.environ.get("AWFT_DATA_ROOT")
    if not root:
        pytest.skip("AWFT_DATA_ROOT is not set (research datasets are not in the repository)")
    path = Path(root)
    if not path.is_dir():
        pytest.skip(f"AWFT_DATA_ROOT={root} is not a directory")
    return path
