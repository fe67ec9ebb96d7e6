"""The untrained AWFT/WFT descriptors against the authors' compute_AWFTdesc / compute_WFTdesc.

Tolerances of spec §14.4: relative L2 per channel ≤ 1e-4 and max abs ≤ 1e-5.  The whole
pipeline runs from the raw reference mesh: orientation repair, curvature, reference frames,
operators, eigenpairs, input functions and the transform.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from torch_awft import load_mesh
from torch_awft.geometry.precompute import precompute
from torch_awft.nn.descriptors import compute_descriptor, preset_config


@pytest.fixture(scope="module")
def pipeline(ref, tmp_path_factory):
    m = ref["mesh"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the horse's orientation repair warns
        mesh = load_mesh(m["vertices"], m["faces"], source=ref.case)
    cache = tmp_path_factory.mktemp(f"cache_{ref.case}")
    # float64 cache entry, so that the CLI test below is served the same bases
    cfg = preset_config("paper-awft", frames="reference").replace(cache_dtype="float64")
    bases = precompute(mesh, config=cfg, cache=cache)
    return mesh, bases, cache


@pytest.mark.parametrize("preset,key", [("paper-awft", "AWFT"), ("paper-wft", "WFT")])
def test_descriptor_matches_authors(ref, pipeline, preset, key):
    mesh, bases, _ = pipeline
    desc, names = compute_descriptor(mesh, preset, frames="reference", bases=bases)
    expected = ref["descriptors"][key].astype(np.float64)
    labels = json.loads(str(ref["descriptors"][f"{key}_labels_json"]))
    assert desc.shape == expected.shape and len(names) == len(labels)
    for name, label in zip(names, labels, strict=True):  # same channel order as the authors
        assert f"tau={label['tau']:g}" in name and label["function"] in name
    rel = np.linalg.norm(desc - expected, axis=0) / np.linalg.norm(expected, axis=0)
    assert rel.max() < 1e-4, f"worst channel {rel.argmax()} ({names[rel.argmax()]}): {rel.max()}"
    assert np.abs(desc - expected).max() < 1e-5


def test_aligned_frames_differ_only_on_anisotropic_channels(ref, pipeline):
    if ref.case == "horse":
        pytest.skip("horse: robust curvature also fixes the authors' mispaired ShapeIndex (§3)")
    mesh, _, _ = pipeline
    desc, names = compute_descriptor(mesh, "paper-awft", frames="aligned")
    expected = ref["descriptors"]["AWFT"].astype(np.float64)
    rel = np.linalg.norm(desc - expected, axis=0) / np.linalg.norm(expected, axis=0)
    iso = np.array(["|iso|" in n for n in names])
    assert rel[iso].max() < 1e-4  # isotropic channels do not depend on the frames
    assert np.median(rel[~iso]) > 1e-3  # the authors' sign-dependent frames are not reproduced


def test_cli_describe_reproduces_compute_awftdesc(ref, pipeline, tmp_path):
    """``torch-awft describe MESH --preset paper-awft --frames reference`` on a .mat shape."""
    import scipy.io

    from torch_awft.cli.main import main

    _, _, cache = pipeline
    m = ref["mesh"]
    v = m["vertices"]
    path = tmp_path / f"{ref.case}.mat"
    scipy.io.savemat(path, {"X": v[:, :1], "Y": v[:, 1:2], "Z": v[:, 2:], "TRIV": m["faces"] + 1.0})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["-q", "describe", str(path), "--preset", "paper-awft", "--frames",
                   "reference", "--cache", str(cache), "--out", str(tmp_path / "out")])
    assert rc == 0
    desc = np.load(tmp_path / "out" / f"{ref.case}.npy")
    meta = json.loads((tmp_path / "out" / f"{ref.case}.json").read_text())
    expected = ref["descriptors"]["AWFT"].astype(np.float64)
    rel = np.linalg.norm(desc - expected, axis=0) / np.linalg.norm(expected, axis=0)
    assert rel.max() < 1e-4 and np.abs(desc - expected).max() < 1e-5
    assert len(meta["channels"]) == 100
