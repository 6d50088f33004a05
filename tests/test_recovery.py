import io
import json

import numpy as np
import pytest
from graph_builders import random_graph

from modularhil import (
    STATE,
    EpisodeRecord,
    ExecutionEvent,
    ForwardPass,
    Gate,
    GraphError,
    GraphQuery,
    JsonlEventWriter,
    Module,
    ModuleGraph,
    ModuleOutput,
    NoAnswer,
    QueryEvent,
    RecoveryLoop,
    UnansweredQuery,
    chain,
    make_algorithm,
    make_selector,
)
from modularhil.driver import EndReason
from modularhil.events import EpisodeEnd, EpisodeStart
from modularhil.sim.logic_world import LogicWorld


def run(graph, correct, selector="graph", algorithm="quc-wa", seed=0, **kw):
    world = LogicWorld(graph, correct, np.random.default_rng(seed))
    loop = RecoveryLoop(
        graph, world.policies(), make_selector(selector), make_algorithm(algorithm), **kw
    )
    return loop.run(True, world, world)


def paper_default_trials(algorithm, trials=100):
    rows = []
    for k in range(trials):
        rng = np.random.default_rng(1000 + k)
        g = random_graph(10, rng)
        world = LogicWorld.sample(g, rng)
        loop = RecoveryLoop(g, world.policies(), GraphQuery(), make_algorithm(algorithm))
        rows.append(loop.run(True, world, world).metrics())
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_paper_default_graph_query_quc_wa():
    m = paper_default_trials("quc-wa")
    assert m["task_cost"].mean() == 0.0
    assert np.median(m["query_cost"]) == pytest.approx(0.96)
    assert np.median(m["failed_attempts"]) == 0
    assert np.median(m["total_timesteps"]) == 4


def test_paper_default_graph_query_query_then_execute():
    m = paper_default_trials("query-then-execute")
    assert np.median(m["failed_attempts"]) == 2
    assert np.median(m["total_timesteps"]) == 6


def four_chain(c=(1.0, 1.0, 0.1, 1.0), q=0.32):
    return chain(["m1", "m2", "m3", "m4"], confidence=list(c), query_cost=q)


ALL_OK = {"m1": True, "m2": True, "m3": True, "m4": True}


def kinds(record):
    return [type(e).__name__ for e in record if not isinstance(e, ForwardPass)]


def test_execute_first_executes_before_asking():
    rec = run(four_chain(), {**ALL_OK, "m3": False}, algorithm="execute-first")
    assert kinds(rec) == [
        "EpisodeStart",
        "ExecutionEvent",
        "QueryEvent",
        "ExecutionEvent",
        "EpisodeEnd",
    ]
    assert rec.queries[0].module == "m3"
    assert rec.success and rec.failed_attempts == 1 and rec.total_timesteps == 3


def test_query_then_execute_alternates():
    rec = run(
        four_chain((0.1, 1.0, 0.1, 1.0)),
        {**ALL_OK, "m1": False, "m3": False},
        algorithm="query-then-execute",
    )
    assert kinds(rec)[1:-1] == ["QueryEvent", "ExecutionEvent", "QueryEvent", "ExecutionEvent"]
    assert [q.module for q in rec.queries] == ["m1", "m3"]


def test_quc_stops_when_reward_estimate_exceeds_tau():
    g = four_chain((0.1, 1.0, 0.1, 1.0))
    rec = run(g, {**ALL_OK, "m1": False, "m3": False}, algorithm="quc")
    # after m1: r_hat = 0.1 <= 0.5, continue; after m3: r_hat = 1 > 0.5, execute
    assert [q.module for q in rec.queries] == ["m1", "m3"]
    assert kinds(rec)[-2] == "ExecutionEvent" and rec.success


def test_quc_wa_stops_without_asking_when_gain_below_cost():
    g = four_chain((1.0, 1.0, 0.7, 1.0), q=0.32)  # gain 0.3 < 0.32
    rec = run(g, {**ALL_OK, "m3": False}, algorithm="quc-wa")
    assert rec.queries == []  # never asks: paper's rule (reason 1 of issue 7)
    assert not rec.success and rec.total_timesteps == 10  # horizon 2N with N = 5


def test_query_for_all_asks_everything_in_topo_order():
    rec = run(four_chain(), ALL_OK, selector="topo", algorithm="query-for-all")
    assert [q.module for q in rec.queries] == ["m1", "m2", "m3", "m4"]
    assert len(rec.executions) == 1 and rec.success


def test_horizon_stops_the_episode():
    rec = run(
        four_chain(),
        {**ALL_OK, "m2": False},
        selector="never",
        algorithm="query-then-execute",
        horizon=3,
    )
    assert len(rec.executions) == 3 and not rec.success
    end = rec.events[-1]
    assert isinstance(end, EpisodeEnd) and end.reason is EndReason.HORIZON and end.t == 3


def test_max_executions():
    rec = run(
        four_chain(),
        {**ALL_OK, "m2": False},
        selector="never",
        algorithm="execute-first",
        max_executions=3,
    )
    assert len(rec.executions) == 3 and rec.events[-1].reason is EndReason.MAX_EXECUTIONS


def test_answer_invalidates_descendants_and_they_can_be_asked_again():
    # Noisy expert that is wrong on its first answer for m3 only.
    g = four_chain((1.0, 0.1, 0.1, 1.0))

    class Scripted:
        def __init__(self):
            self.calls = []

        def answer(self, query):
            self.calls.append(query.module)
            return all(query.inputs.values())

    world = LogicWorld(g, {**ALL_OK, "m2": False, "m3": False})
    human = Scripted()
    # topo + query-for-all: asks m1..m4 in order; then re-asking is impossible.
    # Answer m3 first via a custom selector order: m3 then m2 (m2 invalidates m3).
    from modularhil import ModuleSelector

    class Order(ModuleSelector):
        def __init__(self):
            self.script = ["m3", "m2", "m3"]

        def select(self, view):
            while self.script:
                name = self.script.pop(0)
                i = view.names.index(name)
                if not view.asked[i]:
                    return i
            return None

    loop = RecoveryLoop(g, world.policies(), Order(), make_algorithm("query-for-all"))
    rec = loop.run(True, human, world)
    qs = rec.queries
    assert [q.module for q in qs] == ["m3", "m2", "m3"]
    assert qs[0].answer is False  # m3's inputs were wrong (m2 faulty): correct-for-inputs is False
    assert qs[1].invalidated == ["m3"]
    assert qs[2].answer is True and rec.success


def test_one_invalidation_rule_for_the_cache_and_the_synthetic_engine():
    from modularhil.answers import AnswerCache, record_answer
    from modularhil.sim.engine import LogicEpisode
    from modularhil.sim.generator import WorldSetting, sample_trial

    # state -> a -> b -> d, a -> c -> d: answering a drops b, c and d, not a itself
    g = ModuleGraph(
        (
            Module("a", (STATE,)),
            Module("b", ("a",)),
            Module("c", ("a",)),
            Module("d", ("b", "c")),
        )
    )
    mask = np.array([False, True, False, True])
    assert record_answer(0, g.descendant_indices(0), mask) == [1, 3]
    assert mask.tolist() == [True, False, False, False]
    cache = AnswerCache(g)
    assert cache.record("d", 1, 0) == [] and cache.record("b", 2, 1) == ["d"]
    assert cache.record("c", 3, 2) == [] and cache.record("d", 4, 3) == []
    assert cache.record("b", 5, 4) == ["d"]  # asking b again keeps b and c, drops d
    assert cache.values() == {"b": 5, "c": 3}
    assert cache.record("a", 6, 5) == ["b", "c"]  # in topological order
    assert cache.values() == {"a": 6} and cache.asked.tolist() == [True, False, False, False]
    # the synthetic episode: the dropped modules return to their outputs and priors
    trial = sample_trial(WorldSetting(modules=8, c_high=0.8, c_low=0.3, expert=0.7), 0, 2)
    ep = LogicEpisode(trial)
    n = len(ep.names)
    for m in reversed(range(n)):  # bottom-up: each answer drops those below it
        assert ep.query(m, 0.0, 0.0) is True
    kept = [not any(i in ep.desc(j) for j in range(i)) for i in range(n)]
    assert 0 < sum(kept) < n and ep.asked.tolist() == kept
    assert [a is not None for a in ep.answer] == kept
    assert ep.conf.tolist() == np.where(kept, ep.expert, ep.prior).tolist()


def test_forward_pass_reruns_descendants_after_answer():
    rec = run(four_chain(), {**ALL_OK, "m3": False})
    fps = rec.of_type(ForwardPass)
    assert fps[0].recomputed == ["m1", "m2", "m3", "m4"]
    assert fps[1].recomputed == ["m3", "m4"]
    assert fps[1].outputs == {"m3": True, "m4": True}
    assert fps[1].confidences["m3"] == 1.0


def test_policy_and_graph_must_match():
    g = four_chain()
    world = LogicWorld(g, ALL_OK)
    pol = world.policies()
    del pol["m2"]
    with pytest.raises(GraphError, match="'m2'"):
        RecoveryLoop(g, pol, GraphQuery(), make_algorithm("quc"))
    with pytest.raises(GraphError, match="'zz'"):
        RecoveryLoop(g, {**world.policies(), "zz": pol["m1"]}, GraphQuery(), make_algorithm("quc"))


def test_policy_confidence_is_validated():
    g = chain(["a"])
    loop = RecoveryLoop(g, {"a": lambda inputs: ("x", 1.5)}, GraphQuery(), make_algorithm("quc"))

    class H:
        def answer(self, q):
            return "y"

    class E:
        def execute(self, a):
            return True

    with pytest.raises(ValueError, match=r"'a'.*1.5"):
        loop.run("s", H(), E())


def test_real_values_flow_and_time_varying_costs():
    # A two-module pipeline with string outputs, confidences from the policies and
    # a cost that rises with each earlier query.
    g = ModuleGraph(
        (
            Module("label", (STATE,), Gate.AND, 1.0, lambda t, h: 0.1 + 0.5 * len(h)),
            Module("skill", ("label",), Gate.AND, 1.0, lambda t, h: 0.1 + 0.5 * len(h)),
        )
    )

    def label(inputs):
        return ModuleOutput("banana" if inputs[STATE] == "plate-1" else "?", 0.2)

    def skill(inputs):
        return ("skewer" if inputs["label"] == "banana" else "scoop", 0.3)

    class Person:
        def answer(self, q):
            return {"label": "rice", "skill": "scoop"}[q.module]

    class Arm:
        def execute(self, action):
            return action == "scoop"

    loop = RecoveryLoop(g, {"label": label, "skill": skill}, GraphQuery(), make_algorithm("quc-wa"))
    rec = loop.run("plate-1", Person(), Arm())
    qs = rec.queries
    assert qs[0].module == "label" and qs[0].cost == pytest.approx(0.1)
    # after the first answer the second query costs 0.6 > gain 0.7? gain = 1 - 0.3 = 0.7 >= 0.6
    assert qs[1].module == "skill" and qs[1].cost == pytest.approx(0.6)
    assert rec.executions[-1].action == "scoop" and rec.success


def test_jsonl_round_trip_is_lossless(tmp_path):
    rng = np.random.default_rng(3)
    g = random_graph(10, rng, c_low=0.4, c_high=0.8, expert=0.8)
    world = LogicWorld.sample(g, rng)
    loop = RecoveryLoop(g, world.policies(), GraphQuery(), make_algorithm("quc"))
    rec = loop.run(True, world, world, note="round-trip", values=[1, 2.5, None])
    path = tmp_path / "ep.jsonl"
    rec.to_jsonl(path)
    back = EpisodeRecord.from_jsonl(path)
    assert back.events == rec.events
    assert back.metrics() == rec.metrics()
    assert isinstance(back.events[0], EpisodeStart) and back.events[0].meta["note"] == "round-trip"
    for line in path.read_text().splitlines():
        assert json.loads(line)["type"] in {"start", "forward", "query", "execution", "end"}
    buf = io.StringIO()
    rec.to_jsonl(buf)
    assert EpisodeRecord.from_jsonl(buf.getvalue().splitlines()).events == rec.events


def test_episode_end_holds_the_outcome_and_keeps_its_on_disk_form():
    from modularhil.driver import Outcome
    from modularhil.events import event_from_dict

    outcome = Outcome(
        success=False,
        reason=EndReason.MAX_EXECUTIONS,
        queries=2,
        executions=3,
        failed_attempts=3,
        query_cost=0.64,
        computation_time_s=1.5e-05,
        timesteps=5,
    )
    end = EpisodeEnd.from_outcome(outcome, t=5, at=12.5)
    buf = io.StringIO()
    EpisodeRecord([end]).to_jsonl(buf)
    line = (
        '{"type":"end","t":5,"at":12.5,"success":false,"reason":"max_executions",'
        '"queries":2,"executions":3,"failed_attempts":3,"query_cost":0.64,'
        '"computation_time_s":1.5e-05}\n'
    )
    assert buf.getvalue() == line  # byte for byte: the format of existing logs
    back = event_from_dict(json.loads(line))
    assert back == end and back.reason is EndReason.MAX_EXECUTIONS
    assert {r.value for r in EndReason} == {"success", "horizon", "max_executions"}
    assert all(r == r.value for r in EndReason)  # compares (and serialises) as its string


def test_bad_jsonl_line_is_reported_with_its_number():
    with pytest.raises(ValueError, match="line 2"):
        EpisodeRecord.from_jsonl(
            [
                '{"type": "end", "t": 0, "at": 0, "success": true, "reason": "success", '
                '"queries": 0, "executions": 1, "failed_attempts": 0, "query_cost": 0, '
                '"computation_time_s": 0}',
                '{"type": "bogus"}',
            ]
        )


def test_event_writer_persists_each_event_as_it_happens(tmp_path):
    path = tmp_path / "live.jsonl"
    g = four_chain()
    world = LogicWorld(g, {**ALL_OK, "m3": False})
    seen_lines = []

    class Spy:
        def __init__(self, writer):
            self.writer = writer

        def __call__(self, event):
            self.writer(event)
            seen_lines.append(len(path.read_text().splitlines()))

    with JsonlEventWriter(path) as w:
        loop = RecoveryLoop(
            g, world.policies(), GraphQuery(), make_algorithm("quc-wa"), on_event=Spy(w)
        )
        rec = loop.run(True, world, world)
    assert seen_lines == list(range(1, len(rec) + 1))
    assert EpisodeRecord.from_jsonl(path).events == rec.events


def test_computation_time_is_measured():
    rec = run(four_chain(), {**ALL_OK, "m3": False})
    assert rec.computation_time_s > 0
    assert all(e.compute_time_s >= 0 for e in rec.of_type(ExecutionEvent))
    assert all(e.compute_time_s >= 0 for e in rec.of_type(QueryEvent))


class _AbsentOnce:
    """Gives no answer to the first question, then answers like the world."""

    def __init__(self, world):
        self.world, self.calls = world, 0

    def answer(self, query):
        self.calls += 1
        if self.calls == 1:
            raise NoAnswer("timeout", waited_s=30.0)
        return self.world.answer(query)


def test_unanswered_question_makes_the_robot_act_and_is_not_counted():
    g = four_chain((1.0, 1.0, 0.1, 1.0))
    world = LogicWorld(g, {**ALL_OK, "m3": False}, np.random.default_rng(0))
    loop = RecoveryLoop(g, world.policies(), make_selector("graph"), make_algorithm("quc-wa"))
    rec = loop.run(True, _AbsentOnce(world), world)
    assert kinds(rec) == [
        "EpisodeStart",
        "UnansweredQuery",
        "ExecutionEvent",  # acts on its own outputs and fails (m3 is wrong)
        "QueryEvent",  # asks m3 again next round and gets the answer
        "ExecutionEvent",
        "EpisodeEnd",
    ]
    missed = rec.of_type(UnansweredQuery)[0]
    assert missed.module == "m3" and missed.waited_s == 30.0 and missed.t == 0
    assert rec.executions[0].t == 0  # the silence took no timestep
    assert rec.success and len(rec.queries) == 1 and rec.total_timesteps == 3
    assert rec.query_cost == pytest.approx(0.32)
    assert rec.events[-1].queries == 1
    again = EpisodeRecord.from_jsonl(
        io.StringIO("".join(json.dumps(e.to_dict()) + "\n" for e in rec))
    )
    assert again.of_type(UnansweredQuery) == [missed]
