"""Validation curves of deep functional-map runs (issue #17): the checkpoint choice between
inputs made on the validation shapes 70–79 only, never on the test pairs.

Reads each run's ``metrics.jsonl`` (written by ``training/train_fmap.py``; a run folder, its
``metrics.jsonl`` or a shipped checkpoint, whose ``metrics`` it keeps) and prints, per run, the
best validation error (mean Euclidean error of the predicted map on 10 ordered pairs among
FAUST_r 70–79, /√area) with its epoch, the last one, and the seconds per step; with ``--png``
a plot of validation error against epoch, one line per run.

    python benchmarks/fmap_validation.py NAME=RUN [NAME=RUN ...] [--png docs/figures/x.png]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def read_metrics(run: str) -> list[dict]:
    """The per-epoch records of a run folder, a ``metrics.jsonl`` or a checkpoint file."""
    path = Path(run)
    if path.is_dir():
        path = path / "metrics.jsonl"
    if path.suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    import torch

    return list(torch.load(path, map_location="cpu", weights_only=False)["metrics"])


def summary(records: list[dict]) -> dict:
    """Best / last validation error, and the median seconds per step of the trained epochs."""
    val = [(r["epoch"], r["val_err"]) for r in records if r.get("val_err") is not None]
    best = min(val, key=lambda ev: ev[1])
    steps = [r["seconds_per_step"] for r in records if r.get("seconds_per_step")]
    return {"best_epoch": best[0], "best_val": best[1], "last_epoch": val[-1][0],
            "last_val": val[-1][1], "s_per_step": statistics.median(steps) if steps else None,
            "curve": val}


def plot(runs: dict[str, dict], png: str) -> None:
    """One colour per input (the name before `` (``), a line style per further run of it,
    the legend beside the axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 3.8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    colours = {}
    styles = ("-", "--", ":", "-.")
    seen: dict[str, int] = {}
    for name, s in runs.items():
        base = name.split(" (", 1)[0]
        colour = colours.setdefault(base, f"C{len(colours) % 10}")
        style = styles[seen.get(base, 0) % len(styles)]
        seen[base] = seen.get(base, 0) + 1
        epochs, errs = zip(*s["curve"], strict=True)
        ax.plot(epochs, [100 * e for e in errs], marker=".", color=colour, linestyle=style,
                label=name)
    ax.set_xlabel("epoch (60 training pairs each)")
    ax.set_ylabel("validation error ×100 (FAUST_r 70–79)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="NAME=RUN")
    ap.add_argument("--png", help="write the validation curves here")
    args = ap.parse_args()
    runs = {}
    for item in args.runs:
        name, _, run = item.partition("=")
        runs[name] = summary(read_metrics(run))
    print("| run | best val err ×100 (epoch) | last val err ×100 (epoch) | s / step |")
    print("|---|---:|---:|---:|")
    for name, s in sorted(runs.items(), key=lambda kv: kv[1]["best_val"]):
        sps = "" if s["s_per_step"] is None else f"{s['s_per_step']:.2f}"
        print(f"| {name} | {100 * s['best_val']:.2f} ({s['best_epoch']}) | "
              f"{100 * s['last_val']:.2f} ({s['last_epoch']}) | {sps} |")
    if args.png:
        plot(runs, args.png)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
