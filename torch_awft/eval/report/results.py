"""The per-pair records of an evaluation (:class:`PairRecord`, :class:`EvaluationResults`):
aggregation over pairs and groups, and the CSV / Markdown writers and reader.

Layer eval (numpy, csv).  File formats: ``curves.csv`` (long format ``method, pair, curve,
x, y``), ``pairs.csv`` (per-pair headline numbers), ``summary.csv`` and ``summary.md``
(headline table per method); :func:`read_curves_csv` reads the curves back for
:mod:`torch_awft.eval.plots`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from torch_awft._atomic import atomic_write
from torch_awft.eval.report.pair import METRIC_NAMES

__all__ = ["HEADLINE", "EvaluationResults", "PairRecord", "read_curves_csv"]

#: Columns of the Markdown table: (metric key, column label, scale factor).
HEADLINE: tuple[tuple[str, str, float], ...] = (
    ("cmc@1", "CMC@1", 1.0),
    ("cmc@10", "CMC@10", 1.0),
    ("cmc_sym@1", "sym CMC@1", 1.0),
    ("roc_auc", "ROC AUC", 1.0),
    ("roc_eer", "EER", 1.0),
    ("cqc@0.05", "CQC@0.05", 1.0),
    ("cqc@0.1", "CQC@0.10", 1.0),
    ("mean_error", "100·ē", 100.0),
    ("mean_error_sym", "100·ē sym", 100.0),
    ("flip_rate", "flip rate", 1.0),
    ("map_flipped", "flipped maps", 1.0),
)


@dataclass(frozen=True)
class PairRecord:
    """The result of one (method, pair)."""

    method: str
    pair: str
    x: str
    y: str
    groups: tuple[str, ...]
    metrics: dict[str, float]
    curves: dict[str, tuple[NDArray, NDArray]]
    settings: dict[str, Any]


@dataclass
class EvaluationResults:
    """Per-pair records of :func:`evaluate_methods`, with aggregation and writers."""

    records: list[PairRecord] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        """Methods in order of first appearance."""
        return list(dict.fromkeys(r.method for r in self.records))

    @property
    def groups(self) -> list[str]:
        """Pair groups in order of first appearance."""
        return list(dict.fromkeys(g for r in self.records for g in r.groups))

    def select(self, method: str | None = None, group: str | None = None) -> list[PairRecord]:
        """Records of one method and/or group (None: all)."""
        return [
            r
            for r in self.records
            if (method is None or r.method == method) and (group is None or group in r.groups)
        ]

    def mean_curves(
        self, method: str, group: str | None = None
    ) -> dict[str, tuple[NDArray, NDArray]]:
        """Mean over pairs of each curve of ``method`` ({name: (x (r,), mean y (r,))})."""
        recs = self.select(method, group)
        out: dict[str, tuple[NDArray, NDArray]] = {}
        names = dict.fromkeys(n for r in recs for n in r.curves)
        for name in names:
            have = [r.curves[name] for r in recs if name in r.curves]
            x = have[0][0]
            if any(len(h[0]) != len(x) or not np.allclose(h[0], x) for h in have):
                raise ValueError(f"curve {name!r} of {method!r} has different x grids across pairs")
            out[name] = (x, np.mean([h[1] for h in have], axis=0))
        return out

    def all_mean_curves(
        self, group: str | None = None
    ) -> dict[str, dict[str, tuple[NDArray, NDArray]]]:
        """{method: mean curves} (see :meth:`mean_curves`)."""
        return {m: self.mean_curves(m, group) for m in self.methods if self.select(m, group)}

    def summary(self, group: str | None = None) -> dict[str, dict[str, float]]:
        """{method: {metric: mean over pairs (NaN-skipping), "pairs": count}}."""
        out: dict[str, dict[str, float]] = {}
        for method in self.methods:
            recs = self.select(method, group)
            if not recs:
                continue
            row: dict[str, float] = {"pairs": float(len(recs))}
            for name in METRIC_NAMES:
                vals = np.array([r.metrics.get(name, math.nan) for r in recs], dtype=np.float64)
                row[name] = float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan
            out[method] = row
        return out

    def settings(self) -> dict[str, list[Any]]:
        """Distinct non-None values of each protocol setting over all records."""
        keys = dict.fromkeys(k for r in self.records for k in r.settings)
        out: dict[str, list[Any]] = {}
        for k in keys:
            vals = []
            for r in self.records:
                v = r.settings.get(k)
                if k == "normaliser" or k == "n_queries":
                    continue
                if v is not None and v not in vals:
                    vals.append(v)
            if vals:
                out[k] = vals
        return out

    # -- writers -------------------------------------------------------------------------------

    def write_curves_csv(self, path: str | os.PathLike) -> Path:
        """Every curve of every record, long format ``method, pair, curve, x, y``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["method", "pair", "curve", "x", "y"])
            for r in self.records:
                for name, (x, y) in r.curves.items():
                    w.writerows(
                        (r.method, r.pair, name, f"{a:.10g}", f"{b:.10g}")
                        for a, b in zip(x, y, strict=True)
                    )
        return path

    def write_pairs_csv(self, path: str | os.PathLike) -> Path:
        """One row per (method, pair): shapes, groups, every metric of :data:`METRIC_NAMES`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["method", "pair", "x", "y", "groups", *METRIC_NAMES])
            for r in self.records:
                w.writerow(
                    [
                        r.method,
                        r.pair,
                        r.x,
                        r.y,
                        ";".join(r.groups),
                        *(f"{r.metrics.get(k, math.nan):.10g}" for k in METRIC_NAMES),
                    ]
                )
        return path

    def write_summary_csv(
        self, path: str | os.PathLike, groups: Sequence[str | None] | None = None
    ) -> Path:
        """Mean metrics per (group, method); group ``all`` is every pair."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        groups = [None, *self.groups] if groups is None else list(groups)
        with atomic_write(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", "method", "pairs", *METRIC_NAMES])
            for g in groups:
                for method, row in self.summary(g).items():
                    w.writerow(
                        [
                            g or "all",
                            method,
                            int(row["pairs"]),
                            *(f"{row[k]:.10g}" for k in METRIC_NAMES),
                        ]
                    )
        return path

    def markdown_table(
        self,
        group: str | None = None,
        columns: Sequence[tuple[str, str, float]] = HEADLINE,
        digits: int = 3,
    ) -> str:
        """A Markdown table of headline numbers, one row per method (means over pairs)."""
        head = ["method", "pairs", *(label for _, label, _ in columns)]
        lines = [
            "| " + " | ".join(head) + " |",
            "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|",
        ]
        for method, row in self.summary(group).items():
            cells = [method, str(int(row["pairs"]))]
            for key, _, scale in columns:
                v = row.get(key, math.nan)
                cells.append("–" if not np.isfinite(v) else f"{v * scale:.{digits}f}")
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def markdown(
        self, title: str = "Matching evaluation", groups: Sequence[str | None] | None = None
    ) -> str:
        """A Markdown report: the protocol settings, then one table per group (``all`` first)."""
        groups = [None, *self.groups] if groups is None else list(groups)
        out = [f"# {title}", ""]
        for k, vals in self.settings().items():
            out.append(f"- {k}: " + ", ".join(str(v) for v in vals))
        out += [
            "- CMC: fraction of queries with the ground truth among the k nearest descriptors; "
            "sym: ground truth or its mirror image",
            "- CQC@r: fraction of nearest-neighbour matches with geodesic error ≤ r·Z_Y; "
            "100·ē: mean error ×100",
            "- flip rate: queries nearer to the mirror image than to the truth (excluding "
            "points near the symmetry plane); flipped maps: pairs whose mirrored ground truth "
            "fits better",
        ]
        if any(not np.isfinite(r.metrics.get("cmc@1", math.nan))
               and np.isfinite(r.metrics.get("mean_error", math.nan)) for r in self.records):
            out.append("- –: not defined for the method (a pipeline that outputs a vertex map, "
                       "e.g. a functional map, has no descriptor ranking for CMC / ROC)")
        out.append("")
        for g in groups:
            if not self.select(group=g):
                continue
            out += [f"## {g or 'all pairs'}", "", self.markdown_table(g), ""]
        return "\n".join(out)

    def write_markdown(self, path: str | os.PathLike, **kw: Any) -> Path:
        """Write :meth:`markdown` to ``path``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "w", encoding="utf-8") as fh:
            fh.write(self.markdown(**kw) + "\n")
        return path

    def write(self, out_dir: str | os.PathLike, prefix: str = "") -> dict[str, Path]:
        """Write ``curves.csv``, ``pairs.csv``, ``summary.csv``, ``summary.md`` to ``out_dir``."""
        d = Path(out_dir)
        return {
            "curves": self.write_curves_csv(d / f"{prefix}curves.csv"),
            "pairs": self.write_pairs_csv(d / f"{prefix}pairs.csv"),
            "summary_csv": self.write_summary_csv(d / f"{prefix}summary.csv"),
            "summary_md": self.write_markdown(d / f"{prefix}summary.md"),
        }


def read_curves_csv(
    path: str | os.PathLike, pairs: Iterable[str] | None = None
) -> dict[str, dict[str, tuple[NDArray, NDArray]]]:
    """Mean curves per method from a ``curves.csv`` written by
    :meth:`EvaluationResults.write_curves_csv` (optionally over a subset of pair names).

    Returns
    -------
    {method: {curve: (x (r,) float64, mean y (r,) float64)}}
    """
    keep = None if pairs is None else set(pairs)
    acc: dict[tuple[str, str], dict[str, list[tuple[float, float]]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if keep is not None and row["pair"] not in keep:
                continue
            acc.setdefault((row["method"], row["curve"]), {}).setdefault(row["pair"], []).append(
                (float(row["x"]), float(row["y"]))
            )
    out: dict[str, dict[str, tuple[NDArray, NDArray]]] = {}
    for (method, curve), per_pair in acc.items():
        arrs = [np.asarray(v, dtype=np.float64) for v in per_pair.values()]
        x = arrs[0][:, 0]
        out.setdefault(method, {})[curve] = (x, np.mean([a[:, 1] for a in arrs], axis=0))
    return out
