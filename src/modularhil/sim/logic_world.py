"""The Boolean logic-gate world of the synthetic study, one trial at a time.

Modules are logic gates over Boolean inputs with the state s = True. A module is
correct with probability equal to its confidence (drawn once per trial, then
fixed); a correct module outputs its gate of its inputs, a faulty one outputs
False. The expert answers a query with the module's correct output for its current
inputs, flipped with probability 1 - c_expert (a fresh draw for every query). An
execution succeeds iff the action is True. All draws come from the generator given
to :meth:`LogicWorld.sample`, so a seed fixes the whole trial.

This is the plain per-trial form that plugs into the core's
:class:`~modularhil.recovery.RecoveryLoop` (policies, human, executor).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from modularhil.graph import Gate, ModuleGraph, gate_value
from modularhil.recovery import ModuleOutput, ModulePolicy, Query


def _gate_of_inputs(gate: Gate, inputs: Mapping[str, Any]) -> bool:
    """:func:`~modularhil.graph.gate_value` of a module's inputs by name (the state's
    value, when the module takes it, is one of them)."""
    vals = list(inputs.values())
    return gate_value(gate is Gate.AND, False, range(len(vals)), vals)


class LogicWorld:
    """One trial: which modules are correct, and a seeded noisy expert."""

    def __init__(
        self,
        graph: ModuleGraph,
        correct: Mapping[str, bool],
        rng: np.random.Generator | None = None,
    ) -> None:
        missing = [n for n in graph.order if n not in correct]
        if missing:
            raise ValueError(f"module {missing[0]!r}: correctness not given")
        self.graph = graph
        self.correct = {n: bool(correct[n]) for n in graph.order}
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._expert = dict(zip(graph.order, graph.expert_confidences.tolist(), strict=True))

    @classmethod
    def sample(cls, graph: ModuleGraph, seed: int | np.random.Generator) -> LogicWorld:
        """Draw each module's correctness from its confidence (topological order)."""
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        draws = rng.random(len(graph.order))
        correct = {
            n: bool(d < c)
            for n, d, c in zip(graph.order, draws, graph.prior_confidence, strict=True)
        }
        return cls(graph, correct, rng)

    @property
    def faulty(self) -> list[str]:
        return [n for n, ok in self.correct.items() if not ok]

    def policies(self) -> dict[str, ModulePolicy]:
        """Each module's policy: its gate of its inputs if correct, else False."""
        out: dict[str, ModulePolicy] = {}
        for m in self.graph.modules_in_order:
            out[m.name] = self._policy(m.gate, self.correct[m.name], m.confidence)
        return out

    @staticmethod
    def _policy(gate: Gate, correct: bool, confidence: float) -> ModulePolicy:
        def policy(inputs: Mapping[str, Any]) -> ModuleOutput:
            return ModuleOutput(correct and _gate_of_inputs(gate, inputs), confidence)

        return policy

    def answer(self, query: Query) -> bool:
        """The expert: the correct output for the current inputs, maybe flipped."""
        truth = _gate_of_inputs(self.graph.module(query.module).gate, query.inputs)
        if self.rng.random() >= self._expert[query.module]:
            return not truth
        return truth

    def execute(self, action: Any) -> bool:
        return action is True
