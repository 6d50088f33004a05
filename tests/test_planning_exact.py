"""The exact planner (modularhil.planning) against a slow, obviously correct reference.

:class:`Expectimin` is a plain recursive expectimin over the logic-gate world
(docs/semantics.md#synthetic-world), written from the semantics and not from the
package: no memo, no pruning, no belief object. Its state is the list of
(fault vector, cached answer values in that world, weight) triples, with the set of
cached modules and the clock; its actions are to execute (success ends the episode
at no further cost, failure goes on) or to ask any module (pay its cost, branch on
what the robot sees under the declared observation model, the expert's error bit
enumerated per ask); at the horizon the task has failed. The planner is then
checked against it, against the engine that plays its policy, against two baselines,
and for its own guarantees.

Giving up is an action: executing a certain failure costs nothing and lets the clock
run out (Task Cost 1, no more Query Cost). The cases that first showed the planner
missing it (low task weights, the last timestep, the horizon-free memo) are kept
below as regression tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import pairwise, product

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modularhil.driver import Outcome
from modularhil.graph import OBSERVATION_MODELS, STATE, Gate, Module, ModuleGraph
from modularhil.method import Method
from modularhil.planning import ExactPlanner, PlanningTooLarge, optimum_at
from modularhil.planning.policy import PlannerPolicy
from modularhil.querying import make_algorithm
from modularhil.selectors.never import NeverQuery
from modularhil.sim.enumerated import expected_metrics
from modularhil.sim.episode import LogicTrial
from modularhil.sim.evidence_episode import play_evidence, play_planned
from modularhil.sim.generator import STRUCTURES, WorldSetting, sample_trial

TOL = 1e-9
CONFIDENCES = (0.3, 0.6, 0.9, 1.0)
COSTS = (0.1, 0.32, 1.0)
WEIGHTS = (0.5, 3.0, 20.0)

Particle = tuple[tuple[bool, ...], dict[int, bool], float]
"""One world: which modules are correct, the cached answers' values in it, its weight."""


class Expectimin:
    """The optimal objective E[Query Cost] + w * E[Task Cost] + a * E[Failed Attempts]
    by plain recursion (every action tried at every step, nothing pruned)."""

    def __init__(
        self, graph: ModuleGraph, horizon: int, task_weight: float, attempt_weight: float = 0.0
    ) -> None:
        names = list(graph.order)  # topological: every parent comes before its children
        index = {name: i for i, name in enumerate(names)}
        mods = [graph.module(name) for name in names]
        self.n = len(mods)
        self.parents = [[index[p] for p in m.parents if p != STATE] for m in mods]
        self.takes_state = [STATE in m.parents for m in mods]
        self.is_and = [m.gate is Gate.AND for m in mods]
        self.cost = [m.cost_at(0) for m in mods]
        self.expert = [
            graph.expert_confidence if m.expert_confidence is None else m.expert_confidence
            for m in mods
        ]
        children = [[j for j in range(self.n) if i in self.parents[j]] for i in range(self.n)]
        (self.leaf,) = [i for i in range(self.n) if not children[i]]
        self.below: list[set[int]] = []
        for i in range(self.n):
            seen: set[int] = set()
            stack = list(children[i])
            while stack:
                j = stack.pop()
                if j not in seen:
                    seen.add(j)
                    stack.extend(children[j])
            self.below.append(seen)
        self.horizon = horizon
        self.w = task_weight
        self.a = attempt_weight
        self.reveal = graph.observations == "answers-reveal-inputs"
        self.root: list[Particle] = []
        for ok in product((True, False), repeat=self.n):
            p = math.prod(
                m.confidence if o else 1.0 - m.confidence for m, o in zip(mods, ok, strict=True)
            )
            if p > 0.0:
                self.root.append((ok, {}, p))

    def gate(self, i: int, out: list[bool]) -> bool:
        inputs = [True] * self.takes_state[i] + [out[p] for p in self.parents[i]]
        return all(inputs) if self.is_and[i] else any(inputs)

    def outputs(self, ok: tuple[bool, ...], cache: dict[int, bool]) -> list[bool]:
        out: list[bool] = []
        for i in range(self.n):
            out.append(cache[i] if i in cache else ok[i] and self.gate(i, out))
        return out

    def success_now(self) -> float:
        """P(executing before any answer succeeds)."""
        return sum(p for ok, cache, p in self.root if self.outputs(ok, cache)[self.leaf])

    def optimum(self) -> float:
        return self._value(self.root, 0)

    def _value(self, particles: list[Particle], t: int) -> float:
        """The least expected cost from here, weighted by the particles' total weight."""
        total = sum(p for *_, p in particles)
        if t >= self.horizon:
            return self.w * total
        failing = [x for x in particles if not self.outputs(x[0], x[1])[self.leaf]]
        if not failing:
            return 0.0  # executing now succeeds surely; no value is below 0
        options = []
        # execute: successes end at cost 0, each failing world pays a failed attempt
        options.append(self.a * sum(p for *_, p in failing) + self._value(failing, t + 1))
        for m in range(self.n):
            seen: dict[object, list[Particle]] = {}
            for ok, cache, p in particles:
                g = self.gate(m, self.outputs(ok, cache))
                own = ok[m] and g  # the module's own output, cached or not
                for erred, pe in ((False, self.expert[m]), (True, 1.0 - self.expert[m])):
                    if pe <= 0.0:
                        continue
                    answer = g != erred
                    differed = own != answer
                    obs = (answer, differed) if self.reveal else differed
                    after = {k: v for k, v in cache.items() if k not in self.below[m]}
                    after[m] = answer
                    seen.setdefault(obs, []).append((ok, after, p * pe))
            options.append(self.cost[m] * total + sum(self._value(b, t + 1) for b in seen.values()))
        return min(options)


def one_module(
    c: float, q: float, expert: float = 1.0, observations: str = "changed-only"
) -> ModuleGraph:
    """The smallest episode: one module fed by the state (its answer is always True)."""
    return ModuleGraph(
        (Module("A", (STATE,), Gate.AND, c, q),),
        expert_confidence=expert,
        observations=observations,
    )


def _trial_graph(n: int, structure: str, observations: str | None = None) -> ModuleGraph:
    """A synthetic-study graph: N = ``n`` (the state counted), confidences (0.7, 0.4)."""
    setting = WorldSetting(modules=n, structure=structure, c_high=0.7, c_low=0.4, expert=1.0)
    g = sample_trial(setting, 7, n).graph
    return g if observations is None else g.replace(observations=observations)


def _objective(metrics: dict[str, float], w: float) -> float:
    return metrics["query_cost"] + w * metrics["task_cost"]


HORIZONS = {(2, False): 6, (3, False): 5, (4, False): 4, (2, True): 5, (3, True): 4, (4, True): 3}
"""Longest horizon drawn per (modules, noisy expert): the reference is exponential in it."""


@st.composite
def small_cases(
    draw: st.DrawFn, experts: tuple[float, ...] = (1.0, 0.8)
) -> tuple[ModuleGraph, int, float]:
    """A random DAG of 2-4 modules with AND/OR gates, the last the only leaf; a horizon
    and a task weight."""
    n = draw(st.integers(2, 4))
    names = [f"M{i}" for i in range(1, n + 1)]
    has_child: set[str] = set()
    mods = []
    for i, name in enumerate(names):
        pool = [STATE, *names[:i]]
        if i == n - 1:  # every module without a child feeds the action (one leaf)
            sinks = [p for p in names[:i] if p not in has_child]
            extra = draw(st.lists(st.sampled_from(pool), unique=True, max_size=2))
            parents = sinks + [p for p in extra if p not in sinks]
        else:
            parents = draw(st.lists(st.sampled_from(pool), min_size=1, max_size=3, unique=True))
        has_child.update(parents)
        mods.append(
            Module(
                name,
                tuple(parents),
                draw(st.sampled_from((Gate.AND, Gate.OR))),
                draw(st.sampled_from(CONFIDENCES)),
                draw(st.sampled_from(COSTS)),
            )
        )
    expert = draw(st.sampled_from(experts))
    graph = ModuleGraph(
        tuple(mods),
        expert_confidence=expert,
        observations=draw(st.sampled_from(OBSERVATION_MODELS)),
    )
    horizon = draw(st.integers(0, HORIZONS[n, expert < 1.0]))
    return graph, horizon, draw(st.sampled_from(WEIGHTS))


# ---- 0. the reference itself, on episodes worked by hand ---------------------------------


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
@pytest.mark.parametrize(("c", "q", "w"), [(0.6, 1.0, 0.5), (0.9, 1.0, 3.0), (0.6, 0.32, 20.0)])
def test_reference_on_one_module(observations: str, c: float, q: float, w: float) -> None:
    """T = 1: execute (fail 1 - c). T = 2: execute and give up, or ask then execute.
    T = 3: also execute, ask after a failure, execute again."""
    g = one_module(c, q, observations=observations)
    assert Expectimin(g, 0, w).optimum() == pytest.approx(w)
    assert Expectimin(g, 1, w).optimum() == pytest.approx((1 - c) * w)
    assert Expectimin(g, 2, w).optimum() == pytest.approx(min((1 - c) * w, q))
    assert Expectimin(g, 3, w).optimum() == pytest.approx((1 - c) * min(w, q))
    # a noisy expert: a wrong answer caches False and the task fails
    noisy = one_module(c, q, 0.8, observations)
    assert Expectimin(noisy, 2, w).optimum() == pytest.approx(min((1 - c) * w, q + 0.2 * w))
    assert Expectimin(noisy, 1, w).success_now() == pytest.approx(c)


def test_reference_reads_the_answer_value_only_when_revealed() -> None:
    """A -> B (AND), A at 0.5 (cost 1), B at 0.9 (cost 0.1), T = 3, w = 3.

    answers-reveal-inputs: ask B, whose answer is A's output; True: execute (success);
    False: ask A, execute (B right with 0.9): 0.1 + 0.5 * (1 + 0.1 * 3) = 0.75.
    changed-only: B's answer tells nothing of A, so execute first; after a failure
    (0.55) ask A and execute again, failing only where B is faulty (0.1):
    0.55 * 1 + 0.1 * 3 = 0.85."""
    mods = (Module("A", (STATE,), Gate.AND, 0.5, 1.0), Module("B", ("A",), Gate.AND, 0.9, 0.1))
    reveal = ModuleGraph(mods, observations="answers-reveal-inputs")
    assert Expectimin(reveal, 3, 3.0).optimum() == pytest.approx(0.75)
    assert Expectimin(ModuleGraph(mods), 3, 3.0).optimum() == pytest.approx(0.85)


@settings(max_examples=40)
@given(small_cases())
def test_reference_more_information_never_hurts(case: tuple[ModuleGraph, int, float]) -> None:
    """What changed-only shows is a part of what answers-reveal-inputs shows."""
    graph, horizon, w = case
    values = [
        Expectimin(graph.replace(observations=o), horizon, w).optimum() for o in OBSERVATION_MODELS
    ]
    assert values[1] <= values[0] + TOL


# ---- 1. the planner's optimum is the reference's ------------------------------------------


@settings(max_examples=150)
@given(small_cases())
def test_planner_is_never_below_the_optimum(case: tuple[ModuleGraph, int, float]) -> None:
    graph, horizon, w = case
    v = ExactPlanner(graph, horizon, w).solve()
    assert v.objective == pytest.approx(v.query_cost + w * v.task_cost, abs=TOL)
    assert -TOL <= v.task_cost <= 1 + TOL and v.query_cost >= -TOL and v.failed_attempts >= -TOL
    assert v.objective >= Expectimin(graph, horizon, w).optimum() - TOL  # a real policy (test 2)


@settings(max_examples=100)
@given(small_cases())
def test_planner_optimum_matches_the_reference(case: tuple[ModuleGraph, int, float]) -> None:
    """The acceptance test for a fix: the planner's value is the optimum, always."""
    graph, horizon, w = case
    best = Expectimin(graph, horizon, w).optimum()
    assert ExactPlanner(graph, horizon, w).solve().objective == pytest.approx(best, abs=TOL)


def _chain() -> ModuleGraph:
    """M1 (state, 0.3, cost 1) -> M2 (AND, 0.3, cost 0.1), changed-only, sure expert."""
    return ModuleGraph(
        (
            Module("M1", (STATE,), Gate.AND, 0.3, 1.0),
            Module("M2", ("M1",), Gate.AND, 0.3, 0.1),
        )
    )


# BUG (reported): the planner cannot let the clock run out. (graph, w, T, optimum):
# one module (c 0.6, cost 1), w 0.5, T 2: optimum 0.2 (execute, then give up:
#   0.4 * 0.5); planner 0.6 (after the failure it asks at t = 1, paying 1, and the
#   horizon then fails the task anyway).
# one module (c 0.9, cost 1), w 3, T 2: optimum 0.3; planner 0.4 (the same ask).
# one module (c 0.9, cost 1), expert 0.8, w 20, T 2: optimum 2.0; planner 2.1 (a large
#   weight does not hide it).
# the chain, w 0.5, T 2: optimum 0.45 (ask M2, whose answer is M1's output, then
#   execute: 0.1 + 0.7 * 0.5); planner 0.546 (execute, ask M2, horizon). Here the
#   horizon-free memo answers: without a horizon the robot cannot stop after the
#   failed execution, so that optimum (0.546, two steps deep) is above the one with
#   the horizon, and it is reused because it fits in T.
GIVE_UP_CASES = {
    "one-module-low-weight": (lambda o: one_module(0.6, 1.0, observations=o), 0.5, 2, 0.2),
    "one-module-last-step": (lambda o: one_module(0.9, 1.0, observations=o), 3.0, 2, 0.3),
    "one-module-noisy": (lambda o: one_module(0.9, 1.0, 0.8, o), 20.0, 2, 2.0),
    "chain-free-memo": (lambda o: _chain().replace(observations=o), 0.5, 2, 0.45),
}


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
@pytest.mark.parametrize("name", GIVE_UP_CASES)
def test_reference_on_the_give_up_cases(name: str, observations: str) -> None:
    build, w, horizon, optimum = GIVE_UP_CASES[name]
    assert Expectimin(build(observations), horizon, w).optimum() == pytest.approx(optimum)


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
@pytest.mark.parametrize("name", GIVE_UP_CASES)
def test_planner_on_the_give_up_cases(name: str, observations: str) -> None:
    build, w, horizon, optimum = GIVE_UP_CASES[name]
    assert ExactPlanner(build(observations), horizon, w).solve().objective == pytest.approx(
        optimum, abs=TOL
    )


def test_planner_at_zero_weight_never_asks() -> None:
    """With a free task failure nothing beats never asking (objective 0). The planner
    asks after every failed execution: 0.7603 on this graph (N = 4, all-and, T = 8)."""
    g = _trial_graph(4, "all-and")
    assert ExactPlanner(g, 8, 0.0).solve().objective == pytest.approx(0.0, abs=TOL)


# ---- 2. the planner's value is what the engine plays --------------------------------------


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
@pytest.mark.parametrize("structure", STRUCTURES)
def test_engine_plays_the_planner_value(structure: str, observations: str) -> None:
    for n, w in product((4, 5, 6), WEIGHTS):
        g = _trial_graph(n, structure, observations=observations)
        horizon = 2 * n
        v = ExactPlanner(g, horizon, w).solve()
        policy = PlannerPolicy(w, lookahead=None, horizon=horizon)
        m = expected_metrics(g, lambda lt, p=policy, h=horizon: play_planned(lt, p, h))
        for key in ("query_cost", "task_cost", "failed_attempts"):
            assert m[key] == pytest.approx(getattr(v, key), abs=TOL), (n, w, key)


# ---- 3. never worse than the baselines -----------------------------------------------------

BASELINE_GRAPHS = [(4, "all-and"), (5, "all-or"), (5, "and-then-or"), (6, "or-then-and")]


def _graph_query(horizon: int) -> Callable[[LogicTrial], Outcome]:
    method = Method("graph", "quc-wa", evidence=True)

    def play(lt: LogicTrial) -> Outcome:
        selector, algorithm = method.build()
        return play_evidence(lt, selector, algorithm, horizon)

    return play


def _never(horizon: int) -> Callable[[LogicTrial], Outcome]:
    return lambda lt: play_evidence(lt, NeverQuery(), make_algorithm("execute-first"), horizon)


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
@pytest.mark.parametrize(("n", "structure"), BASELINE_GRAPHS)
def test_optimum_beats_graph_query(n: int, structure: str, observations: str) -> None:
    g = _trial_graph(n, structure, observations=observations)
    horizon = 2 * n
    played = expected_metrics(g, _graph_query(horizon))
    for w in WEIGHTS:
        v = ExactPlanner(g, horizon, w).solve()
        assert v.objective <= _objective(played, w) + TOL, w


@pytest.mark.parametrize(("n", "structure"), BASELINE_GRAPHS)
def test_optimum_beats_never_query(n: int, structure: str) -> None:
    g = _trial_graph(n, structure)
    horizon = 2 * n
    played = expected_metrics(g, _never(horizon))
    fail = 1.0 - Expectimin(g, horizon, 1.0).success_now()
    assert played["task_cost"] == pytest.approx(fail, abs=TOL)  # it only executes
    assert played["query_cost"] == 0.0
    for w in (3.0, 20.0):
        assert ExactPlanner(g, horizon, w).solve().objective <= _objective(played, w) + TOL, w


def test_optimum_beats_never_query_at_a_low_weight() -> None:
    """w = 0.5 on the (4, all-and) graph, T = 8: NeverQuery 0.4680, planner 0.7603."""
    g = _trial_graph(4, "all-and")
    fail = 1.0 - Expectimin(g, 8, 0.5).success_now()
    assert ExactPlanner(g, 8, 0.5).solve().objective <= 0.5 * fail + TOL


# ---- 4. the optimum at a Task Cost target -------------------------------------------------

TARGETS = (0.0, 0.1, 0.3)


def _tradeoff_graph(n: int, structure: str) -> ModuleGraph:
    setting = WorldSetting(modules=n, structure=structure, c_high=0.9, c_low=0.6, low=2)
    return sample_trial(setting, 3, n).graph


@pytest.mark.parametrize(
    ("n", "structure", "horizon"), [(4, "all-and", 4), (4, "and-then-or", 4), (5, "or-then-and", 6)]
)
def test_optimum_at_meets_the_target(n: int, structure: str, horizon: int) -> None:
    g = _tradeoff_graph(n, structure)
    points = [optimum_at(lambda w: [ExactPlanner(g, horizon, w)], x) for x in TARGETS]
    for x, p in zip(TARGETS, points, strict=True):
        assert p.task_cost <= x + TOL
        assert 0.0 <= p.mix <= 1.0 and p.weights[0] <= p.weights[1]
    qc = [p.query_cost for p in points]
    assert qc[0] >= qc[1] - TOL and qc[1] >= qc[2] - TOL
    assert qc[0] > qc[2] + 1e-6  # a looser target is cheaper here


def test_optimum_at_over_several_worlds() -> None:
    """One weight for a set of worlds: the mean Task Cost meets the target."""
    graphs = [_tradeoff_graph(4, s) for s in ("all-and", "and-then-or")]
    p = optimum_at(lambda w: [ExactPlanner(g, 4, w) for g in graphs], 0.1)
    assert p.task_cost <= 0.1 + TOL
    alone = [optimum_at(lambda w, g=g: [ExactPlanner(g, 4, w)], 0.1) for g in graphs]
    # one shared weight is the best mix for the mean target, no worse than each alone
    assert p.query_cost <= np.mean([a.query_cost for a in alone]) + 1e-6


def test_optimum_at_refuses_an_unreachable_target() -> None:
    g = _trial_graph(4, "all-and")
    assert Expectimin(g, 1, 1.0).success_now() < 1.0  # one execution can fail
    with pytest.raises(ValueError, match="out of reach"):
        optimum_at(lambda w: [ExactPlanner(g, 1, w)], 0.0)


def test_optimum_at_a_target_met_without_asking() -> None:
    """P(fail) = 0.1: never asking meets a 0.3 target at Query Cost 0; the planner's
    policies all ask after a failure (Query Cost 0.1, Task Cost 0)."""
    g = one_module(0.9, 1.0)
    assert optimum_at(lambda w: [ExactPlanner(g, 4, w)], 0.3).query_cost == pytest.approx(0.0)


# ---- 5. budget and arguments ---------------------------------------------------------------


def test_planning_too_large() -> None:
    g = _trial_graph(5, "or-then-and")
    with pytest.raises(PlanningTooLarge, match="belief states"):
        ExactPlanner(g, 10, 3.0, max_states=3).solve()
    assert ExactPlanner(g, 10, 3.0).solve().objective > 0.0  # the same plan, unbounded


@pytest.mark.parametrize(
    "kwargs",
    [
        {"horizon": -1},
        {"task_weight": -1.0},
        {"task_weight": math.nan},
        {"task_weight": math.inf},
        {"lookahead": 0},
        {"costs": [0.1, 0.1]},
        {"costs": [0.1, 0.1, 0.1, -1.0]},
    ],
)
def test_bad_arguments(kwargs: dict[str, object]) -> None:
    g = _trial_graph(5, "all-and")  # 4 modules
    args: dict[str, object] = {"horizon": 4, "task_weight": 1.0, **kwargs}
    with pytest.raises(ValueError):
        ExactPlanner(g, **args)  # type: ignore[arg-type]


def test_policy_bad_weight() -> None:
    with pytest.raises(ValueError):
        PlannerPolicy(-1.0)


# ---- 6. lookahead: never worse than executing and stopping ---------------------------------


@pytest.mark.parametrize("lookahead", [1, 2])
@pytest.mark.parametrize(("n", "structure"), BASELINE_GRAPHS)
def test_lookahead_beats_execute_and_stop(n: int, structure: str, lookahead: int) -> None:
    for obs, w in product(OBSERVATION_MODELS, (3.0, 20.0)):
        g = _trial_graph(n, structure, observations=obs)
        horizon = 2 * n
        policy = PlannerPolicy(w, lookahead=lookahead, horizon=horizon)
        m = expected_metrics(g, lambda lt, p=policy, h=horizon: play_planned(lt, p, h))
        stop = w * (1.0 - Expectimin(g, horizon, w).success_now())
        assert _objective(m, w) <= stop + TOL, (obs, w)


@pytest.mark.parametrize("lookahead", [1, 2])
def test_lookahead_beats_execute_and_stop_at_a_low_weight(lookahead: int) -> None:
    """One module (c 0.6, cost 1), w = 0.5, T = 4: executing and stopping costs 0.2;
    the policy asks after the failure (0.4 * 1 = 0.4)."""
    g = one_module(0.6, 1.0)
    policy = PlannerPolicy(0.5, lookahead=lookahead, horizon=4)
    m = expected_metrics(g, lambda lt: play_planned(lt, policy, 4))
    assert _objective(m, 0.5) <= 0.5 * 0.4 + TOL


# ---- 5. a price on failed attempts ----------------------------------------------------------

PRICES = (0.05, 0.5, 3.0)


@settings(max_examples=80)
@given(small_cases(), st.sampled_from(PRICES))
def test_priced_planner_optimum_matches_the_reference(
    case: tuple[ModuleGraph, int, float], price: float
) -> None:
    """With a price on failed attempts the planner is still the optimum: the plain
    recursion prices every failing execution and tries every question, even one that
    tells nothing (marking time by asking can beat failing)."""
    graph, horizon, w = case
    v = ExactPlanner(graph, horizon, w, attempt_weight=price).solve()
    best = Expectimin(graph, horizon, w, price).optimum()
    assert v.objective == pytest.approx(best, abs=TOL)
    total = v.query_cost + w * v.task_cost + price * v.failed_attempts
    assert v.objective == pytest.approx(total, abs=TOL)


@settings(max_examples=40)
@given(small_cases(experts=(1.0,)))
def test_a_dearer_attempt_never_buys_more_failed_attempts(
    case: tuple[ModuleGraph, int, float],
) -> None:
    """For optimal policies at prices a < b: f(a) + a g(a) <= f(b) + a g(b) and
    f(b) + b g(b) <= f(a) + b g(a), so (b - a)(g(b) - g(a)) <= 0."""
    graph, horizon, w = case
    fa = [
        ExactPlanner(graph, horizon, w, attempt_weight=a).solve().failed_attempts
        for a in (0.0, 0.2, 1.0, 5.0)
    ]
    for lo, hi in pairwise(fa):
        assert hi <= lo + TOL


@pytest.mark.parametrize("observations", OBSERVATION_MODELS)
def test_engine_plays_the_priced_planner_value(observations: str) -> None:
    for n, structure in ((4, "all-and"), (5, "and-then-or")):
        g = _trial_graph(n, structure, observations=observations)
        horizon = 2 * n
        for price in (0.3, 2.0):
            v = ExactPlanner(g, horizon, 3.0, attempt_weight=price).solve()
            free = ExactPlanner(g, horizon, 3.0).solve()
            assert v.failed_attempts <= free.failed_attempts + TOL
            policy = PlannerPolicy(3.0, lookahead=None, horizon=horizon, attempt_weight=price)
            m = expected_metrics(g, lambda lt, p=policy, h=horizon: play_planned(lt, p, h))
            for key in ("query_cost", "task_cost", "failed_attempts"):
                assert m[key] == pytest.approx(getattr(v, key), abs=TOL), (n, price, key)


def test_a_bad_price_is_refused() -> None:
    g = _trial_graph(3, "all-and")
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="attempt_weight"):
            ExactPlanner(g, 4, 1.0, attempt_weight=bad)
        with pytest.raises(ValueError, match="attempt_weight"):
            PlannerPolicy(1.0, attempt_weight=bad)
