"""Scale invariance of the geometry (issue #15 item 4): every tolerance is relative to the
mesh's own size, so a ×1e-6 or ×1e6 copy of a mesh gets the same descriptors.

Before the fix the face normals were normalised only above an absolute epsilon, so at ×1e-6 of
a centimetre-sized mesh every face kept an unnormalised, tiny normal and the curvature-driven
descriptors changed completely (relative L2 0.1 - 1.0 here, 0.31 on PSB 125).
"""

from __future__ import annotations

import numpy as np
import pytest

from torch_awft import load_mesh
from torch_awft.geometry.normals import face_normals, length_scale
from torch_awft.nn.descriptors import PRESETS, compute_descriptor

SCALES = (1e-6, 1.0, 1e6)
#: the authors' HKS/WKS input functions (``paper-wft``) keep their absolute 1e-6 eigenvalue
#: floor and a log divided by 1.02 (spec §9.3, reproduced on purpose): not scale-invariant
NOT_INVARIANT_FUNCTIONS = ("HKS", "WKS")


@pytest.fixture(scope="module")
def mesh(meshes):
    """A 2 cm bumpy torus (224 vertices, generic eigenspaces)."""
    return meshes.bumpy_torus(size=0.01)


def _normalised(d: np.ndarray) -> np.ndarray:
    """Columns to unit L2 norm and a fixed sign (scale-equivariant presets change by a factor
    per column; eigenvector signs are the solver's)."""
    n = np.linalg.norm(d, axis=0)
    d = d / np.where(n > 0, n, 1.0)
    s = np.sign(d[np.argmax(np.abs(d), axis=0), np.arange(d.shape[1])])
    return d * np.where(s == 0, 1.0, s)


def test_face_normals_are_unit_at_any_scale():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    for s in SCALES:
        n = face_normals(v * s, np.array([[0, 1, 2]]))
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-12)
    # a degenerate (collinear) face still gets no NaN
    n = face_normals(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]) * 1e-6, np.array([[0, 1, 2]]))
    assert np.all(np.isfinite(n))
    assert length_scale(v * 1e-6) == pytest.approx(np.sqrt(2) * 1e-6)


@pytest.fixture(scope="module")
def descriptors(mesh):
    v, f = mesh
    return {p: {s: compute_descriptor(load_mesh(v * s, f), p) for s in SCALES}
            for p in sorted(PRESETS)}


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_every_preset_is_scale_invariant(descriptors, preset, scale):
    ref, names = descriptors[preset][1.0]
    d, _ = descriptors[preset][scale]
    keep = [i for i, nm in enumerate(names)
            if nm.split("|")[2 if nm.count("|") >= 2 else -1] not in NOT_INVARIANT_FUNCTIONS]
    assert keep, preset
    a, b = _normalised(ref[:, keep]), _normalised(d[:, keep])
    err = np.linalg.norm(a - b) / np.linalg.norm(a)
    assert err < 1e-8, f"{preset} at x{scale:g}: relative L2 {err:.2e}"
