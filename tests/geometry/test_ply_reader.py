"""The numpy reader of plain binary PLY files returns exactly what trimesh returns, and leaves
every other file to trimesh (so that its errors stay those of the trimesh path)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from torch_awft.geometry.mesh import load_mesh
from torch_awft.geometry.mesh.readers import _read_plain_binary_ply, _read_trimesh_file

trimesh = pytest.importorskip("trimesh")


def _shape(seed=0, n=40):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    f = np.stack([rng.permutation(n)[:3] for _ in range(2 * n)])
    return v, f


def _write(path, v, f, *, order="<", vtype="f4", ctype="u1", itype="i4", extra=False,
           trailing=b"", counts=None, fmt=None):
    """A binary PLY written with numpy: vertex x, y, z (plus nx and an uchar when ``extra``),
    faces as ``list <ctype> <itype> vertex_indices``."""
    names = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int", "u4": "uint",
             "u2": "ushort", "i2": "short"}
    vprops = [("x", vtype), ("y", vtype), ("z", vtype)]
    if extra:
        vprops = [("nx", "f4"), *vprops, ("red", "u1")]
    fmt = fmt or ("binary_little_endian" if order == "<" else "binary_big_endian")
    header = ["ply", f"format {fmt} 1.0", "comment written by the test",
              f"element vertex {len(v)}"]
    header += [f"property {names[t]} {n}" for n, t in vprops]
    header += [f"element face {len(f)}", f"property list {names[ctype]} {names[itype]} "
               "vertex_indices", "end_header"]
    vrec = np.zeros(len(v), [(n, order + t) for n, t in vprops])
    for i, c in enumerate("xyz"):
        vrec[c] = v[:, i]
    frec = np.zeros(len(f), [("n", order + ctype), ("i", order + itype, (3,))])
    frec["n"] = 3 if counts is None else counts
    frec["i"] = f
    path.write_bytes(("\n".join(header) + "\n").encode() + vrec.tobytes() + frec.tobytes()
                     + trailing)
    return path


def _trimesh_arrays(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tm = trimesh.load(path, process=False, force="mesh")
    return np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces)


@pytest.mark.parametrize("layout", [
    {}, {"order": ">"}, {"vtype": "f8"}, {"extra": True}, {"itype": "u4"}, {"itype": "u2"},
    {"ctype": "i4", "itype": "i4", "order": ">", "vtype": "f8", "extra": True},
])
def test_plain_binary_ply_equals_trimesh(tmp_path, layout):
    v, f = _shape()
    path = _write(tmp_path / "m.ply", v, f, **layout)
    mine = _read_plain_binary_ply(path)
    assert mine is not None
    ref_v, ref_f = _trimesh_arrays(path)
    assert mine[0].dtype == ref_v.dtype and mine[1].dtype == ref_f.dtype
    np.testing.assert_array_equal(mine[0], ref_v)
    np.testing.assert_array_equal(mine[1], ref_f)


def test_trimesh_export_is_read_directly(tmp_path):
    v, f = _shape(1)
    path = tmp_path / "t.ply"
    trimesh.Trimesh(v, f, process=False).export(path)
    mine = _read_plain_binary_ply(path)
    assert mine is not None
    for a, b in zip(mine, _trimesh_arrays(path), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("case", ["ascii", "polygon", "trailing", "truncated", "no_z"])
def test_other_files_are_left_to_trimesh(tmp_path, case):
    v, f = _shape(2)
    path = tmp_path / "o.ply"
    if case == "ascii":
        _write(path, v, f)
        path.write_bytes(path.read_bytes().replace(b"binary_little_endian", b"ascii"))
    elif case == "polygon":
        counts = np.full(len(f), 3)
        counts[-1] = 4
        _write(path, v, f, counts=counts)
    elif case == "trailing":
        _write(path, v, f, trailing=b"\n")
    elif case == "truncated":
        _write(path, v, f)
        path.write_bytes(path.read_bytes()[:-7])
    else:
        _write(path, v, f)
        path.write_bytes(path.read_bytes().replace(b"property float z\n", b""))
    assert _read_plain_binary_ply(path) is None


def test_load_mesh_of_a_plain_ply_is_the_trimesh_mesh(tmp_path):
    m = trimesh.creation.icosphere(2)
    path = _write(tmp_path / "s.ply", np.asarray(m.vertices), np.asarray(m.faces))
    a, b = _read_trimesh_file(path, "s.ply"), _trimesh_arrays(path)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    mesh = load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, b[0])
    np.testing.assert_array_equal(mesh.faces, b[1])
