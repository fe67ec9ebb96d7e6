"""The one nearest-neighbour kernel: distances, k smallest with ties by index, tree and brute
force in agreement, and the callers in eval / apps / data sharing it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from torch_awft.spectral.neighbours import (
    k_smallest,
    nearest_rows,
    paired_squared_distances,
    squared_distances,
)


def test_squared_distances_are_the_distances():
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((50, 7)), rng.standard_normal((40, 7))
    ysq = np.einsum("ij,ij->i", y, y)
    d = squared_distances(x, y, ysq)
    np.testing.assert_allclose(d, ((x[:, None] - y[None]) ** 2).sum(-1), atol=1e-12)
    assert d.min() >= 0
    # without the row constant: the same order within each row, shifted by ‖x‖²
    e = squared_distances(x, y, ysq, row_constant=False)
    np.testing.assert_allclose(e + np.einsum("ij,ij->i", x, x)[:, None], d, atol=1e-12)
    np.testing.assert_array_equal(np.argmin(e, axis=1), np.argmin(d, axis=1))
    # a row against itself is clamped at 0, never negative
    z = squared_distances(y, y, ysq)
    assert (np.diag(z) >= 0).all() and np.diag(z).max() < 1e-12


def test_paired_distances_equal_the_block_entries():
    rng = np.random.default_rng(1)
    x, y = rng.standard_normal((30, 5)), rng.standard_normal((25, 5))
    xsq, ysq = np.einsum("ij,ij->i", x, x), np.einsum("ij,ij->i", y, y)
    i = rng.integers(0, 30, 12)
    j = rng.integers(0, 25, (12, 4))
    got = paired_squared_distances(x, y, xsq, ysq, i, j)
    np.testing.assert_allclose(got, squared_distances(x[i], y, ysq)[np.arange(12)[:, None], j],
                               rtol=1e-12, atol=1e-12)


def test_k_smallest_sorted_ties_by_index():
    d = np.array([[3.0, 1.0, 1.0, 0.0, 1.0, 5.0],
                  [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]])
    np.testing.assert_array_equal(k_smallest(d, 1), [[3], [0]])
    np.testing.assert_array_equal(k_smallest(d, 3), [[3, 1, 2], [0, 1, 2]])
    np.testing.assert_array_equal(k_smallest(d, 6), [[3, 1, 2, 4, 0, 5], [0, 1, 2, 3, 4, 5]])


@pytest.mark.parametrize("dim", [3, 12])
def test_tree_and_brute_force_agree(dim):
    rng = np.random.default_rng(dim)
    x, y = rng.standard_normal((300, dim)), rng.standard_normal((200, dim))
    want = np.argmin(((x[:, None] - y[None]) ** 2).sum(-1), axis=1)
    for method in ("kdtree", "brute"):
        got = nearest_rows(x, y, method=method, dtype=np.float64)
        assert got.dtype == np.int64 and got.shape == (300,)
        np.testing.assert_array_equal(got, want)
    idx, dist = nearest_rows(x, y, k=4, method="brute", dtype=np.float64, return_distance=True,
                             block_rows=7)
    tidx, tdist = nearest_rows(x, y, k=4, method="kdtree", return_distance=True)
    np.testing.assert_array_equal(idx, tidx)
    np.testing.assert_allclose(dist, tdist, rtol=1e-10)
    np.testing.assert_allclose(dist[:, 0], np.linalg.norm(x - y[want], axis=1), rtol=1e-10)
    # a prebuilt tree gives the same answers as the array it was built on
    np.testing.assert_array_equal(nearest_rows(x, cKDTree(y)), want)


def test_bad_arguments_name_the_cause():
    x, y = np.zeros((4, 3)), np.ones((5, 3))
    with pytest.raises(ValueError, match=r"k must lie in \[1, 5\]"):
        nearest_rows(x, y, k=6)
    with pytest.raises(ValueError, match="differ in dimension"):
        nearest_rows(x, np.ones((5, 2)))
    with pytest.raises(ValueError, match="method must be"):
        nearest_rows(x, y, method="ball")
    with pytest.raises(ValueError, match="k-d tree reference"):
        nearest_rows(x, cKDTree(y), method="brute")
    with pytest.raises(ValueError, match="row constant"):
        nearest_rows(x, y, method="brute", return_distance=True, row_constant=False)


def test_eval_nearest_neighbours_is_the_kernel_on_normalised_descriptors():
    from torch_awft.eval.matching import nearest_neighbours, normalize_descriptors

    rng = np.random.default_rng(7)
    x, y = np.round(rng.random((120, 6)) * 3), np.round(rng.random((90, 6)) * 3)  # many ties
    q = rng.integers(0, 120, 40)
    got = nearest_neighbours(x, y, k=3, queries=q, chunk_size=11, return_distance=True)
    want = nearest_rows(normalize_descriptors(x)[q], normalize_descriptors(y), k=3,
                        method="brute", dtype=np.float64, return_distance=True)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
