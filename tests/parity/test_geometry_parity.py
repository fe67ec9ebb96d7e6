"""Mass, W, curvature and frames against the authors' code (spec §14.4 tolerances)."""

from __future__ import annotations

import numpy as np
import pytest

from torch_awft.geometry.curvature import principal_curvature
from torch_awft.geometry.frames import face_directions, face_frames
from torch_awft.geometry.laplacian import anisotropic_stiffness, cotangent_stiffness, lumped_mass

ANISO = [(a, t) for a in (100, 300) for t in (45, 90, 135, 180)]

SIX = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def _six(t):
    return np.stack([t[:, a, b] for a, b in SIX], axis=1)


def _relmax(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_mass(ref):
    m = ref["mesh"]
    assert _relmax(lumped_mass(m["vertices"], m["faces_alb"]), ref["operators"]["mass"]) < 1e-12


def test_isotropic_stiffness(ref):
    m = ref["mesh"]
    w = cotangent_stiffness(m["vertices"], m["faces_alb"])
    w_ref = ref.stiffness("W_iso")
    assert abs(w - w_ref).max() / abs(w_ref).max() < 1e-12


@pytest.mark.parametrize("faces_key", ["faces", "faces_alb"])
def test_curvature(ref, faces_key):
    m, c = ref["mesh"], ref["curvature"]
    suffix = "_alb" if faces_key == "faces_alb" else ""
    if suffix and f"Cmin{suffix}" not in c:
        suffix = ""  # FAUST: raw faces are the operator faces
    pc = principal_curvature(m["vertices"], m[faces_key], smoothing=10, mode="reference")
    assert _relmax(_six(pc.tensor_unsmoothed), c[f"tensor_unsmoothed{suffix}"]) < 1e-12
    assert _relmax(_six(pc.tensor), c[f"tensor_smoothed{suffix}"]) < 1e-12
    assert np.abs(pc.eigenvalues.T - c[f"eig_sorted_by_abs{suffix}"]).max() < 1e-12
    for mine, key in [(pc.kmin, "Cmin"), (pc.kmax, "Cmax"), (pc.mean, "Cmean"),
                      (pc.gaussian, "Cgauss")]:
        assert np.abs(mine - c[key + suffix]).max() < 1e-12, key
    for mine, key in [(pc.umin, "Umin"), (pc.umax, "Umax"), (pc.normal, "Normal")]:
        assert np.abs(mine - c[key + suffix].T).max() < 1e-10, key  # signs included
    np.testing.assert_array_equal(np.flatnonzero(pc.swapped), c[f"swapped_vertices{suffix}"])


def test_robust_curvature_values_match_on_oriented_faces(ref):
    m = ref["mesh"]
    a = principal_curvature(m["vertices"], m["faces_alb"], mode="reference")
    b = principal_curvature(m["vertices"], m["faces_alb"], mode="robust")
    assert np.abs(a.kmin - b.kmin).max() < 1e-12 and np.abs(a.kmax - b.kmax).max() < 1e-12
    # directions agree up to sign where the principal values are distinct
    distinct = np.abs(a.kmax - a.kmin) > 1e-6
    dots = np.abs((a.umax * b.umax).sum(1))[distinct]
    assert dots.min() > 1 - 1e-8


def test_face_frames(ref):
    m, c = ref["mesh"], ref["curvature"]
    v, f = m["vertices"], m["faces_alb"]
    pc = principal_curvature(v, f, mode="reference")
    d = face_directions(v, f, pc, "reference")
    assert np.abs(d - c["face_Vmax"]).max() < 1e-10
    for deg in (0, 45):
        fr = face_frames(v, f, pc, np.deg2rad(deg), "reference", d)
        assert np.abs(fr.umin - c[f"face_Umin_t{deg}"]).max() < 1e-10
        assert np.abs(fr.umax - c[f"face_Umax_t{deg}"]).max() < 1e-10
        assert np.abs(fr.normal - c["face_normal"]).max() < 1e-12


@pytest.mark.parametrize("alpha,deg", ANISO)
def test_anisotropic_stiffness(ref, alpha, deg):
    m = ref["mesh"]
    v, f = m["vertices"], m["faces_alb"]
    pc = principal_curvature(v, f, mode="reference")
    fr = face_frames(v, f, pc, np.deg2rad(deg), "reference")
    w = anisotropic_stiffness(v, f, fr, alpha)
    w_ref = ref.stiffness(f"W_a{alpha}_t{deg}")
    assert abs(w - w_ref).max() / abs(w_ref).max() < 1e-10
