"""Mesh file readers: OFF / PLY / OBJ / STL through trimesh (``process=False``, vertex order
kept) and MATLAB ``.mat`` shapes (``X, Y, Z, TRIV``; v5/v7 via scipy, v7.3 via h5py).

Binary triangle PLY files of the plain layout (a ``vertex`` element of scalar properties with
x, y, z, then a ``face`` element whose one property is a list of 3 indices) are read directly
with numpy: the same arrays trimesh returns, without importing trimesh (about 1 s of a cold
``describe``, benchmarks/RESULTS.md). Anything else goes to trimesh, errors included.

Layer 2 (numpy / scipy / trimesh only). Each reader returns raw ``(vertices, faces)`` arrays;
:func:`~torch_awft.geometry.mesh.load_mesh` validates them.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft.errors import MeshError
from torch_awft.geometry.mesh.core import _plural

__all__: list[str] = []


def _mat_fields_loadmat(data: dict) -> dict | None:
    """Find X, Y, Z, TRIV among top-level variables or (nested) structs of a loadmat dict."""
    want = ("X", "Y", "Z", "TRIV")

    def search(obj: Any, depth: int) -> dict | None:
        if isinstance(obj, dict):
            if all(k in obj for k in want):
                return {k: obj[k] for k in want}
            items = [val for key, val in obj.items() if not str(key).startswith("__")]
        elif isinstance(obj, np.ndarray) and obj.dtype.names:
            if obj.size != 1:
                return None
            rec = obj.reshape(-1)[0]
            fields = {name: rec[name] for name in obj.dtype.names}
            return search(fields, depth)
        else:
            return None
        if depth >= 4:
            return None
        for val in items:
            found = search(val, depth + 1)
            if found is not None:
                return found
        return None

    return search(data, 0)


def _mat_fields_hdf5(path: Path, source: str) -> dict | None:
    try:
        import h5py
    except ImportError:
        raise MeshError(
            f"{source}: MATLAB v7.3 (HDF5) file needs h5py: pip install torch_awft[hdf5]"
        ) from None
    want = ("X", "Y", "Z", "TRIV")

    def search(group: Any, depth: int) -> dict | None:
        if all(k in group and isinstance(group[k], h5py.Dataset) for k in want):
            # MATLAB writes column-major: (N,1) appears as (1,N), (F,3) as (3,F)
            return {k: np.asarray(group[k][()]).T for k in want}
        if depth >= 4:
            return None
        for key in group:
            if key.startswith("#"):
                continue
            item = group[key]
            if isinstance(item, h5py.Group):
                found = search(item, depth + 1)
                if found is not None:
                    return found
        return None

    try:
        with h5py.File(path, "r") as h5:
            return search(h5, 0)
    except OSError as exc:
        raise MeshError(f"{source}: cannot read MATLAB v7.3 file ({exc})") from None


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _read_mat(path: Path, source: str) -> tuple[NDArray, NDArray]:
    """MATLAB shape ``X, Y, Z (N×1)``, ``TRIV (F×3, 1-based)`` → ``(N,3)``, ``(F,3)`` 0-based."""
    import scipy.io

    with open(path, "rb") as fh:
        head = fh.read(520)
    if _HDF5_SIGNATURE in (head[:8], head[512:520]):  # v7.3 (HDF5, 512-byte user block)
        fields = _mat_fields_hdf5(path, source)
    else:
        try:
            fields = _mat_fields_loadmat(scipy.io.loadmat(path))
        except Exception as exc:  # scipy raises ValueError/TypeError/... on garbage
            raise MeshError(
                f"{source}: cannot read MATLAB file ({type(exc).__name__}: {exc})"
            ) from None
    if fields is None:
        raise MeshError(
            f"{source}: no shape found: expected fields X, Y, Z and TRIV (top-level or in a struct)"
        )
    try:
        xyz = [np.asarray(fields[k], dtype=np.float64).reshape(-1) for k in ("X", "Y", "Z")]
        if not xyz[0].size == xyz[1].size == xyz[2].size:
            raise MeshError(
                f"{source}: X, Y, Z have different lengths "
                f"({xyz[0].size}, {xyz[1].size}, {xyz[2].size})"
            )
        triv = np.asarray(fields["TRIV"])
        if triv.dtype.kind not in "iuf":
            raise MeshError(f"{source}: TRIV is not numeric (dtype {triv.dtype})")
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{source}: X, Y, Z are not numeric ({exc})") from None
    if triv.ndim == 2 and triv.shape[1] != 3 and triv.shape[0] == 3:
        triv = triv.T
    vertices = np.stack(xyz, axis=1)
    return vertices, triv.astype(np.float64) - 1.0  # 1-based -> 0-based (ints checked later)


def _declared_counts(path: Path) -> tuple[int | None, int | None]:
    """Vertex and face counts declared by an OFF/PLY header or counted in an OBJ file."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".off":
            tokens: list[str] = []
            with open(path, "rb") as fh:
                for raw in fh:
                    line = raw.split(b"#", 1)[0].decode("ascii", "replace")
                    tokens.extend(line.split())
                    if len(tokens) >= 3 + (tokens[0].upper().endswith("OFF") if tokens else 0):
                        break
            if tokens and tokens[0].upper().endswith("OFF"):
                tokens = tokens[1:]
            return int(tokens[0]), int(tokens[1])
        if suffix == ".ply":
            counts: dict[str, int] = {}
            with open(path, "rb") as fh:
                for raw in fh:
                    parts = raw.decode("ascii", "replace").split()
                    if parts[:1] == ["element"] and len(parts) >= 3:
                        counts[parts[1]] = int(parts[2])
                    if parts[:1] == ["end_header"]:
                        break
            return counts.get("vertex"), counts.get("face")
        if suffix == ".obj":
            nv = nf = 0
            with open(path, "rb") as fh:
                for raw in fh:
                    s = raw.lstrip()
                    if s.startswith(b"v ") or s.startswith(b"v\t"):
                        nv += 1
                    elif s.startswith(b"f ") or s.startswith(b"f\t"):
                        nf += 1
            return nv, nf
    except (OSError, ValueError, IndexError):
        return None, None
    return None, None


#: PLY scalar types and their numpy codes (the names of the PLY 1.0 spec and their aliases).
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_plain_binary_ply(path: Path) -> tuple[NDArray, NDArray] | None:
    """``(vertices (N, 3) float64, faces (F, 3) int64)`` of a binary PLY of the plain layout
    (module docstring), or ``None`` for any other file (the caller then uses trimesh)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return None
    body = data.find(b"\n", end) + 1
    lines = [ln.split() for ln in data[:end].decode("ascii", "replace").splitlines()[1:]]
    lines = [ln for ln in lines if ln and ln[0] not in ("comment", "obj_info")]
    if not lines or lines[0][:2] not in (["format", "binary_little_endian"],
                                         ["format", "binary_big_endian"]):
        return None
    order = "<" if lines[0][1] == "binary_little_endian" else ">"
    elements: list[tuple[str, int, list[list[str]]]] = []
    for ln in lines[1:]:
        if ln[0] == "element" and len(ln) == 3 and ln[2].isdigit():
            elements.append((ln[1], int(ln[2]), []))
        elif ln[0] == "property" and elements:
            elements[-1][2].append(ln[1:])
        else:
            return None
    if [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, nv, vprops), (_, nf, fprops) = elements
    if any(len(pr) != 2 or pr[0] not in _PLY_TYPES for pr in vprops):
        return None
    names = [pr[1] for pr in vprops]
    if len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names):
        return None
    if (len(fprops) != 1 or len(fprops[0]) != 4 or fprops[0][0] != "list"
            or fprops[0][3] not in ("vertex_indices", "vertex_index")
            or fprops[0][1] not in _PLY_TYPES or fprops[0][2] not in _PLY_TYPES
            or _PLY_TYPES[fprops[0][2]][0] == "f"):
        return None
    vtype = np.dtype([(pr[1], order + _PLY_TYPES[pr[0]]) for pr in vprops])
    ftype = np.dtype([("n", order + _PLY_TYPES[fprops[0][1]]),
                      ("i", order + _PLY_TYPES[fprops[0][2]], (3,))])
    if body == 0 or len(data) != body + nv * vtype.itemsize + nf * ftype.itemsize:
        return None  # polygons, a truncated file or trailing bytes: trimesh decides
    v = np.frombuffer(data, vtype, nv, body)
    f = np.frombuffer(data, ftype, nf, body + nv * vtype.itemsize)
    if not np.all(f["n"] == 3):
        return None
    vertices = np.stack([v[c].astype(np.float64) for c in ("x", "y", "z")], axis=1)
    return vertices, f["i"].astype(np.int64)


def _read_trimesh_file(path: Path, source: str) -> tuple[NDArray, NDArray]:
    if path.suffix.lower() == ".ply":
        plain = _read_plain_binary_ply(path)
        if plain is not None:
            return plain
    import trimesh

    kwargs: dict[str, Any] = {"process": False, "force": "mesh"}
    if path.suffix.lower() == ".obj":
        kwargs.update(maintain_order=True, skip_materials=True)  # else unused vertices vanish
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tm = trimesh.load(path, **kwargs)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise MeshError(f"{source}: cannot read mesh file ({type(exc).__name__}: {exc})") from None
    if not isinstance(tm, trimesh.Trimesh):
        raise MeshError(f"{source}: cannot read mesh file (trimesh returned {type(tm).__name__})")
    vertices = np.asarray(tm.vertices, dtype=np.float64)
    faces = np.asarray(tm.faces)
    if faces.size == 0 or vertices.size == 0:
        return vertices, faces
    nv, nf = _declared_counts(path)
    if nf is not None and nf > faces.shape[0]:
        raise MeshError(
            f"{source}: the file declares {_plural(nf, 'face', 'faces')} but only "
            f"{faces.shape[0]} triangles were read (truncated file, or faces with fewer than "
            f"3 vertices)"
        )
    if nf is not None and nf < faces.shape[0]:
        raise MeshError(
            f"{source}: non-triangle faces: the file has {_plural(nf, 'face', 'faces')}, which "
            f"trimesh turned into {faces.shape[0]} triangles; only triangle meshes are supported"
        )
    if nv is not None and nv != vertices.shape[0]:
        raise MeshError(
            f"{source}: the file has {nv} vertices but trimesh returned {vertices.shape[0]} "
            f"(vertex order would not be preserved)"
        )
    if path.suffix.lower() == ".stl":
        # STL stores a triangle soup without vertex ids: merge exactly equal positions,
        # numbered in order of first appearance.
        _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
        rank = np.empty(first.size, dtype=np.int64)
        rank[np.argsort(first)] = np.arange(first.size)
        vertices = vertices[np.sort(first)]
        faces = rank[inverse.reshape(-1)][faces]
    return vertices, faces
