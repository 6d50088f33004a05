"""Beliefs over faulty modules (issue 7, part A): hand-worked posteriors, a brute-force
reference on played synthetic worlds, sampled vs exact agreement, inconsistent evidence."""

from __future__ import annotations

import ast
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from evidence_players import play, play_topo

import modularhil.belief as pkg
from modularhil.belief import (
    Answered,
    ExactBelief,
    Executed,
    InconsistentEvidenceError,
    SampledBelief,
    cache_after,
    posterior_view,
)
from modularhil.belief.evidence import (
    EvidenceLog,
    PackedWorld,
    bool_to_rows,
    rows_to_bool,
    rows_to_words,
    words_to_rows,
)
from modularhil.graph import STATE, Gate, Module, ModuleGraph, chain
from modularhil.sim.engine import LogicEpisode
from modularhil.sim.generator import STRUCTURES, Trial, WorldSetting, sample_trial
from modularhil.view import SelectionView


class BruteForce:
    """The reference posterior: a plain loop over every fault vector of nonzero prior,
    replaying each item with ModuleGraph.evaluate_gates."""

    def __init__(self, graph: ModuleGraph) -> None:
        self.graph = graph
        fp = 1.0 - graph.prior_confidence
        choices = [(0,) if f == 0 else (1,) if f == 1 else (0, 1) for f in fp]
        self.vectors = list(itertools.product(*choices))
        self.w = []
        for z in self.vectors:
            w = 1.0
            for i, zi in enumerate(z):
                w *= fp[i] if zi else 1.0 - fp[i]
            self.w.append(w)
        self.total = 1.0

    def outputs(self, z: tuple[int, ...], cache: dict[int, bool]) -> list[bool]:
        correct = np.array([not x for x in z])
        answers = {self.graph.order[k]: v for k, v in cache.items()}
        return list(self.graph.evaluate_gates(correct, answers).values())

    def factor(self, z: tuple[int, ...], item: Answered | Executed) -> float:
        outs = self.outputs(z, dict(item.cache))
        if isinstance(item, Executed):
            return 1.0 if outs[-1] == item.success else 0.0
        m = item.module
        expected = self.graph.gate_value(m, outs)
        own = (not z[m]) and expected
        if (own != item.value) != item.differed:
            return 0.0
        c = float(self.graph.expert_confidences[m])
        return c if item.value == expected else 1.0 - c

    def update(self, item: Answered | Executed) -> None:
        self.w = [w * self.factor(z, item) for z, w in zip(self.vectors, self.w, strict=True)]
        s = sum(self.w)
        self.total *= s
        self.w = [w / s for w in self.w]

    def fault_probability(self) -> np.ndarray:
        return np.array(
            [
                sum(w for z, w in zip(self.vectors, self.w, strict=True) if z[i])
                for i in range(len(self.graph.order))
            ]
        )

    def output_probability(self, cache: dict[int, bool]) -> np.ndarray:
        outs = [self.outputs(z, cache) for z in self.vectors]
        return np.array(
            [
                sum(w for o, w in zip(outs, self.w, strict=True) if o[i])
                for i in range(len(self.graph.order))
            ]
        )

    def success_probability(self, cache: dict[int, bool]) -> float:
        return sum(
            w for z, w in zip(self.vectors, self.w, strict=True) if self.outputs(z, cache)[-1]
        )


def random_trial(rng: np.random.Generator, lo: int, hi: int, k: int, seed: int = 0) -> Trial:
    n = int(rng.integers(lo, hi + 1))
    ch, cl = [(1.0, 0.1), (0.9, 0.2), (0.8, 0.3), (0.7, 0.4), (0.6, 0.5)][int(rng.integers(5))]
    ce = [1.0, 1.0, 0.8, 0.6][int(rng.integers(4))]
    setting = WorldSetting(modules=n, structure=STRUCTURES[k % 4], c_high=ch, c_low=cl, expert=ce)
    return sample_trial(setting, seed, k)


# ---- hand-worked posteriors ------------------------------------------------------------

AB = chain(["A", "B"], confidence=[0.8, 0.6])  # P(fault) 0.2 and 0.4, AND chain


def test_and_chain_failed_execution():
    b = ExactBelief(AB)
    b.update(Executed(False, {}))
    p_fail = 1 - 0.8 * 0.6
    np.testing.assert_allclose(b.fault_probability(), [0.2 / p_fail, 0.4 / p_fail])
    np.testing.assert_allclose(b.confidence(), 1 - b.fault_probability())
    assert b.evidence_probability() == pytest.approx(p_fail)
    assert b.success_probability({}) == 0.0
    # answering A True (a correct input for B): success iff B is correct: (0.2*0.6)/0.52
    assert b.success_probability({0: True}) == pytest.approx(0.2 * 0.6 / p_fail)
    assert b.success_probability({1: True}) == 1.0


def test_and_chain_answers_read_through_the_gates():
    # B answered True (c_expert = 1): B's inputs were right, so A is correct; it differed
    # from B's own output, so B is faulty.
    b = ExactBelief(AB)
    b.update(Executed(False, {}))
    b.update(Answered(1, True, True, {}))
    np.testing.assert_allclose(b.fault_probability(), [0.0, 1.0])
    assert b.evidence_probability() == pytest.approx(0.8 * 0.4)
    assert b.current_cache == {1: True}
    assert b.answer_validity() == {1: 1.0}
    # B answered False: its input was wrong, so A is faulty; B says nothing about itself.
    b.reset()
    b.update(Executed(False, {}))
    b.update(Answered(1, False, False, {}))
    np.testing.assert_allclose(b.fault_probability(), [1.0, 0.4])
    assert b.evidence_probability() == pytest.approx(0.2)
    assert b.answer_validity() == {1: 0.0}  # an answer over a faulty upstream: worthless
    # A answered True and agreed with A: A correct, so the failure was B's.
    b.reset()
    b.update(Executed(False, {}))
    b.update(Answered(0, True, False, {}))
    np.testing.assert_allclose(b.fault_probability(), [0.0, 1.0])


def test_noisy_expert_answer():
    g = chain(["A", "B"], confidence=[0.8, 0.6], expert_confidence=0.9)
    b = ExactBelief(g)
    b.update(Executed(False, {}))
    b.update(Answered(1, True, True, {}))
    # (zA, zB): (0,1) .32 * .9 (answer right); (1,0) .12 * .1 and (1,1) .08 * .1 (flipped)
    total = 0.32 * 0.9 + 0.12 * 0.1 + 0.08 * 0.1
    np.testing.assert_allclose(b.fault_probability(), [0.02 / total, (0.288 + 0.008) / total])
    assert b.evidence_probability() == pytest.approx(total)
    # the expert confidence can be given per module, overriding the graph's
    b2 = ExactBelief(AB, expert=[1.0, 0.9])
    b2.update(Executed(False, {}))
    b2.update(Answered(1, True, True, {}))
    np.testing.assert_allclose(b2.fault_probability(), b.fault_probability())


OR3 = ModuleGraph(
    (
        Module("M1", (STATE,), Gate.OR, 0.7),
        Module("M2", (STATE,), Gate.OR, 0.6),
        Module("M3", ("M1", "M2"), Gate.OR, 0.9),
    )
)


def test_or_structure():
    b = ExactBelief(OR3)
    b.update(Executed(False, {}))
    # fails iff M3 faulty, or both M1 and M2 faulty
    p_fail = 0.1 + 0.9 * 0.3 * 0.4
    np.testing.assert_allclose(
        b.fault_probability(),
        [(0.1 * 0.3 + 0.108) / p_fail, (0.1 * 0.4 + 0.108) / p_fail, 0.1 / p_fail],
    )
    # M3 answered True (c_expert = 1), differing: M3 faulty, and M1 and M2 not both faulty
    b.update(Answered(2, True, True, {}))
    np.testing.assert_allclose(b.fault_probability(), [0.3 * 0.6 / 0.88, 0.4 * 0.7 / 0.88, 1.0])
    assert b.evidence_probability() == pytest.approx(0.1 * 0.88)
    assert b.success_probability({0: True}) == 0.0  # M3 is faulty whatever its inputs
    assert b.success_probability({2: True}) == 1.0


def test_prior_override_and_certain_modules():
    b = ExactBelief(AB, prior=[1.0, 0.6])  # A can never be faulty
    assert b.free.tolist() == [1]
    b.update(Executed(False, {}))
    np.testing.assert_allclose(b.fault_probability(), [0.0, 1.0])
    with pytest.raises(InconsistentEvidenceError):
        b.update(Answered(0, False, False, {}))  # A's input is the state: always True


def test_inconsistent_evidence_raises_and_keeps_the_belief():
    for b in (ExactBelief(AB), SampledBelief(AB, particles=256)):
        b.update(Executed(False, {}))
        b.update(Answered(1, True, True, {}))
        before = b.fault_probability()
        with pytest.raises(InconsistentEvidenceError, match=r"evidence item 2 .*Executed"):
            b.update(Executed(False, {1: True}))  # B answered True: the action is True
        np.testing.assert_array_equal(b.fault_probability(), before)
        assert len(b.evidence) == 2
        with pytest.raises(InconsistentEvidenceError, match="item 2"):
            b.update(Answered(1, True, False, {}))  # agreeing with B's own output: B correct


def test_certain_modules_only():
    g = chain(["A", "B"], confidence=[1.0, 0.0])  # A never faulty, B always
    for b in (ExactBelief(g), SampledBelief(g, particles=64)):
        b.update(Executed(False, {}))
        np.testing.assert_array_equal(b.fault_probability(), [0.0, 1.0])
        assert b.evidence_probability() == 1.0
        with pytest.raises(InconsistentEvidenceError):
            b.update(Executed(True, {}))
        b.update(Executed(True, {1: True}))  # B answered True: the action is True
        assert b.success_probability() == 1.0


def test_items_hash_and_are_read_only():
    a = Answered(1, True, False, {0: True})
    assert a == Answered(1, True, False, {0: True}) and hash(a) == hash(
        Answered(1, True, False, {0: True})
    )
    assert len({a, Answered(1, True, False, {0: True}), Executed(True, {0: True})}) == 2
    with pytest.raises(TypeError):
        a.cache[0] = False  # type: ignore[index]
    assert repr(a) == "Answered(module=1, value=True, differed=False, cache={0: True})"


def test_belief_package_imports_only_the_core():
    allowed = {
        "numpy",
        "modularhil.graph",
        "modularhil.view",
        "modularhil.answers",
        "modularhil.belief",
    }
    for path in Path(pkg.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            for name in names:
                top = name.split(".")[0]
                if top in ("numpy", "modularhil"):
                    assert any(name == a or name.startswith(a + ".") for a in allowed), (path, name)
                else:
                    assert top in sys.stdlib_module_names or top == "__future__", (path, name)


def test_evidence_items_are_checked():
    b = ExactBelief(AB)
    with pytest.raises(ValueError, match="out of range"):
        b.update(Answered(2, True, False, {}))
    with pytest.raises(ValueError, match="out of range"):
        b.update(Executed(True, {5: True}))
    with pytest.raises(ValueError, match="bool"):
        Answered(0, 1, False, {})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="module index"):
        Executed(True, {"A": True})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="prior"):
        ExactBelief(AB, prior=[0.5])
    with pytest.raises(ValueError, match="particles"):
        SampledBelief(AB, particles=0)


def test_cache_after_invalidates_descendants():
    g = chain(["A", "B", "C"])
    assert cache_after(g, Answered(0, True, False, {1: True, 2: False})) == {0: True}
    assert cache_after(g, Answered(2, False, False, {0: True})) == {0: True, 2: False}
    assert cache_after(g, Executed(True, {1: True})) == {1: True}


def test_exact_size_limit():
    g = chain([f"M{i}" for i in range(20)], confidence=0.9)
    with pytest.raises(ValueError, match="max_modules = 18"):
        ExactBelief(g)
    ExactBelief(chain([f"M{i}" for i in range(12)], confidence=0.9), max_modules=12)
    # only uncertain modules are enumerated: 60 modules, 3 of them uncertain -> 8 vectors
    conf = [1.0] * 60
    conf[5] = conf[30] = conf[59] = 0.3
    b = ExactBelief(chain([f"M{i}" for i in range(60)], confidence=conf))
    b.update(Executed(False, {}))
    ref = BruteForce(b.graph)
    ref.update(Executed(False, {}))
    np.testing.assert_allclose(b.fault_probability(), ref.fault_probability())


def test_bit_rows_round_trip():
    rng = np.random.default_rng(0)
    for width in (1, 7, 64, 100, 2048):
        m = rng.random((5, width)) < 0.5
        rows = bool_to_rows(m)
        np.testing.assert_array_equal(rows_to_bool(rows, width), m)
        words = rows_to_words(rows, width)
        assert words.dtype == np.uint64 and words.shape == (5, (width + 63) // 64)
        assert words_to_rows(words) == rows


# ---- against the brute-force reference on played worlds --------------------------------


def test_player_follows_the_engine():
    """The evidence player gives the engine's answers and execution outcomes."""
    rng = np.random.default_rng(3)
    for k in range(8):
        trial = random_trial(rng, 5, 10, k)
        items = play(trial, np.random.default_rng(k), 12)
        ep = LogicEpisode(trial)
        for it in items:
            if isinstance(it, Answered):
                ep.query(it.module, 0.0, 0.0)
                assert ep.answer[it.module] is it.value
            else:
                assert ep.execute(0.0) is it.success


def test_exact_matches_brute_force():
    rng = np.random.default_rng(11)
    for k in range(60):
        trial = random_trial(rng, 4, 10, k, seed=1)
        g = trial.graph
        items = play(trial, rng, 2 * len(g.order) + 2, p_query=0.6, deep=k % 2 == 1)
        exact, ref = ExactBelief(g), BruteForce(g)
        for t, it in enumerate(items):
            exact.update(it)
            ref.update(it)
            np.testing.assert_allclose(
                exact.fault_probability(),
                ref.fault_probability(),
                atol=1e-12,
                err_msg=f"trial {k} item {t}",
            )
            assert exact.evidence_probability() == pytest.approx(ref.total, rel=1e-9)
        cache = exact.current_cache
        caches = [cache, {}, {len(g.order) - 1: True}, {0: False}]
        caches.append(
            {
                int(i): bool(v)
                for i, v in zip(rng.choice(len(g.order), 2), rng.random(2) < 0.5, strict=True)
            }
        )
        for c in caches:
            assert exact.success_probability(c) == pytest.approx(
                ref.success_probability(c), abs=1e-12
            )
        assert exact.answer_validity() == {m: float(v) for m, v in sorted(cache.items())}
        np.testing.assert_allclose(
            exact.output_probability(), ref.output_probability(cache), atol=1e-12
        )


def test_evidence_log_replay_equals_item_by_item():
    """The replayed log (plans reusing outputs, AND cones, implied executions dropped)
    gives every fault vector the same log-likelihood as evaluating each item alone."""
    rng = np.random.default_rng(2)
    dropped = 0
    for k in range(24):
        trial = random_trial(rng, 6, 30, k, seed=3)
        g = trial.graph
        world = PackedWorld(g)
        width = 256
        z = rng.random((len(g.order), width)) < 0.3
        full = (1 << width) - 1
        notz = [~r & full for r in bool_to_rows(z)]
        log = EvidenceLog(world)
        ref = np.zeros(width)
        topo = k % 2 == 0
        items = play(trial, rng, 3 * len(g.order), p_query=0.5, deep=k % 3 == 0)
        if topo:  # Query-then-Execute in topological order: many implied failures
            items = play_topo(trial, 2 * len(g.order))
        for it in items:
            log.add(it)
            ok, agree = world.item_bits(it, world.item_value(it, notz, full), notz, full)
            ref = ref + world.item_loglik(it, ok, agree, width)
            np.testing.assert_allclose(world.loglik(notz, full, width, log), ref, atol=1e-9)
        dropped += len(items) - sum(log.counts)
    assert dropped > 20


# ---- sampled vs exact ---------------------------------------------------------------------


def test_sampled_agrees_with_exact():
    """4096 particles: resampling keeps the ESS above 2048, so one marginal's Monte Carlo
    sd is at most sqrt(0.25 / 2048) = 0.011; the worst of ~10 modules x ~25 steps is
    about 3 sd, and resampling and the Metropolis moves add correlation: 0.05 for the
    worst case of a played world, 0.02 for the mean of those worst cases. Measured on
    500 cases drawn like these: worst 0.035, 99th percentile 0.030, mean 0.015 (with
    2048 particles: 0.056, 0.047, 0.022); on the 40 here (a quarter of them
    TopoQuery + Query-then-Execute loops): worst 0.028, mean 0.014."""
    rng = np.random.default_rng(5)
    worst = []
    for k in range(40):
        trial = random_trial(rng, 8, 12, k, seed=2)
        g = trial.graph
        items = play(trial, rng, 2 * len(g.order) + 2, p_query=0.7, deep=k % 2 == 0)
        if k % 4 == 3:
            items = play_topo(trial, 2 * len(g.order) + 2)
        exact = ExactBelief(g)
        sampled = SampledBelief(g, particles=4096, seed=k)
        err = 0.0
        for it in items:
            exact.update(it)
            sampled.update(it)
            err = max(
                err,
                float(np.abs(exact.fault_probability() - sampled.fault_probability()).max()),
                abs(exact.success_probability() - sampled.success_probability()),
            )
        assert sampled.answer_validity() == exact.answer_validity()
        worst.append(err)
    assert max(worst) < 0.05, worst
    assert float(np.mean(worst)) < 0.02, worst


def test_sampled_is_deterministic_per_seed():
    trial = sample_trial(WorldSetting(modules=12, c_high=0.8, c_low=0.3), 0, 4)
    items = play(trial, np.random.default_rng(0), 24, deep=True)

    def run(seed: int) -> tuple[np.ndarray, float, np.ndarray]:
        b = SampledBelief(trial.graph, particles=1024, seed=seed)
        for it in items:
            b.update(it)
        return b.fault_probability(), b.success_probability(), b.packed

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    np.testing.assert_array_equal(a[2], b[2])
    assert not np.array_equal(a[2], c[2])
    assert a[2].dtype == np.uint64 and a[2].shape == (11, 16)


def test_sampled_repairs_a_collapse():
    # an answer True at the end of a 15-module chain (c = 0.6 each) means all 14 upstream
    # modules are correct: prior probability 0.6**14 < 1e-3, so 512 particles miss it
    g = chain([f"M{i}" for i in range(15)], confidence=0.6)
    items = [Executed(False, {}), Answered(14, True, True, {}), Executed(True, {14: True})]
    exact, sampled = ExactBelief(g), SampledBelief(g, particles=512, seed=3)
    for it in items:
        exact.update(it)
        sampled.update(it)
    assert sampled.collapses == 1
    np.testing.assert_allclose(sampled.fault_probability(), exact.fault_probability())
    # all-OR: the action answered False means all 12 redundant inputs were wrong (0.4**12)
    mods = [Module(f"A{i}", (STATE,), Gate.OR, 0.6) for i in range(12)]
    g2 = ModuleGraph((*mods, Module("L", tuple(m.name for m in mods), Gate.OR, 0.9)))
    exact, sampled = ExactBelief(g2), SampledBelief(g2, particles=1024, seed=1)
    exact.update(Answered(12, False, False, {}))
    sampled.update(Answered(12, False, False, {}))
    assert sampled.collapses == 1
    np.testing.assert_allclose(sampled.fault_probability(), exact.fault_probability(), atol=0.05)
    assert 0.0 < sampled.evidence_probability() < 1.0 / 1024


def test_sampled_without_rejuvenation_still_updates():
    b = SampledBelief(AB, particles=512, seed=0, rejuvenate=False)
    b.update(Executed(False, {}))
    assert b.proposed == 0
    np.testing.assert_allclose(b.fault_probability(), [0.2 / 0.52, 0.4 / 0.52], atol=0.06)


# ---- posterior confidences for the selectors -------------------------------------------


def test_posterior_view():
    b = ExactBelief(AB)
    b.update(Executed(False, {}))
    view = SelectionView.from_graph(AB)
    pv = posterior_view(view, b)
    np.testing.assert_allclose(pv.confidence, 1 - np.array([0.2, 0.4]) / 0.52)
    np.testing.assert_array_equal(view.confidence, [0.8, 0.6])  # the input is unchanged
    b.update(Answered(1, False, False, {}))
    g9 = chain(["A", "B"], confidence=[0.8, 0.6], expert_confidence=0.9)
    view = SelectionView.from_graph(g9, asked=["B"])
    pv = posterior_view(view, b)
    np.testing.assert_allclose(pv.confidence, [0.0, 0.0])  # A faulty; B's answer worthless
    assert pv.asked.tolist() == [False, True] and pv.cost is not view.cost
    b.reset()
    b.update(Answered(1, True, False, {}))
    pv = posterior_view(view, b, answered="expert")
    np.testing.assert_allclose(pv.confidence, [1.0, 0.9])
    with pytest.raises(ValueError, match="modules"):
        posterior_view(SelectionView.from_graph(OR3), b)
