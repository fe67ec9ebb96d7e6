"""Bit-for-bit fingerprint of the library's outputs, to prove a refactor changed nothing.

Computes, through the public facade only (so that any revision of the package can run it):

* the bases of FAUST ``tr_reg_090`` (9 paper operators, K = 200, float64, no cache): mass,
  eigenvalues and eigenvectors;
* the ``paper-awft`` descriptor of the same mesh (aligned and reference frames) and the
  ``hks`` / ``wks`` baselines;
* the bases and ``paper-awft80`` descriptor of one synthetic human (no data needed);
* optionally (``--parity``) the parity report's text (``benchmarks/parity_report.py``).

and prints one SHA-256 per array.  ``--against REV`` also runs the *same* script in a temporary
``git worktree`` of REV and reports every entry that differs::

    OMP_NUM_THREADS=1 python benchmarks/fingerprint.py --against 6e525fd [--parity]

Exit status 0 when every fingerprint matches (or without ``--against``), 1 otherwise.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _digest(a) -> str:
    a = np.ascontiguousarray(np.asarray(a))
    return hashlib.sha256(a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()).hexdigest()


def _bases_entries(prefix: str, b) -> dict[str, str]:
    return {f"{prefix}.mass": _digest(b.mass), f"{prefix}.evals": _digest(b.evals),
            f"{prefix}.evecs": _digest(b.evecs)}


def fingerprints(parity: bool, reference: Path | None = None) -> dict[str, str]:
    import torch_awft

    out: dict[str, str] = {}
    data = os.environ.get("AWFT_DATA_ROOT")
    mesh_path = Path(data or "/nonexistent") / "MPI-FAUST/training/registrations/tr_reg_090.ply"
    if mesh_path.is_file():
        mesh = torch_awft.load_mesh(mesh_path)
        bases = torch_awft.precompute(mesh, k=200)
        out.update(_bases_entries("faust090.bases", bases))
        for preset in ("paper-awft", "hks", "wks"):
            desc, _ = torch_awft.compute_descriptor(mesh, preset, bases=bases)
            out[f"faust090.{preset}"] = _digest(desc)
        desc, _ = torch_awft.compute_descriptor(mesh, "paper-awft", frames="reference")
        out["faust090.paper-awft.reference"] = _digest(desc)
    human = torch_awft.SyntheticHumans(n_subjects=1, n_poses=1, seed=0)[0].mesh
    hb = torch_awft.precompute(human, k=60)
    out.update(_bases_entries("synthetic.bases", hb))
    try:
        desc, _ = torch_awft.compute_descriptor(human, "paper-awft80", bases=hb)
    except torch_awft.errors.TorchAWFTError:  # a revision whose preset needs more than k=60
        desc, _ = torch_awft.compute_descriptor(human, "paper-awft80")
    out["synthetic.paper-awft80"] = _digest(desc)
    if parity:
        if reference is None or not reference.is_dir():
            raise SystemExit(f"--parity: no reference outputs at {reference} (give --reference)")
        res = subprocess.run([sys.executable, str(Path(__file__).with_name("parity_report.py")),
                              "--reference", str(reference)], capture_output=True, text=True)
        table = "\n".join(line for line in res.stdout.splitlines() if line.startswith("|"))
        if res.returncode or not table:
            raise SystemExit(f"--parity: the parity report failed:\n{res.stderr[-2000:]}")
        out["parity_report.table"] = hashlib.sha256(table.encode()).hexdigest()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", help="git revision to compare with (run in a temporary worktree)")
    p.add_argument("--parity", action="store_true", help="also fingerprint the parity report")
    p.add_argument("--json", action="store_true", help="print the fingerprints as JSON only")
    p.add_argument("--reference", type=Path, default=ROOT.parent / "shared" / "reference",
                   help="the authors' reference outputs for --parity (default: ../shared/reference"
                        " beside this checkout; passed on to the other revision's run)")
    args = p.parse_args(argv)
    args.reference = args.reference.resolve()
    mine = fingerprints(args.parity, args.reference)
    if args.json:
        print(json.dumps(mine))
        return 0
    if not args.against:
        for k, v in mine.items():
            print(f"{k:36s} {v[:16]}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(wt),
                        args.against], check=True)
        try:
            # the script of *this* revision, run against the package of the other one
            (wt / "benchmarks").mkdir(exist_ok=True)
            script = wt / "benchmarks" / "_fingerprint_probe.py"
            script.write_text(Path(__file__).read_text())
            env = {**os.environ, "PYTHONPATH": str(wt)}
            cmd = [sys.executable, str(script), "--json", "--reference", str(args.reference)]
            cmd += ["--parity"] if args.parity else []
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=wt)
            if res.returncode:
                print(res.stderr, file=sys.stderr)
                return 1
            theirs = json.loads(res.stdout.strip().splitlines()[-1])
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)])
    bad = 0
    for k in sorted(set(mine) | set(theirs)):
        same = mine.get(k) == theirs.get(k)
        bad += not same
        print(f"{'same' if same else 'DIFFERENT':9s} {k}")
    print(f"{len(mine) - bad} of {len(set(mine) | set(theirs))} identical to {args.against}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
