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
    "mental_physical_demand": "Mental/physical demand",
    "effort": "Effort",
    "subjective_success": "Subjective success",
    "satisfaction": "Satisfaction",
}
COLOURS = {"ours": "#2b7bba", "never": "#9e9e9e", "always": "#e08a2c", "confidence": "#5aa05a"}


def bar_chart(
    summary: Mapping[str, Any],
    metrics: Sequence[str],
    path: str | Path,
    title: str = "",
    labels: Mapping[str, str] | None = None,
) -> Path:
    """Write one figure (PNG or PDF by suffix) for ``metrics`` of a summary from
    :func:`~modularhil.study.analysis.summarise`."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("charts need matplotlib: pip install 'modularhil[feeding]'") from None
    methods = list(summary["methods"])
    labels = labels or {}
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.4), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        means = [summary["methods"][m][metric]["mean"] or 0.0 for m in methods]
        sds = [summary["methods"][m][metric]["sd"] or 0.0 for m in methods]
        xs = list(range(len(methods)))
        ax.bar(
            xs,
            means,
            yerr=sds,
            capsize=4,
            color=[COLOURS.get(m, "#777777") for m in methods],
            edgecolor="black",
            linewidth=0.6,
        )
        ax.set_xticks(xs, [labels.get(m, m) for m in methods], rotation=20, ha="right")
        ax.set_title(TITLES.get(metric, metric), fontsize=10)
        top = max((u + s for u, s in zip(means, sds, strict=True)), default=1.0) or 1.0
        level = 0
        for t in summary.get("tests", []):
            if t["metric"] != metric or not t.get("significant"):
                continue
            i, j = methods.index(t["a"]), methods.index(t["b"])
            y = top * (1.06 + 0.16 * level)
            ax.plot([i, i, j, j], [y * 0.98, y, y, y * 0.98], color="black", linewidth=0.8)
            ax.text((i + j) / 2, y, "*", ha="center", va="bottom", fontsize=12)
            level += 1
        ax.set_ylim(0, top * (1.2 + 0.16 * level))
        ax.spines[["top", "right"]].set_visible(False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
