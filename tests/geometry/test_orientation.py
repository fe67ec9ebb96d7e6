"""Orientation detection and repair (spec §3) against a literal transcription and the reference.

``peyre_reorient_literal`` below follows the steps of Peyré's ``perform_faces_reorientation``
(``method='slow'``) as spec §3 describes them, with Python loops (test code only): coarse pass,
LIFO propagation with the "swap the first two vertices" rule, global sign from
``compute_normal``. The library's vectorised version must flip the same faces.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh import MeshWarning, load_mesh, orient_faces
from torch_awft.geometry.normals import peyre_normals


def peyre_reorient_literal(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Spec §3 steps 1–4, literally (neighbour order aside), returning the repaired faces."""
    faces = faces.copy()
    nf = len(faces)
    # step 1: coarse pass, normals towards the centroid
    g = vertices.mean(axis=0)
    for t in range(nf):
        a, b, c = vertices[faces[t]]
        if np.cross(b - a, c - a) @ ((a + b + c) / 3 - g) > 0:
            faces[t] = faces[t][::-1]
    # step 2: neighbours through shared (undirected) edges
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for t in range(nf):
        for k in range(3):
            i, j = int(faces[t, k]), int(faces[t, (k + 1) % 3])
            edge_faces.setdefault((min(i, j), max(i, j)), []).append(t)
    nbrs: list[list[int]] = [[] for _ in range(nf)]
    for fs in edge_faces.values():
        if len(fs) == 2:
            nbrs[fs[0]].append(fs[1])
            nbrs[fs[1]].append(fs[0])
    # step 3: propagation from face 0 with a LIFO stack
    state = np.zeros(nf, dtype=int)  # 0 unvisited, 1 queued, 2 done
    stack = [0]
    state[0] = 1
    for _ in range(nf):
        if not stack:
            t = int(np.flatnonzero(state == 0)[0])
            stack.append(t)
            state[t] = 1
        f = stack.pop()
        state[f] = 2
        for k in sorted(nbrs[f]):
            if state[k] != 0:
                continue
            state[k] = 1
            stack.append(k)
            fk, ff = list(faces[k]), list(faces[f])
            done = False
            for i in range(3):
                for j in range(3):
                    if done or fk[i] != ff[j]:
                        continue
                    done = True
                    same = fk[(i + 1) % 3] == ff[(j + 1) % 3] or fk[i - 1] == ff[j - 1]
                    if same:
                        faces[k, [0, 1]] = faces[k, [1, 0]]
    # step 4: global sign
    vn, _ = peyre_normals(vertices, faces)
    d = vn @ vertices.mean(axis=0)
    if np.sum(d < 0) > np.sum(d > 0):
        faces[:, [0, 1]] = faces[:, [1, 0]]
    return faces


def same_up_to_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(F,) bool``: row f of ``a`` is a cyclic rotation of row f of ``b``."""
    return np.any([(np.roll(a, r, axis=1) == b).all(axis=1) for r in range(3)], axis=0)


def reversed_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(F,) bool``: row f of ``a`` has the opposite orientation of row f of ``b``."""
    return same_up_to_rotation(a[:, ::-1], b)


def scramble(faces: np.ndarray, rng: np.random.Generator, n_flip: int) -> np.ndarray:
    """Reverse ``n_flip`` random faces and cyclically rotate all faces at random."""
    f = faces.copy()
    idx = rng.choice(len(f), size=n_flip, replace=False)
    f[idx] = f[idx, ::-1]
    shift = rng.integers(0, 3, size=len(f))
    return np.take_along_axis(f, (np.arange(3)[None] + shift[:, None]) % 3, axis=1)


def shifted(mesh, offset) -> tuple[np.ndarray, np.ndarray]:
    v, f = mesh
    return v + np.asarray(offset, dtype=float), f


CASES = {
    "sphere_offset_z": lambda m: shifted(m.icosphere(1), [0.2, -0.1, 3.0]),
    "sphere_offset_neg": lambda m: shifted(m.icosphere(1), [-2.0, -1.0, -0.5]),
    "cube_offset": lambda m: shifted(m.cube(), [0.3, 0.7, -1.5]),
    "grid_boundary": lambda m: shifted(m.flat_grid(6), [0.1, 0.2, 0.3]),
    "two_components": lambda m: shifted(m.two_components(), 0.25),
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_literal_peyre(name, seed, meshes):
    v, f0 = CASES[name](meshes)
    rng = np.random.default_rng(seed)
    f = scramble(f0, rng, n_flip=max(1, len(f0) // 5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        mine, reoriented = orient_faces(v, f)
    assert reoriented
    ref = peyre_reorient_literal(v, f)
    flipped_ref = reversed_rows(ref, f)
    assert (same_up_to_rotation(ref, f) | flipped_ref).all()  # sanity of the transcription
    flipped_mine = reversed_rows(mine, f)
    np.testing.assert_array_equal(flipped_mine, flipped_ref)
    assert same_up_to_rotation(mine, ref).all()
    # unflipped faces are returned exactly as given, flipped ones as (b, a, c)
    np.testing.assert_array_equal(mine[~flipped_mine], f[~flipped_mine])
    np.testing.assert_array_equal(mine[flipped_mine], f[flipped_mine][:, [1, 0, 2]])
    # consistent now: no directed half-edge twice
    he = np.concatenate([mine[:, [0, 1]], mine[:, [1, 2]], mine[:, [2, 0]]])
    assert len(np.unique(he, axis=0)) == len(he)


def test_components_oriented_independently_by_their_root(meshes):
    # component 1 consistent but inward, component 2 with one flipped face: Peyré's repair
    # touches both (roots follow the coarse pass, then the global sign)
    v, f = meshes.two_components()
    v = v + [0.0, 0.0, 1.0]
    f = f.copy()
    f[:4] = f[:4, ::-1]
    f[6] = f[6, ::-1]
    mine, _ = orient_faces(v, f)
    ref = peyre_reorient_literal(v, f)
    np.testing.assert_array_equal(reversed_rows(mine, f), reversed_rows(ref, f))


def test_consistent_meshes_untouched(meshes):
    v, f = shifted(meshes.icosphere(1), [0.0, 0.0, 2.0])
    out, re = orient_faces(v, f[:, ::-1].copy())  # consistent but inward: left as is
    assert not re
    np.testing.assert_array_equal(out, f[:, ::-1])


def test_global_sign_test_is_orientation_invariant(meshes):
    """Why steps 1 and 3 matter: ``compute_normal``'s heuristic flip makes the vertex normals
    (almost always) independent of the global orientation, so step 4 alone cannot pick one."""
    v, f = shifted(meshes.icosphere(1), [0.3, 0.2, 4.0])
    vn1, _ = peyre_normals(v, f)
    vn2, _ = peyre_normals(v, f[:, ::-1])
    np.testing.assert_allclose(vn1, vn2, atol=1e-12)


def test_non_orientable_raises(meshes):
    v, f = meshes.mobius(16)
    with pytest.raises(MeshError, match=r"strip: surface is not orientable"):
        orient_faces(v, f, source="strip")


def test_load_mesh_orientation_fields(meshes):
    v, f = shifted(meshes.icosphere(1), [0.0, 1.0, 2.0])
    f_bad = f.copy()
    f_bad[3] = f_bad[3, ::-1]
    with pytest.warns(MeshWarning, match="inconsistent face orientation"):
        m = load_mesh(v, f_bad)
    assert m.reoriented and m.report.n_flipped_faces in (1, len(f) - 1)
    np.testing.assert_array_equal(m.faces, f_bad)
    np.testing.assert_array_equal(
        reversed_rows(m.faces_oriented, f_bad).sum(), m.report.n_flipped_faces
    )


# --------------------------------------------------------------------------------------------
# parity with the authors' calc_ALB (shared/reference)
# --------------------------------------------------------------------------------------------


def _reference_mesh(root, case: str):
    path = root / case / "mesh.npz"
    if not path.is_file():
        pytest.skip(f"reference mesh not found: {path}")
    return np.load(path)


@pytest.mark.parity
def test_horse_matches_calc_alb(reference_root):
    z = _reference_mesh(reference_root, "horse")
    assert bool(z["reoriented"])
    with pytest.warns(MeshWarning, match=r"7 duplicated half-edges.*3 faces flipped"):
        m = load_mesh(z["vertices"], z["faces"], source="horse.mat")
    assert m.reoriented
    np.testing.assert_array_equal(m.faces, z["faces"])
    flipped = reversed_rows(m.faces_oriented, z["faces"])
    assert flipped.sum() == 3
    np.testing.assert_array_equal(np.flatnonzero(flipped), [6778, 6779, 6780])
    assert same_up_to_rotation(m.faces_oriented, z["faces_alb"]).all()
    # the three flipped faces are even stored exactly as calc_ALB stores them
    np.testing.assert_array_equal(m.faces_oriented[flipped], z["faces_alb"][flipped])


@pytest.mark.parity
def test_horse_literal_transcription_matches_calc_alb(reference_root):
    z = _reference_mesh(reference_root, "horse")
    ref = peyre_reorient_literal(z["vertices"], z["faces"])
    assert same_up_to_rotation(ref, z["faces_alb"]).all()


@pytest.mark.parity
def test_faust_left_unchanged(reference_root):
    z = _reference_mesh(reference_root, "faust_tr_reg_090")
    assert not bool(z["reoriented"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = load_mesh(z["vertices"], z["faces"], source="tr_reg_090")
    assert not m.reoriented
    np.testing.assert_array_equal(m.faces_oriented, z["faces"])
    np.testing.assert_array_equal(m.faces_oriented, z["faces_alb"])
