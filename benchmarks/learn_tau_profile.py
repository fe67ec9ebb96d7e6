"""Where an ``awft-learn`` training step goes (issue #17): the ``paper-awft80`` layer with
learnable τ on one FAUST_r training shape, forward with autograd, backward, and forward
without autograd, CPU seconds per repetition, then a ``torch.profiler`` table of one
forward + backward (self CPU time by operator).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/learn_tau_profile.py --cache CACHE [--data-root ROOT] \\
        [--shape 0] [--repeats 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from torch_awft.data import FaustR
from torch_awft.geometry.precompute import precompute
from torch_awft.nn.descriptors import preset_config, preset_functions, preset_layer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", required=True)
    ap.add_argument("--data-root", help="folder holding FAUST_r/ (default $AWFT_DATA_ROOT)")
    ap.add_argument("--shape", type=int, default=0, help="FAUST_r training shape index")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    sample = FaustR(args.data_root, split="train", cache=args.cache)[args.shape]
    bases = precompute(sample.mesh, config=preset_config("paper-awft", "aligned"),
                       cache=args.cache)
    f = torch.as_tensor(np.asarray(preset_functions("paper-awft80", sample.mesh, bases,
                                                    "aligned")), dtype=torch.float32)
    layer = preset_layer("paper-awft80", learn_tau=True)
    print(f"{sample.name}: N = {sample.n_vertices}, {f.shape[1]} functions, float32, one thread")
    for _ in range(args.repeats):
        t = time.process_time()
        y = layer(f, bases)
        fwd = time.process_time() - t
        t = time.process_time()
        y.square().sum().backward()
        bwd = time.process_time() - t
        with torch.no_grad():
            t = time.process_time()
            layer(f, bases)
            plain = time.process_time() - t
        print(f"forward (autograd) {fwd:.2f}  backward {bwd:.2f}  forward (no autograd) "
              f"{plain:.2f} CPU-s")
    from torch.profiler import profile

    with profile() as prof:
        layer(f, bases).square().sum().backward()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=8))


if __name__ == "__main__":
    main()
