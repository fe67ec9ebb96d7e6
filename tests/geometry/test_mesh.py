"""Tests of torch_awft.geometry.mesh: readers, validation errors and warnings, repair."""

from __future__ import annotations

import struct
import sys
import warnings

import numpy as np
import pytest

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh import (
    MIN_VERTICES,
    ZERO_AREA_RTOL,
    Mesh,
    MeshReport,
    MeshWarning,
    load_mesh,
    orient_faces,
    validate_mesh,
)

# --------------------------------------------------------------------------------------------
# writers
# --------------------------------------------------------------------------------------------


def write_off(path, vertices, faces):
    """ASCII OFF; ``faces`` is a list of index sequences (polygons allowed)."""
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [" ".join(repr(float(c)) if np.isfinite(c) else str(c) for c in v) for v in vertices]
    lines += [" ".join(str(int(i)) for i in [len(f), *f]) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_obj(path, vertices, faces):
    lines = [f"v {v[0]!r} {v[1]!r} {v[2]!r}" for v in np.asarray(vertices, float).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_ply(path, vertices, faces, index_type="int", binary=True):
    """PLY with float32 vertices and ``list uchar <index_type>`` faces (polygons allowed)."""
    fmt = {"int": "i", "uint": "I", "ushort": "H", "short": "h"}[index_type]
    header = (
        "ply\n"
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0\n"
        f"element vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\n"
        f"property list uchar {index_type} vertex_indices\n"
        "end_header\n"
    ).encode()
    if binary:
        body = b"".join(struct.pack("<3f", *map(float, v)) for v in vertices)
        body += b"".join(struct.pack(f"<B{len(f)}{fmt}", len(f), *map(int, f)) for f in faces)
    else:
        rows = [" ".join(repr(float(c)) for c in v) for v in vertices]
        rows += [" ".join(str(int(i)) for i in [len(f), *f]) for f in faces]
        body = ("\n".join(rows) + "\n").encode()
    path.write_bytes(header + body)
    return path


def write_mat_v73(path, fields: dict, group: str | None = "shape"):
    """A MATLAB v7.3-like file: HDF5 with a 512-byte user block holding a MATLAB header."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512) as h5:
        g = h5.create_group(group) if group else h5
        for key, val in fields.items():
            g.create_dataset(key, data=np.asarray(val, dtype=np.float64).T)  # column-major
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 ."
    header = header.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"
    with open(path, "r+b") as fh:
        fh.write(header.ljust(512, b"\x00"))
    return path


def mat_fields(mesh) -> dict:
    v, f = mesh
    return {"X": v[:, :1], "Y": v[:, 1:2], "Z": v[:, 2:], "TRIV": (f + 1).astype(np.float64)}


# --------------------------------------------------------------------------------------------
# clean inputs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["tetrahedron", "cube", "icosphere"])
def test_closed_fixtures_load_clean(name, meshes):
    v, f = getattr(meshes, name)()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = load_mesh(v, f)
    assert isinstance(m, Mesh)
    assert m.vertices.dtype == np.float64 and m.vertices.shape == v.shape
    assert m.faces.dtype == np.int64 and m.faces.shape == f.shape
    np.testing.assert_array_equal(m.faces, f)
    np.testing.assert_array_equal(m.faces_oriented, f)
    assert not m.reoriented
    assert m.source == "<array>"
    np.testing.assert_array_equal(m.vertex_map, np.arange(len(v)))
    np.testing.assert_array_equal(m.face_map, np.arange(len(f)))
    r = m.report
    assert (r.n_boundary_edges, r.n_components, r.n_nonmanifold_vertices) == (0, 1, 0)
    assert r.orientation_consistent and r.closed and r.euler_characteristic == 2
    assert r.warnings == ()
    # outward: positive signed volume
    p = v[f]
    vol = np.einsum("fi,fi->f", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6
    assert vol > 0
    assert m.n_vertices == len(v) and m.n_faces == len(f)


def test_mesh_properties_and_immutability(cube):
    m = load_mesh(*cube)
    assert m.area == pytest.approx(6.0)
    np.testing.assert_allclose(m.face_areas, 0.5)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0  # read-only arrays
    with pytest.raises(AttributeError):
        m.source = "x"  # frozen dataclass
    assert "n_vertices=8" in repr(m)
    text = str(m.report)
    assert "vertices: 8, faces: 12" in text and "orientation: consistent" in text


def test_icosphere_area(icosphere):
    m = load_mesh(*icosphere)
    assert m.area == pytest.approx(4 * np.pi, rel=0.03)


def test_validate_mesh_standalone(icosphere, flat_grid):
    r = validate_mesh(*icosphere)
    assert isinstance(r, MeshReport) and r.n_faces == 320 and r.n_edges == 480
    with pytest.warns(MeshWarning, match="boundary edge"):
        r = validate_mesh(*flat_grid, source="grid")
    assert r.n_boundary_edges == 16 and r.source == "grid"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = validate_mesh(*flat_grid, warn=False)
    assert len(r.warnings) == 1


# --------------------------------------------------------------------------------------------
# bad-mesh corpus: every case must raise MeshError with a specific one-line message
# --------------------------------------------------------------------------------------------


def _tet():
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return v, f


def case_missing_file(tmp, meshes):
    return (tmp / "nothere.off",), r"nothere\.off: file not found"


def case_directory(tmp, meshes):
    return (tmp,), "is a directory, not a mesh file"


def case_garbage_off(tmp, meshes):
    p = tmp / "garbage.off"
    p.write_text("hello, this is not a mesh\n")
    return (p,), r"garbage\.off: cannot read mesh file"


def case_garbage_ply(tmp, meshes):
    p = tmp / "garbage.ply"
    p.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8)))
    return (p,), r"garbage\.ply: cannot read mesh file"


def case_truncated_ply(tmp, meshes):
    v, f = _tet()
    p = write_ply(tmp / "trunc.ply", v, f)
    p.write_bytes(p.read_bytes()[:-20])
    return (p,), r"trunc\.ply: cannot read mesh file"


def case_empty_off(tmp, meshes):
    p = tmp / "empty.off"
    p.write_text("OFF\n0 0 0\n")
    return (p,), r"empty\.off: empty mesh \(0 vertices, 0 faces\)"


def case_empty_arrays(tmp, meshes):
    return (np.zeros((0, 3)), np.zeros((0, 3), int)), r"<array>: empty mesh"


def case_nan_off(tmp, meshes):
    v, f = _tet()
    v[2, 1] = np.nan
    return (write_off(tmp / "nan.off", v, f),), (
        r"nan\.off: 1 vertex has non-finite coordinates \(NaN or inf\) \(first: vertex 2\)"
    )


def case_inf_array(tmp, meshes):
    v, f = _tet()
    v[[1, 3], 0] = np.inf
    return (v, f), r"2 vertices have non-finite coordinates .* \(first: vertex 1\)"


def case_negative_index_ply(tmp, meshes):
    v, f = _tet()
    f[2, 2] = -1
    return (write_ply(tmp / "neg.ply", v, f),), (
        r"neg\.ply: 1 face has a negative vertex index \(first: face 2 = \[0, 3, -1\]\)"
    )


def case_negative_index_array(tmp, meshes):
    v, f = _tet()
    f[1, 0] = -4
    return (v, f), r"<array>: 1 face has a negative vertex index \(first: face 1"


def case_index_too_large_ply(tmp, meshes):
    v, f = _tet()
    f[3, 1] = 4
    return (write_ply(tmp / "big.ply", v, f),), (
        r"big\.ply: 1 face has a vertex index out of range \(>= 4 vertices\) \(first: face 3"
    )


def case_index_too_large_off(tmp, meshes):
    v, f = _tet()
    f[3, 1] = 9
    return (write_off(tmp / "big.off", v, f),), r"big\.off: cannot read mesh file .*range"


def case_zero_area_collinear(tmp, meshes):
    v, f = _tet()
    v = np.concatenate([v, [[0.5, 0.5, 0.0]]])
    f = np.concatenate([f, [[1, 4, 2]]])  # collinear (1,0,0)-(0.5,0.5,0)-(0,1,0)
    return (write_off(tmp / "flat.off", v, f),), (
        r"flat\.off: 1 face has zero area \(first: face 4\); pass repair=True"
    )


def case_coincident_vertices(tmp, meshes):
    v, f = _tet()
    v = np.concatenate([v, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    f = np.concatenate([f, [[0, 4, 5]]])
    return (v, f), r"1 face has zero area \(first: face 4\)"


def case_repeated_vertex(tmp, meshes):
    v, f = _tet()
    f = np.concatenate([f, [[1, 2, 1]]])
    return (write_obj(tmp / "rep.obj", v, f),), (
        r"rep\.obj: 1 face repeats a vertex \(first: face 4 = \[1, 2, 1\]\)"
    )


def case_duplicate_face(tmp, meshes):
    v, f = _tet()
    f = np.concatenate([f, f[[2]]])
    return (write_off(tmp / "dup.off", v, f),), (
        r"dup\.off: 1 duplicate face \(same vertices as an earlier face; first: face 4 "
        r"duplicates face 2\)"
    )


def case_duplicate_face_reversed(tmp, meshes):
    v, f = _tet()
    f = np.concatenate([f, f[[1], ::-1], f[[3]][:, [1, 2, 0]]])
    return (v, f), r"2 duplicate faces .*first: face 4 duplicates face 1"


def case_unreferenced_vertex(tmp, meshes):
    v, f = _tet()
    v = np.insert(v, 2, [5.0, 5.0, 5.0], axis=0)
    f = np.where(f >= 2, f + 1, f)
    return (write_ply(tmp / "lonely.ply", v, f),), (
        r"lonely\.ply: 1 vertex is not used by any face \(first: vertex 2\); pass repair=True"
    )


def case_unreferenced_vertex_obj(tmp, meshes):
    v, f = _tet()
    v = np.insert(v, 1, [5.0, 5.0, 5.0], axis=0)
    f = np.where(f >= 1, f + 1, f)
    return (write_obj(tmp / "lonely.obj", v, f),), r"lonely\.obj: 1 vertex is not used .*vertex 1\)"


def case_mobius(tmp, meshes):
    return (write_off(tmp / "mobius.off", *meshes.mobius()),), (
        r"mobius\.off: surface is not orientable \(e\.g\. a Möbius strip\)"
    )


def case_quads_off(tmp, meshes):
    v, f = meshes.cube()
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return (write_off(tmp / "quads.off", v, quads),), (
        r"quads\.off: non-triangle faces: the file has 6 faces, which trimesh turned into 12"
    )


def case_mixed_polygons_ply(tmp, meshes):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0.0]])
    p = write_ply(tmp / "poly.ply", v, [[0, 1, 2, 3], [1, 4, 2]], binary=False)
    return (p,), (r"poly\.ply: non-triangle faces: the file has 2 faces")


def case_mixed_polygons_binary_ply(tmp, meshes):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0.0]])
    p = write_ply(tmp / "poly.ply", v, [[0, 1, 2, 3], [1, 4, 2]])
    return (p,), r"poly\.ply: (cannot read mesh file|non-triangle faces)"


def case_truncated_off(tmp, meshes):
    v, f = _tet()
    p = write_off(tmp / "short.off", v, f)
    p.write_text(p.read_text().replace("4 4 0", "4 5 0"))
    return (p,), r"short\.off: the file declares 5 faces but only 4 triangles were read"


def case_two_vertex_face_off(tmp, meshes):
    v, f = _tet()
    return (write_off(tmp / "line.off", v, [*f[:3].tolist(), [1, 2]]),), (
        r"line\.off: the file declares 4 faces but only 3 triangles were read"
    )


def case_quads_obj(tmp, meshes):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    return (write_obj(tmp / "quad.obj", v, [[0, 1, 2, 3]]),), (
        r"quad\.obj: non-triangle faces: the file has 1 face,"
    )


def case_quads_array(tmp, meshes):
    return (np.zeros((4, 3)), np.array([[0, 1, 2, 3]])), (
        r"<array>: non-triangle faces: faces have 4 vertices each"
    )


def case_bad_vertex_shape(tmp, meshes):
    return (np.zeros((4, 2)), np.array([[0, 1, 2]])), (
        r"<array>: vertices must have shape \(N, 3\), got \(4, 2\)"
    )


def case_ragged_faces(tmp, meshes):
    faces = np.empty(2, dtype=object)
    faces[0], faces[1] = [0, 1, 2], [0, 1, 2, 3]
    return (np.zeros((4, 3)), faces), r"<array>: faces must be a \(F, 3\) array of triangles"


def case_float_faces(tmp, meshes):
    v, f = _tet()
    return (v, f + 0.5), r"<array>: face indices must be integers \(first: face 0"


def case_too_few_vertices(tmp, meshes):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    return (write_off(tmp / "tri.off", v, [[0, 1, 2]]),), (
        rf"tri\.off: too few vertices \(3\); a surface needs at least {MIN_VERTICES}"
    )


def case_mat_garbage(tmp, meshes):
    p = tmp / "junk.mat"
    p.write_bytes(b"this is not a MATLAB file" * 20)
    return (p,), r"junk\.mat: cannot read MATLAB file"


def case_mat_no_fields(tmp, meshes):
    import scipy.io

    p = tmp / "nofields.mat"
    scipy.io.savemat(p, {"vertices": np.zeros((4, 3))})
    return (p,), r"nofields\.mat: no shape found: expected fields X, Y, Z and TRIV"


def case_mat_zero_based(tmp, meshes):
    import scipy.io

    fields = mat_fields(meshes.tetrahedron())
    fields["TRIV"] = fields["TRIV"] - 1  # 0-based by mistake
    p = tmp / "zero.mat"
    scipy.io.savemat(p, fields)
    return (p,), r"zero\.mat: \d+ faces? ha(s|ve) a negative vertex index"


CASES = [
    case_missing_file,
    case_directory,
    case_garbage_off,
    case_garbage_ply,
    case_truncated_ply,
    case_empty_off,
    case_empty_arrays,
    case_nan_off,
    case_inf_array,
    case_negative_index_ply,
    case_negative_index_array,
    case_index_too_large_ply,
    case_index_too_large_off,
    case_zero_area_collinear,
    case_coincident_vertices,
    case_repeated_vertex,
    case_duplicate_face,
    case_duplicate_face_reversed,
    case_unreferenced_vertex,
    case_unreferenced_vertex_obj,
    case_mobius,
    case_quads_off,
    case_mixed_polygons_ply,
    case_mixed_polygons_binary_ply,
    case_truncated_off,
    case_two_vertex_face_off,
    case_quads_obj,
    case_quads_array,
    case_bad_vertex_shape,
    case_ragged_faces,
    case_float_faces,
    case_too_few_vertices,
    case_mat_garbage,
    case_mat_no_fields,
    case_mat_zero_based,
]


@pytest.mark.parametrize("case", CASES, ids=[c.__name__[5:] for c in CASES])
def test_bad_mesh_raises(case, tmp_path, meshes):
    args, pattern = case(tmp_path, meshes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        with pytest.raises(MeshError, match=pattern) as info:
            load_mesh(*args)
    msg = str(info.value)
    assert "\n" not in msg  # one line
    assert isinstance(info.value, ValueError)


def test_validate_mesh_raises_the_same(tmp_path):
    v, f = _tet()
    f = np.concatenate([f, f[[0]]])
    with pytest.raises(MeshError, match=r"mine: 1 duplicate face"):
        validate_mesh(v, f, "mine")


def test_zero_area_threshold_is_relative():
    # a tiny but well-shaped tetrahedron is fine; a needle below the threshold is not
    v, f = _tet()
    load_mesh(v * 1e-9, f)
    h = 0.1 * ZERO_AREA_RTOL
    v2 = np.concatenate([v, [[0.5, 0.5, h]]])
    f2 = np.concatenate([f, [[1, 2, 4]]])
    with pytest.raises(MeshError, match="zero area"):
        load_mesh(v2, f2)
    v2[4, 2] = 1e3 * ZERO_AREA_RTOL  # above the threshold: a sliver, but not degenerate
    with pytest.warns(MeshWarning, match="non-manifold edge"):  # accepted, with a warning
        load_mesh(v2, f2)


def test_missing_h5py_gives_install_hint(tmp_path, monkeypatch, meshes):
    p = write_mat_v73(tmp_path / "shape73.mat", mat_fields(meshes.tetrahedron()))
    monkeypatch.setitem(sys.modules, "h5py", None)
    with pytest.raises(MeshError, match=r"shape73\.mat: .*pip install torch_awft\[hdf5\]"):
        load_mesh(p)


def test_wrong_arguments():
    v, f = _tet()
    with pytest.raises(TypeError):
        load_mesh(v)
    with pytest.raises(TypeError):
        load_mesh("x.off", f)


# --------------------------------------------------------------------------------------------
# warnings
# --------------------------------------------------------------------------------------------


def test_boundary_warning(flat_grid):
    with pytest.warns(MeshWarning, match=r"<array>: mesh is not closed: 16 boundary edges"):
        m = load_mesh(*flat_grid)
    assert m.report.n_boundary_edges == 16 and m.report.n_components == 1
    assert not m.reoriented and m.report.euler_characteristic == 1


def test_components_warning(two_components, tmp_path):
    p = write_off(tmp_path / "two.off", *two_components)
    with pytest.warns(MeshWarning, match=r"two\.off: mesh has 2 connected components"):
        m = load_mesh(p)
    assert m.report.n_components == 2 and m.source == str(p)
    assert len(m.report.warnings) == 1


def test_nonmanifold_vertex_warning():
    v, f = _tet()
    # a second tetrahedron touching the first only at vertex 0 (a "bow-tie" vertex)
    v2 = np.concatenate([v, -v[1:]])
    f2 = np.concatenate([f, np.where(f == 0, 0, f + 3)[:, ::-1]])
    with pytest.warns(MeshWarning, match=r"1 non-manifold vertex .*first: vertex 0"):
        m = load_mesh(v2, f2)
    assert m.report.n_components == 1 and m.report.n_nonmanifold_vertices == 1


def test_orientation_warning(icosphere):
    v, f = icosphere
    f_raw = f.copy()
    f_raw[[5, 77]] = f_raw[[5, 77]][:, ::-1]
    with pytest.warns(MeshWarning, match=r"inconsistent face orientation .* faces? flipped"):
        m = load_mesh(v + [0.0, 0.0, 3.0], f_raw)
    assert m.reoriented
    np.testing.assert_array_equal(m.faces, f_raw)  # raw faces kept
    assert m.report.n_flipped_faces in (2, len(f) - 2)
    assert m.report.n_duplicated_half_edges == 6
    assert "inconsistent (6 duplicated half-edges)" in str(m.report)
    # the repaired faces are consistent: re-orienting them changes nothing
    again, re = orient_faces(m.vertices, m.faces_oriented)
    assert not re
    np.testing.assert_array_equal(again, m.faces_oriented)


# --------------------------------------------------------------------------------------------
# repair
# --------------------------------------------------------------------------------------------


def test_repair_removes_and_maps(meshes):
    v0, f0 = meshes.cube()
    # input: an unreferenced vertex at 3 (shifting ids), a degenerate face using an extra
    # vertex that becomes unreferenced, a duplicate face, a repeated-vertex face
    extra_lonely = np.array([[9.0, 9.0, 9.0]])
    extra_degen = np.array([[0.5, 0.0, 0.0]])  # on edge 0-4 of the cube: collinear with them
    v = np.concatenate([v0[:3], extra_lonely, v0[3:], extra_degen])  # ids: 0..2, 3, 4..8, 9
    remap = np.array([0, 1, 2, 4, 5, 6, 7, 8])  # cube id -> input id
    f = remap[f0]
    bad = np.array(
        [[remap[0], 9, remap[4]], f[5].tolist(), [remap[1], remap[1], remap[2]]]
    )  # collinear, duplicate of face 5, repeated vertex
    f_in = np.concatenate([f[:7], bad[:1], f[7:], bad[1:]])  # bad faces at 7, 13, 14
    with pytest.raises(MeshError, match="repeats a vertex"):
        load_mesh(v, f_in)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = load_mesh(v, f_in, repair=True)
    r = m.report
    assert (r.removed_degenerate_faces, r.removed_duplicate_faces) == (2, 1)
    assert r.removed_unreferenced_vertices == 2
    np.testing.assert_array_equal(m.vertex_map, remap)
    np.testing.assert_array_equal(m.face_map, np.r_[0:7, 8:13])
    np.testing.assert_array_equal(m.vertices, v0)
    np.testing.assert_array_equal(m.faces, f0)
    np.testing.assert_array_equal(m.vertices, v[m.vertex_map])
    np.testing.assert_array_equal(m.vertex_map[m.faces], f_in[m.face_map])
    assert "2 degenerate faces, 1 duplicate faces, 2 unreferenced vertices" in str(r)
    rv = validate_mesh(v, f_in, repair=True)
    assert rv.removed_degenerate_faces == 2 and rv.n_vertices == 8


def test_repair_keeps_first_duplicate(tetrahedron):
    v, f = tetrahedron
    f_in = np.concatenate([f[:2], f[[0], ::-1], f[2:]])
    m = load_mesh(v, f_in, repair=True)
    np.testing.assert_array_equal(m.faces, f)
    np.testing.assert_array_equal(m.face_map, [0, 1, 3, 4])


def test_repair_cannot_fix_everything():
    v, f = _tet()
    with pytest.raises(MeshError, match="empty mesh after repair"):
        load_mesh(v, np.array([[0, 0, 1], [1, 2, 2]]), repair=True)
    with pytest.raises(MeshError, match="too few vertices"):
        load_mesh(v, np.array([[0, 1, 2], [0, 1, 1]]), repair=True)
    with pytest.raises(MeshError, match="non-finite"):
        load_mesh(np.where(v == 1, np.nan, v), f, repair=True)


# --------------------------------------------------------------------------------------------
# readers
# --------------------------------------------------------------------------------------------


def test_formats_roundtrip(tmp_path, icosphere):
    v, f = icosphere
    v32 = v.astype(np.float32).astype(np.float64)  # PLY stores float32
    paths = {
        "off": write_off(tmp_path / "s.off", v, f),
        "obj": write_obj(tmp_path / "s.obj", v, f),
        "ply_bin": write_ply(tmp_path / "s.ply", v, f),
        "ply_ascii": write_ply(tmp_path / "a.ply", v, f, binary=False),
    }
    for key, p in paths.items():
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            m = load_mesh(p)
        np.testing.assert_array_equal(m.faces, f, err_msg=key)
        np.testing.assert_allclose(m.vertices, v32 if key == "ply_bin" else v, atol=1e-7)
        assert m.source == str(p)
    m = load_mesh(paths["off"], source="custom")
    assert m.source == "custom"


def test_ply_uint16_indices(tmp_path, icosphere):
    v, f = icosphere
    p = write_ply(tmp_path / "u16.ply", v, f, index_type="ushort")
    assert b"list uchar ushort vertex_indices" in p.read_bytes()[:400]
    m = load_mesh(p)
    np.testing.assert_array_equal(m.faces, f)
    assert m.faces.dtype == np.int64


def test_stl_is_merged_in_order(tmp_path, icosphere):
    import trimesh

    v, f = icosphere
    p = tmp_path / "s.stl"
    trimesh.Trimesh(v, f, process=False).export(p)
    m = load_mesh(p)
    assert m.n_vertices == len(v) and m.n_faces == len(f)
    np.testing.assert_allclose(m.vertices[m.faces], v[f], atol=1e-6)
    np.testing.assert_array_equal(m.faces[0], [0, 1, 2])  # first-appearance numbering


def test_trimesh_object(icosphere):
    import trimesh

    tm = trimesh.Trimesh(*icosphere, process=False)
    m = load_mesh(tm)
    np.testing.assert_array_equal(m.faces, icosphere.faces)
    assert m.source == "<array>"


@pytest.mark.parametrize("fmt", ["off", "ply", "obj"])
def test_vertex_order_preserved_with_duplicate_positions(tmp_path, fmt, meshes):
    # the grid cut along x = 0.5 into two halves whose seam vertices coincide in position
    v, f = meshes.flat_grid(n=5)
    seam = np.flatnonzero(np.isclose(v[:, 0], 0.5))
    v2 = np.concatenate([v, v[seam]])
    right = v[f].mean(axis=1)[:, 0] > 0.5
    new_id = np.arange(len(v))
    new_id[seam] = len(v) + np.arange(seam.size)
    f2 = np.where(right[:, None], new_id[f], f)
    # shuffle vertex order: positions are deliberately not sorted
    perm = np.random.default_rng(1).permutation(len(v2))
    inv = np.argsort(perm)
    v3, f3 = v2[perm], inv[f2]
    writer = {"off": write_off, "ply": write_ply, "obj": write_obj}[fmt]
    p = writer(tmp_path / f"seam.{fmt}", v3, f3)
    with pytest.warns(MeshWarning) as rec:
        m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, v3)
    np.testing.assert_array_equal(m.faces, f3)
    assert m.report.n_components == 2
    assert any("2 connected components" in str(w.message) for w in rec)


def test_mat_v5_top_level_and_struct(tmp_path, icosphere):
    import scipy.io

    v, f = icosphere
    fields = mat_fields(icosphere)
    p1 = tmp_path / "top.mat"
    scipy.io.savemat(p1, fields)
    p2 = tmp_path / "struct.mat"
    scipy.io.savemat(p2, {"shape": fields, "other": np.arange(3)})
    p3 = tmp_path / "nested.mat"
    scipy.io.savemat(p3, {"data": {"surface": fields, "name": "ico"}}, do_compression=True)
    for p in (p1, p2, p3):
        m = load_mesh(p)
        np.testing.assert_array_equal(m.vertices, v)
        np.testing.assert_array_equal(m.faces, f)


@pytest.mark.parametrize("group", [None, "shape"])
def test_mat_v73_hdf5(tmp_path, icosphere, group):
    v, f = icosphere
    p = write_mat_v73(tmp_path / "h5.mat", mat_fields(icosphere), group=group)
    m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, f)


# --------------------------------------------------------------------------------------------
# research data (skipped unless $AWFT_DATA_ROOT is set)
# --------------------------------------------------------------------------------------------


@pytest.mark.data
def test_faust_registration(data_root):
    p = data_root / "MPI-FAUST" / "training" / "registrations" / "tr_reg_000.ply"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = load_mesh(p)
    assert (m.n_vertices, m.n_faces) == (6890, 13776)
    assert not m.reoriented and m.report.warnings == ()
    assert m.report.euler_characteristic == 2


@pytest.mark.data
def test_psb_meshes_uint16(data_root):
    import json

    psb = data_root / "PSB"
    if not (psb / "categories.json").is_file():
        pytest.skip(f"{psb} not found")
    cats = json.loads((psb / "categories.json").read_text())
    ids = [ids_[0] for ids_ in cats.values()] + [93, 121]  # one per category + genus 1
    for i in ids:
        p = psb / "meshes" / f"{i}.ply"
        assert b"ushort" in p.read_bytes()[:300]
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            m = load_mesh(p)
        assert m.report.closed and m.report.n_components == 1
        assert m.faces.max() == m.n_vertices - 1
        chi = m.report.euler_characteristic
        assert chi == (0 if i in (93, 121) else 2)


@pytest.mark.parametrize("case", CASES, ids=[c.__name__[5:] for c in CASES])
def test_bad_mesh_precompute_writes_nothing(case, tmp_path, meshes):
    from torch_awft.geometry.precompute import precompute

    args, pattern = case(tmp_path, meshes)
    mesh_arg = args[0] if len(args) == 1 else (args[0], args[1])
    cache = tmp_path / "cache"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        with pytest.raises(MeshError, match=pattern):
            precompute(mesh_arg, k=4, cache=cache)
    assert not cache.exists() or not any(cache.iterdir())
