"""The evidence-aware option in the synthetic world."""

from __future__ import annotations

import numpy as np

from modularhil.driver import drive
from modularhil.method import Method
from modularhil.sim.engine import LogicEpisode, LogicTrial, horizon_for
from modularhil.sim.evidence_episode import EvidenceEpisode, KnownFailureGuard
from modularhil.sim.generator import WorldSetting, sample_trial


def play(setting, method, k, evidence):
    sel, alg = method.build()
    lt = LogicTrial(sample_trial(setting, 0, k))
    if not evidence:
        return drive(LogicEpisode(lt), sel, alg, horizon_for(setting))
    ep = EvidenceEpisode(lt)
    return drive(ep, sel, KnownFailureGuard(alg, ep.success_now), horizon_for(setting))


def test_identical_to_the_paper_where_confidences_do_not_overlap():
    """At (1.0, 0.1) the evidence changes nothing: every trial plays the same."""
    s = WorldSetting(10, "all-and", 1.0, 0.1, 3, 0.32, 0.0, 1.0)
    m = Method("graph", "quc-wa")
    for k in range(60):
        a, b = play(s, m, k, False), play(s, m, k, True)
        assert (a.success, a.queries, a.executions, a.query_cost) == (
            b.success,
            b.queries,
            b.executions,
            b.query_cost,
        )


def test_overlapping_confidences_recover():
    s = WorldSetting(10, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 1.0)
    m = Method("graph", "quc-wa")
    paper = [play(s, m, k, False) for k in range(80)]
    ours = [play(s, m, k, True) for k in range(80)]
    assert np.mean([not o.success for o in paper]) > 0.5  # the paper's rules get stuck
    assert np.mean([not o.success for o in ours]) < 0.1


def test_the_guard_never_repeats_a_known_failure():
    s = WorldSetting(10, "all-and", 0.7, 0.4, 3, 0.32, 0.0, 1.0)
    sel, alg = Method("graph", "quc-wa").build()
    for k in range(20):
        ep = EvidenceEpisode(LogicTrial(sample_trial(s, 0, k)))
        guard = KnownFailureGuard(alg, ep.success_now)
        executed_at = []
        original = ep.execute

        def execute(compute_s, ep=ep, original=original, executed_at=executed_at):
            executed_at.append(ep.success_now())
            return original(compute_s)

        ep.execute = execute
        drive(ep, sel, guard, horizon_for(s))
        # every execution happened with a positive chance of success, unless no
        # module was left to ask (the selector returned None) or time ran out
        assert all(p > 0 for p in executed_at[:-1])


def test_the_belief_sees_no_hidden_state():
    """The episode hands the belief answers, 'differed' flags and outcomes only."""
    s = WorldSetting(8, "all-or", 0.8, 0.3, 3, 0.32, 0.0, 0.9)
    lt = LogicTrial(sample_trial(s, 0, 3))
    ep = EvidenceEpisode(lt)
    sel, alg = Method("graph", "quc-wa").build()
    drive(ep, sel, KnownFailureGuard(alg, ep.success_now), horizon_for(s))
    kinds = {type(e).__name__ for e in ep.belief.evidence}
    assert kinds <= {"Answered", "Executed"}
    for e in ep.belief.evidence:
        assert set(vars(e)) <= {"module", "value", "differed", "cache", "success"}


def test_value_of_information_needs_a_belief_and_follows_the_exact_gain():
    import pytest

    from modularhil.belief import ExactBelief, Executed, posterior_view
    from modularhil.graph import chain
    from modularhil.selectors import ValueOfInformation, make_selector
    from modularhil.view import SelectionView

    voi = make_selector("voi")
    assert isinstance(voi, ValueOfInformation)
    with pytest.raises(ValueError, match="posterior view"):
        voi.select(SelectionView.create([0.5, 0.5], [0.3, 0.3]))
    g = chain(["a", "b", "c"], confidence=[0.9, 0.5, 0.8], query_cost=[0.3, 0.3, 0.6])
    belief = ExactBelief(g)
    belief.update(Executed(False, {}))
    view = posterior_view(SelectionView.from_graph(g), belief)
    now = belief.success_probability()
    gains = [belief.success_if_asked(i) - now for i in range(3)]
    # by hand: fixing b (the likeliest fault) gains most per cost
    p_fail = 1 - 0.9 * 0.5 * 0.8
    assert gains[1] == pytest.approx(0.9 * 0.5 * 0.8 / p_fail)  # P(a, c right, b wrong | fail)
    assert gains[0] == pytest.approx(0.1 * 0.5 * 0.8 / p_fail)
    assert voi.select(view) == int(np.argmax(np.array(gains) / [0.3, 0.3, 0.6]))


def test_hybrid_query_scores_each_part_by_its_gate():
    from modularhil.selectors import GraphQuery, HybridQuery
    from modularhil.view import SelectionView

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(2, 8))
        c = rng.uniform(0, 1, n)
        q = rng.uniform(0, 0.6, n)
        # all-OR: the same graph as GraphQuery's
        v = SelectionView.create(c, q, is_and=False)
        assert HybridQuery().select(v) == GraphQuery().select(v)
    # all-AND: an autonomous edge costs -ln c >= 1 - c, so low modules are asked sooner
    v = SelectionView.create([0.55, 0.95], [0.5, 0.5], is_and=True)
    assert GraphQuery(forced=False).select(v) is None  # 0.45 < 0.5: never worth it
    assert HybridQuery().select(v) == 0  # -ln 0.55 = 0.598 > 0.5
