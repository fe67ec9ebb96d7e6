"""Fixtures for the parity tests against the authors' reference outputs (spec §14.3)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

# ``../shared/reference`` beside the project, or $AWFT_REFERENCE_ROOT (e.g. from a worktree)
REFERENCE = Path(os.environ.get("AWFT_REFERENCE_ROOT")
                 or Path(__file__).resolve().parents[3] / "shared" / "reference")
CASES = ["faust_tr_reg_090", "horse"]
ANISO = [(a, t) for a in (100, 300) for t in (45, 90, 135, 180)]


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/parity" in str(item.fspath).replace("\\", "/"):
            item.add_marker(pytest.mark.parity)


class Reference:
    """Lazy access to ``shared/reference/<case>/*.npz``."""

    def __init__(self, case: str) -> None:
        self.case = case
        self.folder = REFERENCE / case
        self._files: dict[str, dict] = {}

    def __getitem__(self, name: str) -> dict:
        if name not in self._files:
            with np.load(self.folder / f"{name}.npz", allow_pickle=False) as z:
                self._files[name] = {k: z[k] for k in z.files}
        return self._files[name]

    def stiffness(self, name: str) -> sp.csr_matrix:
        o = self["operators"]
        n = o["mass"].shape[0]
        return sp.coo_matrix(
            (o[f"{name}_vals"], (o[f"{name}_rows"], o[f"{name}_cols"])), shape=(n, n)
        ).tocsr()


@pytest.fixture(scope="session", params=CASES)
def ref(request) -> Reference:
    if not (REFERENCE / request.param / "mesh.npz").exists():
        pytest.skip(f"reference outputs not found at {REFERENCE / request.param} "
                    "(needs ../shared/reference beside the project)")
    return Reference(request.param)
