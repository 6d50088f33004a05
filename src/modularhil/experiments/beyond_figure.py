"""The "beyond the paper" figure and report section (evidence-aware recovery)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from modularhil.experiments.beyond import LABELS, METHODS, compare
from modularhil.experiments.grids import BEYOND_EXPERTS as EXPERTS
from modularhil.experiments.grids import BEYOND_OVERLAP as OVERLAP

COLOURS = {
    "paper": "#9e3d3d",
    "evidence": "#2b7bba",
    "evidence-voi": "#4f9d4f",
    "hybrid": "#c88a2e",
}
STYLES = {1.0: "-", 0.8: "--", 0.6: ":"}


def draw_beyond(rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = compare(rows)
    structures = list(dict.fromkeys(r["structure"] for r in rows))
    fig, axes = plt.subplots(
        2, len(structures), figsize=(3.3 * len(structures), 6.0), squeeze=False
    )
    xs = list(range(len(OVERLAP)))
    ticks = [f"({h:g},{lo:g})" for h, lo in OVERLAP]
    for j, s in enumerate(structures):
        for i, metric in enumerate(("task_cost", "query_cost")):
            ax = axes[i][j]
            for m in METHODS:
                for ce in EXPERTS:
                    ys = []
                    for h, lo in OVERLAP:
                        e = [
                            t
                            for t in table
                            if t["structure"] == s
                            and t["expert"] == ce
                            and (t["c_high"], t["c_low"]) == (h, lo)
                        ]
                        ys.append(e[0][f"{m}_{metric}"] if e else float("nan"))
                    ax.plot(
                        xs,
                        ys,
                        STYLES.get(ce, "-"),
                        color=COLOURS[m],
                        marker="o",
                        markersize=3,
                        linewidth=1.2,
                        label=f"{LABELS[m]}, c_expert={ce:g}",
                    )
            ax.set_xticks(xs, ticks, rotation=30, fontsize=7)
            ax.set_title(f"{s}: {'Task Cost' if i == 0 else 'Query Cost'}", fontsize=9)
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(
        "Beyond the paper: evidence-aware recovery over overlapping confidences "
        "(N=10, 3 low modules, Q=0.32)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.1, 1, 0.96))
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"beyond.{ext}"
        fig.savefig(p, dpi=130)
        paths.append(p)
    plt.close(fig)
    return paths


def beyond_section(rows: Sequence[dict[str, Any]], trials: int) -> str:
    """Markdown for report.md's "Beyond the paper" section."""
    table = compare(rows)
    lines = [
        "## Beyond the paper: evidence-aware recovery",
        "",
        "The paper's rules change confidences only through queries, so when confidences "
        "overlap, GraphQuery + QUC-WA stops asking (every remaining gain c_expert - c_i is "
        "below its cost) and an answer given over a faulty upstream module masks it. The "
        "evidence-aware option keeps a belief over which modules are faulty, updated from "
        "each answer's value read through the gates, whether it differed from the module's "
        "own output, and each execution's outcome (never the hidden fault vector), hands "
        "the posterior confidences to the selector and the querying algorithm, discounts "
        "answers whose value shows a faulty upstream, and never repeats an execution the "
        "evidence says must fail. `evidence-voi` asks where an answer most raises the exact "
        "success probability per unit cost.",
        "",
        f"Mean Task Cost / Query Cost over {trials} paired trials per setting "
        "(the same trials for every method):",
        "",
        "| structure | c_expert | (c_high, c_low) | "
        + " | ".join(LABELS[m] for m in METHODS)
        + " |",
        "|---|---|---|" + "---|" * len(METHODS),
    ]
    for t in table:
        cells = " | ".join(
            f"{t[f'{m}_task_cost']:.2f} / {t[f'{m}_query_cost']:.2f}" for m in METHODS
        )
        lines.append(
            f"| {t['structure']} | {t['expert']:g} | ({t['c_high']:g}, {t['c_low']:g}) | {cells} |"
        )
    worse = [t for t in table if t.get("evidence_worse")]
    worse_voi = [t for t in table if t.get("evidence-voi_worse")]
    lines += [
        "",
        f"Settings where the evidence-aware GraphQuery + QUC-WA has a higher Task Cost than "
        f"the paper's by more than two standard errors of the paired difference: "
        f"{len(worse)} of {len(table)}"
        + (
            ""
            if not worse
            else " ("
            + ", ".join(
                f"{t['structure']} c_e={t['expert']:g} ({t['c_high']:g},{t['c_low']:g})"
                for t in worse
            )
            + ")"
        )
        + f"; for ValueOfInformation: {len(worse_voi)}; for HybridQuery (no evidence): "
        + f"{sum(bool(t.get('hybrid_worse')) for t in table)}.",
        "",
        "A lower bound for any method with this evidence: every faulty module must be "
        "answered once (nothing else changes its output), so Query Cost >= E[#faulty] x Q "
        "(1.06 at (0.8, 0.3) and 1.15 at (0.7, 0.4) for N = 10, all-AND). An answer fixes a "
        "module only when everything upstream is right, so answering in topological order "
        "with free executions between answers needs about E[position of the last faulty "
        "module] answers (about 7 of 9 at (0.7, 0.4), Query Cost about 2.2); group tests "
        "(a downstream answer certifying its ancestors) do not pay at fault rates of 0.3-0.6 "
        "(individual testing is optimal for rates above 0.38).",
        "",
        "What the expert's answers reveal under the gate semantics: an answer is the "
        "module's correct output for its inputs at that moment, so in an AND chain an answer "
        "True (with c_expert = 1) means every module upstream is correct, and an answer False "
        "means some module upstream is wrong; whether it differed from the module's own "
        "output says whether the module itself was faulty (when its inputs were right). An "
        "answer given over a faulty upstream module is wrong for the task and must be asked "
        "again once that module is fixed: the answer cache's invalidation does this as soon "
        "as the upstream module is answered, and until then the posterior view counts the "
        "answer as wrong, so the selectors turn to the module above it.",
        "",
        "![beyond](beyond.png)",
        "",
    ]
    return "\n".join(lines)
