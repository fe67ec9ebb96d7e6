"""Matching figures laid out like AWFT Figures 7–8: CMC, ROC and CQC side by side.

matplotlib (a required dependency) is imported only when a function here is called, which
keeps ``import torch_awft.eval`` light; figures are drawn on an Agg canvas
(``matplotlib.figure.Figure``), never through ``pyplot``, so no global backend is changed and
nothing opens a window.

Input curves are either an :class:`~torch_awft.eval.report.EvaluationResults` (its per-method
means are plotted) or a mapping ``{method: {curve name: (x, y)}}`` as returned by
:meth:`EvaluationResults.all_mean_curves` or :func:`~torch_awft.eval.report.read_curves_csv`.

Panels
------
CMC: hit rate (%) against the number of best matches k = 1..R (linear x, as in the paper).
ROC: true-positive rate against false-positive rate, log-x (10^-4 .. 1 by default).
CQC: % of correspondences with normalised geodesic error ≤ r, r on [0, 0.25] by default.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torch_awft._atomic import atomic_write

__all__ = ["plot_cmc", "plot_cqc", "plot_matching", "plot_roc", "save_report_figures"]

Curves = Mapping[str, Mapping[str, tuple[Any, Any]]]


def _mpl():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return Figure, FigureCanvasAgg


def _as_curves(curves: Any, group: str | None = None) -> Curves:
    if hasattr(curves, "all_mean_curves"):
        return curves.all_mean_curves(group)
    if not isinstance(curves, Mapping):
        raise TypeError(
            f"curves must be EvaluationResults or a mapping, got {type(curves).__name__}"
        )
    return curves


def _lines(ax: Any, curves: Curves, name: str, scale: float = 1.0, **kw: Any) -> int:
    n = 0
    for method, cs in curves.items():
        if name not in cs:
            continue
        x, y = (np.asarray(a, dtype=np.float64) for a in cs[name])
        ax.plot(x, y * scale, label=method, linewidth=1.6, **kw)
        n += 1
    return n


def plot_cmc(ax: Any, curves: Any, name: str = "cmc", max_rank: int | None = None) -> Any:
    """CMC panel on ``ax`` (hit rate in % against rank, one line per method)."""
    c = _as_curves(curves)
    _lines(ax, c, name, 100.0)
    ax.set_xlabel("number of best matches")
    ax.set_ylabel("hit rate (%)")
    ax.set_title("CMC" + (" (symmetric)" if name.endswith("_sym") else ""))
    if max_rank is not None:
        ax.set_xlim(1, max_rank)
    ax.set_ylim(0, 101.5)
    ax.grid(True, alpha=0.3)
    return ax


def plot_roc(ax: Any, curves: Any, name: str = "roc", fpr_min: float = 1e-4) -> Any:
    """ROC panel on ``ax`` (TPR against FPR, log-x from ``fpr_min`` to 1)."""
    c = _as_curves(curves)
    for method, cs in c.items():
        if name not in cs:
            continue
        x, y = (np.asarray(a, dtype=np.float64) for a in cs[name])
        keep = x > 0
        ax.plot(x[keep], y[keep], label=method, linewidth=1.6)
    ax.set_xscale("log")
    ax.set_xlim(fpr_min, 1.0)
    ax.set_ylim(0, 1.015)
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_title("ROC" + (" (symmetric)" if name.endswith("_sym") else ""))
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_cqc(ax: Any, curves: Any, name: str = "cqc", r_max: float = 0.25) -> Any:
    """CQC panel on ``ax`` (% correspondences against normalised geodesic error)."""
    c = _as_curves(curves)
    _lines(ax, c, name, 100.0)
    ax.set_xlim(0, r_max)
    ax.set_ylim(0, 101.5)
    ax.set_xlabel("geodesic error")
    ax.set_ylabel("% correspondences")
    ax.set_title("CQC" + (" (symmetric)" if "_sym" in name else ""))
    ax.grid(True, alpha=0.3)
    return ax


def plot_matching(
    curves: Any,
    path: str | os.PathLike | None = None,
    *,
    title: str | None = None,
    symmetric: bool = False,
    group: str | None = None,
    dpi: int = 150,
    figsize: tuple[float, float] = (15.0, 4.4),
) -> Any:
    """One row of CMC, ROC and CQC panels with one line per method, saved as PNG if ``path``.

    Parameters
    ----------
    curves : EvaluationResults or {method: {curve: (x, y)}}
    path : output PNG, optional
    title : figure title (e.g. "FAUST, 380 pairs")
    symmetric : plot the ``*_sym`` curves (symmetry-aware CMC / ROC, per-map CQC)
    group : pair group of an EvaluationResults (None: all pairs)

    Returns
    -------
    matplotlib.figure.Figure
    """
    Figure, FigureCanvasAgg = _mpl()
    c = _as_curves(curves, group)
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    suffix = "_sym" if symmetric else ""
    plot_cmc(axes[0], c, "cmc" + suffix)
    plot_roc(axes[1], c, "roc" + suffix)
    plot_cqc(axes[2], c, "cqc" + suffix)
    handles, labels = axes[0].get_legend_handles_labels()
    if not handles:
        handles, labels = axes[2].get_legend_handles_labels()
    if handles:
        axes[2].legend(handles, labels, loc="lower right", fontsize="small")
    if title:
        fig.suptitle(title)
    if path is not None:
        p = Path(path)
        with atomic_write(p) as fh:
            fig.savefig(fh, dpi=dpi, format=p.suffix.lstrip(".") or "png")
    return fig


def save_report_figures(
    results: Any,
    out_dir: str | os.PathLike,
    *,
    prefix: str = "",
    title: str = "",
    groups: Sequence[str | None] | None = None,
) -> list[Path]:
    """PNG figures for every pair group (``all`` first) and both variants (exact, symmetric).

    Files: ``<prefix>matching_<group>.png`` and ``<prefix>matching_<group>_sym.png``.
    """
    d = Path(out_dir)
    groups = [None, *results.groups] if groups is None else list(groups)
    paths: list[Path] = []
    for g in groups:
        if not results.select(group=g):
            continue
        n = len({r.pair for r in results.select(group=g)})
        label = g or "all"
        for sym in (False, True):
            mean = results.all_mean_curves(g)
            if sym and not any("cmc_sym" in cs for cs in mean.values()):
                continue
            p = d / f"{prefix}matching_{label}{'_sym' if sym else ''}.png"
            head = f"{title} — " if title else ""
            plot_matching(mean, p, title=f"{head}{label} ({n} pairs){', symmetric' if sym else ''}")
            paths.append(p)
    return paths
