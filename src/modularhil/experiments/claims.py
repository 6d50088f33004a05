"""The paper's written claims about the synthetic study, as data.

Every claim of the appendix's "Key takeaways" and "Recommendations" (and the main
text's summaries of Fig. 4) is a :class:`Claim`: its section, its words, and what it
asserts about our summary statistics, as one of the assertion records below (which
cells, which methods, which metrics). Nothing here reads numbers:
:mod:`modularhil.experiments.checks` evaluates the assertions and writes
``report.md``. Where our numbers do not support a claim, ``why_not`` says why (often
one of the reference code's defects, docs/semantics.md#reference-defects, or a point
where we follow the paper's figures, docs/semantics.md#text-and-figures).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

from modularhil.experiments.grids import (
    ALGORITHM_NAMES,
    CONFIDENCE_PAIRS,
    DEFAULT_WORLD,
    FIGURES,
    SELECTOR_NAMES,
)
from modularhil.method import Method
from modularhil.sim.generator import STRUCTURES, WorldSetting


def world(**changes: Any) -> WorldSetting:
    """The paper's default world with ``changes`` (:class:`WorldSetting` fields)."""
    return replace(DEFAULT_WORLD, **changes)


def selector_method(name: str) -> Method:
    """Selector ``name`` as the figures' selector rows run it (with QUC-WA)."""
    return Method(name, "quc-wa")


def algorithm_method(name: str) -> Method:
    """Querying algorithm ``name`` as the figures' algorithm rows run it (with GraphQuery)."""
    return Method("graph", name)


NUM_MODULES = FIGURES["num-modules"].values
QUERY_COSTS = FIGURES["query-cost"].values
EXPERT_CONFIDENCES = FIGURES["expert"].values
HIGH_EXPERT_CONFIDENCES = (1.0, 0.8)
"""The "high expert confidence" of the expert-confidence claims."""

TIMING_WORLD = world(modules=100)
# The timing claims name their methods: QUC-WA against the other three algorithms
# (Query-For-All is not one of them), and ConfidenceQuery against BruteForce and
# GraphQuery (GraphQuery with QUC-WA is the algorithm cell of QUC-WA).
TIMED_ALGORITHMS = ("execute-first", "query-then-execute", "quc", "quc-wa")
TIMED_SELECTORS = ("confidence", "brute-force")
TIMING_CELLS = tuple(
    (TIMING_WORLD, m)
    for m in (
        *(algorithm_method(a) for a in TIMED_ALGORITHMS),
        *(selector_method(s) for s in TIMED_SELECTORS),
    )
)
"""The cells whose Computation Time a claim compares (``selector_method("graph")`` is
``algorithm_method("quc-wa")``)."""


# ---- what a claim asserts ---------------------------------------------------------
@dataclass(frozen=True)
class InvariantInN:
    """Each method's median Query Cost, Failed Attempts and Total Timesteps are the same
    at every N >= 5, and its Task Cost varies by at most 0.1."""

    methods: tuple[Method, ...]
    label: Literal["selector", "algorithm"]
    """Which half of each method the evidence names it by."""


@dataclass(frozen=True)
class QucWaSlowest:
    """At N = 100, QUC-WA's Computation Time is clearly above that of Execute-First,
    Query-then-Execute and QUC."""


@dataclass(frozen=True)
class ConfidenceMostScalable:
    """At N = 100, ConfidenceQuery's Computation Time is clearly below that of
    BruteForce and GraphQuery."""


@dataclass(frozen=True)
class BestAlgorithms:
    """In every world and metric, the best median of the ``wanted`` algorithms is the
    best of all algorithms."""

    worlds: tuple[WorldSetting, ...]
    wanted: tuple[str, ...]
    metrics: tuple[str, ...]
    where: str
    """The name of the varied setting, for the evidence."""


@dataclass(frozen=True)
class BestSelectors:
    """In every world, each ``wanted`` selector has the best Task Cost (within sampling
    error) and the best median Total Timesteps of all selectors."""

    worlds: tuple[WorldSetting, ...]
    wanted: tuple[str, ...]
    where: str
    """The name of the varied setting, for the evidence."""


@dataclass(frozen=True)
class NotTestable:
    """Our grid cannot test the claim, for ``reason``."""

    reason: str


@dataclass(frozen=True)
class AllOrLowest:
    """For every selector, all-OR has the lowest median Failed Attempts and Total
    Timesteps and the lowest Task Cost of the structures."""


@dataclass(frozen=True)
class FailedOrderAlgorithms:
    """In every structure, median Failed Attempts: Execute-First >= Query-then-Execute
    >= both QUC variants."""


@dataclass(frozen=True)
class FailedOrderStructures:
    """Mean Failed Attempts over Execute-First, Query-then-Execute, QUC and QUC-WA:
    OR-then-AND >= all-AND >= AND-then-OR >= all-OR."""


@dataclass(frozen=True)
class OverlapRaisesTaskCost:
    """Each method's Task Cost is higher at (0.7, 0.4) than at (1, 0.1) (or already 1)."""

    methods: tuple[Method, ...]
    label: Literal["selector", "algorithm"]
    """Which half of each method the evidence names it by."""


@dataclass(frozen=True)
class TaskZeroToOne:
    """Every selector but NeverQuery has Task Cost <= 0.05 at (1, 0.1) and >= 0.8 at
    (0.7, 0.4)."""


@dataclass(frozen=True)
class QucMostRobust:
    """At (0.7, 0.4), QUC's Task Cost is the lowest of the algorithms (within sampling
    error)."""


@dataclass(frozen=True)
class QucBeatsEfQte:
    """At every confidence pair, QUC's Task Cost (within sampling error) and median
    Failed Attempts are at most those of Execute-First and Query-then-Execute."""


@dataclass(frozen=True)
class InvariantInQ:
    """Every selector's median Failed Attempts and Total Timesteps are the same at every q."""


@dataclass(frozen=True)
class BinaryTreeHighestQueryCost:
    """At every q, BinaryTreeQuery's median Query Cost is the highest of the selectors
    and above GraphQuery's."""


@dataclass(frozen=True)
class ExpertDegrades:
    """Every selector but NeverQuery has a higher Task Cost at c_expert 0.4 than at 1."""


@dataclass(frozen=True)
class BinaryTreeUnderqueries:
    """At every c_expert, BinaryTreeQuery has a lower median Query Cost and a higher
    Task Cost than GraphQuery."""


@dataclass(frozen=True)
class LowExpertOverUnder:
    """At c_expert 0.4, QUC's median Query Cost is above QUC-WA's."""


@dataclass(frozen=True)
class GraphBeatsConfidence:
    """In every heterogeneity cell, GraphQuery's Task Cost (within sampling error) and
    median Total Timesteps are at most ConfidenceQuery's; ``strict`` also wants at least
    one cell where its Task Cost is clearly lower."""

    strict: bool


@dataclass(frozen=True)
class FeedingChoice:
    """In the default world, GraphQuery + QUC-WA has a Task Cost (within sampling error)
    and median Total Timesteps at most those of every method of the figures."""


Assertion = (
    InvariantInN
    | QucWaSlowest
    | ConfidenceMostScalable
    | BestAlgorithms
    | BestSelectors
    | NotTestable
    | AllOrLowest
    | FailedOrderAlgorithms
    | FailedOrderStructures
    | OverlapRaisesTaskCost
    | TaskZeroToOne
    | QucMostRobust
    | QucBeatsEfQte
    | InvariantInQ
    | BinaryTreeHighestQueryCost
    | ExpertDegrades
    | BinaryTreeUnderqueries
    | LowExpertOverUnder
    | GraphBeatsConfidence
    | FeedingChoice
)


@dataclass(frozen=True)
class Claim:
    """One written claim of the paper and what it asserts about our numbers."""

    section: str
    text: str
    asserts: Assertion
    why_not: str = ""
    """Why our numbers may not support the claim (shown unless they do)."""
    figure: str = ""
    timing: bool = False
    """The claim compares Computation Times (see
    :data:`~modularhil.experiments.checks.TIMING_MARGIN`)."""


# ---- the claims -------------------------------------------------------------------
# The paper's "all methods except NeverQuery and TopoQuery" / "except Query-For-All".
INVARIANT_SELECTORS = tuple(
    selector_method(s) for s in SELECTOR_NAMES if s not in ("never", "topo")
)
INVARIANT_ALGORITHMS = tuple(algorithm_method(a) for a in ALGORITHM_NAMES if a != "query-for-all")
NON_OR_WORLDS = tuple(world(structure=x) for x in STRUCTURES if x != "all-or")

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Number of modules N",
        "Module selectors: all metrics except Computation Time are invariant "
        "to N for all methods except NeverQuery and TopoQuery.",
        InvariantInN(INVARIANT_SELECTORS, "selector"),
        why_not="At N = 3 the graph has two modules, both low, which is why the check starts "
        "at N = 5.",
        figure="num-modules",
    ),
    Claim(
        "Number of modules N",
        "Querying algorithms: all metrics except Computation Time are invariant "
        "to N for all methods except Query-For-All.",
        InvariantInN(INVARIANT_ALGORITHMS, "algorithm"),
        figure="num-modules",
    ),
    Claim(
        "Number of modules N",
        "Query-until-Confident-Workload-Aware has the highest Computation Time "
        "(an extra step predicts the query cost); the other three are nearly identical.",
        QucWaSlowest(),
        why_not="Our QUC-WA's stopping test is one comparison on numbers the view already "
        "holds; in the reference the cost prediction was a separate, slower step. Query-For-All "
        "is by far the slowest here because it makes the most selector calls.",
        figure="num-modules",
        timing=True,
    ),
    Claim(
        "Number of modules N",
        "Recommendation: BruteForce, GraphQuery or ConfidenceQuery, the latter "
        "being the most scalable to large module graphs.",
        ConfidenceMostScalable(),
        why_not="All three of our selectors are O(N) closed forms (docs/semantics.md#selectors); "
        "ConfidenceQuery is still "
        "the cheapest but the gap is microseconds, not the reference's orders of magnitude.",
        figure="num-modules",
        timing=True,
    ),
    Claim(
        "Number of modules N",
        "Recommendation: Query-until-Confident or QUC-WA minimise Failed Attempts "
        "and Total Timesteps.",
        BestAlgorithms(
            tuple(world(modules=k) for k in NUM_MODULES),
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "N",
        ),
        figure="num-modules",
    ),
    Claim(
        "Number of modules N",
        "When confidences differ from (1, 0.1), selector performance degrades at "
        "large N through numerical underflow (BinaryTreeQuery most, then GraphQuery, then "
        "BruteForce).",
        NotTestable("The grid varies N only at (1, 0.1)."),
        why_not="Our products are computed in log space, so underflow cannot occur by construction "
        "(tests/test_objectives.py checks N = 100).",
        figure="num-modules",
    ),
    Claim(
        "Graph structure",
        "All metrics (except Query Cost) are lower for the all-OR structure.",
        AllOrLowest(),
        figure="structure",
    ),
    Claim(
        "Graph structure",
        "Both QUC variants have the lowest Failed Attempts, except in all-OR "
        "(where Execute-First and Query-then-Execute do better); recommendation for non-redundant "
        "architectures.",
        BestAlgorithms(NON_OR_WORLDS, ("quc", "quc-wa"), ("failed_attempts",), "structure"),
        figure="structure",
    ),
    Claim(
        "Graph structure",
        "Failed Attempts: Execute-First > Query-then-Execute > QUC ~ QUC-WA "
        "regardless of structure.",
        FailedOrderAlgorithms(),
        figure="structure",
    ),
    Claim(
        "Graph structure",
        "Failed Attempts across structures: OR-then-AND > all-AND > AND-then-OR > all-OR.",
        FailedOrderStructures(),
        figure="structure",
    ),
    Claim(
        "Graph structure",
        "Recommendation: BruteForce, GraphQuery or ConfidenceQuery perform best "
        "across redundancy structures (GraphQuery competitive even when its proxy does not match).",
        BestSelectors(
            tuple(world(structure=x) for x in STRUCTURES),
            ("confidence", "brute-force", "graph"),
            "structure",
        ),
        why_not="In all-OR one autonomous execution usually succeeds, so NeverQuery and TopoQuery "
        "need fewer timesteps (the paper's structure section says so too); the three recommended "
        "selectors are best on Task Cost everywhere.",
        figure="structure",
    ),
    Claim(
        "Confidence values",
        "Module selectors: all metrics are higher when confidences overlap.",
        OverlapRaisesTaskCost(
            tuple(selector_method(s) for s in SELECTOR_NAMES if s != "never"), "selector"
        ),
        why_not="TopoQuery with QUC-WA almost never asks (its first module is usually a confident "
        "one whose gain is below the query cost), so its Task Cost is near 1 at every confidence "
        "level.",
        figure="confidence",
    ),
    Claim(
        "Confidence values",
        "Task Cost of every selector except NeverQuery rises from 0.0 to 1.0 with "
        "less-separated confidences.",
        TaskZeroToOne(),
        why_not="With our semantics the rise is large but not always to 1.0 at (0.7, 0.4).",
        figure="confidence",
    ),
    Claim(
        "Confidence values",
        "Query-until-Confident is the most robust querying algorithm to overlapping confidences.",
        QucMostRobust(),
        figure="confidence",
    ),
    Claim(
        "Confidence values",
        "QUC has lower Task Cost and Failed Attempts than Execute-First and Query-then-Execute.",
        QucBeatsEfQte(),
        figure="confidence",
    ),
    Claim(
        "Confidence values",
        "Recommendation: BruteForce or GraphQuery, the most competitive selectors "
        "regardless of the confidence level.",
        BestSelectors(
            tuple(world(c_high=h, c_low=lo) for h, lo in CONFIDENCE_PAIRS),
            ("brute-force", "graph"),
            "confidences",
        ),
        figure="confidence",
    ),
    Claim(
        "Query cost",
        "Module selectors: Failed Attempts and Total Timesteps are invariant to q.",
        InvariantInQ(),
        figure="query-cost",
    ),
    Claim(
        "Query cost",
        "BruteForce, GraphQuery and ConfidenceQuery have lower Total Timesteps than the "
        "other selectors (recommendation: any of them, whatever the workload).",
        BestSelectors(
            tuple(world(query_cost=q) for q in QUERY_COSTS),
            ("confidence", "brute-force", "graph"),
            "q",
        ),
        figure="query-cost",
    ),
    Claim(
        "Query cost",
        "BinaryTreeQuery has the highest Query Cost; BruteForce and GraphQuery lower.",
        BinaryTreeHighestQueryCost(),
        why_not="The reference's BinaryTreeQuery did not rebuild its tree from the current "
        "confidences (docs/semantics.md#reference-defects), so it kept choosing stale modules; "
        "ours is rebuilt at every call and "
        "picks the same low-confidence modules as BruteForce.",
        figure="query-cost",
    ),
    Claim(
        "Query cost",
        "Both QUC variants have the lowest Failed Attempts and Total Timesteps at every "
        "query cost.",
        BestAlgorithms(
            tuple(world(query_cost=q) for q in QUERY_COSTS),
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "q",
        ),
        figure="query-cost",
    ),
    Claim(
        "Expert confidence",
        "Performance of all module selectors degrades as c_expert decreases.",
        ExpertDegrades(),
        figure="expert",
    ),
    Claim(
        "Expert confidence",
        "BruteForce, GraphQuery and ConfidenceQuery perform best at high expert confidence.",
        BestSelectors(
            tuple(world(expert=c) for c in HIGH_EXPERT_CONFIDENCES),
            ("confidence", "brute-force", "graph"),
            "c_expert",
        ),
        figure="expert",
    ),
    Claim(
        "Expert confidence",
        "BinaryTreeQuery under-queries regardless of c_expert, leading to high Task Cost.",
        BinaryTreeUnderqueries(),
        why_not="Again the reference's stale tree (docs/semantics.md#reference-defects); "
        "rebuilt every call it queries like BruteForce.",
        figure="expert",
    ),
    Claim(
        "Expert confidence",
        "At high c_expert both QUC variants are best in Total Timesteps and Failed Attempts.",
        BestAlgorithms(
            tuple(world(expert=c) for c in HIGH_EXPERT_CONFIDENCES),
            ("quc", "quc-wa"),
            ("failed_attempts", "total_timesteps"),
            "c_expert",
        ),
        why_not="At c_expert 0.8 a wrong answer leaves a faulty module looking fixed; QUC keeps "
        "querying while r_hat stays low, whereas Query-then-Execute's executions end some trials "
        "sooner.",
        figure="expert",
    ),
    Claim(
        "Expert confidence",
        "At low c_expert Query-until-Confident over-queries (r_hat never exceeds "
        "tau) while QUC-WA under-queries (the gain c_expert - c_i stays below lambda q).",
        LowExpertOverUnder(),
        figure="expert",
    ),
    Claim(
        "Module heterogeneity",
        "GraphQuery outperforms ConfidenceQuery in Total Timesteps and Task Cost, "
        "especially when confidences overlap or the workload variance beta is high.",
        GraphBeatsConfidence(strict=True),
        figure="heterogeneity",
    ),
    Claim(
        "Module heterogeneity",
        "GraphQuery performs at least as well as ConfidenceQuery across these settings.",
        GraphBeatsConfidence(strict=False),
        figure="heterogeneity",
    ),
    Claim(
        "Bite acquisition choice",
        "At N = 10, all-AND, (1, 0.1), q = 0.32, c_expert = 1, GraphQuery + "
        "QUC-WA minimises Total Timesteps and Task Cost (BruteForce equally competitive).",
        FeedingChoice(),
        figure="fig4",
    ),
)
