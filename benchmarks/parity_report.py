"""Parity with the authors' code: recompute the README's "Faithfulness" table.

For each reference case (``../shared/reference/<case>/*.npz``, spec §14.3) this runs the
library from the raw reference mesh in float64 and compares with the authors' outputs the way
the parity tests do (``tests/parity/``, the parity parts of ``tests/test_eigen.py`` and
``tests/test_functions.py``):

* mass, W (isotropic and the 8 anisotropic operators), curvature and face frames on the
  reference's repaired faces ``faces_alb`` (as the geometry parity tests: this isolates §6–§7
  from the orientation repair of §3, spec §14.1 item 3); curvature also on the raw faces;
* one :func:`torch_awft.precompute` per case (preset ``paper-awft``, ``frames="reference"``,
  K = 200, float64, no cache) on :func:`torch_awft.load_mesh` of the raw faces → eigenvalues of
  the 9 operators, the input functions (isotropic basis, reference-mode curvature on the raw
  faces, as ``compute_descriptor`` uses them) and the ``paper-awft`` / ``paper-wft``
  descriptors.

Each cell is the achieved maximum error in the README's measure; the last column is PASS when
every value is below its tolerance (spec §14.4) in every case shown and the side checks the
tests also make hold (swapped-vertex sets, λ₁ ≈ 0, eigenvector subspaces, channel order).

    OMP_NUM_THREADS=1 python benchmarks/parity_report.py [--cases horse] [--out parity.md] [--json]
        [--eigen-method eigsh]

The eigen-solver is the library's default (``auto``: ``fast`` on both cases); ``eigsh`` is
slower and lands closer to the reference on the eigenvalues (both within tolerance).

Exit status 0 when every row passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

import torch_awft
from torch_awft import load_mesh, precompute, principal_curvature
from torch_awft._atomic import atomic_write
from torch_awft.geometry import functions as fn
from torch_awft.geometry.bases import parse_operator_label
from torch_awft.geometry.frames import face_directions, face_frames
from torch_awft.geometry.laplacian import anisotropic_stiffness, cotangent_stiffness, lumped_mass
from torch_awft.nn.descriptors import compute_descriptor, preset_config

log = logging.getLogger("parity_report")

DEFAULT_REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"
CASES = ["faust_tr_reg_090", "horse"]
CASE_LABELS = {"faust_tr_reg_090": "FAUST tr_reg_090", "horse": "horse (inconsistent orientation)"}
ANISO = [(a, t) for a in (100, 300) for t in (45, 90, 135, 180)]
EIGEN_NAMES = ["iso"] + [f"a{a}_t{t}" for a, t in ANISO]
SIX = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]  # the reference's xx,xy,xz,yy,yz,zz
WFT_FUNCTIONS = ["geovec1", "geovec3", "geovec4", "geovec5", "geovec6", "Constant", "Fiedler",
                 "ShapeIndex", "HKS", "WKS"]

#: (key, quantity as in the README, tolerances of spec §14.4, separator between values)
ROWS: list[tuple[str, str, tuple[float, ...], str]] = [
    ("mass", "mass (rel. max)", (1e-12,), " / "),
    ("stiffness", "W isotropic / 8 anisotropic (max abs / max\\|W\\|)", (1e-12, 1e-10), " / "),
    ("curvature", "curvature values, directions with signs, frames", (1e-12, 1e-10), ", "),
    ("eigenvalues", "eigenvalues k ≥ 2, 9 operators (rel.)", (1e-9,), " / "),
    ("functions", "input functions (geovec, HKS, WKS, ShapeIndex, Fiedler; rel. L2)", (1e-9,),
     " / "),
    ("awft", "AWFT descriptor, 100 channels (rel. L2 / max abs)", (1e-4, 1e-5), " / "),
    ("wft", "WFT descriptor, 50 channels (rel. L2 / max abs)", (1e-4, 1e-5), " / "),
]
TOLERANCES = {key: tol for key, _, tol, _ in ROWS}


# --------------------------------------------------------------------------------------------
# comparison measures (copied from the parity tests)
# --------------------------------------------------------------------------------------------


def rel_max(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| / max |b|."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def max_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max())


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    """‖a − b‖₂ / ‖b‖₂ over all entries."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def sparse_rel_max(a: sp.spmatrix, b: sp.spmatrix) -> float:
    """max |A − B| / max |B| for sparse matrices (values, not patterns, spec §14.3)."""
    return float(abs(a - b).max() / abs(b).max())


def six(tensors: np.ndarray) -> np.ndarray:
    """(N, 3, 3) symmetric tensors → (N, 6) upper-triangle components."""
    return np.stack([tensors[:, a, b] for a, b in SIX], axis=1)


def cyclic_canonical(faces: np.ndarray) -> np.ndarray:
    """(F, 3) faces rotated cyclically so that the smallest index comes first."""
    shift = np.argmin(faces, axis=1)
    cols = (shift[:, None] + np.arange(3)[None, :]) % 3
    return np.take_along_axis(faces, cols, axis=1)


def eigenspace_min_singular(lam_ref: np.ndarray, phi: np.ndarray, mass: np.ndarray,
                            phi_ref: np.ndarray) -> float:
    """Smallest singular value of G = Φᵀ A Φ_ref over the reference's eigenvalue clusters.

    Sign- and basis-invariant eigenvector agreement (spec §14.3), as ``tests/test_eigen.py``.
    """
    g = phi.T @ (mass[:, None] * phi_ref)  # (K, 30)
    breaks = np.flatnonzero(np.diff(lam_ref) > 1e-4 * lam_ref[1:]) + 1
    worst = math.inf
    for idx in np.split(np.arange(len(lam_ref)), breaks):
        cols = idx[idx < phi_ref.shape[1]]
        if cols.size:
            worst = min(worst, float(np.linalg.svd(g[np.ix_(idx, cols)], compute_uv=False).min()))
    return worst


# --------------------------------------------------------------------------------------------
# one case
# --------------------------------------------------------------------------------------------


def load_reference(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """The case's ``.npz`` files as ``{file stem: {key: array}}``."""
    out = {}
    for name in ("mesh", "operators", "eigen", "curvature", "functions", "descriptors"):
        with np.load(folder / f"{name}.npz", allow_pickle=False) as z:
            out[name] = {k: z[k] for k in z.files}
    return out


def reference_stiffness(ref: dict, name: str) -> sp.csr_matrix:
    o = ref["operators"]
    n = o["mass"].shape[0]
    return sp.coo_matrix(
        (o[f"{name}_vals"], (o[f"{name}_rows"], o[f"{name}_cols"])), shape=(n, n)
    ).tocsr()


def _row(values: Sequence[float], detail: dict[str, Any], key: str,
         checks: dict[str, bool] | None = None) -> dict[str, Any]:
    tol = TOLERANCES[key]
    checks = checks or {}
    passed = all(v < t for v, t in zip(values, tol, strict=True)) and all(checks.values())
    return {"values": [float(v) for v in values], "tolerances": list(tol), "pass": passed,
            "checks": checks, "detail": detail}


def geometry_rows(ref: dict) -> dict[str, dict[str, Any]]:
    """Mass, W and curvature/frames rows on the reference's faces (as tests/parity)."""
    m, c = ref["mesh"], ref["curvature"]
    v, f_alb = m["vertices"], m["faces_alb"]
    rows = {"mass": _row([rel_max(lumped_mass(v, f_alb), ref["operators"]["mass"])], {}, "mass")}

    w_iso = sparse_rel_max(cotangent_stiffness(v, f_alb), reference_stiffness(ref, "W_iso"))
    pc_alb = principal_curvature(v, f_alb, smoothing=10, mode="reference")
    directions = face_directions(v, f_alb, pc_alb, "reference")
    w_aniso = {}
    for alpha, deg in ANISO:
        fr = face_frames(v, f_alb, pc_alb, np.deg2rad(deg), "reference", directions)
        w = anisotropic_stiffness(v, f_alb, fr, alpha)
        name = f"W_a{alpha}_t{deg}"
        w_aniso[name] = sparse_rel_max(w, reference_stiffness(ref, name))
    rows["stiffness"] = _row([w_iso, max(w_aniso.values())], {"W_iso": w_iso, **w_aniso},
                             "stiffness")

    values: dict[str, float] = {}  # measured against 1e-12
    vectors: dict[str, float] = {}  # directions and frames, against 1e-10
    checks: dict[str, bool] = {}
    # raw faces (the input functions' curvature) and, where they differ, the repaired ones
    variants = [("faces", "")] + ([("faces_alb", "_alb")] if "Cmin_alb" in c else [])
    for faces_key, suffix in variants:
        pc = principal_curvature(v, m[faces_key], smoothing=10, mode="reference")
        tag = f"[{faces_key}]"
        values[f"tensor_unsmoothed{tag}"] = rel_max(six(pc.tensor_unsmoothed),
                                                     c[f"tensor_unsmoothed{suffix}"])
        values[f"tensor_smoothed{tag}"] = rel_max(six(pc.tensor), c[f"tensor_smoothed{suffix}"])
        values[f"eig_sorted_by_abs{tag}"] = max_abs(pc.eigenvalues.T,
                                                    c[f"eig_sorted_by_abs{suffix}"])
        for mine, key in [(pc.kmin, "Cmin"), (pc.kmax, "Cmax"), (pc.mean, "Cmean"),
                          (pc.gaussian, "Cgauss")]:
            values[f"{key}{tag}"] = max_abs(mine, c[key + suffix])
        for mine, key in [(pc.umin, "Umin"), (pc.umax, "Umax"), (pc.normal, "Normal")]:
            vectors[f"{key}{tag}"] = max_abs(mine, c[key + suffix].T)  # signs included
        checks[f"swapped_vertices{tag}"] = bool(np.array_equal(
            np.flatnonzero(pc.swapped), c[f"swapped_vertices{suffix}"]))
    vectors["face_Vmax"] = max_abs(directions, c["face_Vmax"])
    for deg in (0, 45):
        fr = face_frames(v, f_alb, pc_alb, np.deg2rad(deg), "reference", directions)
        vectors[f"face_Umin_t{deg}"] = max_abs(fr.umin, c[f"face_Umin_t{deg}"])
        vectors[f"face_Umax_t{deg}"] = max_abs(fr.umax, c[f"face_Umax_t{deg}"])
        values[f"face_normal_t{deg}"] = max_abs(fr.normal, c["face_normal"])
    rows["curvature"] = _row([max(values.values()), max(vectors.values())],
                             {**values, **vectors}, "curvature", checks)
    return rows


def pipeline_rows(ref: dict, case: str, eigen_method: str = "auto"
                  ) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Eigenvalue, input-function and descriptor rows from one precompute of the raw mesh."""
    m = ref["mesh"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the horse's orientation repair warns
        mesh = load_mesh(m["vertices"], m["faces"], source=case)
    info: dict[str, Any] = {
        "reoriented": bool(mesh.reoriented),
        # our repair (no cyclic rotations, spec §3) against calc_ALB's faces
        "faces_oriented_match_faces_alb_up_to_rotation": bool(np.array_equal(
            cyclic_canonical(mesh.faces_oriented), cyclic_canonical(m["faces_alb"]))),
    }
    t0 = time.perf_counter()
    config = preset_config("paper-awft", frames="reference").replace(eigen_method=eigen_method)
    bases = precompute(mesh, config=config)
    info["seconds_precompute"] = round(time.perf_counter() - t0, 2)
    rows: dict[str, dict[str, Any]] = {}

    e = ref["eigen"]
    rel: dict[str, float] = {}
    lam1: dict[str, float] = {}
    subspace: dict[str, float] = {}
    for name in EIGEN_NAMES:
        lam, phi = bases.basis(*parse_operator_label(name))
        lam_ref = e[f"evals_{name}"]
        rel[name] = float(np.max(np.abs(lam[1:] - lam_ref[1:]) / lam_ref[1:]))
        lam1[name] = float(lam[0])
        subspace[name] = eigenspace_min_singular(lam_ref, np.asarray(phi, np.float64),
                                                 bases.mass, e[f"evecs_{name}"].astype(np.float64))
    checks = {"lambda1_below_1e-10": max(abs(x) for x in lam1.values()) < 1e-10,
              "evecs_min_singular_ge_1-1e-6": min(subspace.values()) >= 1 - 1e-6,
              "faces_oriented_match_faces_alb_up_to_rotation":
                  info["faces_oriented_match_faces_alb_up_to_rotation"]}
    rows["eigenvalues"] = _row([max(rel.values())],
                               {"rel": rel, "lambda1": lam1, "evecs_min_singular": subspace},
                               "eigenvalues", checks)

    # input functions: isotropic basis, reference curvature on the raw faces (spec §9)
    lam, phi = bases.basis(0.0, 0.0)
    phi = np.asarray(phi, np.float64)
    pc = principal_curvature(mesh.vertices, mesh.faces, smoothing=10, mode="reference")
    names = [f"geovec{j}" for j in range(1, 7)] + ["HKS", "WKS", "ShapeIndex", "Fiedler",
                                                   "Cmean", "Cgauss"]
    f = fn.input_functions(names, evals=lam, evecs=phi, mass=bases.mass, kmin=pc.kmin,
                           kmax=pc.kmax, normals=pc.normal, vertices=mesh.vertices)
    r = ref["functions"]
    expected = [r["geovec"][:, j] for j in range(6)] + [r["HKS80"], r["WKS80"], r["ShapeIndex"],
                                                        r["Fiedler"], r["Cmean"], r["Cgauss"]]
    per_function = {}
    for q, (name, want) in enumerate(zip(names, expected, strict=True)):
        got = f[:, q] * (np.sign(f[:, q] @ want) if name == "Fiedler" else 1.0)
        per_function[name] = rel_l2(got, want)
    readme_set = [n for n in names if n not in ("Cmean", "Cgauss")]  # the README's row
    rows["functions"] = _row([max(per_function[n] for n in readme_set)], per_function,
                             "functions")

    for key, preset, ref_key in (("awft", "paper-awft", "AWFT"), ("wft", "paper-wft", "WFT")):
        t0 = time.perf_counter()
        desc, channel_names = compute_descriptor(mesh, preset, frames="reference", bases=bases)
        info[f"seconds_{key}"] = round(time.perf_counter() - t0, 2)
        want = ref["descriptors"][ref_key].astype(np.float64)
        labels = json.loads(str(ref["descriptors"][f"{ref_key}_labels_json"]))
        same_order = desc.shape == want.shape and len(channel_names) == len(labels) and all(
            f"tau={lab['tau']:g}" in n and lab["function"] in n
            for n, lab in zip(channel_names, labels, strict=False))
        if desc.shape != want.shape:
            rows[key] = _row([math.nan, math.nan], {"shape": list(desc.shape)}, key,
                             {"channel_order": False})
            continue
        rel_ch = np.linalg.norm(desc - want, axis=0) / np.linalg.norm(want, axis=0)
        worst = int(rel_ch.argmax())
        rows[key] = _row([float(rel_ch.max()), max_abs(desc, want)],
                         {"worst_channel": channel_names[worst],
                          "median_rel_l2": float(np.median(rel_ch))},
                         key, {"channel_order": same_order})
    return rows, info


def compute_case(folder: Path, case: str, eigen_method: str = "auto") -> dict[str, Any]:
    """All rows of one case: ``{"rows": {key: row}, "info": {...}}``."""
    t0 = time.perf_counter()
    ref = load_reference(folder)
    rows = geometry_rows(ref)
    more, info = pipeline_rows(ref, case, eigen_method)
    info["eigen_method"] = eigen_method
    rows.update(more)
    info["seconds_total"] = round(time.perf_counter() - t0, 2)
    log.info("%s: %.1f s", case, info["seconds_total"])
    return {"rows": rows, "info": info}


# --------------------------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------------------------


def _sci(x: float, digits: int) -> str:
    """1.5e-07 → '1.5e-7' (the README's style)."""
    if not math.isfinite(x):
        return str(x)
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown table: quantity | tolerance | one column per case | PASS/FAIL.

    ``results`` maps case name → ``{"rows": {row key: {"values": [...], "pass": bool,
    "checks": {name: bool}}}}`` as from :func:`compute_case`; rows missing in a case print "—".
    """
    cases = list(results)
    header = ["quantity", "tolerance"] + [CASE_LABELS.get(c, c) for c in cases] + ["PASS/FAIL"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key, label, tol, sep in ROWS:
        cells = [label, sep.join(_sci(t, 0) for t in tol)]
        failed = []
        for case in cases:
            row = results[case]["rows"].get(key)
            if row is None:
                cells.append("—")
                continue
            cells.append(sep.join(_sci(v, 1) for v in row["values"]))
            if not row["pass"]:
                bad = [n for n, ok in row.get("checks", {}).items() if not ok]
                failed.append(case + (f": {', '.join(bad)}" if bad else ""))
        cells.append("PASS" if not failed else "FAIL (" + "; ".join(failed) + ")")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def all_pass(results: dict[str, dict[str, Any]]) -> bool:
    return all(row["pass"] for r in results.values() for row in r["rows"].values())


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", type=Path, default=DEFAULT_REFERENCE,
                    help=f"folder with <case>/*.npz (default {DEFAULT_REFERENCE})")
    ap.add_argument("--cases", nargs="+", default=CASES, help=f"default: {' '.join(CASES)}")
    ap.add_argument("--out", type=Path, help="also write the Markdown table to this file")
    ap.add_argument("--json", action="store_true",
                    help="print the full results (per-component values, checks, timings) as "
                         "JSON instead of the table")
    ap.add_argument("--eigen-method", default="auto",
                    choices=["auto", "eigsh", "dense", "fast", "fast-v1"],
                    help="precompute's eigen-solver (default auto, as the library)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(message)s")
    missing = [c for c in args.cases if not (args.reference / c / "mesh.npz").is_file()]
    if missing:
        ap.error("reference outputs not found: "
                 + ", ".join(str(args.reference / c) for c in missing))

    results = {case: compute_case(args.reference / case, case, args.eigen_method)
               for case in args.cases}
    table = format_table(results)
    if args.out is not None:
        seconds = ", ".join(f"{c} {r['info']['seconds_total']:.0f} s" for c, r in results.items())
        note = (f"\n`benchmarks/parity_report.py`, torch_awft {torch_awft.__version__}, "
                f"reference {args.reference}, eigen_method {args.eigen_method}; {seconds}.\n")
        with atomic_write(args.out, "w") as fh:
            fh.write(table + note)
    if args.json:
        json.dump({"reference": str(args.reference), "results": results}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(table)
    return 0 if all_pass(results) else 1


if __name__ == "__main__":
    sys.exit(main())
