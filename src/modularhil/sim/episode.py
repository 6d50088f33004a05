"""One episode of the synthetic study's logic-gate world, in flat lists and arrays.

:class:`LogicEpisode` is the logic-gate world of :mod:`modularhil.sim.logic_world`
kept in flat arrays and lists instead of callables and events, driven by the same
:func:`~modularhil.driver.drive` as the real-robot loop, so its metrics equal those
of :class:`~modularhil.recovery.RecoveryLoop` on the same trial (the tests check
this) at a fraction of the cost. :class:`LogicTrial` is a trial's static part, built
once and played by every method; :class:`HistoryWorkload` makes query costs vary
with time. The batched engine (:mod:`modularhil.sim.batched`) and the
evidence-aware episode (:mod:`modularhil.sim.evidence_episode`) build on these;
:mod:`modularhil.sim.engine` plays trials with them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from modularhil.answers import record_answer
from modularhil.belief.evidence import Answered, Evidence, Executed
from modularhil.graph import gate_value
from modularhil.sim.generator import Trial
from modularhil.view import SelectionView


class LogicTrial:
    """The static part of a trial in flat lists and arrays (built once, played often)."""

    def __init__(self, trial: Trial) -> None:
        g = trial.graph
        n = len(g.order)
        self.trial = trial
        self.n = n
        self.names = g.order
        self.parents = [g.parent_indices(i) for i in range(n)]
        self.state_fed = [g.takes_state(i) for i in range(n)]
        self.is_and_list = g.is_and.tolist()
        self.is_and = g.is_and
        self.correct = trial.correct.tolist()
        self.prior = g.prior_confidence
        self.expert = g.expert_confidences
        self.expert_list = self.expert.tolist()
        self.cost = g.costs()
        self.graph = g
        # Every module's output before any answer (the same for every method).
        self.initial = list(g.evaluate_gates(trial.correct).values())


class LogicEpisode:
    """One play of a trial in the logic-gate world (an :class:`~modularhil.driver.EpisodeWorld`)."""

    def __init__(
        self,
        trial: Trial | LogicTrial,
        workload: HistoryWorkload | None = None,
        observer: Callable[[Evidence], None] | None = None,
    ) -> None:
        lt = trial if isinstance(trial, LogicTrial) else LogicTrial(trial)
        self.workload = workload
        self.observer = observer
        """Told what a robot observes, as it happens: each answer's value and whether it
        differed from the module's own output, and each execution's outcome (never the
        hidden faults). The evidence-aware option's belief listens here."""
        self.query_times: list[int] = []
        self.names = lt.names
        self.parents = lt.parents
        self.state_fed = lt.state_fed
        self.is_and_list = lt.is_and_list
        self.is_and = lt.is_and
        self.correct = lt.correct
        self.prior = lt.prior
        self.expert = lt.expert
        self.expert_list = lt.expert_list
        self.cost = lt.cost
        self.desc = lt.graph.descendant_indices
        self.noise = lt.trial.noise()
        n = lt.n
        self.conf = self.prior.copy()
        self.asked = np.zeros(n, dtype=bool)
        self.answer: list[bool | None] = [None] * n
        self.out = list(lt.initial)
        self.t = 0
        # One view for the whole episode: its arrays are this episode's own, updated in
        # place by query(); only t changes between other steps.
        self._view = SelectionView(
            self.names, self.conf, self.cost, self.is_and, self.asked, self.expert, 0
        )

    def correct_output(self, i: int) -> bool:
        """Module ``i``'s correct output for its current inputs: its gate of its
        parents' outputs now (what the noise-free expert answers)."""
        return gate_value(self.is_and_list[i], self.state_fed[i], self.parents[i], self.out)

    def _recompute(self, indices: Sequence[int] | range) -> None:
        out, answer, correct = self.out, self.answer, self.correct
        is_and, state_fed, parents = self.is_and_list, self.state_fed, self.parents
        for i in indices:
            a = answer[i]
            out[i] = (
                a
                if a is not None
                else (correct[i] and gate_value(is_and[i], state_fed[i], parents[i], out))
            )

    def view(self) -> SelectionView:
        self._view.t = self.t
        if self.workload is not None:
            self._view.cost = self.cost * self.workload.multiplier(self.t, self.query_times)
        return self._view

    def query(self, module: int, cost: float, compute_s: float) -> bool:
        """Ask the expert about ``module`` (always answered: returns True)."""
        self.query_times.append(self.t)
        truth = self.correct_output(module)
        if self.observer is not None:
            before = self.answers()
            own = bool(self.correct[module] and truth)  # the module's output, as the robot sees it
        if self.noise.random() >= self.expert_list[module]:
            truth = not truth
        self.answer[module] = truth
        self.conf[module] = self.expert[module]
        below = self.desc(module)
        for d in record_answer(module, below, self.asked):
            self.answer[d] = None
            self.conf[d] = self.prior[d]
        self._recompute([module, *below])
        self.t += 1
        if self.observer is not None:
            self.observer(Answered(module, truth, own != truth, before))
        return True

    def execute(self, compute_s: float) -> bool:
        self.t += 1
        ok = self.out[-1] is True  # the action module is last in topological order
        if self.observer is not None:
            self.observer(Executed(ok, self.answers()))
        return ok

    def answers(self) -> dict[int, bool]:
        """The answers in effect now, by module index."""
        return {i: a for i, a in enumerate(self.answer) if a is not None}


class HistoryWorkload:
    """Time-varying query costs for the synthetic world: q_i(t) = q_i * m(t, history).

    m is a :class:`~modularhil.workload.HistoryAwareWorkload` with intercept 1 and
    weight ``scale`` on the recency sum sum_k exp(-(t - t_k) / tau) over earlier
    queries: every query raises the cost of the next ones, and the effect fades.
    """

    def __init__(self, scale: float = 0.5, tau: float = 3.0) -> None:
        from modularhil.workload import HistoryAwareWorkload, QueryType

        self.scale, self.tau = float(scale), float(tau)
        self._model = HistoryAwareWorkload({"intercept": 1.0, "recent": self.scale}, self.tau)
        self._type = QueryType()

    def multiplier(self, t: int, query_times: Sequence[int]) -> float:
        from modularhil.workload import TimedQuery

        return self._model.predict(self._type, t, [TimedQuery(self._type, k) for k in query_times])
