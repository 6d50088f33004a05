"""Figures drawn like the paper's: medians with quartile bands, the mean for Task Cost.

Every figure of the appendix has one row of panels per comparison (module
selectors with QUC-WA; querying algorithms with GraphQuery) and one panel per
metric. Fig. 4 puts one highlighted metric per variable side by side (a) next to
the heterogeneity study (b). Each figure is written as PNG and PDF.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.axes import Axes

from modularhil.experiments.cells import METHOD_COLUMNS, WORLD_COLUMNS, WORLD_FIELDS
from modularhil.experiments.grids import FIG4, FIGURES, FigureSpec, Row
from modularhil.method import ALGORITHM_LABELS, SELECTOR_LABELS, Method
from modularhil.sim.engine import METRICS
from modularhil.sim.generator import WorldSetting

METRIC_LABELS = {
    "query_cost": "Query Cost",
    "failed_attempts": "Failed Attempts",
    "computation_time_s": "Computation Time (ms)",
    "task_cost": "Task Cost (mean)",
    "total_timesteps": "Total Timesteps",
}
PANEL_ORDER = (
    "query_cost",
    "failed_attempts",
    "computation_time_s",
    "task_cost",
    "total_timesteps",
)
COLORS = {
    "never": "#7f7f7f",
    "topo": "#8c564b",
    "confidence": "#1f77b4",
    "brute-force": "#2ca02c",
    "mip": "#17becf",
    "binary-tree": "#9467bd",
    "graph": "#d62728",
    "execute-first": "#ff7f0e",
    "query-then-execute": "#bcbd22",
    "quc": "#1f77b4",
    "quc-wa": "#d62728",
    "query-for-all": "#7f7f7f",
}
FIG4_PANELS = (
    ("num-modules", "computation_time_s"),
    ("structure", "failed_attempts"),
    ("confidence", "task_cost"),
    ("query-cost", "total_timesteps"),
)


class Summary:
    """Fast lookup of a cell's summary statistics."""

    def __init__(self, summary: pd.DataFrame) -> None:
        self._rows: dict[tuple[Any, ...], dict[str, Any]] = {}
        for rec in summary.to_dict("records"):
            self._rows[self._key_of_record(rec)] = rec

    @staticmethod
    def _key_of_record(rec: dict[str, Any]) -> tuple[Any, ...]:
        return tuple(_norm(rec[c]) for c in (*WORLD_COLUMNS, *METHOD_COLUMNS))

    @staticmethod
    def key(world: WorldSetting, method: Method) -> tuple[Any, ...]:
        w = asdict(world)
        m = method.to_dict()
        return tuple(_norm(w[f]) for f in WORLD_FIELDS) + tuple(_norm(m[c]) for c in METHOD_COLUMNS)

    def get(self, world: WorldSetting, method: Method) -> dict[str, Any] | None:
        return self._rows.get(self.key(world, method))

    def stat(self, world: WorldSetting, method: Method, metric: str) -> tuple[float, float, float]:
        """(centre, q1, q3): the mean for Task Cost (no band), else median and quartiles."""
        r = self.get(world, method)
        if r is None:
            return (float("nan"),) * 3
        scale = 1e3 if metric == "computation_time_s" else 1.0
        if metric == "task_cost":
            m = float(r["task_cost_mean"])
            return m, m, m
        return tuple(scale * float(r[f"{metric}_{s}"]) for s in ("median", "q1", "q3"))  # type: ignore[return-value]


def _norm(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 9)
    if hasattr(v, "item"):
        return _norm(v.item())
    return v


def _series_label(spec_row: Row, m: Method) -> str:
    if len({x.selector for x in spec_row.methods}) > 1:
        return SELECTOR_LABELS[m.selector]
    return ALGORITHM_LABELS[m.algorithm]


def _series_color(spec_row: Row, m: Method) -> str:
    if len({x.selector for x in spec_row.methods}) > 1:
        return COLORS[m.selector]
    return COLORS[m.algorithm]


def _xlabels(spec: FigureSpec) -> list[str]:
    if spec.variable == "confidences":
        return [f"({h:g}, {lo:g})" for h, lo in spec.values]
    return [str(v) if isinstance(v, str) else f"{v:g}" for v in spec.values]


def _panel(ax: Axes, spec: FigureSpec, row: Row, metric: str, s: Summary) -> None:
    xs = list(range(len(spec.values)))
    for m in row.methods:
        stats = [s.stat(spec.world(row, v), m, metric) for v in spec.values]
        centre = [c for c, _, _ in stats]
        ax.plot(
            xs,
            centre,
            marker="o",
            ms=3.5,
            lw=1.5,
            color=_series_color(row, m),
            label=_series_label(row, m),
        )
        if metric != "task_cost":
            ax.fill_between(
                xs,
                [lo for _, lo, _ in stats],
                [hi for _, _, hi in stats],
                color=_series_color(row, m),
                alpha=0.15,
                lw=0,
            )
    ax.set_xticks(xs)
    ax.set_xticklabels(
        _xlabels(spec),
        rotation=30 if len(xs) > 5 or spec.variable in ("structure", "confidences") else 0,
        fontsize=7,
        ha="right" if spec.variable in ("structure", "confidences") else "center",
    )
    ax.set_title(METRIC_LABELS[metric], fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if metric == "task_cost":
        ax.set_ylim(-0.05, 1.05)


def draw_figure(spec: FigureSpec, s: Summary, out_dir: Path, trials: int) -> list[Path]:
    nrows = len(spec.rows)
    fig, axes = plt.subplots(
        nrows, len(PANEL_ORDER), figsize=(16, 3.0 * nrows + 0.6), squeeze=False
    )
    for r, row in enumerate(spec.rows):
        for c, metric in enumerate(PANEL_ORDER):
            _panel(axes[r][c], spec, row, metric, s)
        axes[r][0].set_ylabel(row.title, fontsize=8)
        axes[r][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    for ax in axes[-1]:
        ax.set_xlabel(spec.title, fontsize=8)
    fig.suptitle(
        f"{spec.title}: medians with quartile bands over {trials} trials (mean for Task Cost)",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return _save(fig, out_dir, spec.name)


def draw_fig4(s: Summary, out_dir: Path, trials: int) -> list[Path]:
    fig, axes = plt.subplots(2, 5, figsize=(20, 7), squeeze=False)
    for c, (name, metric) in enumerate(FIG4_PANELS):
        spec = FIGURES[name]
        for r, row in enumerate(spec.rows):
            ax = axes[r][c]
            _panel(ax, spec, row, metric, s)
            ax.set_title(f"{spec.title}\n{METRIC_LABELS[metric]}", fontsize=8)
            if c == 0:
                ax.set_ylabel(row.title, fontsize=8)
            if c == 3:
                ax.legend(fontsize=6, loc="upper right")
    hetero = FIGURES["heterogeneity"]
    for r, row in enumerate(hetero.rows[:2]):
        ax = axes[r][4]
        _panel(ax, hetero, row, "task_cost", s)
        ax.set_title(f"(b) {row.title}\nTask Cost (mean) vs beta", fontsize=8)
        ax.legend(fontsize=6)
    fig.suptitle(
        f"Fig. 4: (a) systematic ablations, one metric per variable; (b) module "
        f"heterogeneity. {trials} trials per cell.",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return _save(fig, out_dir, FIG4)


def _save(fig: Any, out_dir: Path, name: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = out_dir / f"{name}.{ext}"
        tmp = out_dir / f".{name}.tmp.{ext}"
        fig.savefig(tmp, dpi=130)
        tmp.replace(p)
        paths.append(p)
    plt.close(fig)
    return paths


def draw_all(
    summary: pd.DataFrame, out_dir: Path, names: tuple[str, ...], trials: int
) -> list[Path]:
    s = Summary(summary)
    paths: list[Path] = []
    for name in names:
        if name == FIG4:
            paths += draw_fig4(s, out_dir, trials)
        else:
            paths += draw_figure(FIGURES[name], s, out_dir, trials)
    return paths


__all__ = ["METRICS", "Summary", "draw_all"]
