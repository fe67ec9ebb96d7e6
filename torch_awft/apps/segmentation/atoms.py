"""Atoms (vertices with identical label vectors) and their co-association matrix (protocols §1.2
steps 2–3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from torch_awft.apps.segmentation._options import _BLOCK_ELEMENTS

__all__ = ["CoAssociation", "ensemble_atoms"]


def ensemble_atoms(
    ensemble: ArrayLike,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Group vertices with identical label vectors across the runs (protocols §1.2 step 2).

    Parameters
    ----------
    ensemble : (T, N) int, the base clusterings

    Returns
    -------
    atom_of_vertex : (N,) int64 in ``0..n_atoms-1`` (atoms ordered lexicographically by their
        label vectors)
    atom_labels : (T, n_atoms) int64, the label vector of each atom
    atom_sizes : (n_atoms,) int64, number of vertices per atom
    """
    e = np.asarray(ensemble)
    if e.ndim != 2 or e.shape[1] == 0:
        raise ValueError(f"ensemble must be a (T, N) integer array, got shape {e.shape}")
    key = np.zeros(e.shape[1], dtype=np.int64)
    for row in e:  # combine run by run, re-compressing keys so they stay < N
        r = np.unique(row, return_inverse=True)[1].astype(np.int64)
        key = np.unique(key * (int(r.max()) + 1) + r, return_inverse=True)[1].astype(np.int64)
    sizes = np.bincount(key)
    first = np.full(sizes.size, -1, dtype=np.int64)
    first[key[::-1]] = np.arange(e.shape[1] - 1, -1, -1)  # first vertex of each atom
    return key, e[:, first].astype(np.int64), sizes


class CoAssociation:
    """The co-association matrix of atoms, kept as exact integer counts (protocols §1.2 step 3).

    ``c̄_ij = counts_ij / T`` is the fraction of runs in which atoms ``i`` and ``j`` share a label;
    ``c̄_ii = 1``. Counts are ``uint8`` for ``T ≤ 255`` (else ``uint16``/``uint32``), so the dense
    matrix costs 1 byte per atom pair.

    Parameters
    ----------
    atom_labels : (T, n_atoms) int, label vector of each atom (from :func:`ensemble_atoms`)
    """

    def __init__(self, atom_labels: ArrayLike) -> None:
        lab = np.asarray(atom_labels)
        t, n = lab.shape
        self.n_runs = int(t)
        self.n = int(n)
        dtype = np.uint8 if t <= 255 else (np.uint16 if t <= 65535 else np.uint32)
        # One-hot matrix H (n, Σk_t) and counts = H Hᵀ; float32 products of 0/1 entries are
        # exact integers far below 2^24.
        offs, cols = 0, np.empty((t, n), dtype=np.int64)
        for r in range(t):
            inv = np.unique(lab[r], return_inverse=True)[1]
            cols[r] = inv + offs
            offs += int(inv.max()) + 1
        h = np.zeros((n, offs), dtype=np.float32)
        h[np.repeat(np.arange(n), t), cols.T.ravel()] = 1.0
        self.counts = np.empty((n, n), dtype=dtype)
        step = max(1, _BLOCK_ELEMENTS // max(n, 1))
        for s in range(0, n, step):
            self.counts[s : s + step] = np.rint(h[s : s + step] @ h.T).astype(dtype)

    @classmethod
    def from_matrix(cls, cbar: ArrayLike, n_runs: int) -> CoAssociation:
        """Wrap a given co-association matrix ``(n, n)`` with entries ``m/n_runs``."""
        c = np.asarray(cbar, dtype=np.float64)
        obj = cls.__new__(cls)
        obj.n_runs, obj.n = int(n_runs), int(c.shape[0])
        counts = np.rint(c * n_runs)
        if not np.allclose(counts, c * n_runs, atol=1e-6) or not np.allclose(c, c.T):
            raise ValueError("cbar must be symmetric with entries m / n_runs")
        obj.counts = counts.astype(np.uint8 if n_runs <= 255 else np.uint32)
        np.fill_diagonal(obj.counts, n_runs)
        return obj

    def row(self, i: int) -> NDArray[np.float64]:
        """``c̄_i·`` as float64, ``(n,)``."""
        return self.counts[i].astype(np.float64) / self.n_runs

    def block(self, rows: slice) -> NDArray[np.float64]:
        """``c̄[rows]`` as float64, ``(len(rows), n)``."""
        return self.counts[rows].astype(np.float64) / self.n_runs

    def dense(self) -> NDArray[np.float64]:
        """The whole ``(n, n)`` float64 matrix (small problems and tests only)."""
        return self.block(slice(None))
