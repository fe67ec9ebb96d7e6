"""What a correspondence evaluation prepares before it matches: the geodesic rows of every
target shape and the descriptors of every shape, each timed (wall and CPU seconds, this
process and its workers, with the load average).

``geodesics``: the full heat-method rows of every shape of the dataset split (the metrics
need the rows of every ground-truth vertex, i.e. all of them on FAUST) into
``--geodesic-cache``, ``--jobs`` shapes at a time in worker processes; a cached shape is only
read.  Prints wall and CPU seconds per shape and milliseconds of CPU per row.

``describe``: :func:`~torch_awft.apps.correspondence.describe_samples` of every shape twice,
through the bases cache ``--cache`` and its descriptor cache (``CACHE/descriptors``): the
first pass computes what is missing and writes it, the second one only reads.  Prints wall
and CPU seconds of both and the ratio.

Example (the 20 FAUST test shapes)::

    AWFT_DATA_ROOT=/work/shared/data OMP_NUM_THREADS=1 python benchmarks/eval_prep.py \\
        geodesics --dataset faust --geodesic-cache /work/cache/geodesics --jobs 2
    AWFT_DATA_ROOT=/work/shared/data OMP_NUM_THREADS=1 python benchmarks/eval_prep.py \\
        describe --dataset faust --method awft --cache /work/cache
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from concurrent.futures import ProcessPoolExecutor


def _clock() -> tuple[float, float]:
    """(wall, CPU of this process and its finished children) in seconds."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter(), time.process_time() + c.ru_utime + c.ru_stime


def _dataset(args):
    from torch_awft.apps.correspondence import make_dataset

    return make_dataset(args.dataset, root=args.data_root, split=args.split, cache=args.cache)


def _rows_of_one(args: argparse.Namespace, i: int) -> tuple[str, int, float, float, bool]:
    """(name, rows, wall s, CPU s, computed) of shape ``i``'s full rows (one BLAS thread)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from torch_awft.eval.geodesics import GeodesicSolver

    s = _dataset(args)[i]
    with threadpool_limits(1):
        t0, c0 = time.perf_counter(), time.process_time()
        g = GeodesicSolver(s.mesh.vertices, s.mesh.faces, method="heat",
                           cache=args.geodesic_cache)
        cached = (g.cache.root / f"{g.key}.full.npy").is_file()
        g.prefetch(np.arange(s.n_vertices))
        return (s.name, s.n_vertices, time.perf_counter() - t0, time.process_time() - c0,
                not cached)


def geodesics(args: argparse.Namespace) -> None:
    n = min(len(_dataset(args)), args.limit or 10**9)
    t0, c0 = _clock()
    computed = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for name, rows, wall, cpu, fresh in pool.map(_rows_of_one, [args] * n, range(n)):
            print(f"{name}: {'computed' if fresh else 'read'} {rows} rows, wall {wall:.1f} s, "
                  f"CPU {cpu:.1f} s ({1e3 * cpu / rows:.2f} ms per row), "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
            if fresh:
                computed.append(cpu)
    t1, c1 = _clock()
    print(f"{n} shapes ({len(computed)} computed, CPU {sum(computed):.1f} s of them), "
          f"{args.jobs} workers: wall {t1 - t0:.1f} s, CPU {c1 - c0:.1f} s")


def describe(args: argparse.Namespace) -> None:
    from torch_awft.apps.correspondence import describe_samples

    ds = _dataset(args)
    samples = [ds[i] for i in range(len(ds))]
    seen = []
    for label in ("first pass (computes what is missing)", "second pass (reads)"):
        la = os.getloadavg()[0]
        t0, c0 = _clock()
        describe_samples(samples, [args.method], cache=args.cache, progress=False,
                         jobs=args.jobs)
        t1, c1 = _clock()
        seen.append((t1 - t0, c1 - c0))
        print(f"{label}: {len(samples)} shapes, jobs {args.jobs}: wall {t1 - t0:.2f} s, "
              f"CPU {c1 - c0:.2f} s, load {la:.1f}", flush=True)
    print(f"first/second: {seen[0][0] / seen[1][0]:.0f}x wall, "
          f"{seen[0][1] / max(seen[1][1], 1e-9):.0f}x CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["geodesics", "describe"])
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--split", default="test")
    ap.add_argument("--data-root", default=os.environ.get("AWFT_DATA_ROOT"))
    ap.add_argument("--cache", help="bases cache (describe: CACHE/descriptors too)")
    ap.add_argument("--geodesic-cache", help="folder of cached geodesic rows")
    ap.add_argument("--method", default="awft")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--limit", type=int, help="geodesics: only the first N shapes")
    args = ap.parse_args()
    if args.what == "geodesics":
        if not args.geodesic_cache:
            ap.error("geodesics needs --geodesic-cache")
        geodesics(args)
    else:
        if not args.cache:
            ap.error("describe needs --cache")
        describe(args)


if __name__ == "__main__":
    main()
