"""A domain-shift test set: the FAUST_r test shapes 80–99 remeshed anisotropically, ground truth
carried through.

For every shape (deterministic, seeded by the shape id):

1. **anisotropic decimation**: edge collapses, shortest edge first, where edge length is
   measured after stretching the shape ×3 along a random direction (so the collapses remove
   the edges across that direction and the triangles come out elongated along it), to a random
   45–55 % of the vertices; a collapse keeps one endpoint where it is (the surviving vertices
   are original vertices) and is refused when it breaks the link condition (manifoldness),
   folds a face (normal turned by more than ~70°) or makes a sliver (quality
   4√3·area / Σ edge² below 0.1 in the unstretched shape);
2. **random refinement**: a random 12–22 % of the remaining edges split at their midpoints
   (conforming: both adjacent faces are split), so new vertices lie where no original vertex
   was;
3. **vertex jitter**: every vertex moved in its tangent plane by a Gaussian of 0.15 mean edge
   lengths (standard deviation).

The result differs from the original in connectivity and vertex count (about 3,300–4,300
vertices against 5,000) and has irregular, anisotropic triangles.  Ground truth: row ``r`` of
the shape's ``.vts`` (the FAUST_r correspondence rows) becomes the remeshed vertex nearest to
the original vertex of that row, and likewise for ``.sym.vts`` (the mirrored truth), so the
output folder is a :class:`torch_awft.data.MeshFolder` with ``.vts`` ground truth (rows
correspond across shapes as in FAUST_r).  ``manifest.json`` records per shape the vertex and
face counts, the stretch direction, the triangle quality and the ground-truth quantisation
(mean / max distance from an original row vertex to its remeshed vertex, ×100 / √area: a floor
under any measured error).

The meshes are derived from licensed data (FAUST terms): write them outside the repository ::

    python benchmarks/remesh_faust_r.py --data-root $AWFT_DATA_ROOT \
        --out /work/scratch/faust_r_remeshed

The same recipe with another seed and a milder stretch gives the copies of the training and
validation shapes for mesh augmentation (``train_fmap.py --augment-remeshed FOLDER``): ::

    python benchmarks/remesh_faust_r.py --data-root $AWFT_DATA_ROOT --shapes 0-79 \
        --seed 20261225 --stretch 2 --out /work/scratch/faust_r_remeshed_train
"""

from __future__ import annotations

import argparse
import heapq
import json
from pathlib import Path

import numpy as np

_SEED = 20261224
_STRETCH = 3.0
_MIN_QUALITY = 0.1
_MIN_NORMAL_COS = 0.3
_JITTER = 0.15


def _edges(f: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` (sorted endpoints) of faces ``f`` (F, 3)."""
    return np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                     axis=0)


def _quality(p: np.ndarray) -> float:
    """4√3·area / Σ edge² of one triangle ``p`` (3, 3): 1 equilateral, 0 degenerate."""
    n = np.cross(p[1] - p[0], p[2] - p[0])
    s = ((p[1] - p[0]) ** 2).sum() + ((p[2] - p[1]) ** 2).sum() + ((p[0] - p[2]) ** 2).sum()
    return float(2.0 * np.sqrt(3.0) * np.linalg.norm(n) / max(s, 1e-300))


class _Mesh:
    """A mutable triangle mesh: faces as lists, vertex → incident faces as sets."""

    def __init__(self, v: np.ndarray, f: np.ndarray) -> None:
        self.v = [row for row in v]
        self.f = [list(map(int, row)) for row in f]
        self.alive = [True] * len(self.f)
        self.vf: list[set[int]] = [set() for _ in range(len(v))]
        for k, (a, b, c) in enumerate(self.f):
            self.vf[a].add(k)
            self.vf[b].add(k)
            self.vf[c].add(k)

    def nbrs(self, u: int) -> set[int]:
        return {w for k in self.vf[u] for w in self.f[k]} - {u}

    def normal(self, tri) -> np.ndarray:
        p = [self.v[i] for i in tri]
        return np.cross(p[1] - p[0], p[2] - p[0])

    def collapse(self, u: int, v: int) -> bool:
        """Merge ``v`` into ``u`` (``u`` keeps its position); False (nothing changed) if refused."""
        shared = self.vf[u] & self.vf[v]
        if len(shared) != 2:
            return False
        opp = {w for k in shared for w in self.f[k]} - {u, v}
        nu, nv = self.nbrs(u), self.nbrs(v)
        if nu & nv != opp or len(nu | nv) - 2 > 12 or len(nu | nv) < 5:
            return False
        moved = self.vf[v] - shared
        for k in moved:
            old = self.f[k]
            new = [u if w == v else w for w in old]
            n0, n1 = self.normal(old), self.normal(new)
            l0, l1 = np.linalg.norm(n0), np.linalg.norm(n1)
            if l1 <= 1e-14 * max(l0, 1e-300) or n0 @ n1 < _MIN_NORMAL_COS * l0 * l1:
                return False
            if _quality(np.array([self.v[i] for i in new])) < _MIN_QUALITY:
                return False
        for k in moved:
            self.f[k] = [u if w == v else w for w in self.f[k]]
            self.vf[u].add(k)
        for k in shared:
            self.alive[k] = False
            for w in self.f[k]:
                self.vf[w].discard(k)
        self.vf[v] = set()
        return True

    def split(self, a: int, b: int) -> None:
        """Split edge (a, b) at its midpoint, and both faces beside it."""
        m = len(self.v)
        self.v.append(0.5 * (self.v[a] + self.v[b]))
        self.vf.append(set())
        for k in list(self.vf[a] & self.vf[b]):
            x, y, z = self.f[k]
            while {x, y} != {a, b}:  # rotate so that (x, y) is the edge, orientation kept
                x, y, z = y, z, x
            self.f[k] = [x, m, z]
            self.f.append([m, y, z])
            self.alive.append(True)
            new = len(self.f) - 1
            self.vf[y].discard(k)
            self.vf[y].add(new)
            self.vf[z].add(new)
            self.vf[m] |= {k, new}

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Compacted ``(vertices (n, 3), faces (f, 3))`` without the removed vertices."""
        f = np.array([t for t, ok in zip(self.f, self.alive, strict=True) if ok], dtype=np.int64)
        used = np.unique(f)
        remap = np.full(len(self.v), -1, dtype=np.int64)
        remap[used] = np.arange(used.size)
        return np.array(self.v)[used], remap[f]


def remesh(v: np.ndarray, f: np.ndarray, rng: np.random.Generator,
           stretch: float = _STRETCH) -> tuple[np.ndarray, np.ndarray, dict]:
    """The three steps of the module docstring on one mesh; returns vertices, faces, info."""
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    stretched = v + (stretch - 1.0) * (v @ d)[:, None] * d
    mesh = _Mesh(v, f)
    target = int(round(len(v) * rng.uniform(0.45, 0.55)))
    e = _edges(f)
    lengths = np.linalg.norm(stretched[e[:, 0]] - stretched[e[:, 1]], axis=1)
    heap = [(float(lv), int(a), int(b)) for lv, (a, b) in zip(lengths, e, strict=True)]
    heapq.heapify(heap)
    n_alive = len(v)
    while heap and n_alive > target:
        _, a, b = heapq.heappop(heap)
        if not mesh.vf[a] or not mesh.vf[b] or b not in mesh.nbrs(a):
            continue
        u, w = (a, b) if rng.random() < 0.5 else (b, a)
        if not (mesh.collapse(u, w) or mesh.collapse(w, u)):
            continue
        n_alive -= 1
        keep = u if mesh.vf[u] else w
        for x in mesh.nbrs(keep):
            heapq.heappush(heap, (float(np.linalg.norm(stretched[keep] - stretched[x])),
                                  keep, x))
    # random conforming refinement
    faces = np.array([t for t, ok in zip(mesh.f, mesh.alive, strict=True) if ok], dtype=np.int64)
    e = _edges(faces)
    frac = rng.uniform(0.12, 0.22)
    for a, b in e[rng.permutation(len(e))[: int(round(frac * len(e)))]]:
        mesh.split(int(a), int(b))
    nv, nf = mesh.arrays()
    # tangential jitter
    tri = nv[nf]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(nv)
    for c in range(3):
        np.add.at(vn, nf[:, c], fn)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    edge = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).mean()
    step = rng.normal(scale=_JITTER * edge, size=nv.shape)
    step -= (step * vn).sum(1, keepdims=True) * vn
    nv = nv + step
    tri = nv[nf]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    q = 2 * np.sqrt(3) * area2 / (np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2) ** 2).sum(1)
    info = {"stretch_direction": [round(float(x), 4) for x in d], "decimation_target": target,
            "split_fraction": round(float(frac), 4), "quality_mean": round(float(q.mean()), 3),
            "quality_p05": round(float(np.quantile(q, 0.05)), 3)}
    return nv, nf, info


def main() -> None:
    import trimesh
    from scipy.spatial import cKDTree

    from torch_awft.data.base import read_vts, resolve_root
    from torch_awft.geometry.mesh import load_mesh

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root")
    ap.add_argument("--out", required=True)
    ap.add_argument("--shapes", default="80-99", help="id range, e.g. 80-99")
    ap.add_argument("--seed", type=int, default=_SEED,
                    help="base seed (shape k uses [seed, k]; default: the test set's)")
    ap.add_argument("--stretch", type=float, default=_STRETCH,
                    help="anisotropy of the decimation (1: isotropic; default: the test set's 3)")
    args = ap.parse_args()
    if args.stretch < 1.0:
        ap.error("--stretch must be at least 1")
    src = resolve_root(args.data_root, "remesh_faust_r") / "FAUST_r"
    out = Path(args.out)
    (out / "corres").mkdir(parents=True, exist_ok=True)
    lo, hi = (int(x) for x in args.shapes.split("-"))
    manifest = {"recipe": {"seed": args.seed, "stretch": args.stretch, "min_quality": _MIN_QUALITY,
                           "jitter_edges": _JITTER, "source": str(src)}, "shapes": {}}
    for k in range(lo, hi + 1):
        name = f"tr_reg_{k:03d}"
        m = load_mesh(src / "off" / f"{name}.ply")
        v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
        nv, nf, info = remesh(v, f, np.random.default_rng([args.seed, k]), args.stretch)
        new = load_mesh(nv, nf, source=name)  # validates (manifold, no degenerate faces)
        tree = cKDTree(nv)
        sqrt_area = float(np.sqrt(new.area))
        for ext in ("vts", "sym.vts"):
            rows = read_vts(src / "corres" / f"{name}.{ext}", len(v))
            dist, idx = tree.query(v[rows])
            np.savetxt(out / "corres" / f"{name}.{ext}", idx + 1, fmt="%d")
            if ext == "vts":
                info["gt_quantisation_mean_x100"] = round(100 * float(dist.mean()) / sqrt_area, 3)
                info["gt_quantisation_max_x100"] = round(100 * float(dist.max()) / sqrt_area, 3)
        trimesh.Trimesh(nv.astype(np.float32), nf, process=False).export(out / f"{name}.ply")
        chi = len(nv) - len(_edges(nf)) + len(nf)
        info.update({"n_vertices": int(len(nv)), "n_faces": int(len(nf)),
                     "original_vertices": int(len(v)), "euler_characteristic": int(chi)})
        manifest["shapes"][name] = info
        print(name, json.dumps(info), flush=True)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))


if __name__ == "__main__":
    main()
