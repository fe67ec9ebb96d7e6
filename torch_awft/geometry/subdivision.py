"""Loop subdivision of closed triangle meshes (numpy/scipy)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["loop_subdivision"]


def loop_subdivision(
    faces: NDArray[np.int64], n_vertices: int
) -> tuple[sp.csr_matrix, NDArray[np.int64], NDArray[np.int64]]:
    """One level of Loop subdivision of a closed triangle mesh.

    Parameters
    ----------
    faces : (F, 3) int64
        Closed manifold, consistently oriented.
    n_vertices : int

    Returns
    -------
    S : (n + E, n) csr
        New vertex positions are ``S @ old`` (old vertices first, then one per edge); rows
        sum to 1, so ``S`` also maps per-vertex weights.
    new_faces : (4F, 3) int64
        Orientation preserved.
    edges : (E, 2) int64
        The sorted old-vertex pair of each new edge vertex (vertex ``n + e``).
    """
    f = np.asarray(faces, dtype=np.int64)
    n = int(n_vertices)
    tail = f.reshape(-1)
    head = f[:, [1, 2, 0]].reshape(-1)
    opp = f[:, [2, 0, 1]].reshape(-1)
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    keys, edge_of, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    edge_of = edge_of.reshape(-1)
    if np.any(counts != 2):
        raise ValueError("loop_subdivision needs a closed manifold mesh (2 faces per edge)")
    ne = keys.size
    edges = np.stack([keys // n, keys % n], axis=1)
    # edge vertices: 3/8 (a + b) + 1/8 (c + d)
    rows = [n + np.repeat(np.arange(ne), 2), n + edge_of]
    cols = [edges.reshape(-1), opp]
    vals = [np.full(2 * ne, 3.0 / 8.0), np.full(opp.size, 1.0 / 8.0)]
    # old vertices: (1 - k beta) v + beta sum(neighbours) (Loop's weights)
    nb_i = np.concatenate([edges[:, 0], edges[:, 1]])
    nb_j = np.concatenate([edges[:, 1], edges[:, 0]])
    val = np.bincount(nb_i, minlength=n).astype(np.float64)
    beta = (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2.0 * np.pi / val)) ** 2) / val
    rows += [nb_i, np.arange(n)]
    cols += [nb_j, np.arange(n)]
    vals += [beta[nb_i], 1.0 - val * beta]
    s = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n + ne, n)
    ).tocsr()
    m = (n + edge_of).reshape(f.shape[0], 3)  # edge vertex of (a,b), (b,c), (c,a)
    a, b, c = f.T
    mab, mbc, mca = m.T
    new_faces = np.concatenate(
        [
            np.stack([a, mab, mca], 1),
            np.stack([b, mbc, mab], 1),
            np.stack([c, mca, mbc], 1),
            np.stack([mab, mbc, mca], 1),
        ]
    )
    return s, new_faces.astype(np.int64), edges
