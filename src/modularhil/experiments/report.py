"""``report.md``: each written claim of the paper about the synthetic study, checked.

Every claim of the appendix's "Key takeaways" and "Recommendations" (and the main
text's summaries of Fig. 4) is a :class:`Claim` with a check that reads our summary
statistics and returns a verdict with the numbers behind it. Where our numbers do
not support a claim, the report says why (often one of the reference code's
defects, docs/semantics.md#reference-defects, or a point where we follow the paper's
figures, docs/semantics.md#text-and-figures).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from modularhil.experiments.figures import Summary
from modularhil.experiments.grids import (
    CONFIDENCE_PAIRS,
    DEFAULT_WORLD,
    FIGURES,
    HETERO_PAIRS,
)
from modularhil.method import ALGORITHM_LABELS, SELECTOR_LABELS, Method
from modularhil.sim.generator import STRUCTURES, WorldSetting

SUPPORTED, PARTLY, NOT, UNTESTED = "supported", "partly supported", "not supported", "not tested"
TIMING_TIE = "within timing noise"
Verdict = tuple[str, str]

TIMING_MARGIN = 1.25
"""A Computation Time comparison counts only when one time is at least this many times
the other; closer than that, it is a tie that load on the machine alone can reverse."""


def W(**kw: Any) -> WorldSetting:
    return replace(DEFAULT_WORLD, **kw)


def S(name: str) -> Method:
    return Method(name, "quc-wa")


def A(name: str) -> Method:
    return Method("graph", name)


SELS = ("never", "topo", "confidence", "brute-force", "binary-tree", "graph")
ALGS = ("execute-first", "query-then-execute", "quc", "quc-wa", "query-for-all")
NS = FIGURES["num-modules"].values
TIMING_WORLD = W(modules=100)
TIMING_CELLS = tuple(
    (TIMING_WORLD, m)
    for m in (
        *(A(a) for a in ("execute-first", "query-then-execute", "quc", "quc-wa")),
        *(S(s) for s in ("confidence", "brute-force")),
    )
)
"""The cells whose Computation Time a claim compares (S("graph") is A("quc-wa"))."""


class Numbers:
    """Summary statistics by (world, method), with sampling error for Task Cost."""

    def __init__(
        self, summary: Summary, timing: Mapping[tuple[Any, ...], float] | None = None
    ) -> None:
        self.s = summary
        self.timing = dict(timing or {})

    def row(self, w: WorldSetting, m: Method) -> dict[str, Any]:
        r = self.s.get(w, m)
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


def _sname(m: Method) -> str:
    return SELECTOR_LABELS[m.selector]


def _aname(m: Method) -> str:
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


# ---- the checks -------------------------------------------------------------------
def invariant_in_n(
    methods: list[Method], label: Callable[[Method], str]
) -> Callable[[Numbers], Verdict]:
    def check(n: Numbers) -> Verdict:
        flags, lines = [], []
        for m in methods:
            spans = {}
            for metric in ("query_cost", "failed_attempts", "total_timesteps"):
                vals = [n.med(W(modules=k), m, metric) for k in NS if k >= 5]
                spans[metric] = (min(vals), max(vals))
            tasks = [n.task(W(modules=k), m) for k in NS if k >= 5]
            ok = all(hi - lo < 1e-9 for lo, hi in spans.values()) and max(tasks) - min(tasks) <= 0.1
            flags.append(ok)
            lines.append(
                f"{label(m)}: "
                + ", ".join(f"{k} {_fmt(lo)}..{_fmt(hi)}" for k, (lo, hi) in spans.items())
                + f", task cost {_fmt(min(tasks))}..{_fmt(max(tasks))}"
            )
        return _verdict(flags), "N = 5..100, medians: " + "; ".join(lines)

    return check


def quc_wa_slowest(n: Numbers) -> Verdict:
    others = ("execute-first", "query-then-execute", "quc")
    t = {a: n.time_ms(TIMING_WORLD, A(a)) for a in (*others, "quc-wa")}
    verdict = _timing_verdict(_slower(t["quc-wa"], t[a]) for a in others)
    ev = "N = 100, ms per trial: " + ", ".join(
        f"{ALGORITHM_LABELS[a]} {v:.4f}" for a, v in t.items()
    )
    return verdict, ev


def confidence_most_scalable(n: Numbers) -> Verdict:
    others = ("brute-force", "graph")
    t = {s: n.time_ms(TIMING_WORLD, S(s)) for s in ("confidence", *others)}
    verdict = _timing_verdict(_slower(t[s], t["confidence"]) for s in others)
    return verdict, "N = 100, ms per trial: " + ", ".join(
        f"{SELECTOR_LABELS[s]} {v:.4f}" for s, v in t.items()
    )


def best_algorithms(
    worlds: list[WorldSetting], wanted: tuple[str, ...], metrics: tuple[str, ...], where: str
) -> Callable[[Numbers], Verdict]:
    def check(n: Numbers) -> Verdict:
        flags, bad = [], []
        for w in worlds:
            for metric in metrics:
                vals = {a: n.med(w, A(a), metric) for a in ALGS}
                ok = min(vals[a] for a in wanted) <= min(vals.values()) + 1e-9
                flags.append(ok)
                if not ok:
                    best = min(vals, key=lambda a: vals[a])
                    bad.append(
                        f"{where}={_axis(w)}: {metric} best is {ALGORITHM_LABELS[best]} "
                        f"({_fmt(vals[best])} vs {_fmt(min(vals[a] for a in wanted))})"
                    )
        ev = f"{sum(flags)}/{len(flags)} (setting, metric) pairs" + (
            ": " + "; ".join(bad) if bad else ""
        )
        return _verdict(flags), ev

    return check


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


def all_or_lowest(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELS:
        m = S(s)
        ok = True
        for metric in ("failed_attempts", "total_timesteps"):
            v_or = n.med(W(structure="all-or"), m, metric)
            others = [n.med(W(structure=x), m, metric) for x in STRUCTURES if x != "all-or"]
            ok &= v_or <= min(others) + 1e-9
        t_or = n.task(W(structure="all-or"), m)
        ok &= t_or <= min(n.task(W(structure=x), m) for x in STRUCTURES) + 1e-9
        flags.append(ok)
        lines.append(
            f"{SELECTOR_LABELS[s]}: task cost all-OR {_fmt(t_or)} vs "
            + "/".join(_fmt(n.task(W(structure=x), m)) for x in STRUCTURES if x != "all-or")
        )
    return _verdict(flags), "; ".join(lines)


def failed_order_algorithms(n: Numbers) -> Verdict:
    flags, lines = [], []
    for x in STRUCTURES:
        w = W(structure=x)
        f = {
            a: n.med(w, A(a), "failed_attempts")
            for a in ("execute-first", "query-then-execute", "quc", "quc-wa")
        }
        ok = f["execute-first"] >= f["query-then-execute"] >= max(f["quc"], f["quc-wa"])
        flags.append(ok)
        lines.append(f"{x}: " + " / ".join(_fmt(v) for v in f.values()))
    return _verdict(flags), "median failed attempts EF / QTE / QUC / QUC-WA: " + "; ".join(lines)


def failed_order_structures(n: Numbers) -> Verdict:
    algs = ("execute-first", "query-then-execute", "quc", "quc-wa")
    mean_failed = {}
    for x in STRUCTURES:
        rows = [n.row(W(structure=x), A(a)) for a in algs]
        mean_failed[x] = sum(float(r["failed_attempts_mean"]) for r in rows) / len(rows)
    order = ("or-then-and", "all-and", "and-then-or", "all-or")
    ok = all(mean_failed[a] >= mean_failed[b] for a, b in itertools.pairwise(order))
    ev = "mean failed attempts over EF, QTE, QUC, QUC-WA: " + ", ".join(
        f"{x} {_fmt(mean_failed[x])}" for x in order
    )
    return (SUPPORTED if ok else NOT), ev


def best_selectors(
    worlds: list[WorldSetting], wanted: tuple[str, ...], where: str
) -> Callable[[Numbers], Verdict]:
    def check(n: Numbers) -> Verdict:
        flags, bad = [], []
        for w in worlds:
            best_task = min(SELS, key=lambda s: n.task(w, S(s)))
            for s in wanted:
                ok_task = n.task_le(w, S(s), S(best_task))
                steps = {x: n.med(w, S(x), "total_timesteps") for x in SELS}
                ok_steps = steps[s] <= min(steps.values()) + 1e-9
                flags.append(ok_task and ok_steps)
                if not (ok_task and ok_steps):
                    bad.append(
                        f"{where}={_axis(w)}: {SELECTOR_LABELS[s]} task {_fmt(n.task(w, S(s)))} "
                        f"(best {_fmt(n.task(w, S(best_task)))}), timesteps {_fmt(steps[s])} "
                        f"(best {_fmt(min(steps.values()))})"
                    )
        ev = f"{sum(flags)}/{len(flags)} (setting, selector) pairs best within sampling error"
        return _verdict(flags), ev + (": " + "; ".join(bad) if bad else "")

    return check


def overlap_raises_task_cost(
    methods: list[Method], label: Callable[[Method], str]
) -> Callable[[Numbers], Verdict]:
    def check(n: Numbers) -> Verdict:
        flags, lines = [], []
        for m in methods:
            t = [n.task(W(c_high=h, c_low=lo), m) for h, lo in CONFIDENCE_PAIRS]
            flags.append(t[-1] > t[0] + 1e-9 or (t[0] >= 1 - 1e-9))
            lines.append(f"{label(m)} " + " -> ".join(_fmt(x) for x in t))
        return _verdict(flags), "Task Cost over (1, 0.1) ... (0.7, 0.4): " + "; ".join(lines)

    return check


def task_zero_to_one(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELS:
        if s == "never":
            continue
        t = [n.task(W(c_high=h, c_low=lo), S(s)) for h, lo in CONFIDENCE_PAIRS]
        flags.append(t[0] <= 0.05 and t[-1] >= 0.8)
        lines.append(f"{SELECTOR_LABELS[s]} {_fmt(t[0])} -> {_fmt(t[-1])}")
    return _verdict(flags), "; ".join(lines)


def quc_most_robust(n: Numbers) -> Verdict:
    w = W(c_high=0.7, c_low=0.4)
    t = {a: n.task(w, A(a)) for a in ALGS}
    ok = all(n.task_le(w, A("quc"), A(a)) for a in ALGS)
    return (SUPPORTED if ok else NOT), "(0.7, 0.4) task cost: " + ", ".join(
        f"{ALGORITHM_LABELS[a]} {_fmt(v)}" for a, v in t.items()
    )


def quc_beats_ef_qte(n: Numbers) -> Verdict:
    flags, lines = [], []
    for h, lo in CONFIDENCE_PAIRS:
        w = W(c_high=h, c_low=lo)
        ok = all(
            n.task_le(w, A("quc"), A(a))
            and n.med(w, A("quc"), "failed_attempts") <= n.med(w, A(a), "failed_attempts")
            for a in ("execute-first", "query-then-execute")
        )
        flags.append(ok)
        lines.append(
            f"({h:g}, {lo:g}): task QUC {_fmt(n.task(w, A('quc')))} vs EF "
            f"{_fmt(n.task(w, A('execute-first')))} / QTE {_fmt(n.task(w, A('query-then-execute')))}"
        )
    return _verdict(flags), "; ".join(lines)


def invariant_in_q(n: Numbers) -> Verdict:
    flags, lines = [], []
    for s in SELS:
        for metric in ("failed_attempts", "total_timesteps"):
            vals = [n.med(W(query_cost=q), S(s), metric) for q in FIGURES["query-cost"].values]
            flags.append(max(vals) - min(vals) < 1e-9)
            if max(vals) - min(vals) >= 1e-9:
                lines.append(f"{SELECTOR_LABELS[s]} {metric} {_fmt(min(vals))}..{_fmt(max(vals))}")
    return _verdict(flags), (
        "varies: " + "; ".join(lines)
    ) if lines else "medians identical across q"


def binary_tree_highest_query_cost(n: Numbers) -> Verdict:
    flags, lines = [], []
    for q in FIGURES["query-cost"].values:
        w = W(query_cost=q)
        v = {s: n.med(w, S(s), "query_cost") for s in SELS}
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
    for s in SELS:
        if s in ("never",):
            continue
        t = [n.task(W(expert=c), S(s)) for c in FIGURES["expert"].values]
        flags.append(t[-1] > t[0] + 1e-9)
        lines.append(f"{SELECTOR_LABELS[s]} " + " -> ".join(_fmt(x) for x in t))
    return _verdict(flags), "Task Cost at c_expert 1 -> 0.4: " + "; ".join(lines)


def binary_tree_underqueries(n: Numbers) -> Verdict:
    flags, lines = [], []
    for c in FIGURES["expert"].values:
        w = W(expert=c)
        bt, gq = n.task(w, S("binary-tree")), n.task(w, S("graph"))
        qb, qg = n.med(w, S("binary-tree"), "query_cost"), n.med(w, S("graph"), "query_cost")
        flags.append(qb < qg - 1e-9 and bt > gq)
        lines.append(
            f"c_expert {c:g}: BinaryTree query cost {_fmt(qb)} task {_fmt(bt)} vs "
            f"GraphQuery {_fmt(qg)} / {_fmt(gq)}"
        )
    return _verdict(flags), "; ".join(lines)


def low_expert_over_under(n: Numbers) -> Verdict:
    w = W(expert=0.4)
    q_quc, q_wa = n.med(w, A("quc"), "query_cost"), n.med(w, A("quc-wa"), "query_cost")
    k_quc = float(n.row(w, A("quc"))["total_timesteps_median"])
    ok = q_quc > q_wa + 1e-9
    return (SUPPORTED if ok else NOT), (
        f"c_expert 0.4: median query cost QUC {_fmt(q_quc)} (timesteps {_fmt(k_quc)}) vs QUC-WA {_fmt(q_wa)}"
    )


def graph_beats_confidence(strict: bool) -> Callable[[Numbers], Verdict]:
    def check(n: Numbers) -> Verdict:
        g, c = Method("graph", "quc-wa"), Method("confidence", "quc-wa")
        flags, better, lines = [], 0, []
        for h, lo in HETERO_PAIRS:
            for b in FIGURES["heterogeneity"].values:
                w = W(c_high=h, c_low=lo, beta=b)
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
        if strict and verdict == SUPPORTED and better == 0:
            verdict = PARTLY
        ev = (
            f"GraphQuery at least as good in {sum(flags)}/{len(flags)} cells (Task Cost within 2 SE and "
            f"median Total Timesteps); clearly better Task Cost in {better} cells"
        )
        return verdict, ev + (": worse at " + "; ".join(lines) if lines else "")

    return check


def feeding_choice(n: Numbers) -> Verdict:
    w = DEFAULT_WORLD
    cands = [S(s) for s in SELS] + [A(a) for a in ALGS]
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


@dataclass(frozen=True)
class Claim:
    section: str
    text: str
    check: Callable[[Numbers], Verdict]
    why_not: str = ""
    figure: str = ""
    timing: bool = False
    """The check compares Computation Times (see :data:`TIMING_MARGIN`)."""


SEL_MAIN = [S(s) for s in ("confidence", "brute-force", "binary-tree", "graph")]
ALG_MAIN = [A(a) for a in ("execute-first", "query-then-execute", "quc", "quc-wa")]
NON_OR = [W(structure=x) for x in STRUCTURES if x != "all-or"]

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Number of modules N",
        "Module selectors: all metrics except Computation Time are invariant "
        "to N for all methods except NeverQuery and TopoQuery.",
        invariant_in_n(SEL_MAIN, _sname),
        "At N = 3 the graph has two modules, both low, which is why the check starts at N = 5.",
        "num-modules",
    ),
    Claim(
        "Number of modules N",
        "Querying algorithms: all metrics except Computation Time are invariant "
        "to N for all methods except Query-For-All.",
        invariant_in_n(ALG_MAIN, _aname),
        "",
        "num-modules",
    ),
    Claim(
        "Number of modules N",
        "Query-until-Confident-Workload-Aware has the highest Computation Time "
        "(an extra step predicts the query cost); the other three are nearly identical.",
        quc_wa_slowest,
        "Our QUC-WA's stopping test is one comparison on numbers the view already "
        "holds; in the reference the cost prediction was a separate, slower step. Query-For-All "
        "is by far the slowest here because it makes the most selector calls.",
        "num-modules",
        timing=True,
    ),
    Claim(
        "Number of modules N",
        "Recommendation: BruteForce, GraphQuery or ConfidenceQuery, the latter "
        "being the most scalable to large module graphs.",
        confidence_most_scalable,
        "All three of our selectors are O(N) closed forms (docs/semantics.md#selectors); "
        "ConfidenceQuery is still "
        "the cheapest but the gap is microseconds, not the reference's orders of magnitude.",
        "num-modules",
        timing=True,
    ),
    Claim(
        "Number of modules N",
        "Recommendation: Query-until-Confident or QUC-WA minimise Failed Attempts "
        "and Total Timesteps.",
        best_algorithms(
            [W(modules=k) for k in NS],
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "N",
        ),
        "",
        "num-modules",
    ),
    Claim(
        "Number of modules N",
        "When confidences differ from (1, 0.1), selector performance degrades at "
        "large N through numerical underflow (BinaryTreeQuery most, then GraphQuery, then BruteForce).",
        lambda n: (UNTESTED, "The grid varies N only at (1, 0.1)."),
        "Our products are computed in log space, so underflow cannot occur by construction "
        "(tests/test_objectives.py checks N = 100).",
        "num-modules",
    ),
    Claim(
        "Graph structure",
        "All metrics (except Query Cost) are lower for the all-OR structure.",
        all_or_lowest,
        "",
        "structure",
    ),
    Claim(
        "Graph structure",
        "Both QUC variants have the lowest Failed Attempts, except in all-OR "
        "(where Execute-First and Query-then-Execute do better); recommendation for non-redundant "
        "architectures.",
        best_algorithms(NON_OR, ("quc", "quc-wa"), ("failed_attempts",), "structure"),
        "",
        "structure",
    ),
    Claim(
        "Graph structure",
        "Failed Attempts: Execute-First > Query-then-Execute > QUC ~ QUC-WA "
        "regardless of structure.",
        failed_order_algorithms,
        "",
        "structure",
    ),
    Claim(
        "Graph structure",
        "Failed Attempts across structures: OR-then-AND > all-AND > AND-then-OR > all-OR.",
        failed_order_structures,
        "",
        "structure",
    ),
    Claim(
        "Graph structure",
        "Recommendation: BruteForce, GraphQuery or ConfidenceQuery perform best "
        "across redundancy structures (GraphQuery competitive even when its proxy does not match).",
        best_selectors(
            [W(structure=x) for x in STRUCTURES],
            ("confidence", "brute-force", "graph"),
            "structure",
        ),
        "In all-OR one autonomous execution usually succeeds, so NeverQuery and TopoQuery need "
        "fewer timesteps (the paper's structure section says so too); the three recommended "
        "selectors are best on Task Cost everywhere.",
        "structure",
    ),
    Claim(
        "Confidence values",
        "Module selectors: all metrics are higher when confidences overlap.",
        overlap_raises_task_cost([S(s) for s in SELS if s != "never"], _sname),
        "TopoQuery with QUC-WA almost never asks (its first module is usually a confident one whose "
        "gain is below the query cost), so its Task Cost is near 1 at every confidence level.",
        "confidence",
    ),
    Claim(
        "Confidence values",
        "Task Cost of every selector except NeverQuery rises from 0.0 to 1.0 with "
        "less-separated confidences.",
        task_zero_to_one,
        "With our semantics the rise is large but not always to 1.0 at (0.7, 0.4).",
        "confidence",
    ),
    Claim(
        "Confidence values",
        "Query-until-Confident is the most robust querying algorithm to overlapping confidences.",
        quc_most_robust,
        "",
        "confidence",
    ),
    Claim(
        "Confidence values",
        "QUC has lower Task Cost and Failed Attempts than Execute-First and Query-then-Execute.",
        quc_beats_ef_qte,
        "",
        "confidence",
    ),
    Claim(
        "Confidence values",
        "Recommendation: BruteForce or GraphQuery, the most competitive selectors "
        "regardless of the confidence level.",
        best_selectors(
            [W(c_high=h, c_low=lo) for h, lo in CONFIDENCE_PAIRS],
            ("brute-force", "graph"),
            "confidences",
        ),
        "",
        "confidence",
    ),
    Claim(
        "Query cost",
        "Module selectors: Failed Attempts and Total Timesteps are invariant to q.",
        invariant_in_q,
        "",
        "query-cost",
    ),
    Claim(
        "Query cost",
        "BruteForce, GraphQuery and ConfidenceQuery have lower Total Timesteps than the "
        "other selectors (recommendation: any of them, whatever the workload).",
        best_selectors(
            [W(query_cost=q) for q in FIGURES["query-cost"].values],
            ("confidence", "brute-force", "graph"),
            "q",
        ),
        "",
        "query-cost",
    ),
    Claim(
        "Query cost",
        "BinaryTreeQuery has the highest Query Cost; BruteForce and GraphQuery lower.",
        binary_tree_highest_query_cost,
        "The reference's BinaryTreeQuery did not rebuild its tree from the current confidences "
        "(docs/semantics.md#reference-defects), so it kept choosing stale modules; "
        "ours is rebuilt at every call and "
        "picks the same low-confidence modules as BruteForce.",
        "query-cost",
    ),
    Claim(
        "Query cost",
        "Both QUC variants have the lowest Failed Attempts and Total Timesteps at every "
        "query cost.",
        best_algorithms(
            [W(query_cost=q) for q in FIGURES["query-cost"].values],
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "q",
        ),
        "",
        "query-cost",
    ),
    Claim(
        "Expert confidence",
        "Performance of all module selectors degrades as c_expert decreases.",
        expert_degrades,
        "",
        "expert",
    ),
    Claim(
        "Expert confidence",
        "BruteForce, GraphQuery and ConfidenceQuery perform best at high expert confidence.",
        best_selectors(
            [W(expert=c) for c in (1.0, 0.8)], ("confidence", "brute-force", "graph"), "c_expert"
        ),
        "",
        "expert",
    ),
    Claim(
        "Expert confidence",
        "BinaryTreeQuery under-queries regardless of c_expert, leading to high Task Cost.",
        binary_tree_underqueries,
        "Again the reference's stale tree (docs/semantics.md#reference-defects); "
        "rebuilt every call it queries like BruteForce.",
        "expert",
    ),
    Claim(
        "Expert confidence",
        "At high c_expert both QUC variants are best in Total Timesteps and Failed Attempts.",
        best_algorithms(
            [W(expert=c) for c in (1.0, 0.8)],
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "c_expert",
        ),
        "At c_expert 0.8 a wrong answer leaves a faulty module looking fixed; QUC keeps querying "
        "while r_hat stays low, whereas Query-then-Execute's executions end some trials sooner.",
        "expert",
    ),
    Claim(
        "Expert confidence",
        "At low c_expert Query-until-Confident over-queries (r_hat never exceeds "
        "tau) while QUC-WA under-queries (the gain c_expert - c_i stays below lambda q).",
        low_expert_over_under,
        "",
        "expert",
    ),
    Claim(
        "Module heterogeneity",
        "GraphQuery outperforms ConfidenceQuery in Total Timesteps and Task Cost, "
        "especially when confidences overlap or the workload variance beta is high.",
        graph_beats_confidence(strict=True),
        "",
        "heterogeneity",
    ),
    Claim(
        "Module heterogeneity",
        "GraphQuery performs at least as well as ConfidenceQuery across these settings.",
        graph_beats_confidence(strict=False),
        "",
        "heterogeneity",
    ),
    Claim(
        "Bite acquisition choice",
        "At N = 10, all-AND, (1, 0.1), q = 0.32, c_expert = 1, GraphQuery + "
        "QUC-WA minimises Total Timesteps and Task Cost (BruteForce equally competitive).",
        feeding_choice,
        "",
        "fig4",
    ),
)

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
- **Computation Time** comes from the batched engine: the selector and algorithm time of each
  lockstep step over all trials of a cell is split evenly over the trials in that step, so trials that
  outlast the others carry more of the fixed per-call overhead. Values are microseconds per trial and
  noisy at that scale; they are not comparable with the reference's per-trial timings.
- **Answers** are the module's correct output for its current inputs; a new answer invalidates the
  answers of every descendant, which may be asked again (this is why Query-For-All with GraphQuery
  can re-ask downstream modules and run into the horizon at large N).
"""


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
            verdict, evidence = c.check(n)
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


def verdicts(summary: Summary) -> list[tuple[Claim, str, str]]:
    n = Numbers(summary)
    out = []
    for c in CLAIMS:
        try:
            v, e = c.check(n)
        except KeyError:
            v, e = UNTESTED, "cells not run"
        out.append((c, v, e))
    return out
