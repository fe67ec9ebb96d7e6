"""Labels on the mesh: vertex → face labels (protocols §1.3) and connected components of a label."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import connected_components

__all__ = ["label_components", "vertex_to_face_labels"]


def vertex_to_face_labels(
    labels: ArrayLike, faces: ArrayLike, mass: ArrayLike | None = None
) -> NDArray[np.int64]:
    """Face labels from vertex labels: majority of the three corners (protocols §1.3).

    When the three corner labels differ, the face takes the label of the corner with the
    largest ``mass`` (lumped vertex area; ties and ``mass=None``: the first such corner).

    Parameters
    ----------
    labels : (N,) int
    faces : (F, 3) int, 0-based
    mass : (N,) float, optional

    Returns
    -------
    (F,) int64
    """
    lab = np.asarray(labels, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64)
    lf = lab[f]
    if mass is None:
        tie = lf[:, 0]
    else:
        m = np.asarray(mass, dtype=np.float64)[f]
        tie = lf[np.arange(f.shape[0]), np.argmax(m, axis=1)]
    a, b, c = lf[:, 0], lf[:, 1], lf[:, 2]
    return np.where((a == b) | (a == c), a, np.where(b == c, b, tie))


def label_components(
    labels: ArrayLike, faces: ArrayLike, n_vertices: int | None = None
) -> tuple[int, NDArray[np.int64]]:
    """Connected patches of equally labelled vertices (edges of the mesh whose ends agree).

    Returns
    -------
    n_components : int, total number of patches over all labels
    component : (N,) int64, patch id of each vertex
    """
    lab = np.asarray(labels, dtype=np.int64)
    f = np.asarray(faces, dtype=np.int64)
    n = lab.size if n_vertices is None else int(n_vertices)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[lab[e[:, 0]] == lab[e[:, 1]]]
    adj = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(adj, directed=False)
    return int(n_comp), comp.astype(np.int64)
