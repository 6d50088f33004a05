"""FilteredBelief against a slow reference that enumerates every world outright.

A world is a fault vector plus one expert-error bit per ask. The reference below
simulates each world with plain booleans (its own copy of the rules of
docs/semantics.md#synthetic-world and docs/semantics.md#answer-cache, not the
package's), lists what a robot would see under each observation model
(docs/semantics.md#observation-models), and sums the prior weights of the worlds
whose observations match a real :class:`LogicEpisode`'s. The belief must give the
same posterior, prediction and branch probabilities.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modularhil.belief import ExactBelief
from modularhil.belief.evidence import Answered, Evidence, Executed, InconsistentEvidenceError
from modularhil.belief.filtered import FilteredBelief
from modularhil.graph import OBSERVATION_MODELS, ModuleGraph, chain
from modularhil.sim.episode import LogicEpisode
from modularhil.sim.generator import STRUCTURES, Trial, WorldSetting, sample_trial

TOL = 1e-9
EXECUTE = -1
"""An action: execute (any other action is the index of the module asked)."""

# ---- the reference --------------------------------------------------------------------


@dataclass(frozen=True)
class Structure:
    """What the reference reads of a graph: parents, gates, descendants (its own closure)."""

    parents: tuple[tuple[int, ...], ...]
    takes_state: tuple[bool, ...]
    is_and: tuple[bool, ...]
    below: tuple[frozenset[int], ...]
    prior: tuple[float, ...]
    expert: tuple[float, ...]

    @staticmethod
    def of(graph: ModuleGraph) -> Structure:
        n = len(graph.order)
        parents = tuple(tuple(graph.parent_indices(i)) for i in range(n))
        below: list[set[int]] = [set() for _ in range(n)]
        for i in reversed(range(n)):  # a child comes after its parents
            for p in parents[i]:
                below[p] |= {i} | below[i]
        return Structure(
            parents,
            tuple(graph.takes_state(i) for i in range(n)),
            tuple(bool(x) for x in graph.is_and),
            tuple(frozenset(b) for b in below),
            tuple(float(c) for c in graph.prior_confidence),
            tuple(float(c) for c in graph.expert_confidences),
        )

    @property
    def n(self) -> int:
        return len(self.parents)

    def gate(self, i: int, out: list[bool]) -> bool:
        inputs = [out[p] for p in self.parents[i]] + ([True] if self.takes_state[i] else [])
        return all(inputs) if self.is_and[i] else any(inputs)

    def outputs(self, correct: tuple[bool, ...], cache: dict[int, bool]) -> list[bool]:
        out: list[bool] = []
        for i in range(self.n):
            out.append(cache[i] if i in cache else correct[i] and self.gate(i, out))
        return out


@dataclass
class World:
    """One world's weight, and what happened in it step by step."""

    weight: float
    correct: tuple[bool, ...]
    seen: dict[str, list[tuple[object, ...]]]  # observations per model
    caches: list[dict[int, bool]]  # the answers in effect after each step


def ask(
    s: Structure, correct: tuple[bool, ...], cache: dict[int, bool], m: int, err: bool
) -> tuple[bool, bool, dict[int, bool]]:
    """Ask ``m``: the answer's value, whether it differed, and the cache after it."""
    out = s.outputs(correct, cache)
    g = s.gate(m, out)
    own = correct[m] and g
    value = g != err
    after = {k: v for k, v in cache.items() if k not in s.below[m]}
    after[m] = value
    return value, value != own, after


def worlds(s: Structure, actions: list[int]) -> list[World]:
    """Every (fault vector, expert errors) with positive prior weight, simulated."""
    asks = sum(a != EXECUTE for a in actions)
    out: list[World] = []
    for correct in itertools.product((False, True), repeat=s.n):
        w_f = math.prod(c if ok else 1.0 - c for c, ok in zip(s.prior, correct, strict=True))
        for errs in itertools.product((False, True), repeat=asks):
            w = w_f
            cache: dict[int, bool] = {}
            seen: dict[str, list[tuple[object, ...]]] = {m: [] for m in OBSERVATION_MODELS}
            caches: list[dict[int, bool]] = []
            k = 0
            for a in actions:
                if a == EXECUTE:
                    ok = s.outputs(correct, cache)[-1]
                    for model in OBSERVATION_MODELS:
                        seen[model].append(("x", ok))
                else:
                    err = errs[k]
                    k += 1
                    w *= 1.0 - s.expert[a] if err else s.expert[a]
                    value, differed, cache = ask(s, correct, cache, a, err)
                    seen["changed-only"].append(("a", a, differed))
                    seen["answers-reveal-inputs"].append(("a", a, value, differed))
                caches.append(cache)
            if w > 0.0:
                out.append(World(w, correct, seen, caches))
    return out


def seen_by_robot(item: Evidence, model: str) -> tuple[object, ...]:
    if isinstance(item, Executed):
        return ("x", item.success)
    if model == "changed-only":
        return ("a", item.module, item.differed)
    return ("a", item.module, item.value, item.differed)


def faulty(i: int) -> Callable[[World], bool]:
    return lambda w: not w.correct[i]


@dataclass
class Reference:
    """The reference posterior after the first ``t`` items."""

    s: Structure
    consistent: list[World]
    t: int

    @staticmethod
    def after(
        s: Structure, all_worlds: list[World], items: list[Evidence], model: str
    ) -> Reference:
        seen = [seen_by_robot(x, model) for x in items]
        t = len(items)
        return Reference(s, [w for w in all_worlds if w.seen[model][:t] == seen], t)

    def _cache(self, w: World) -> dict[int, bool]:
        return w.caches[self.t - 1] if self.t else {}

    def probability(self, event: Callable[[World], bool]) -> float:
        """P(event | the observations so far), by summing world weights."""
        total = sum(w.weight for w in self.consistent)
        return sum(w.weight for w in self.consistent if event(w)) / total

    def fault_probability(self) -> list[float]:
        return [self.probability(faulty(i)) for i in range(self.s.n)]

    def success_probability(self) -> float:
        return self.probability(lambda w: self.s.outputs(w.correct, self._cache(w))[-1])

    def answer_validity(self) -> dict[int, float]:
        keys = {tuple(sorted(self._cache(w))) for w in self.consistent}
        assert len(keys) == 1  # which answers are in effect depends on the actions only
        return {m: self.probability(self.answer_true(m)) for m in keys.pop()}

    def answer_true(self, m: int) -> Callable[[World], bool]:
        return lambda w: self._cache(w)[m]

    def _asked(self, m: int) -> list[tuple[float, bool, bool, bool]]:
        """(weight, value, differed, success after) of asking ``m`` next, per world and error."""
        rows = []
        c = self.s.expert[m]
        for w in self.consistent:
            for err, p in ((False, c), (True, 1.0 - c)):
                if p > 0.0:
                    value, differed, cache = ask(self.s, w.correct, self._cache(w), m, err)
                    ok = self.s.outputs(w.correct, cache)[-1]
                    rows.append((w.weight * p, value, differed, ok))
        return rows

    def success_if_asked(self, m: int) -> float:
        rows = self._asked(m)
        return sum(p for p, _, _, ok in rows if ok) / sum(p for p, *_ in rows)

    def next_answer(self, m: int, model: str) -> dict[tuple[bool | None, bool], float]:
        """P(what asking ``m`` now shows the robot): (value or None, differed)."""
        rows = self._asked(m)
        total = sum(p for p, *_ in rows)
        dist: dict[tuple[bool | None, bool], float] = {}
        for p, value, differed, _ in rows:
            key = (None if model == "changed-only" else value, differed)
            dist[key] = dist.get(key, 0.0) + p / total
        return {k: v for k, v in dist.items() if v > 1e-12}


# ---- playing the real world -------------------------------------------------------------


def small_graph(
    n_total: int, structure: str, seed: int, conf: list[float], ce: float
) -> ModuleGraph:
    setting = WorldSetting(modules=n_total, structure=structure, expert=ce)
    g = sample_trial(setting, seed, 0).graph
    return g.replace(confidence=dict(zip(g.order, conf, strict=True)))


def play(graph: ModuleGraph, correct: list[bool], noise: int, actions: list[int]) -> list[Evidence]:
    """A real LogicEpisode on ``correct``, stopped at the first success."""
    trial = Trial(graph, np.array(correct, dtype=bool), np.random.SeedSequence(noise))
    items: list[Evidence] = []
    ep = LogicEpisode(trial, observer=items.append)
    for a in actions:
        if a == EXECUTE:
            if ep.execute(0.0):
                break
        else:
            ep.query(a % len(graph.order), 0.0, 0.0)
    return items


@st.composite
def episodes(draw: st.DrawFn, max_total: int = 7) -> tuple[ModuleGraph, list[bool], int, list[int]]:
    n_total = draw(st.integers(3, max_total))
    n = n_total - 1
    structure = draw(st.sampled_from(STRUCTURES))
    conf = draw(st.lists(st.floats(0.05, 0.95), min_size=n, max_size=n))
    ce = draw(st.sampled_from([1.0, 0.8]))
    graph = small_graph(n_total, structure, draw(st.integers(0, 10_000)), conf, ce)
    correct = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    actions = draw(st.lists(st.integers(EXECUTE, n - 1), min_size=1, max_size=7))
    return graph, correct, draw(st.integers(0, 2**32 - 1)), actions


def close(a: object, b: object) -> bool:
    return bool(
        np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0, atol=TOL)
    )


def actions_played(items: list[Evidence]) -> list[int]:
    return [EXECUTE if isinstance(x, Executed) else x.module for x in items]


# ---- the tests --------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(episodes())
def test_filtered_belief_equals_the_enumerated_reference(
    case: tuple[ModuleGraph, list[bool], int, list[int]],
) -> None:
    graph, correct, noise, actions = case
    items = play(graph, correct, noise, actions)
    s = Structure.of(graph)
    everything = worlds(s, actions_played(items))
    for model in OBSERVATION_MODELS:
        belief = FilteredBelief(graph, observations=model)
        for t in range(len(items) + 1):
            if t:
                belief.update(items[t - 1])
            ref = Reference.after(s, everything, items[:t], model)
            assert close(belief.fault_probability(), ref.fault_probability()), (model, t)
            assert close(belief.confidence(), 1.0 - np.array(ref.fault_probability()))
            assert abs(belief.success_probability() - ref.success_probability()) < TOL
            validity = belief.answer_validity()
            expected = ref.answer_validity()
            assert validity.keys() == expected.keys()
            assert close(list(validity.values()), list(expected.values())), (model, t)
        for m in range(s.n):
            assert abs(belief.success_if_asked(m) - ref.success_if_asked(m)) < TOL
            got = {(b.value, b.differed): b.probability for b in belief.answer_branches(m)}
            want = ref.next_answer(m, model)
            assert got.keys() == want.keys(), (model, m)
            assert close([got[k] for k in want], list(want.values()))
        p, _ = belief.execution_branch()
        assert abs(p - ref.success_probability()) < TOL


@settings(max_examples=80, deadline=None)
@given(episodes(max_total=9))
def test_revealed_answers_give_the_exact_belief(
    case: tuple[ModuleGraph, list[bool], int, list[int]],
) -> None:
    graph, correct, noise, actions = case
    items = play(graph, correct, noise, actions * 2)
    filtered = FilteredBelief(graph, observations="answers-reveal-inputs")
    exact = ExactBelief(graph)
    noiseless = bool(np.all(graph.expert_confidences == 1.0))
    for item in items:
        filtered.update(item)
        exact.update(item)
        assert close(filtered.fault_probability(), exact.fault_probability())
        assert abs(filtered.success_probability() - exact.success_probability()) < TOL
        fv, ev = filtered.answer_validity(), exact.answer_validity()
        assert fv.keys() == ev.keys()
        assert close(list(fv.values()), list(ev.values()))
        if noiseless:
            for m in range(len(graph.order)):
                assert abs(filtered.success_if_asked(m) - exact.success_if_asked(m)) < TOL


# ---- the issue's example: a chain of four, M2 asked, the answer agrees -------------------------

C = 0.7
F = 1.0 - C
P_AGREE = 1.0 - C * F
"""P(the answer for M2 agrees with M2's output) = P(not (M1 correct and M2 faulty)):
the noise-free answer is M1's output; M2's own output is that AND M2 correct."""


def four() -> ModuleGraph:
    return chain(["M1", "M2", "M3", "M4"], confidence=C)


def summary(b: FilteredBelief) -> tuple[list[float], float, dict[int, float]]:
    return list(b.fault_probability()), b.success_probability(), b.answer_validity()


def test_issue_example_changed_only_cannot_read_the_value() -> None:
    beliefs = []
    for value in (True, False):
        b = FilteredBelief(four(), observations="changed-only")
        b.update(Answered(1, value, False, {}))
        beliefs.append(b)
    yes, no = beliefs
    assert yes.key() == no.key()
    assert close(yes.fault_probability(), no.fault_probability())
    # By hand: the agreement rules out only (M1 correct, M2 faulty).
    p_m1_correct = C * C / P_AGREE  # M1 correct and agreeing: M2 correct too
    fault = [F / P_AGREE, F * F / P_AGREE, F, F]
    assert close(yes.fault_probability(), fault)
    assert abs(yes.fault_probability()[0] - 0.3 / 0.79) < TOL
    assert abs(yes.success_probability() - p_m1_correct * C * C) < TOL
    assert close(list(yes.answer_validity().values()), [p_m1_correct])


def test_issue_example_revealed_value_tells_upstream_apart() -> None:
    got = {}
    for value in (True, False):
        b = FilteredBelief(four(), observations="answers-reveal-inputs")
        b.update(Answered(1, value, False, {}))
        got[value] = summary(b)
    # True: M1 right, and agreeing then means M2 right; False: M1 is the faulty one.
    assert close(got[True][0], [0.0, 0.0, F, F])
    assert abs(got[True][1] - C * C) < TOL
    assert got[True][2] == {1: 1.0}
    assert close(got[False][0], [1.0, F, F, F])
    assert got[False][1] == 0.0
    assert got[False][2] == {1: 0.0}
    assert not close(got[True][0], got[False][0])


def test_issue_example_after_a_failure() -> None:
    """A failed execution, then the agreeing answer for M2: a robot that sees only
    agreement cannot tell "M1 faulty" (answer False) from "M4 faulty" (answer True)."""
    fail = Executed(False, {})
    p_fail_agree = P_AGREE - C**4  # every agreeing world but the all-correct one fails
    changed = []
    for value in (True, False):
        b = FilteredBelief(four(), observations="changed-only")
        b.update(fail)
        b.update(Answered(1, value, False, {}))
        changed.append(b.fault_probability())
    assert close(changed[0], changed[1])
    assert abs(changed[0][0] - F / p_fail_agree) < TOL
    assert abs(changed[0][3] - F * P_AGREE / p_fail_agree) < TOL
    revealed = {}
    for value in (True, False):
        b = FilteredBelief(four(), observations="answers-reveal-inputs")
        b.update(fail)
        b.update(Answered(1, value, False, {}))
        revealed[value] = b.fault_probability()
    assert close(revealed[True], [0.0, 0.0, F / (1 - C * C), F / (1 - C * C)])
    assert close(revealed[False], [1.0, F, F, F])


# ---- branches ---------------------------------------------------------------------------------


def same(a: FilteredBelief, b: FilteredBelief) -> None:
    assert a.key() == b.key()
    assert a.cached == b.cached
    assert close(a.fault_probability(), b.fault_probability())
    assert abs(a.success_probability() - b.success_probability()) < TOL
    assert a.answer_validity().keys() == b.answer_validity().keys()
    assert close(list(a.answer_validity().values()), list(b.answer_validity().values()))


@settings(max_examples=80, deadline=None)
@given(episodes(max_total=8), st.sampled_from(OBSERVATION_MODELS))
def test_branches_are_the_updates_they_stand_for(
    case: tuple[ModuleGraph, list[bool], int, list[int]], model: str
) -> None:
    graph, correct, noise, actions = case
    trial = Trial(graph, np.array(correct, dtype=bool), np.random.SeedSequence(noise))
    belief = FilteredBelief(graph, observations=model)
    ep = LogicEpisode(trial, observer=belief.update)
    for a in actions:
        if a == EXECUTE:
            if ep.execute(0.0):
                break
        else:
            ep.query(a, 0.0, 0.0)
    cache = ep.answers()
    before = (summary(belief), belief.key(), belief.cached)
    for m in range(len(graph.order)):
        branches = belief.answer_branches(m)
        assert branches and all(b.probability > 0.0 for b in branches)
        assert abs(sum(b.probability for b in branches) - 1.0) < TOL
        for b in branches:
            assert (b.value is None) == (model == "changed-only")
            child = belief.copy()
            value = True if b.value is None else b.value
            child.update(Answered(m, value, b.differed, cache))
            same(b.belief, child)
    p, failed = belief.execution_branch()
    assert abs(p - belief.success_probability()) < TOL
    if p >= 1.0:
        assert failed is None
    else:
        assert failed is not None
        child = belief.copy()
        child.update(Executed(False, cache))
        same(failed, child)
        assert failed.success_probability() == 0.0  # the same answers: it fails again
    assert (summary(belief), belief.key(), belief.cached) == before  # branching copies


# ---- impossible evidence ----------------------------------------------------------------------


@pytest.mark.parametrize("model", OBSERVATION_MODELS)
@pytest.mark.parametrize("ce", [1.0, 0.8])
def test_an_execution_contradicting_the_last_is_refused(model: str, ce: float) -> None:
    b = FilteredBelief(
        chain(["A", "B", "C"], confidence=C, expert_confidence=ce), observations=model
    )
    b.update(Answered(0, True, True, {}))  # A's answer changed its output: A is faulty
    b.update(Executed(True, {0: True}))
    check_refused(b, Executed(False, {0: True}))


@pytest.mark.parametrize("model", OBSERVATION_MODELS)
def test_an_answer_contradicting_a_noise_free_one_is_refused(model: str) -> None:
    b = FilteredBelief(chain(["A", "B", "C"], confidence=C), observations=model)
    b.update(Executed(False, {}))
    b.update(Answered(0, True, True, {}))  # A faulty for sure (the expert is never wrong)
    check_refused(b, Answered(0, True, False, {0: True}))  # now A agrees: A correct


def test_a_false_answer_for_a_state_fed_module_is_refused_when_revealed() -> None:
    b = FilteredBelief(chain(["A", "B", "C"], confidence=C), observations="answers-reveal-inputs")
    b.update(Executed(False, {}))
    check_refused(b, Answered(0, False, False, {}))  # the state is True: A's gate is True


def check_refused(b: FilteredBelief, item: Evidence) -> None:
    before = (summary(b), b.key(), b.cached, b.evidence)
    assert b.fault_probability().max() > 0.0
    with pytest.raises(InconsistentEvidenceError):
        b.update(item)
    assert (summary(b), b.key(), b.cached, b.evidence) == before
