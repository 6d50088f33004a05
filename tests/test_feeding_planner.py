"""The feeding planner: exact over the chain posterior's model, and in the loop."""

from __future__ import annotations

import copy
import io
import itertools
import math
import time

import numpy as np
import pytest
from feeding_fakes import FixedFood, fake_backends, fake_confidences
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from modularhil.events import (
    EpisodeEnd,
    EpisodeRecord,
    EpisodeStart,
    ExecutionEvent,
    ForwardPass,
    NewState,
    QueryEvent,
)
from modularhil.feeding.belief import ChainEvidence
from modularhil.feeding.modules import MODULE_NAMES
from modularhil.feeding.participant import ParticipantProfile, SimulatedParticipant
from modularhil.feeding.pipeline import BiteAcquisition
from modularhil.feeding.planner import ChainModel, ChainPlanner, planner_loop_options
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.world import PlateWorld
from modularhil.querying import RoundState
from modularhil.recovery import RecoveryLoop
from modularhil.selectors import GraphQuery
from modularhil.view import SelectionView

N = len(MODULE_NAMES)
EXPERT = 1.0
OUTPUT = {"food": "a", "box": [0.0, 0.0, 10.0, 10.0], "skill": "s", "params": [0.0, 0.0, 1.0, 1.0]}
WRONG = {"food": "b", "box": [90.0, 90.0, 99.0, 99.0], "skill": "t", "params": [50.0, 0, 9, 9]}
KEYS = ("food", "box", "skill", "params")


# -- the events the loop would emit (built as tests/test_feeding_evidence.py does) -------
def forward(confidences: dict[str, float], recomputed: list[str]) -> ForwardPass:
    return ForwardPass(
        t=0,
        at=time.time(),
        outputs={m: {} for m in recomputed},
        confidences={m: confidences[m] for m in recomputed},
        recomputed=recomputed,
        duration_s=0.0,
    )


def answered_event(m: int, faulty: bool) -> QueryEvent:
    answer = dict(OUTPUT)
    if faulty:
        answer[KEYS[m]] = WRONG[KEYS[m]]
    return QueryEvent(
        t=0,
        at=time.time(),
        module=MODULE_NAMES[m],
        cost=0.3,
        answer=answer,
        previous_output=dict(OUTPUT),
        previous_confidence=0.5,
        invalidated=[],
        compute_time_s=0,
        response_time_s=0,
    )


def executed(ok: bool) -> ExecutionEvent:
    return ExecutionEvent(
        t=0, at=time.time(), action={}, success=ok, compute_time_s=0, duration_s=0
    )


def ask(ev: ChainEvidence, m: int, faulty: bool) -> None:
    """An answer and the re-run that follows it: m at its expert confidence, the
    modules downstream at the confidence the belief holds for them (the planner's
    assumption)."""
    conf = dict(ev.confidences)
    ev.observe(answered_event(m, faulty))
    ev.observe(forward({**conf, MODULE_NAMES[m]: EXPERT}, list(MODULE_NAMES[m:])))


def fail(ev: ChainEvidence, renews: bool) -> None:
    """A failed attempt; with ``renews`` a new frame, every module re-run at the
    confidence the belief holds for it."""
    conf = dict(ev.confidences)
    ev.observe(executed(False))
    if renews:
        ev.observe(NewState(t=0, at=time.time(), dropped=[]))
        ev.observe(forward(conf, list(MODULE_NAMES)))


def start(conf: list[float], failures: int = 0) -> tuple[ChainEvidence, dict[str, float]]:
    c = dict(zip(MODULE_NAMES, conf, strict=True))
    ev = ChainEvidence()
    ev.observe(forward(c, list(MODULE_NAMES)))
    for _ in range(failures):
        ev.observe(executed(False))
    return ev, c


def view_of(ev: ChainEvidence, costs: list[float], t: int = 0) -> SelectionView:
    asked = [i in ev.answered for i in range(N)]
    return ev.view(SelectionView.create([0.5] * N, costs, asked=asked, t=t))


# -- (a) the optimum by plain recursion over ChainEvidence, no memo ------------------------
def reference_value(ev, costs, planner, executions, left) -> float:
    """min over execute / ask every unanswered module, each outcome a copy of the belief
    fed the events the loop would emit."""
    if left <= 0 or executions >= planner.max_executions:
        return planner.task_weight
    ok = ev.success_now()
    nxt = copy.deepcopy(ev)
    fail(nxt, planner.renews)
    best = (1 - ok) * (
        planner.attempt_weight + reference_value(nxt, costs, planner, executions + 1, left - 1)
    )
    pf = ev.fault_probability()
    for m in range(N):
        if m in ev.answered:
            continue
        v = costs[m]
        for faulty, pr in ((True, pf[m]), (False, 1 - pf[m])):
            if pr > 0:
                after = copy.deepcopy(ev)
                ask(after, m, faulty)
                v += pr * reference_value(after, costs, planner, executions, left - 1)
        best = min(best, v)
    return best


confs = st.lists(st.floats(0.0, 1.0), min_size=N, max_size=N)
costs_ = st.lists(st.floats(0.0, 2.0), min_size=N, max_size=N)


@settings(max_examples=100, deadline=None)
@given(
    confs,
    costs_,
    st.floats(0.0, 20.0),
    st.floats(0.0, 3.0),
    st.integers(1, 3),
    st.integers(1, 4),
    st.integers(0, 2),
    st.booleans(),
)
def test_value_is_the_plain_recursions_optimum(conf, costs, tw, aw, max_ex, horizon, f0, renews):
    ev, _ = start(conf, f0)
    planner = ChainPlanner(tw, aw, max_executions=max_ex, horizon=horizon, renews=renews)
    got = planner.plan(view_of(ev, costs), 0).value
    want = reference_value(ev, costs, planner, 0, horizon)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


# -- (a) the planner's own policy tree, scored on the world ChainEvidence assumes ---------
def prior_of(c: dict[str, float], floor: float = 0.05) -> list[float]:
    return [min(max(1.0 - c[m], floor), 1.0 - floor) for m in MODULE_NAMES]


def vector_probability(z, faults) -> float:
    return math.prod(p if bit else 1 - p for bit, p in zip(z, faults, strict=True))


def world_cost(z, ev, costs, planner, executions, t, r=0.05) -> float:
    """The cost of the planner's policy given the hidden faults ``z`` (1 = wrong), every
    residual outcome and every redraw enumerated. The world is the one ChainEvidence is
    exact for: a re-run draws every unanswered module's fault afresh from its
    confidence (the belief drops what executions said), and with ``renews`` a failed
    attempt brings a new frame (every module a fresh draw)."""
    if planner.horizon - t <= 0 or executions >= planner.max_executions:
        return planner.task_weight
    m = planner.plan(view_of(ev, costs, t), executions).action
    if m is None:
        right = all(not z[i] for i in range(N) if i not in ev.answered)
        p_ok = (1 - r) if right else 0.0
        after = copy.deepcopy(ev)
        fail(after, planner.renews)
        cost = 0.0
        if p_ok < 1:
            if planner.renews:
                cont = sum(
                    vector_probability(z2, prior_of(after.confidences))
                    * world_cost(z2, after, costs, planner, executions + 1, t + 1, r)
                    for z2 in itertools.product((0, 1), repeat=N)
                )
            else:
                cont = world_cost(z, after, costs, planner, executions + 1, t + 1, r)
            cost = (1 - p_ok) * (planner.attempt_weight + cont)
        return cost
    after = copy.deepcopy(ev)
    ask(after, m, bool(z[m]))
    faults = prior_of(after.confidences)
    free = [i for i in range(N) if i not in after.answered]
    total = 0.0
    for bits in itertools.product((0, 1), repeat=len(free)):
        z2 = list(z)
        z2[m] = 0
        for i, b in zip(free, bits, strict=True):
            z2[i] = b
        pr = math.prod(faults[i] if b else 1 - faults[i] for i, b in zip(free, bits, strict=True))
        total += pr * world_cost(tuple(z2), after, costs, planner, executions, t + 1, r)
    return costs[m] + total


@settings(max_examples=40, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(
    confs,
    costs_,
    st.floats(0.0, 20.0),
    st.floats(0.0, 2.0),
    st.integers(1, 3),
    st.integers(1, 4),
    st.integers(0, 2),
    st.booleans(),
)
def test_value_is_what_the_policy_costs_in_the_world(
    conf, costs, tw, aw, max_ex, horizon, f0, renews
):
    ev, c = start(conf, f0)
    planner = ChainPlanner(tw, aw, max_executions=max_ex, horizon=horizon, renews=renews)
    # the hidden faults now: the prior times the likelihood of f0 failures, by hand
    p = prior_of(c)
    joint = {
        z: vector_probability(z, p) * (0.05 if not any(z) else 1.0) ** f0
        for z in itertools.product((0, 1), repeat=N)
    }
    norm = sum(joint.values())
    want = sum(w / norm * world_cost(z, ev, costs, planner, 0, 0) for z, w in joint.items())
    # near-ties go to executing within 1e-9 relative at each decision: a looser check
    assert planner.plan(view_of(ev, costs), 0).value == pytest.approx(want, rel=1e-7, abs=1e-7)


# -- (b) the planner's belief after hypothetical steps is ChainEvidence's -----------------
@settings(max_examples=100, deadline=None)
@given(
    confs,
    st.integers(0, 2),
    st.lists(st.tuples(st.integers(-1, N - 1), st.booleans()), min_size=1, max_size=8),
    st.booleans(),
)
def test_internal_belief_follows_chain_evidence(conf, f0, steps, renews):
    ev, _ = start(conf, f0)
    model = ChainModel(copy.deepcopy(ev), renews, [EXPERT] * N)
    s = model.start
    for m, faulty in steps:  # m == -1: a failed execution
        if m == -1:
            fail(ev, renews)
            s = model.after_failure(s)
        else:
            ask(ev, m, faulty)
            s = model.after_answer(s, m, faulty)
        assert model.fault_probability(s) == pytest.approx(ev.fault_probability(), abs=1e-12)
        assert model.success_now(s) == pytest.approx(ev.success_now(), abs=1e-12)
        assert {i for i in range(N) if s.answered >> i & 1} == ev.answered


# -- (c) sanity -------------------------------------------------------------------------
CHEAP = [0.01, 0.01, 0.01, 0.01]


def test_sure_modules_execute_at_once():
    ev, _ = start([1.0, 1.0, 1.0, 1.0])
    assert ChainPlanner().next_query(RoundState(0, 0), view_of(ev, CHEAP)) is None


@pytest.mark.parametrize("low", range(N))
def test_an_unsure_module_is_asked_first(low):
    conf = [1.0] * N
    conf[low] = 0.05
    ev, _ = start(conf)
    assert ChainPlanner().next_query(RoundState(0, 0), view_of(ev, CHEAP)) == low


@settings(max_examples=30, deadline=None)
@given(confs, costs_, st.integers(0, 2))
def test_without_a_task_weight_it_never_asks(conf, costs, f0):
    ev, _ = start(conf, f0)
    planner = ChainPlanner(task_weight=0.0, attempt_weight=0.0)
    assert planner.next_query(RoundState(0, 0), view_of(ev, costs)) is None


def test_it_is_fast_and_checks_its_inputs():
    ev, _ = start([0.3, 0.6, 0.2, 0.9])
    planner = ChainPlanner(attempt_weight=1.0)
    view = view_of(ev, [0.26, 0.32, 0.26, 0.44])
    planner.plan(view)
    tic = time.perf_counter()
    for _ in range(20):
        planner.plan(view)
    assert (time.perf_counter() - tic) / 20 < 0.05  # milliseconds; generous on a busy box
    with pytest.raises(ValueError, match="ChainEvidence"):
        planner.plan(SelectionView.create([1.0] * N, CHEAP))
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="task_weight"):
            ChainPlanner(task_weight=bad)
        with pytest.raises(ValueError, match="attempt_weight"):
            ChainPlanner(attempt_weight=bad)
    with pytest.raises(ValueError, match="forward pass"):
        planner.plan(_unobserved_view())


def _unobserved_view() -> SelectionView:
    v = SelectionView.create([1.0] * N, CHEAP)
    return SelectionView(
        v.names, v.confidence, v.cost, v.is_and, v.asked, v.expert_confidence, 0, ChainEvidence()
    )


# -- (d) in the recovery loop, on the feeding pipeline ------------------------------------
PERFECT = ParticipantProfile("P", label_accuracy=1.0, box_jitter_px=0.0, point_jitter_px=0.0)


def play(food_score: float, dynamic: bool, seed: int) -> list[EpisodeRecord]:
    pipeline = BiteAcquisition(
        fake_backends(food=FixedFood([("chicken", food_score), ("lettuce", 5.0)])),
        fake_confidences(),
    )
    world = PlateWorld(generate_plate("savory-salad", seed), dynamic=dynamic)
    records = []
    for b in range(5):
        if not world.has_items():
            break
        frame = world.observe(b, 0)
        rng = np.random.default_rng([seed, b])
        executor = world.executor(b, rng, None, prefix=f"bite{b}")
        human = SimulatedParticipant(PERFECT, lambda: world.plate, rng)

        def renew(b=b, frame=frame, executor=executor):
            new = world.observe(b, len(executor.results))
            frame.image = new.image
            return frame.image, new.source

        loop = RecoveryLoop(
            pipeline.graph(),
            pipeline.policies(frame, rng),
            max_executions=3,
            new_state=renew if world.renews else None,
            **planner_loop_options(renews=world.renews),
        )
        record = loop.run(frame.image, human, executor, bite=b + 1)
        records.append(record)
        last = executor.results[-1] if executor.results else None
        world.bite_done(record.success, last)
    return records


@pytest.mark.parametrize(("food_score", "dynamic"), [(90.0, False), (50.0, True)])
def test_the_planner_plays_a_plate(food_score, dynamic):
    records = play(food_score, dynamic, seed=3)
    assert records
    asked = 0
    for record in records:
        events = record.events
        start_event, end = events[0], events[-1]
        assert isinstance(start_event, EpisodeStart) and isinstance(end, EpisodeEnd)
        assert start_event.selector.startswith("ChainPlanner(")
        assert start_event.algorithm == "planner"
        assert isinstance(events[1], ForwardPass)
        for a, b in itertools.pairwise(events):
            if isinstance(a, QueryEvent):  # an answer re-runs it and what is downstream
                assert isinstance(b, ForwardPass) and b.recomputed[0] == a.module
        executions = [e for e in events if isinstance(e, ExecutionEvent)]
        queries = [e for e in events if isinstance(e, QueryEvent)]
        asked += len(queries)
        assert end.executions == len(executions) <= 3
        assert end.queries == len(queries)
        assert end.success == any(e.success for e in executions)
        assert end.t == len(queries) + len(executions) <= 10
        buf = io.StringIO()
        record.to_jsonl(buf)
        buf.seek(0)
        assert EpisodeRecord.from_jsonl(buf).events == events
    if food_score < 70:  # M1 at confidence 0: the planner asks about the food
        assert asked > 0
        first = next(e for e in records[0].events if isinstance(e, QueryEvent))
        assert first.module == "food_type"


def test_the_loop_wants_a_policy_or_a_pair():
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    graph, pol = pipeline.graph(), pipeline.policies(None, np.random.default_rng(0))
    with pytest.raises(ValueError, match="policy"):
        RecoveryLoop(graph, pol)
    with pytest.raises(ValueError, match="policy"):
        RecoveryLoop(graph, pol, GraphQuery())
