"""Bar charts like the paper's Fig. 5: one panel per metric, a bar per method with
its sd, and a star over each pair whose Wilcoxon test is significant (p < 0.05)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TITLES = {
    "queries_per_plate": "Mean queries per plate",
    "executions_per_plate": "Mean executions per plate",
    "successful_bites_per_plate": "Mean successful bites per plate",
    "mental_physical_demand": "Mental/physical demand\n(lower is better)",
    "effort": "Effort\n(lower is better)",
    "subjective_success": "Subjective success\n(higher is better)",
    "satisfaction": "Satisfaction\n(higher is better)",
}
COLOURS = {"ours": "#2b7bba", "never": "#9e9e9e", "always": "#e08a2c", "confidence": "#5aa05a"}


def _levels(pairs: Sequence[tuple[int, int]]) -> list[int]:
    """A stacking level per bracket: shortest spans lowest, and brackets that share
    or overlap an x range never share a level (so no star sits on another bracket)."""
    order = sorted(range(len(pairs)), key=lambda k: (pairs[k][1] - pairs[k][0], pairs[k]))
    levels = [0] * len(pairs)
    placed: list[tuple[int, int, int]] = []
    for k in order:
        lo, hi = pairs[k]
        level = 0
        while any(lv == level and lo <= h and l <= hi for l, h, lv in placed):  # noqa: E741
            level += 1
        placed.append((lo, hi, level))
        levels[k] = level
    return levels


def bar_chart(
    summary: Mapping[str, Any],
    metrics: Sequence[str],
    path: str | Path,
    title: str = "",
    labels: Mapping[str, str] | None = None,
    *,
    ymax: float | None = None,
    ylabel: str = "",
    show_n: bool = False,
    formats: Sequence[str] = (),
) -> Path:
    """Write one figure (PNG or PDF by suffix) for ``metrics`` of a summary from
    :func:`~modularhil.feeding.analysis.statistics.summarise`. ``ymax`` fixes the scale's top (5
    for Likert answers) so panels compare; ``show_n`` puts each bar's n under its
    label (subjective items may differ in n); ``formats`` also saves the same figure
    with those suffixes (e.g. ``("pdf",)``)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("charts need matplotlib: pip install 'modularhil[feeding]'") from None
    methods = list(summary["methods"])
    labels = labels or {}
    width = max(3.2, 0.95 * len(methods) + 0.6)
    fig, axes = plt.subplots(1, len(metrics), figsize=(width * len(metrics), 3.6), squeeze=False)
    panels = [_panel(summary, methods, metric) for metric in metrics]
    # a fixed scale (Likert) is shared by every panel, so the bars compare across items
    shared = max([ymax or 0.0] + [p["top"] for p in panels]) if ymax is not None else None
    ytop = 0.0
    for ax, metric, panel in zip(axes[0], metrics, panels, strict=True):
        xs = list(range(len(methods)))
        cells = panel["cells"]
        ax.bar(
            xs,
            panel["means"],
            yerr=panel["sds"],
            capsize=4,
            color=[COLOURS.get(m, "#777777") for m in methods],
            edgecolor="black",
            linewidth=0.6,
        )
        names = [labels.get(m, m).replace(" ", "\n", 1) for m in methods]
        if show_n:
            names = [f"{s}\n(n={c['n']})" for s, c in zip(names, cells, strict=True)]
        ax.set_xticks(xs, names, fontsize=9)
        for x, c in zip(xs, cells, strict=True):
            if c["mean"] is None:
                ax.text(x, 0, "no data", ha="center", va="bottom", fontsize=8, color="#555555")
        ax.set_title(TITLES.get(metric, metric), fontsize=10)
        top = shared or panel["top"] or 1.0
        sig = panel["significant"]
        levels = _levels(sig)
        step = 0.13 * top
        for (i, j), level in zip(sig, levels, strict=True):
            y = top * 1.05 + step * level
            tick = 0.025 * top
            ax.plot([i, i, j, j], [y - tick, y, y, y - tick], color="black", linewidth=0.8)
            ax.text((i + j) / 2, y, "*", ha="center", va="bottom", fontsize=13)
        ax.set_ylim(0, top * 1.12 + step * (max(levels) + 1 if levels else 0))
        ytop = max(ytop, ax.get_ylim()[1])
        if ylabel and ax is axes[0][0]:
            ax.set_ylabel(ylabel, fontsize=9)
        ax.spines[["top", "right"]].set_visible(False)
    if ymax is not None:
        for ax in axes[0]:
            ax.set_ylim(0, ytop)
            ax.set_yticks([float(v) for v in range(int(ymax) + 1)])
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    for suffix in formats:
        fig.savefig(out.with_suffix("." + suffix.lstrip(".")), dpi=130, metadata=_metadata(suffix))
    plt.close(fig)
    return out


def _panel(summary: Mapping[str, Any], methods: Sequence[str], metric: str) -> dict[str, Any]:
    """One panel's bars (None means drawn as 0 with "no data"), the top of its error
    bars, and the significant pairs as (left, right) bar indices."""
    cells = [summary["methods"][m][metric] for m in methods]
    means = [c["mean"] if c["mean"] is not None else 0.0 for c in cells]
    sds = [c["sd"] or 0.0 for c in cells]
    sig = [
        (min(ia, ib), max(ia, ib))
        for t in summary.get("tests", [])
        if t["metric"] == metric and t.get("significant")
        for ia, ib in [(list(methods).index(t["a"]), list(methods).index(t["b"]))]
    ]
    top = max((u + s for u, s in zip(means, sds, strict=True)), default=0.0)
    return {"cells": cells, "means": means, "sds": sds, "top": top, "significant": sig}


def _metadata(suffix: str) -> dict[str, Any] | None:
    """No creation date in a PDF, so the same data gives the same file."""
    return {"CreationDate": None} if suffix.lstrip(".").lower() == "pdf" else None
