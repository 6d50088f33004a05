import numpy as np
import pytest

from modularhil import RecoveryLoop, make_algorithm, make_selector
from modularhil.driver import drive
from modularhil.graph import STATE
from modularhil.sim.engine import LogicEpisode, LogicTrial, run_trials
from modularhil.sim.generator import STRUCTURES, WorldSetting, random_parents, sample_trial
from modularhil.sim.logic_world import LogicWorld


@pytest.mark.parametrize("n_total", [2, 3, 4, 5, 6, 7, 10, 25, 100])
@pytest.mark.parametrize("structure", STRUCTURES)
def test_generator_structure_rules(structure, n_total):
    for seed in range(20):
        rng = np.random.default_rng(seed)
        parents, gates = random_parents(n_total, structure, rng)
        last = n_total - 1
        assert len(parents) == last
        has_child = set()
        for i, ps in enumerate(parents, start=1):
            assert ps, f"module {i} has no parent"
            assert all(0 <= p < i for p in ps)  # only earlier modules: a DAG
            has_child.update(ps)
        # every module but the action has a child: the action is the only leaf
        assert has_child >= set(range(0, last))
        if structure in ("all-and", "all-or"):
            assert len(set(gates)) == 1
            continue
        h = n_total // 2
        top, bottom = ("AND", "OR") if structure == "and-then-or" else ("OR", "AND")
        for i in range(1, n_total):
            assert gates[i - 1].value == (top if i < h else bottom)
        assert parents[h - 1] == [h - 1]  # the bridge's only parent
        if h - 1 >= 1:
            assert parents[0] == [0]
            for i in range(2, h):  # top modules draw among top modules only
                assert all(1 <= p < h for p in parents[i - 1])
        for i in range(h + 1, n_total):  # bottom modules draw among bottom modules only
            assert all(h <= p for p in parents[i - 1])


def test_trials_depend_only_on_seed_setting_and_index():
    s = WorldSetting(modules=12, structure="or-then-and", c_high=0.8, c_low=0.3, beta=0.4)
    a = sample_trial(s, 7, 5)
    sample_trial(WorldSetting(), 7, 5)  # other draws in between change nothing
    b = sample_trial(s, 7, 5)
    assert a.graph.to_dict() == b.graph.to_dict()
    assert a.correct.tolist() == b.correct.tolist()
    assert a.noise().random(5).tolist() == b.noise().random(5).tolist()
    c = sample_trial(s, 8, 5)
    assert (a.graph.to_dict(), a.correct.tolist()) != (c.graph.to_dict(), c.correct.tolist())


def test_low_modules_costs_and_correctness_follow_the_setting():
    s = WorldSetting(modules=10, c_high=0.9, c_low=0.2, low=3, query_cost=0.32, beta=0.5)
    confs, costs, correct_high, correct_low = [], [], [], []
    for k in range(400):
        t = sample_trial(s, 0, k)
        c = t.graph.prior_confidence
        confs.append(c)
        q = t.graph.costs()
        costs.extend(q)
        assert np.sum(c == 0.2) == 3 and np.sum(c == 0.9) == 6
        correct_high.extend(t.correct[c == 0.9])
        correct_low.extend(t.correct[c == 0.2])
    costs = np.array(costs)
    assert costs.min() >= 0.16 and costs.max() <= 0.48
    assert abs(costs.mean() - 0.32) < 0.01
    assert abs(np.mean(correct_high) - 0.9) < 0.03
    assert abs(np.mean(correct_low) - 0.2) < 0.04
    # all modules low when fewer than k exist
    t = sample_trial(WorldSetting(modules=3, low=3), 0, 0)
    assert t.graph.prior_confidence.tolist() == [0.1, 0.1]


def test_expert_noise_flips_answers_at_the_right_rate():
    s = WorldSetting(modules=5, c_high=1.0, c_low=1.0, expert=0.7)
    wrong = total = 0
    for k in range(300):
        lt = LogicTrial(sample_trial(s, 0, k))
        ep = LogicEpisode(lt)
        for m in range(len(lt.names)):
            truth = ep.correct_output(m)
            ep.query(m, 0.0, 0.0)
            total += 1
            wrong += ep.answer[m] != truth
    assert abs(wrong / total - 0.3) < 0.03
    # every query draws afresh: not the same first value in every trial
    firsts = {round(sample_trial(s, 0, k).noise().random(), 12) for k in range(20)}
    assert len(firsts) == 20


@pytest.mark.parametrize("structure", STRUCTURES)
def test_fast_engine_equals_the_recovery_loop(structure):
    s = WorldSetting(modules=9, structure=structure, c_high=0.8, c_low=0.3, expert=0.8, beta=0.3)
    for k in range(40):
        for sel in ("graph", "brute-force", "topo", "binary-tree"):
            for alg in ("quc", "quc-wa", "execute-first", "query-then-execute", "query-for-all"):
                tr = sample_trial(s, 1, k)
                o = drive(LogicEpisode(tr), make_selector(sel), make_algorithm(alg), 18)
                w = LogicWorld(
                    tr.graph,
                    dict(zip(tr.graph.order, tr.correct.tolist(), strict=True)),
                    tr.noise(),
                )
                rec = RecoveryLoop(
                    tr.graph, w.policies(), make_selector(sel), make_algorithm(alg), horizon=18
                ).run(True, w, w)
                assert rec.success == o.success
                assert rec.query_cost == o.query_cost
                assert rec.failed_attempts == o.failed_attempts
                assert rec.total_timesteps == o.queries + o.executions


def test_paper_default_numbers():
    s = WorldSetting()
    m = run_trials(s, make_selector("graph"), make_algorithm("quc-wa"), 100)
    assert m["task_cost"].mean() == 0
    assert np.median(m["query_cost"]) == pytest.approx(0.96)
    assert np.median(m["failed_attempts"]) == 0 and np.median(m["total_timesteps"]) == 4
    m = run_trials(s, make_selector("graph"), make_algorithm("query-then-execute"), 100)
    assert np.median(m["failed_attempts"]) == 2 and np.median(m["total_timesteps"]) == 6
    assert (m["computation_time_s"] > 0).all()


def test_world_setting_validation():
    with pytest.raises(ValueError, match="structure"):
        WorldSetting(structure="all-xor")
    with pytest.raises(ValueError, match="modules"):
        WorldSetting(modules=1)
    with pytest.raises(ValueError, match="beta"):
        WorldSetting(beta=2)
    assert STATE == "state"


def _same(o, o2):
    return (o.success, o.queries, o.executions, o.failed_attempts, o.query_cost, o.timesteps) == (
        o2.success,
        o2.queries,
        o2.executions,
        o2.failed_attempts,
        o2.query_cost,
        o2.timesteps,
    )


@pytest.mark.parametrize("structure", STRUCTURES)
def test_batched_engine_equals_one_episode_at_a_time(structure):
    from modularhil.method import Method
    from modularhil.sim.batched import run_batch, supports

    worlds = [
        WorldSetting(modules=10, structure=structure),
        WorldSetting(modules=9, structure=structure, c_high=0.8, c_low=0.3, expert=0.6, beta=0.5),
        WorldSetting(modules=7, structure=structure, c_high=0.5, c_low=0.0, expert=0.8),
        WorldSetting(modules=30, structure=structure, c_high=0.7, c_low=0.4, beta=0.6),
    ]
    for w in worlds:
        lts = [LogicTrial(sample_trial(w, 2, k)) for k in range(12)]
        for s in ("never", "topo", "confidence", "brute-force", "binary-tree", "graph"):
            for a in ("execute-first", "query-then-execute", "quc", "quc-wa", "query-for-all"):
                sel, alg = Method(s, a).build()
                assert supports(sel, alg)
                batch = run_batch(lts, sel, alg, 2 * w.modules)
                for lt, o in zip(lts, batch, strict=True):
                    assert _same(o, drive(LogicEpisode(lt), sel, alg, 2 * w.modules)), (w, s, a)


def test_custom_selectors_fall_back_to_one_episode_at_a_time():
    from modularhil import ModuleSelector
    from modularhil.sim.batched import supports

    class First(ModuleSelector):
        def select(self, view):
            idx = np.flatnonzero(view.candidates)
            return int(idx[0]) if idx.size else None

    assert not supports(First(), make_algorithm("quc"))
    m = run_trials(WorldSetting(), First(), make_algorithm("query-for-all"), 10)
    # asking everyone in topological order fixes everything at c_expert = 1
    assert m["task_cost"].mean() == 0.0 and np.median(m["total_timesteps"]) == 10
    topo = run_trials(WorldSetting(), make_selector("topo"), make_algorithm("query-for-all"), 10)
    assert (m["query_cost"] == topo["query_cost"]).all()
