"""What the beliefs remember between calls gives what computing afresh gives: the
posterior view (kept until the evidence or the view changes) and the enumerated
fault vectors (bit patterns shared by every graph with as many uncertain modules)."""

from __future__ import annotations

import numpy as np
import pytest

from modularhil.belief import Answered, ExactBelief, Executed, SampledBelief
from modularhil.belief.evidence import PackedWorld
from modularhil.belief.exact import enumerate_faults
from modularhil.belief.filtered import FilteredBelief
from modularhil.belief.posterior import posterior_view
from modularhil.sim.generator import WorldSetting, sample_trial
from modularhil.view import SelectionView


def _graph(n: int = 7, structure: str = "all-and", k: int = 0):
    return sample_trial(WorldSetting(n, structure, 0.8, 0.3), 3, k).graph


def _same(a, b) -> None:
    assert np.array_equal(a.confidence, b.confidence)
    assert np.array_equal(a.asked, b.asked) and a.t == b.t
    assert np.array_equal(a.cost, b.cost)


@pytest.mark.parametrize(
    "make",
    [ExactBelief, lambda g: SampledBelief(g, particles=256, seed=1), FilteredBelief],
)
def test_the_view_is_remembered_only_while_nothing_changed(make) -> None:
    g = _graph()
    belief = make(g)
    view = SelectionView.create(g.prior_confidence, g.costs())
    first = belief.view(view)
    assert belief.view(view) is first  # nothing changed: the same view
    _same(first, posterior_view(view, belief))
    belief.update(Answered(2, False, False, {}))  # new evidence: a new view
    second = belief.view(view)
    assert second is not first
    _same(second, posterior_view(view, belief))
    assert not np.array_equal(second.confidence, first.confidence)
    view.t += 1  # the same object, changed in place: a new view
    third = belief.view(view)
    assert third is not second and third.t == view.t
    view.asked[2] = True
    fourth = belief.view(view)
    _same(fourth, posterior_view(view, belief))
    belief.update(Executed(False, {2: False}))
    _same(belief.view(view), posterior_view(view, belief))
    belief.reset()
    _same(belief.view(view), posterior_view(view, belief))


def test_a_planner_branch_of_a_filtered_belief_gets_its_own_view() -> None:
    g = _graph()
    view = SelectionView.create(g.prior_confidence, g.costs())
    belief = FilteredBelief(g)
    root = belief.view(view)
    for branch in belief.answer_branches(len(g.order) - 1):
        got = branch.belief.view(view)
        assert got is not root
        _same(got, posterior_view(view, branch.belief))
    _, failed = belief.execution_branch()
    assert failed is not None
    _same(failed.view(view), posterior_view(view, failed))


def _kron_enumeration(world: PackedWorld):
    """The straightforward enumeration: a bit row per uncertain module and the prior
    weights as a chain of Kronecker products."""
    fp = world.fault_prior
    free = np.flatnonzero((fp > 0.0) & (fp < 1.0))
    width = 1 << free.size
    full = (1 << width) - 1
    index = np.arange(width)
    faulty = [full if fp[i] >= 1.0 else 0 for i in range(world.n)]
    w = np.ones(1)
    for j, i in enumerate(free):
        faulty[int(i)] = sum(1 << int(p) for p in np.flatnonzero((index >> j) & 1))
        w = np.kron(np.array([1.0 - fp[i], fp[i]]), w)
    return free, faulty, w


@pytest.mark.parametrize("structure", ["all-and", "or-then-and"])
@pytest.mark.parametrize("n", [2, 5, 9, 12])
def test_enumerated_faults_are_the_kronecker_ones_bit_for_bit(structure: str, n: int) -> None:
    rng = np.random.default_rng(n)
    for k in range(4):
        g = _graph(n, structure, k)
        prior = None if k == 0 else rng.choice([0.0, 1.0, 0.25, 0.8, rng.random()], len(g.order))
        world = PackedWorld(g, prior)
        free, faulty, w = enumerate_faults(world, 18, "test")
        ref = _kron_enumeration(world)
        assert np.array_equal(free, ref[0]) and faulty == ref[1]
        assert w.tobytes() == ref[2].tobytes()  # the same floats, not merely close
