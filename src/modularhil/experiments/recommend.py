"""``modularhil recommend``: the paper's "closest synthetic setting" procedure as a command.

Describe a system (or give its module-graph file); the closest synthetic world is
simulated for every selector/algorithm pair and the pairs are ranked by the user's
metric order (default Task Cost, Total Timesteps, Query Cost, Failed Attempts).
Differences within sampling error (two standard errors of the mean) are ties. Ties
are broken by robustness -- the tied pairs are re-run at neighbouring settings
(beta = 0.4; confidences one grid step closer) and the best worst case is kept --
and then by Computation Time.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from modularhil.experiments.cells import play_world
from modularhil.experiments.grids import ALGORITHM_NAMES, SELECTOR_NAMES
from modularhil.graph import Gate, ModuleGraph
from modularhil.method import Method
from modularhil.sim.evidence_episode import PLAN_EXACTLY_UP_TO
from modularhil.sim.generator import WorldSetting

DEFAULT_ORDER = ("task_cost", "total_timesteps", "query_cost", "failed_attempts")
RANKABLE = ("task_cost", "total_timesteps", "query_cost", "failed_attempts", "computation_time_s")
CONFIDENCE_STEPS = ((1.0, 0.1), (0.9, 0.2), (0.8, 0.3), (0.7, 0.4), (0.6, 0.5))


BEYOND_CANDIDATES = (
    Method("graph", "quc-wa", evidence=True),
    Method("voi", "quc-wa", evidence=True),
    Method("hybrid", "quc-wa"),
    Method("hybrid", "quc-wa", evidence=True),
)
"""Beyond the paper: the evidence-aware option and the two new selectors."""


PLANNER = Method("planner", evidence=True, planner="exact")
"""Beyond the paper: the exact planner, a candidate where it is tractable."""
PLANNER_MAX_N = 8
"""Largest N (counting the state) the exact planner is ranked at (seconds per trial there)."""
ROLLOUT_PLANNER = Method("planner", evidence=True, planner="rollout")
"""Beyond the paper: the rollout planner, the candidate planner beyond exact reach."""
ROLLOUT_MAX_N = 50
"""Largest N the rollout planner is ranked at (0.03-0.16 s per trial there)."""


def planner_fits(world: WorldSetting) -> bool:
    """Whether the exact planner plays ``world`` in seconds per trial: N is small and
    so is the number of uncertain modules (fewer with a noisy expert)."""
    sure = world.expert >= 1.0
    return world.modules <= PLANNER_MAX_N and world.uncertain <= PLAN_EXACTLY_UP_TO[sure]


def rollout_fits(world: WorldSetting) -> bool:
    """Whether the rollout planner plays ``world`` in well under a second per trial."""
    return world.modules <= ROLLOUT_MAX_N


def planner_candidate(world: WorldSetting) -> Method | None:
    """The planner ranked for ``world``: the exact one where it and every neighbouring
    setting (the robustness re-runs) fit it, else the rollout where they fit that."""
    worlds = [world, *neighbours(world)]
    if all(planner_fits(w) for w in worlds):
        return PLANNER
    if all(rollout_fits(w) for w in worlds):
        return ROLLOUT_PLANNER
    return None


def candidates(beyond: bool = False, world: WorldSetting | None = None) -> list[Method]:
    """Every selector/algorithm pair (MIP left out: it returns BruteForce's choice,
    slower), and with ``beyond`` the evidence-aware methods too, and a planner
    (:func:`planner_candidate`) when ``world`` is given and small enough for one."""
    paper = [Method(s, a) for s in SELECTOR_NAMES for a in ALGORITHM_NAMES]
    if not beyond:
        return paper
    extra = list(BEYOND_CANDIDATES)
    planner = planner_candidate(world) if world is not None else None
    if planner is not None:
        extra.append(planner)
    return paper + extra


def world_from_graph(graph: ModuleGraph) -> WorldSetting:
    """The closest synthetic world to a module graph (N counts the state)."""
    gates = [m.gate for m in graph.modules_in_order]
    if all(g is Gate.AND for g in gates):
        structure = "all-and"
    elif all(g is Gate.OR for g in gates):
        structure = "all-or"
    else:
        half = len(gates) // 2
        first_and = sum(g is Gate.AND for g in gates[: max(half, 1)])
        structure = "and-then-or" if first_and >= max(half, 1) / 2 else "or-then-and"
    c = graph.prior_confidence
    high, low_c = float(c.max()), float(c.min())
    n_low = int(np.sum(c < high - 1e-12)) if low_c < high else 0
    q = graph.costs()
    q_mean = float(q.mean())
    beta = float(min(1.0, (q.max() - q.min()) / (2 * q_mean))) if q_mean > 0 else 0.0
    return WorldSetting(
        modules=len(graph) + 1,
        structure=structure,
        c_high=high,
        c_low=low_c,
        low=n_low,
        query_cost=q_mean,
        beta=round(beta, 3),
        expert=graph.expert_confidence,
    )


@dataclass
class Scores:
    method: Method
    mean: dict[str, float]
    se: dict[str, float]
    median: dict[str, float]
    worst: dict[str, float] | None = None


def score(world: WorldSetting, methods: list[Method], trials: int, seed: int) -> list[Scores]:
    cols = play_world(asdict(world), [m.to_dict() for m in methods], trials, seed)
    out = []
    for m, col in zip(methods, cols, strict=True):
        mean, se, med = {}, {}, {}
        for k in RANKABLE:
            v = np.asarray(col[k], dtype=float)
            mean[k] = float(v.mean())
            se[k] = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
            med[k] = float(np.median(v))
        out.append(Scores(m, mean, se, med))
    return out


def tied_best(rows: list[Scores], metric: str, values: str = "mean") -> list[Scores]:
    """The rows within two standard errors of the best on ``metric``."""
    get = (
        (lambda r: r.mean[metric]) if values == "mean" else (lambda r: (r.worst or r.mean)[metric])
    )
    best = min(rows, key=get)
    out = []
    for r in rows:
        tol = 2 * math.hypot(r.se[metric], best.se[metric]) + 1e-12
        if get(r) <= get(best) + tol:
            out.append(r)
    return out


def neighbours(world: WorldSetting) -> list[WorldSetting]:
    """Neighbouring settings for the robustness tie-break."""
    out = []
    if world.beta != 0.4:
        out.append(replace(world, beta=0.4))
    closer: WorldSetting | None = None
    pair = (world.c_high, world.c_low)
    if pair in CONFIDENCE_STEPS:
        i = CONFIDENCE_STEPS.index(pair)
        if i + 1 < len(CONFIDENCE_STEPS):
            h, lo = CONFIDENCE_STEPS[i + 1]
            closer = replace(world, c_high=h, c_low=lo)
    elif world.c_high - world.c_low > 0.2:
        closer = replace(world, c_high=world.c_high - 0.1, c_low=world.c_low + 0.1)
    if closer is not None:
        out.append(closer)
        if closer.beta != 0.4:
            out.append(replace(closer, beta=0.4))
    return out


@dataclass
class Recommendation:
    world: WorldSetting
    order: tuple[str, ...]
    table: list[Scores]
    tied: list[str]
    chosen: Method
    steps: list[str]


def recommend(
    world: WorldSetting,
    order: tuple[str, ...] = DEFAULT_ORDER,
    trials: int = 100,
    seed: int = 0,
    methods: list[Method] | None = None,
    beyond: bool = False,
) -> Recommendation:
    for m in order:
        if m not in RANKABLE:
            raise ValueError(f"unknown metric {m!r} (choose from {', '.join(RANKABLE)})")
    methods = methods or candidates(beyond, world)
    table = score(world, methods, trials, seed)
    steps: list[str] = []
    pool = table
    for metric in order:
        pool = tied_best(pool, metric)
        steps.append(f"{metric}: {len(pool)} tied within sampling error")
        if len(pool) == 1:
            break
    tied = [r.method.label for r in pool]
    if len(pool) > 1:
        near = neighbours(world)
        worst: dict[Method, dict[str, float]] = {r.method: dict(r.mean) for r in pool}
        for w in near:
            for r in score(w, [r.method for r in pool], trials, seed):
                for k in RANKABLE:
                    worst[r.method][k] = max(worst[r.method][k], r.mean[k])
        for r in pool:
            r.worst = worst[r.method]
        steps.append(
            "robustness: re-ran the tied pairs at "
            + "; ".join(_describe(w, world) for w in near)
            + " and kept the best worst case"
        )
        for metric in order:
            pool = tied_best(pool, metric, values="worst")
            if len(pool) == 1:
                break
        if len(pool) > 1:
            pool = [min(pool, key=lambda r: r.median["computation_time_s"])]
            steps.append("then by Computation Time")
    ranked = sorted(table, key=lambda r: tuple(r.mean[m] for m in order))
    return Recommendation(world, order, ranked, tied, pool[0].method, steps)


def _describe(w: WorldSetting, base: WorldSetting) -> str:
    parts = []
    if w.beta != base.beta:
        parts.append(f"beta {w.beta:g}")
    if (w.c_high, w.c_low) != (base.c_high, base.c_low):
        parts.append(f"confidences ({w.c_high:g}, {w.c_low:g})")
    return " + ".join(parts)


PAPER_CHOICES = {
    "feeding": (WorldSetting(), Method("graph", "quc-wa")),
    "visuo-haptic": (
        WorldSetting(structure="or-then-and", query_cost=0.16),
        Method("graph", "quc-wa"),
    ),
}


def paper_note(rec: Recommendation) -> str | None:
    """Where the paper made a choice for this setting, compare ours with it."""
    for name, (w, m) in PAPER_CHOICES.items():
        if w == rec.world:
            if m == rec.chosen:
                return f"matches the paper's choice for the {name} system ({m.label})"
            return f"the paper chose {m.label} for the {name} system; " + _why_not(rec, m)
    if rec.world.modules == 100 and rec.world.structure == "all-or":
        return (
            "the paper recommends ConfidenceQuery with a QUC variant for a 100-module all-OR "
            "swarm, for scalability; our ranking is by outcomes first and Computation Time last"
        )
    return None


def _why_not(rec: Recommendation, paper: Method) -> str:
    rows = {r.method: r for r in rec.table}
    ours, theirs = rows[rec.chosen], rows.get(paper)
    if theirs is None:
        return "it was not among the candidates"
    if paper.label not in rec.tied:
        for k in rec.order:
            if abs(theirs.mean[k] - ours.mean[k]) > 1e-12:
                return (
                    f"here its mean {k} is {theirs.mean[k]:.3g} against {ours.mean[k]:.3g} "
                    "for ours, beyond sampling error"
                )
        return "it ranks lower on the metric order"
    if theirs.worst is not None and ours.worst is not None:
        for k in rec.order:
            if theirs.worst[k] > ours.worst[k] + 1e-12:
                return (
                    f"it ties ours at this setting, but at the neighbouring settings its worst "
                    f"mean {k} is {theirs.worst[k]:.3g} against {ours.worst[k]:.3g} for ours"
                )
    return (
        "it ties ours on every metric, at this setting and at its neighbours; Computation Time "
        f"broke the tie ({1e3 * theirs.median['computation_time_s']:.3f} ms vs "
        f"{1e3 * ours.median['computation_time_s']:.3f} ms per trial)"
    )
