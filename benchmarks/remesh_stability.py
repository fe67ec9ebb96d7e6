"""How much a shipped deep functional-map model's inputs and features move when the same shape
is remeshed (a diagnostic for the README's generalisation table).

For each FAUST_r shape id given and each model: the shape as it is (FAUST_r) and its remeshed
copy (``benchmarks/remesh_faust_r.py``; same pose, same scale, other triangles), compared at
the correspondence rows (``.vts`` of both):

* ``input corr``: median over channels of the Pearson correlation between the standardised
  input channels (what the network's first layer sees) at corresponding rows;
* ``feature cos``: mean cosine similarity of the output features at corresponding rows;
* ``self-map err``: the nearest-feature map original → remeshed of the *same* shape, mean
  Euclidean error at the rows ×100 / √area (no pose change at all: what remeshing alone costs).

    python benchmarks/remesh_stability.py --data-root $AWFT_DATA_ROOT --cache /work/cache \\
        --remeshed /work/scratch/faust_r_remeshed --ids 80 --ckpt faust_r --ckpt faust_r_wks
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    import torch

    from torch_awft.data.base import read_vts, resolve_root
    from torch_awft.geometry.mesh import load_mesh
    from torch_awft.nn.fmap_net import feature_point_map, load_fmap_checkpoint, shape_for_mesh

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root")
    ap.add_argument("--cache")
    ap.add_argument("--remeshed", required=True, help="output folder of remesh_faust_r.py")
    ap.add_argument("--ids", default="80", help="comma list of FAUST_r shape ids")
    ap.add_argument("--ckpt", action="append", required=True)
    args = ap.parse_args()
    src = resolve_root(args.data_root, "remesh_stability") / "FAUST_r"
    rem = Path(args.remeshed)
    models = {c: load_fmap_checkpoint(c) for c in args.ckpt}
    print("| model | shape | vertices (orig → remeshed) | input corr (median) | "
          "feature cos (mean) | self-map err ×100 |")
    print("|---|---|---|---:|---:|---:|")
    by_function = []
    for sid in (int(s) for s in args.ids.split(",")):
        name = f"tr_reg_{sid:03d}"
        a = load_mesh(src / "off" / f"{name}.ply")
        b = load_mesh(rem / f"{name}.ply")
        ra = read_vts(src / "corres" / f"{name}.vts", a.n_vertices)
        rb = read_vts(rem / "corres" / f"{name}.vts", b.n_vertices)
        for ckpt, model in models.items():
            sa = shape_for_mesh(model, a, cache=args.cache, name=name)
            sb = shape_for_mesh(model, b, cache=args.cache, name=name + "_remeshed")
            with torch.no_grad():
                fa, fb = model.features(sa), model.features(sb)
            xa, xb = _standardised_inputs(model, sa)[ra], _standardised_inputs(model, sb)[rb]
            corr = [np.corrcoef(xa[:, c], xb[:, c])[0, 1] for c in range(xa.shape[1])]
            na = torch.nn.functional.normalize(fa, dim=-1)[ra]
            nb = torch.nn.functional.normalize(fb, dim=-1)[rb]
            cos = float((na * nb).sum(-1).mean())
            p2p = feature_point_map(fa, fb)
            err = np.linalg.norm(b.vertices[p2p[ra]] - b.vertices[rb], axis=1).mean()
            if model.input_name == "awft":
                by_function.append((name, xa, xb, _wft_pair(a, b, ra, rb, args.cache)))
            print(f"| {model.method} ({ckpt}) | {name} | "
                  f"{a.n_vertices} → {b.n_vertices} | {np.nanmedian(corr):.3f} | {cos:.3f} | "
                  f"{100 * err / np.sqrt(b.area):.2f} |", flush=True)
    if by_function:
        _print_by_function(by_function)


def _corr(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    return np.array([np.corrcoef(xa[:, c], xb[:, c])[0, 1] for c in range(xa.shape[1])])


def _wft_pair(a, b, ra, rb, cache):
    """log of the isotropic WFT (``wft``: the AWFT input's functions and τ on the isotropic
    basis) of both meshes at their rows."""
    from torch_awft.geometry.precompute import precompute
    from torch_awft.nn.descriptors import compute_descriptor
    from torch_awft.nn.fmap_net import input_precompute_config

    out = []
    for m, r in ((a, ra), (b, rb)):
        bases = precompute(m, config=input_precompute_config("awft"), cache=cache)
        out.append(np.log(compute_descriptor(m, "wft", bases=bases)[0][r] + 1e-12))
    return out


def _print_by_function(items) -> None:
    """Median input correlation per input function: the AWFT input (16 channels per function)
    and the isotropic WFT of the same functions (2 channels per function)."""
    from torch_awft.nn.descriptors import PRESETS, _names

    funcs = PRESETS["paper-awft80"].functions
    of_a = np.array([n.split("|")[2] for n in _names(PRESETS["paper-awft80"], 0)])
    of_w = np.array([n.split("|")[2] for n in _names(PRESETS["wft"], 0)])
    print("\n| shape | input | " + " | ".join(funcs) + " |")
    print("|---|---|" + "---:|" * len(funcs))
    for name, xa, xb, (wa, wb) in items:
        ca, cw = _corr(xa, xb), _corr(wa, wb)
        for label, c, of in (("AWFT (anisotropic)", ca, of_a), ("WFT (isotropic)", cw, of_w)):
            print(f"| {name} | {label} | "
                  + " | ".join(f"{np.nanmedian(c[of == f]):.3f}" for f in funcs) + " |")


def _standardised_inputs(model, shape) -> np.ndarray:
    """(N, C) float64: the input channels after the model's log + frozen standardisation."""
    import torch

    with torch.no_grad():
        stage = model.input  # a DescriptorHead: log, then the frozen per-channel shift / scale
        x = stage._pre(model.input_channels(shape).to(stage.shift))
        return ((x - stage.shift) / stage.scale).double().numpy()


if __name__ == "__main__":
    main()
