"""``report.md``: each written claim of the paper about the synthetic study, checked.

:func:`evaluate` reads what a :class:`~modularhil.experiments.claims.Claim` asserts
(:mod:`modularhil.experiments.claims`) against our summary statistics and returns a
verdict with the numbers behind it; :func:`build_report` does so for every claim and
writes the report.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from typing import Any, Literal, assert_never

from modularhil.experiments.claims import (
    CLAIMS,
    EXPERT_CONFIDENCES,
    NUM_MODULES,
    QUERY_COSTS,
    TIMED_ALGORITHMS,
    TIMING_WORLD,
    AllOrLowest,
    Assertion,
    BestAlgorithms,
    BestSelectors,
    BinaryTreeHighestQueryCost,
    BinaryTreeUnderqueries,
    ConfidenceMostScalable,
    ExpertDegrades,
    FailedOrderAlgorithms,
    FailedOrderStructures,
    FeedingChoice,
    GraphBeatsConfidence,
    InvariantInN,
    InvariantInQ,
    LowExpertOverUnder,
    NotTestable,
    OverlapRaisesTaskCost,
    QucBeatsEfQte,
    QucMostRobust,
    QucWaSlowest,
    TaskZeroToOne,
    algorithm_method,
    selector_method,
    world,
)
from modularhil.experiments.figures import Summary
from modularhil.experiments.grids import (
    ALGORITHM_NAMES,
    CONFIDENCE_PAIRS,
    DEFAULT_WORLD,
    FIGURES,
    HETERO_PAIRS,
    SELECTOR_NAMES,
)
from modularhil.method import ALGORITHM_LABELS, SELECTOR_LABELS, Method
from modularhil.sim.generator import STRUCTURES, WorldSetting

SUPPORTED, PARTLY, NOT, UNTESTED = "supported", "partly supported", "not supported", "not tested"
TIMING_TIE = "within timing noise"
Verdict = tuple[str, str]

TIMING_MARGIN = 1.25
"""A Computation Time comparison counts only when one time is at least this many times
the other; closer than that, it is a tie that load on the machine alone can reverse."""


class Numbers:
    """Summary statistics by (world, method), with sampling error for Task Cost."""

    def __init__(
        self, summary: Summary, timing: Mapping[tuple[Any, ...], float] | None = None
    ) -> None:
        self.summary = summary
        self.timing = dict(timing or {})

    def row(self, w: WorldSetting, m: Method) -> dict[str, Any]:
        r = self.summary.get(w, m)
        if r is None:
            raise KeyError((w, m))
        return r

    def med(self, w: WorldSetting, m: Method, metric: str) -> float:
        return float(self.row(w, m)[f"{metric}_median"])

    def time_ms(self, w: WorldSetting, m: Method) -> float:
        """Computation Time per trial in ms: the repeated measurement where there is one
        (:func:`~modularhil.experiments.timing.repeated_timing`), else the grid's median."""
        self.row(w, m)  # KeyError when the cell was not run
        key = Summary.key(w, m)
        if key in self.timing:
            return 1e3 * float(self.timing[key])
        return 1e3 * self.med(w, m, "computation_time_s")

    def task(self, w: WorldSetting, m: Method) -> float:
        return float(self.row(w, m)["task_cost_mean"])

    def task_se(self, w: WorldSetting, m: Method) -> float:
        p, n = self.task(w, m), int(self.row(w, m)["trials"])
        return math.sqrt(max(p * (1 - p), 0.25 / n) / n)

    def task_le(self, w: WorldSetting, a: Method, b: Method) -> bool:
        """Task Cost of a <= that of b within two standard errors."""
        se = math.hypot(self.task_se(w, a), self.task_se(w, b))
        return self.task(w, a) <= self.task(w, b) + 2 * se


def _label(m: Method, by: Literal["selector", "algorithm"]) -> str:
    if by == "selector":
        return SELECTOR_LABELS[m.selector]
    return ALGORITHM_LABELS[m.algorithm]


def _verdict(ok: Iterable[bool]) -> str:
    flags = list(ok)
    if all(flags):
        return SUPPORTED
    return PARTLY if any(flags) else NOT


def _slower(a: float, b: float) -> bool | None:
    """Whether time ``a`` is clearly above ``b`` (True), clearly below (False), or within
    :data:`TIMING_MARGIN` of it (None: a tie, which load alone could reverse)."""
    if a >= TIMING_MARGIN * b:
        return True
    if b >= TIMING_MARGIN * a:
        return False
    return None


def _timing_verdict(results: Iterable[bool | None]) -> str:
    rs = list(results)
    if all(r is None for r in rs):
        return TIMING_TIE
    if all(rs):
        return SUPPORTED
    return NOT if not any(rs) else PARTLY


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _axis(w: WorldSetting) -> str:
    d = DEFAULT_WORLD
    parts = []
    if w.modules != d.modules:
        parts.append(f"N {w.modules}")
    if w.structure != d.structure:
        parts.append(w.structure)
    if (w.c_high, w.c_low) != (d.c_high, d.c_low):
        parts.append(f"({w.c_high:g}, {w.c_low:g})")
    if w.query_cost != d.query_cost:
        parts.append(f"q {w.query_cost:g}")
    if w.expert != d.expert:
        parts.append(f"c_expert {w.expert:g}")
    if w.beta != d.beta:
        parts.append(f"beta {w.beta:g}")
    return ", ".join(parts) or "defaults"


# ---- the checks, one per kind of assertion ----------------------------------------
def invariant_in_n(n: Numbers, a: InvariantInN) -> Verdict:
    flags, lines = [], []
    for m in a.methods:
        spans = {}
        for metric in ("query_cost", "failed_attempts", "total_timesteps"):
            vals = [n.med(world(modules=k), m, metric) for k in NUM_MODULES if k >= 5]
            spans[metric] = (min(vals), max(vals))
        tasks = [n.task(world(modules=k), m) for k in NUM_MODULES if k >= 5]
        ok = all(hi - lo < 1e-9 for lo, hi in spans.values()) and max(tasks) - min(tasks) <= 0.1
        flags.append(ok)
        lines.append(
            f"{_label(m, a.label)}: "
            + ", ".join(f"{k} {_fmt(lo)}..{_fmt(hi)}" for k, (lo, hi) in spans.items())
            + f", task cost {_fmt(min(tasks))}..{_fmt(max(tasks))}"
        )
    return _verdict(flags), "N = 5..100, medians: " + "; ".join(lines)


def quc_wa_slowest(n: Numbers) -> Verdict:
    others = tuple(x for x in TIMED_ALGORITHMS if x != "quc-wa")
    t = {x: n.time_ms(TIMING_WORLD, algorithm_method(x)) for x in (*others, "quc-wa")}
    verdict = _timing_verdict(_slower(t["quc-wa"], t[x]) for x in others)
    ev = "N = 100, ms per trial: " + ", ".join(
        f"{ALGORITHM_LABELS[x]} {v:.4f}" for x, v in t.items()
    )
    return verdict, ev


def confidence_most_scalable(n: Numbers) -> Verdict:
    others = ("brute-force", "graph")
    t = {s: n.time_ms(TIMING_WORLD, selector_method(s)) for s in ("confidence", *others)}
    verdict = _timing_verdict(_slower(t[s], t["confidence"]) for s in others)
    return verdict, "N = 100, ms per trial: " + ", ".join(
        f"{SELECTOR_LABELS[s]} {v:.4f}" for s, v in t.items()
    )


def best_algorithms(n: Numbers, a: BestAlgorithms) -> Verdict:
    flags, bad = [], []
    for w in a.worlds:
        for metric in a.metrics:
            vals = {x: n.med(w, algorithm_method(x), metric) for x in ALGORITHM_NAMES}
            ok = min(vals[x] for x in a.wanted) <= min(vals.values()) + 1e-9
            flags.append(ok)
            if not ok:
                best = min(vals, key=lambda x: vals[x])
                bad.append(
                    f"{a.where}={_axis(w)}: {metric} best is {ALGORITHM_LABELS[best]} "
                    f"({_fmt(vals[best])} vs {_fmt(min(vals[x] for x in a.wanted))})"
                )
    ev = f"{sum(flags)}/{len(flags)} (setting, metric) pairs" + (
        ": " + "; ".join(bad) if bad else ""
    )
    return _verdict(flags), ev


def all_or_lowest(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELECTOR_NAMES:
        m = selector_method(s)
        ok = True
        for metric in ("failed_attempts", "total_timesteps"):
            v_or = n.med(world(structure="all-or"), m, metric)
            others = [n.med(world(structure=x), m, metric) for x in STRUCTURES if x != "all-or"]
            ok &= v_or <= min(others) + 1e-9
        t_or = n.task(world(structure="all-or"), m)
        ok &= t_or <= min(n.task(world(structure=x), m) for x in STRUCTURES) + 1e-9
        flags.append(ok)
        lines.append(
            f"{SELECTOR_LABELS[s]}: task cost all-OR {_fmt(t_or)} vs "
            + "/".join(_fmt(n.task(world(structure=x), m)) for x in STRUCTURES if x != "all-or")
        )
    return _verdict(flags), "; ".join(lines)


# The paper's order names these four algorithms (not Query-For-All).
_ORDERED_ALGORITHMS = ("execute-first", "query-then-execute", "quc", "quc-wa")


def failed_order_algorithms(n: Numbers) -> Verdict:
    flags, lines = [], []
    for x in STRUCTURES:
        w = world(structure=x)
        f = {a: n.med(w, algorithm_method(a), "failed_attempts") for a in _ORDERED_ALGORITHMS}
        ok = f["execute-first"] >= f["query-then-execute"] >= max(f["quc"], f["quc-wa"])
        flags.append(ok)
        lines.append(f"{x}: " + " / ".join(_fmt(v) for v in f.values()))
    return _verdict(flags), "median failed attempts EF / QTE / QUC / QUC-WA: " + "; ".join(lines)


def failed_order_structures(n: Numbers) -> Verdict:
    mean_failed = {}
    for x in STRUCTURES:
        rows = [n.row(world(structure=x), algorithm_method(a)) for a in _ORDERED_ALGORITHMS]
        mean_failed[x] = sum(float(r["failed_attempts_mean"]) for r in rows) / len(rows)
    order = ("or-then-and", "all-and", "and-then-or", "all-or")
    ok = all(mean_failed[a] >= mean_failed[b] for a, b in itertools.pairwise(order))
    ev = "mean failed attempts over EF, QTE, QUC, QUC-WA: " + ", ".join(
        f"{x} {_fmt(mean_failed[x])}" for x in order
    )
    return (SUPPORTED if ok else NOT), ev


def best_selectors(n: Numbers, a: BestSelectors) -> Verdict:
    flags, bad = [], []
    for w in a.worlds:
        best_task = min(SELECTOR_NAMES, key=lambda s: n.task(w, selector_method(s)))
        best = selector_method(best_task)
        for s in a.wanted:
            m = selector_method(s)
            ok_task = n.task_le(w, m, best)
            steps = {x: n.med(w, selector_method(x), "total_timesteps") for x in SELECTOR_NAMES}
            ok_steps = steps[s] <= min(steps.values()) + 1e-9
            flags.append(ok_task and ok_steps)
            if not (ok_task and ok_steps):
                bad.append(
                    f"{a.where}={_axis(w)}: {SELECTOR_LABELS[s]} task {_fmt(n.task(w, m))} "
                    f"(best {_fmt(n.task(w, best))}), timesteps {_fmt(steps[s])} "
                    f"(best {_fmt(min(steps.values()))})"
                )
    ev = f"{sum(flags)}/{len(flags)} (setting, selector) pairs best within sampling error"
    return _verdict(flags), ev + (": " + "; ".join(bad) if bad else "")


def overlap_raises_task_cost(n: Numbers, a: OverlapRaisesTaskCost) -> Verdict:
    flags, lines = [], []
    for m in a.methods:
        t = [n.task(world(c_high=h, c_low=lo), m) for h, lo in CONFIDENCE_PAIRS]
        flags.append(t[-1] > t[0] + 1e-9 or (t[0] >= 1 - 1e-9))
        lines.append(f"{_label(m, a.label)} " + " -> ".join(_fmt(x) for x in t))
    return _verdict(flags), "Task Cost over (1, 0.1) ... (0.7, 0.4): " + "; ".join(lines)


def task_zero_to_one(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELECTOR_NAMES:
        if s == "never":
            continue
        t = [n.task(world(c_high=h, c_low=lo), selector_method(s)) for h, lo in CONFIDENCE_PAIRS]
        flags.append(t[0] <= 0.05 and t[-1] >= 0.8)
        lines.append(f"{SELECTOR_LABELS[s]} {_fmt(t[0])} -> {_fmt(t[-1])}")
    return _verdict(flags), "; ".join(lines)


def quc_most_robust(n: Numbers) -> Verdict:
    w = world(c_high=0.7, c_low=0.4)
    quc = algorithm_method("quc")
    t = {a: n.task(w, algorithm_method(a)) for a in ALGORITHM_NAMES}
    ok = all(n.task_le(w, quc, algorithm_method(a)) for a in ALGORITHM_NAMES)
    return (SUPPORTED if ok else NOT), "(0.7, 0.4) task cost: " + ", ".join(
        f"{ALGORITHM_LABELS[a]} {_fmt(v)}" for a, v in t.items()
    )


def quc_beats_ef_qte(n: Numbers) -> Verdict:
    quc = algorithm_method("quc")
    ef, qte = algorithm_method("execute-first"), algorithm_method("query-then-execute")
    flags, lines = [], []
    for h, lo in CONFIDENCE_PAIRS:
        w = world(c_high=h, c_low=lo)
        ok = all(
            n.task_le(w, quc, m)
            and n.med(w, quc, "failed_attempts") <= n.med(w, m, "failed_attempts")
            for m in (ef, qte)
        )
        flags.append(ok)
        lines.append(
            f"({h:g}, {lo:g}): task QUC {_fmt(n.task(w, quc))} vs EF "
            f"{_fmt(n.task(w, ef))} / QTE {_fmt(n.task(w, qte))}"
        )
    return _verdict(flags), "; ".join(lines)


def invariant_in_q(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELECTOR_NAMES:
        for metric in ("failed_attempts", "total_timesteps"):
            vals = [n.med(world(query_cost=q), selector_method(s), metric) for q in QUERY_COSTS]
            flags.append(max(vals) - min(vals) < 1e-9)
            if max(vals) - min(vals) >= 1e-9:
                lines.append(f"{SELECTOR_LABELS[s]} {metric} {_fmt(min(vals))}..{_fmt(max(vals))}")
    return _verdict(flags), (
        "varies: " + "; ".join(lines)
    ) if lines else "medians identical across q"


def binary_tree_highest_query_cost(n: Numbers) -> Verdict:
    flags, lines = [], []
    for q in QUERY_COSTS:
        w = world(query_cost=q)
        v = {s: n.med(w, selector_method(s), "query_cost") for s in SELECTOR_NAMES}
        flags.append(
            v["binary-tree"] >= max(v.values()) - 1e-9 and v["binary-tree"] > v["graph"] + 1e-9
        )
        lines.append(
            f"q {q:g}: BinaryTree {_fmt(v['binary-tree'])}, GraphQuery {_fmt(v['graph'])}, "
            f"BruteForce {_fmt(v['brute-force'])}"
        )
    return _verdict(flags), "; ".join(lines)


def expert_degrades(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELECTOR_NAMES:
        if s == "never":
            continue
        t = [n.task(world(expert=c), selector_method(s)) for c in EXPERT_CONFIDENCES]
        flags.append(t[-1] > t[0] + 1e-9)
        lines.append(f"{SELECTOR_LABELS[s]} " + " -> ".join(_fmt(x) for x in t))
    return _verdict(flags), "Task Cost at c_expert 1 -> 0.4: " + "; ".join(lines)


def binary_tree_underqueries(n: Numbers) -> Verdict:
    binary_tree, graph = selector_method("binary-tree"), selector_method("graph")
    flags, lines = [], []
    for c in EXPERT_CONFIDENCES:
        w = world(expert=c)
        bt, gq = n.task(w, binary_tree), n.task(w, graph)
        qb, qg = n.med(w, binary_tree, "query_cost"), n.med(w, graph, "query_cost")
        flags.append(qb < qg - 1e-9 and bt > gq)
        lines.append(
            f"c_expert {c:g}: BinaryTree query cost {_fmt(qb)} task {_fmt(bt)} vs "
            f"GraphQuery {_fmt(qg)} / {_fmt(gq)}"
        )
    return _verdict(flags), "; ".join(lines)


def low_expert_over_under(n: Numbers) -> Verdict:
    w = world(expert=0.4)
    quc, quc_wa = algorithm_method("quc"), algorithm_method("quc-wa")
    q_quc, q_wa = n.med(w, quc, "query_cost"), n.med(w, quc_wa, "query_cost")
    k_quc = float(n.row(w, quc)["total_timesteps_median"])
    ok = q_quc > q_wa + 1e-9
    return (SUPPORTED if ok else NOT), (
        f"c_expert 0.4: median query cost QUC {_fmt(q_quc)} (timesteps {_fmt(k_quc)}) "
        f"vs QUC-WA {_fmt(q_wa)}"
    )


def graph_beats_confidence(n: Numbers, a: GraphBeatsConfidence) -> Verdict:
    g, c = Method("graph", "quc-wa"), Method("confidence", "quc-wa")
    flags, better, lines = [], 0, []
    for h, lo in HETERO_PAIRS:
        for b in FIGURES["heterogeneity"].values:
            w = world(c_high=h, c_low=lo, beta=b)
            ok = (
                n.task_le(w, g, c)
                and n.med(w, g, "total_timesteps") <= n.med(w, c, "total_timesteps") + 1e-9
            )
            flags.append(ok)
            if n.task(w, g) < n.task(w, c) - 2 * math.hypot(n.task_se(w, g), n.task_se(w, c)):
                better += 1
            if not ok:
                lines.append(
                    f"({h:g}, {lo:g}) beta {b:g}: task {_fmt(n.task(w, g))} vs {_fmt(n.task(w, c))}"
                )
    verdict = _verdict(flags)
    if a.strict and verdict == SUPPORTED and better == 0:
        verdict = PARTLY
    ev = (
        f"GraphQuery at least as good in {sum(flags)}/{len(flags)} cells (Task Cost within "
        f"2 SE and median Total Timesteps); clearly better Task Cost in {better} cells"
    )
    return verdict, ev + (": worse at " + "; ".join(lines) if lines else "")


def feeding_choice(n: Numbers) -> Verdict:
    w = DEFAULT_WORLD
    cands = [selector_method(s) for s in SELECTOR_NAMES] + [
        algorithm_method(a) for a in ALGORITHM_NAMES
    ]
    best = Method("graph", "quc-wa")
    ok = all(
        n.task_le(w, best, m)
        and n.med(w, best, "total_timesteps") <= n.med(w, m, "total_timesteps") + 1e-9
        for m in cands
    )
    ties = [
        m.label
        for m in cands
        if m != best
        and abs(n.task(w, m) - n.task(w, best)) < 1e-9
        and abs(n.med(w, m, "total_timesteps") - n.med(w, best, "total_timesteps")) < 1e-9
    ]
    return (SUPPORTED if ok else NOT), (
        f"GraphQuery + QUC-WA: task cost {_fmt(n.task(w, best))}, median timesteps "
        f"{_fmt(n.med(w, best, 'total_timesteps'))}; tied: {', '.join(ties) or 'none'}"
    )


def evaluate(asserts: Assertion, n: Numbers) -> Verdict:
    """The verdict on what a claim asserts, and the numbers behind it (KeyError when a
    cell it needs was not run)."""
    match asserts:
        case InvariantInN():
            return invariant_in_n(n, asserts)
        case QucWaSlowest():
            return quc_wa_slowest(n)
        case ConfidenceMostScalable():
            return confidence_most_scalable(n)
        case BestAlgorithms():
            return best_algorithms(n, asserts)
        case BestSelectors():
            return best_selectors(n, asserts)
        case NotTestable():
            return UNTESTED, asserts.reason
        case AllOrLowest():
            return all_or_lowest(n)
        case FailedOrderAlgorithms():
            return failed_order_algorithms(n)
        case FailedOrderStructures():
            return failed_order_structures(n)
        case OverlapRaisesTaskCost():
            return overlap_raises_task_cost(n, asserts)
        case TaskZeroToOne():
            return task_zero_to_one(n)
        case QucMostRobust():
            return quc_most_robust(n)
        case QucBeatsEfQte():
            return quc_beats_ef_qte(n)
        case InvariantInQ():
            return invariant_in_q(n)
        case BinaryTreeHighestQueryCost():
            return binary_tree_highest_query_cost(n)
        case ExpertDegrades():
            return expert_degrades(n)
        case BinaryTreeUnderqueries():
            return binary_tree_underqueries(n)
        case LowExpertOverUnder():
            return low_expert_over_under(n)
        case GraphBeatsConfidence():
            return graph_beats_confidence(n, asserts)
        case FeedingChoice():
            return feeding_choice(n)
        case _:
            assert_never(asserts)


# ---- the report -------------------------------------------------------------------
SEMANTICS_NOTES = """\
## How our semantics differ from the reference code

These are settled in modularhil's docs/semantics.md#text-and-figures and
docs/semantics.md#reference-defects; they explain most differences from the paper's curves.

- **BinaryTreeQuery** is rebuilt from the current confidences at every call (the reference cached its
  tree or ordered modules by name), so it no longer keeps returning stale choices.
- **Mixed structures**: every module is classed by its own gate in P3 and r_hat (the reference left
  the AND/OR sets empty in AND-then-OR and OR-then-AND, so QUC stopped after one query and BruteForce
  lost its task term).
- **Expert noise** is drawn independently for every query of every trial (the reference re-seeded the
  noise generator identically for every trial).
- **MIP** excludes already-answered modules and is left out of the figures, as in the paper.
- **GraphQuery** forces one query (one graph copy per module not yet asked) and returns the first
  query edge on the cheapest path, following the paper's figures; it runs at every N.
- **N counts the state**: N = 10 means nine queryable modules; Total Timesteps counts every query and
  every execution, the successful one included (as in the figures).
- **Computation Time** is each trial's own: the wall time its selector and querying algorithm spend
  deciding (building the selector's view included, answers and executions not), summed over the
  episode. The batched engine gives every other metric; each trial is also played on its own through
  the one-episode loop, which times its own calls (and must play the same episode). Values are tens of
  microseconds per trial and noisy at that scale (one run's median moves under load).
- **Answers** are the module's correct output for its current inputs; a new answer invalidates the
  answers of every descendant, which may be asked again (this is why Query-For-All with GraphQuery
  can re-ask downstream modules and run into the horizon at large N).
"""  # noqa: E501 (the report's own lines)


TIMING_NOTE = (
    f"per-trial medians are minima over repeated replays of the compared cells "
    f"(one run's median moves several-fold under load); times within "
    f"{TIMING_MARGIN:g}x of each other count as ties"
)


def build_report(
    summary: Summary,
    trials: int,
    seed: int,
    wall_s: float | None,
    figures: list[str],
    timing: Mapping[tuple[Any, ...], float] | None = None,
) -> str:
    """The report; ``timing`` holds repeated Computation Time measurements
    (:func:`~modularhil.experiments.timing.repeated_timing`) for the timing claims."""
    n = Numbers(summary, timing)
    lines = [
        "# Reproduction of the synthetic study",
        "",
        f"{trials} trials per cell, seed {seed}."
        + (f" Grid wall time {wall_s:.1f} s." if wall_s is not None else ""),
        "Figures: " + ", ".join(f"[{f}]({f}.png)" for f in figures) + ".",
        "",
        "Each claim the paper makes about these experiments (appendix key takeaways and "
        "recommendations, and the main text's summary of Fig. 4), checked against our numbers. "
        "Task Cost comparisons allow two standard errors; other comparisons use medians.",
    ]
    counts: dict[str, int] = {}
    section = None
    for c in CLAIMS:
        if c.section != section:
            section = c.section
            lines += ["", f"## {section}", ""]
        try:
            verdict, evidence = evaluate(c.asserts, n)
        except KeyError:
            verdict, evidence = UNTESTED, "the cells this claim needs were not run (see --only)"
        counts[verdict] = counts.get(verdict, 0) + 1
        lines.append(f"- **{verdict}** — {c.text}")
        lines.append(f"  - ours: {evidence}")
        if c.timing:
            lines.append(f"  - timing-dependent: {TIMING_NOTE}")
        if verdict != SUPPORTED and c.why_not:
            lines.append(f"  - why: {c.why_not}")
    lines += ["", "## Tally", ""]
    lines += [f"- {k}: {v}" for k, v in sorted(counts.items())]
    lines += ["", SEMANTICS_NOTES]
    return "\n".join(lines) + "\n"
