"""Test folders for the generalisation table of the deep functional-map models (README).

Writes two :class:`torch_awft.data.MeshFolder` folders with ``.vts`` / ``.sym.vts`` ground
truth, every shape put in the FAUST_r convention the shipped models were trained in (each shape
rescaled on its own so that its height, the y extent, is 1, its minimum corner moved to the
origin; FAUST_r is exactly the registrations so rescaled, then remeshed):

``faust_reg/``
    The MPI-FAUST registrations 80–99 (the SMPL template connectivity, 6,890 vertices, against
    FAUST_r's own 5k LRVD meshes): ``.vts`` = every vertex (the identity ground truth),
    ``.sym.vts`` = the template's left-right symmetry map
    (:func:`torch_awft.data.faust.faust_symmetry_map`, fitted on the training shapes 0–79).
``synthetic/``
    :class:`torch_awft.data.SyntheticHumans` with ``seed=1`` (the demo's evaluation seed:
    3 subjects × 4 poses, resolution 2, 2,402 vertices): ``.vts`` = identity, ``.sym.vts`` =
    the exact mirror permutation.

The FAUST meshes are licensed data: write outside the repository ::

    python benchmarks/generalisation_sets.py --data-root $AWFT_DATA_ROOT --cache /work/cache \\
        --out /work/scratch/generalisation
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def _write(folder: Path, name: str, v: np.ndarray, f: np.ndarray, sym: np.ndarray) -> None:
    import trimesh

    v = np.asarray(v, np.float64)
    v = (v - v.min(0)) / (v[:, 1].max() - v[:, 1].min())  # the FAUST_r convention
    trimesh.Trimesh(v.astype(np.float32), np.asarray(f), process=False).export(
        folder / f"{name}.ply")
    np.savetxt(folder / "corres" / f"{name}.vts", np.arange(1, len(v) + 1), fmt="%d")
    np.savetxt(folder / "corres" / f"{name}.sym.vts", np.asarray(sym) + 1, fmt="%d")


def main() -> None:
    from torch_awft.data import FaustRegistrations, SyntheticHumans

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root")
    ap.add_argument("--cache", help="bases cache folder (also keeps the FAUST symmetry map)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    for sub in ("faust_reg", "synthetic"):
        (out / sub / "corres").mkdir(parents=True, exist_ok=True)
    regs = FaustRegistrations(args.data_root, split="test", cache=args.cache)
    for s in regs:
        _write(out / "faust_reg", s.name, s.mesh.vertices, s.mesh.faces, s.sym)
    synth = SyntheticHumans(seed=1)
    for s in synth:
        _write(out / "synthetic", s.name, s.mesh.vertices, s.mesh.faces, s.sym)
    print(f"{len(regs)} registrations, {len(synth)} synthetic humans -> {out}")


if __name__ == "__main__":
    main()
