"""Data-free properties of curvature, frames and the (an)isotropic stiffness matrices."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import trimesh

from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.frames import face_frames
from torch_awft.geometry.laplacian import anisotropic_stiffness, cotangent_stiffness, lumped_mass


def bumpy_ellipsoid(subdivisions: int = 3):
    """A closed, outward-oriented, asymmetric surface with distinct principal curvatures."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.array([1.0, 0.7, 0.5])
    v = v * (1 + 0.1 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return v, np.asarray(s.faces, np.int64)


def aniso(v, f, alpha, theta, frames="aligned", mode="robust"):
    pc = principal_curvature(v, f, mode=mode)
    return anisotropic_stiffness(v, f, face_frames(v, f, pc, theta, frames), alpha)


@pytest.fixture(scope="module")
def shape():
    return bumpy_ellipsoid()


def test_mass_sums_to_area(shape):
    v, f = shape
    assert np.isclose(lumped_mass(v, f).sum(), trimesh.Trimesh(v, f, process=False).area)


def test_cotangent_matches_textbook_weights():
    # right isosceles triangle pair forming a unit square: diagonal has cot(90°) = 0
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    w = cotangent_stiffness(v, f).toarray()
    assert w[0, 2] == pytest.approx(0.0, abs=1e-15)  # diagonal edge: two right angles
    assert w[0, 1] == pytest.approx(0.5 * 1.0)  # one 45° angle: ½ cot 45°
    np.testing.assert_allclose(w.sum(1), 0, atol=1e-15)


@pytest.mark.parametrize("alpha,deg", [(0, 0), (10, 30), (100, 45), (300, 90)])
def test_stiffness_symmetric_zero_rowsum_nsd(shape, alpha, deg):
    v, f = shape
    w = aniso(v, f, alpha, np.deg2rad(deg))
    assert abs(w - w.T).max() == 0.0
    assert np.abs(w.sum(axis=1)).max() < 1e-12 * abs(w).max()
    assert (w.diagonal() < 0).all()
    top = scipy.linalg.eigvalsh(w.toarray())[-1]
    assert top < 1e-10 * abs(w).max()


def test_alpha_zero_is_cotangent(shape):
    v, f = shape
    w0 = aniso(v, f, 0.0, 0.7)
    assert abs(w0 - cotangent_stiffness(v, f)).max() < 1e-12 * abs(w0).max()


@pytest.mark.parametrize("frames,mode", [("aligned", "robust"), ("reference", "reference")])
def test_theta_plus_pi_is_the_same_operator(shape, frames, mode):
    v, f = shape
    for deg in (0, 45, 90):
        a = aniso(v, f, 100, np.deg2rad(deg), frames, mode)
        b = aniso(v, f, 100, np.deg2rad(deg + 180), frames, mode)
        assert abs(a - b).max() < 1e-12 * abs(a).max()


def test_anisotropy_changes_the_operator(shape):
    v, f = shape
    a, b = aniso(v, f, 100, 0.0), aniso(v, f, 100, np.pi / 2)
    assert abs(a - b).max() > 1e-3 * abs(a).max()


def test_vertex_permutation_equivariance(shape):
    v, f = shape
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(v))  # new vertex i is old vertex perm[i]
    inv = np.argsort(perm)
    v2, f2 = v[perm], inv[f][rng.permutation(len(f))]
    for alpha, deg in [(0, 0), (100, 45)]:
        w = aniso(v, f, alpha, np.deg2rad(deg)).toarray()
        w2 = aniso(v2, f2, alpha, np.deg2rad(deg)).toarray()
        np.testing.assert_allclose(w2, w[np.ix_(perm, perm)], atol=1e-12 * abs(w).max())
    np.testing.assert_allclose(lumped_mass(v2, f2), lumped_mass(v, f)[perm], rtol=1e-13)


def test_cyclic_rotation_of_faces_changes_nothing(shape):
    v, f = shape
    w = aniso(v, f, 300, np.deg2rad(45))
    w2 = aniso(v, np.roll(f, 1, axis=1), 300, np.deg2rad(45))
    assert abs(w - w2).max() < 1e-11 * abs(w).max()


def test_rigid_motion_and_scale_invariance(shape):
    v, f = shape
    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # proper rotation
    moved = 2.5 * v @ q.T + np.array([3.0, -1.0, 0.5])
    w = aniso(v, f, 100, np.deg2rad(45))
    w2 = aniso(moved, f, 100, np.deg2rad(45))
    # cotangent-type weights are scale-free; the curvature values are dimensionless
    assert abs(w - w2).max() < 1e-10 * abs(w).max()
    np.testing.assert_allclose(lumped_mass(moved, f), 6.25 * lumped_mass(v, f), rtol=1e-12)


def test_mirroring_swaps_45_and_135(shape):
    v, f = shape
    mirrored = v * np.array([-1.0, 1.0, 1.0])
    f_mirrored = f[:, ::-1]  # keep the surface outward-oriented
    w45 = aniso(mirrored, f_mirrored, 100, np.deg2rad(45))
    w135 = aniso(v, f, 100, np.deg2rad(135))
    w45_orig = aniso(v, f, 100, np.deg2rad(45))
    assert abs(w45 - w135).max() < 1e-10 * abs(w45).max()
    assert abs(w45 - w45_orig).max() > 1e-3 * abs(w45).max()


def test_sphere_curvature_is_umbilic_and_convex():
    s = trimesh.creation.icosphere(subdivisions=4, radius=3.0)
    pc = principal_curvature(s.vertices, s.faces, mode="robust")
    assert (pc.kmin > 0).all() and (pc.kmax > 0).all()  # convex, outward
    # the estimator has no area normalisation, so the icosphere's uneven edges show (~12%)
    assert np.ptp(pc.mean) / pc.mean.mean() < 0.15
    assert np.abs(pc.kmax - pc.kmin).max() < 0.05 * pc.mean.mean()
    # dimensionless: the same for another radius
    s2 = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    pc2 = principal_curvature(s2.vertices, s2.faces, mode="robust")
    np.testing.assert_allclose(pc2.kmin, pc.kmin, atol=1e-12)


def test_cylinder_principal_directions():
    c = trimesh.creation.cylinder(radius=1.0, height=6.0, sections=48)
    c = c.subdivide().subdivide()
    pc = principal_curvature(c.vertices, c.faces, mode="robust")
    side = np.abs(c.vertices[:, 2]) < 1.5  # away from the caps
    # max curvature runs around the circumference (⊥ axis), min along the axis
    assert np.median(np.abs(pc.umax[side, 2])) < 0.05
    assert np.median(np.abs(pc.umin[side, 2])) > 0.95
    # diagonal edges bias the unweighted edge average: kmin ≈ 0.44 kmax here, not 0
    assert np.median(pc.kmax[side]) > 2 * np.median(np.abs(pc.kmin[side]))


def test_reference_and_aligned_frames_agree_where_signs_agree(shape):
    v, f = shape
    pc = principal_curvature(v, f, mode="reference")
    ref = face_frames(v, f, pc, 0.0, "reference")
    ali = face_frames(v, f, pc, 0.0, "aligned")
    u = pc.umax[f]
    flip = (np.cross(pc.umin, pc.umax) * pc.normal).sum(1) < 0
    u = np.where(flip[f][..., None], -u, u)
    coherent = ((u[:, 0] * u[:, 1]).sum(1) > 0.9) & ((u[:, 0] * u[:, 2]).sum(1) > 0.9)
    assert coherent.mean() > 0.3
    dots = np.abs((ref.umax * ali.umax).sum(1))[coherent]
    assert np.median(dots) > 0.999
