"""Peak memory of a command and all its child processes: the summed resident set size of the
process tree (the main process and, e.g., the eigen-solve workers), sampled every
``--interval`` seconds. ``/usr/bin/time -v`` reports the largest single process only, which
under-counts a ``--jobs 2`` run by the workers' working sets. Pages that processes share
count once per process (e.g. a forked child's copy-on-write memory), so the sum is an upper
bound; the package's workers start from a forkserver and share little with the main process.

Prints one JSON line on stderr when the command ends: ``wall_s``, ``peak_tree_gb``,
``peak_main_gb`` (the main process alone), ``samples`` and the command's exit status, which is
also this script's.

    python benchmarks/tree_rss.py -- torch-awft -v describe --preset paper-awft --jobs 2 \\
        --cache CACHE --out OUT teddy2_170.ply

Needs ``psutil`` (installed with ``dask[distributed]``, a dependency of the package).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import psutil


def _rss(proc: psutil.Process) -> tuple[int, int]:
    """(RSS of ``proc`` and its descendants, RSS of ``proc``) in bytes; processes that end
    while being read count as zero."""
    try:
        main = proc.memory_info().rss
        children = proc.children(recursive=True)
    except psutil.Error:
        return 0, 0
    total = main
    for child in children:  # a handful of workers, not vertices
        try:
            total += child.memory_info().rss
        except psutil.Error:
            pass
    return total, main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--interval", type=float, default=0.2, help="seconds between samples")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARGS ...]")
    args = ap.parse_args()
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("give the command after --")
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd)
    proc = psutil.Process(child.pid)
    peak_tree = peak_main = samples = 0
    while child.poll() is None:
        tree, main_rss = _rss(proc)
        peak_tree, peak_main = max(peak_tree, tree), max(peak_main, main_rss)
        samples += 1
        time.sleep(args.interval)
    print(json.dumps({"command": cmd, "wall_s": round(time.perf_counter() - t0, 1),
                      "peak_tree_gb": round(peak_tree / 1e9, 3),
                      "peak_main_gb": round(peak_main / 1e9, 3), "samples": samples,
                      "returncode": child.returncode}), file=sys.stderr, flush=True)
    return child.returncode


if __name__ == "__main__":
    sys.exit(main())
