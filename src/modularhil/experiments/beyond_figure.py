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
    "evidence-changed": "#7a5cb8",
    "evidence-voi": "#4f9d4f",
    "hybrid": "#c88a2e",
}
STYLES = {1.0: "-", 0.8: "--", 0.6: ":"}


def draw_beyond(
    rows: Sequence[dict[str, Any]],
    out: Path,
    planning: Sequence[dict[str, Any]] | None = None,
) -> list[Path]:
    """beyond.png/pdf: Task and Query Cost of every method over the overlap grid, and
    (``planning``: :func:`~modularhil.experiments.planning_study.summarise` rows) a row
    with the planner and the exact optimum beside them on the small worlds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = compare(rows)
    structures = list(dict.fromkeys(r["structure"] for r in rows))
    nrows = 3 if planning else 2
    fig, axes = plt.subplots(
        nrows, len(structures), figsize=(3.3 * len(structures), 3.0 * nrows + 0.6), squeeze=False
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
    if planning:
        _draw_planning(axes[2], planning)
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(
        "Beyond the paper: evidence-aware recovery over overlapping confidences "
        "(N=10, 3 low modules, Q=0.32)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.12 if planning is None else 0.09, 1, 0.96))
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"beyond.{ext}"
        fig.savefig(p, dpi=130)
        paths.append(p)
    plt.close(fig)
    return paths


PLAN_COLOURS = {
    "paper": "#9e3d3d",
    "evidence": "#2b7bba",
    "rollout": "#d08c2e",
    "planner": "#2e8b57",
    "optimum": "#555555",
}


def _draw_planning(axes: Any, summary: Sequence[dict[str, Any]]) -> None:
    """Query Cost per method with the paired standard error against the planner (bars),
    Task Cost written above, one panel per (world, observation model)."""
    from modularhil.experiments.planning_study import METHODS as PLAN_METHODS

    keys = list(dict.fromkeys((e["c_high"], e["c_low"], e["observations"]) for e in summary))
    for ax, (hi, lo, obs) in zip(axes, keys, strict=False):
        es = {
            e["method"]: e
            for e in summary
            if (e["c_high"], e["c_low"], e["observations"]) == (hi, lo, obs)
        }
        ms = [m for m in PLAN_METHODS if m in es]
        xs = list(range(len(ms)))
        ax.bar(
            xs,
            [es[m]["query_cost"] for m in ms],
            yerr=[es[m]["query_cost_se"] for m in ms],
            color=[PLAN_COLOURS[m] for m in ms],
            capsize=3,
        )
        for x, m in zip(xs, ms, strict=True):
            ax.text(
                x,
                es[m]["query_cost"] + es[m]["query_cost_se"] + 0.03,
                f"TC {es[m]['task_cost']:.2f}",
                ha="center",
                fontsize=6,
            )
        top = max(es[m]["query_cost"] + es[m]["query_cost_se"] for m in ms)
        ax.set_ylim(0, top * 1.15 + 0.05)  # room for the Task Cost labels
        short = {"evidence": "evidence-\naware"}
        ax.set_xticks(xs, [short.get(m, m) for m in ms], fontsize=7)
        ax.set_title(f"N=8 ({hi:g}, {lo:g}), {obs}: Query Cost", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(keys) :]:
        ax.axis("off")


def planning_section(summary: Sequence[dict[str, Any]], trials: int) -> str:
    """Markdown: the planner and the exact optimum beside the paper's method."""
    from modularhil.experiments.planning_study import LABELS as PLAN_LABELS
    from modularhil.experiments.planning_study import METHODS as PLAN_METHODS

    lines = [
        "### The planner and the exact optimum",
        "",
        "On small worlds (N = 8, all-AND, 3 low modules, Q = 0.32, c_expert = 1) the "
        "exact optimum is computable: dynamic programming over the robot's belief states "
        "(modularhil.planning). The planner plays it, deciding at once which module to ask "
        "and whether (task weight 10: a failed task is worth 10 query-cost units); the "
        "optimum row is its expected value on each trial's graph, an exact sum over the "
        "graph's fault vectors. Each world is read under both observation models: what "
        "the synthetic expert reveals (answers-reveal-inputs) and what a robot sees "
        "(changed-only). The rollout planner (one step of lookahead over TopoQuery + "
        "Query-then-Execute on worlds sampled from the belief, what `simulate --selector "
        "planner` plays beyond exact reach) is shown where the optimum measures its gap. "
        f"Means over {trials} paired trials; +- is the standard error of the paired "
        "difference to the planner on the same trials.",
        "",
        "| world | observations | method | Task Cost | Query Cost | Failed Attempts | "
        "Query Cost - planner |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in summary:
        if e["method"] not in PLAN_METHODS:
            continue
        lines.append(
            f"| ({e['c_high']:g}, {e['c_low']:g}) | {e['observations']} | "
            f"{PLAN_LABELS[e['method']]} | {e['task_cost']:.2f} | {e['query_cost']:.2f} | "
            f"{e['failed_attempts']:.2f} | "
            + (
                "-"
                if e["method"] == "planner"
                else f"{e['query_cost_diff']:+.2f} +- {e['query_cost_se']:.2f}"
            )
            + " |"
        )
    lines += [
        "",
        "The optimum executes early and often: an execution costs no query and tests the "
        "whole pipeline, so it spends failed attempts the evidence-aware loop does not. "
        "With the robot's observations only (changed-only) every method asks more, and "
        "the optimum's lead over the evidence-aware loop grows.",
        "",
    ]
    return "\n".join(lines)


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
        "evidence says must fail. That belief reads each answer's value, which the "
        "synthetic expert reveals (answers-reveal-inputs: an answer's truth value is a free "
        "test of everything upstream); `evidence-changed` is the same loop reading only "
        "what a robot sees (changed-only: whether the answer changed the module's output, "
        "and the execution outcomes). `evidence-voi` asks where an answer most raises the "
        "exact success probability per unit cost.",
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
    worse_changed = [t for t in table if t.get("evidence-changed_worse")]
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
        + f"; with changed-only observations: {len(worse_changed)}"
        + f"; for ValueOfInformation: {len(worse_voi)}; for HybridQuery (no evidence): "
        + f"{sum(bool(t.get('hybrid_worse')) for t in table)}.",
        "",
        "There is no simple lower bound here: a clairvoyant must answer every faulty "
        "module, but a robot must also find them, and the exact optimum (next section) "
        "does it by group testing -- it executes first, a free test of the whole "
        "pipeline, asks the low-confidence modules, and skips a module whenever a later "
        "answer proves it right.",
        "",
        "What the expert's answers reveal under the gate semantics (the synthetic "
        "expert's observation model, answers-reveal-inputs): an answer is the "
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
