"""A sure expert's answer counts as certain in the posterior view: asking it again cannot
fix it (regression: the evidence-aware loop used to re-ask such a module until the
horizon when its answer's validity was uncertain, e.g. under changed-only)."""

from __future__ import annotations

from itertools import product

import numpy as np

from modularhil.belief.filtered import FilteredBelief
from modularhil.driver import drive
from modularhil.graph import chain
from modularhil.method import Method
from modularhil.sim.episode import LogicTrial
from modularhil.sim.evidence_episode import EvidenceEpisode
from modularhil.sim.generator import Trial
from modularhil.view import SelectionView


def test_sure_answer_is_certain_noisy_answer_keeps_its_validity() -> None:
    for expert, expected in ((1.0, 1.0), (0.8, None)):
        g = chain(["A", "B", "C"], [0.8, 0.3, 0.3], 0.32, expert_confidence=expert)
        ep = EvidenceEpisode(
            LogicTrial(Trial(g, np.array([True, True, True]), np.random.SeedSequence(0))),
            observations="changed-only",
        )
        ep.query(1, 0.32, 0.0)
        view = ep.view()
        validity = ep.belief.answer_validity()[1]
        assert 0.0 < validity < 1.0  # the answer's value is latent: its inputs may be wrong
        want = expected if expected is not None else validity
        assert view.confidence[1] == want
        assert isinstance(ep.belief, FilteredBelief) and view.asked[1]
        assert isinstance(view, SelectionView)


def test_evidence_loop_never_repeats_a_sure_answer_it_cannot_change() -> None:
    """On a chain under changed-only, over every fault vector: no module is asked twice
    unless a module above it was answered in between, and every episode succeeds."""
    names = [f"M{i}" for i in range(1, 8)]
    conf = [0.8, 0.8, 0.8, 0.8, 0.3, 0.3, 0.3]
    g = chain(names, conf, 0.32)
    sel, alg = Method("graph", "quc-wa", evidence=True).build()
    for bits in product((True, False), repeat=7):
        lt = LogicTrial(Trial(g, np.array(bits), np.random.SeedSequence(0)))
        ep = EvidenceEpisode(lt, observations="changed-only")
        asked: list[int] = []
        query = ep.world.query

        def spy(m: int, c: float, s: float, asked: list[int] = asked, query=query) -> bool:
            asked.append(m)
            return query(m, c, s)

        ep.world.query = spy  # type: ignore[method-assign]
        out = drive(ep, sel, ep.guard(alg), 16)
        assert out.success, (bits, asked)
        for k, m in enumerate(asked):
            before = asked[:k]
            if m in before:
                last = len(before) - 1 - before[::-1].index(m)
                assert any(a < m for a in asked[last + 1 : k]), (bits, asked)
