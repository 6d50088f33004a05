"""The evidence-aware option in the synthetic world (beyond the paper, issue 7).

A :class:`~modularhil.sim.engine.LogicEpisode` whose selectors and querying
algorithms see *posterior* confidences: a belief over which modules are faulty
(:mod:`modularhil.belief`) is updated with the evidence a real robot has -- each
answer's value read through the gates and whether it differed from the module's
own output, and each execution's outcome -- never with the hidden fault vector.

Answers whose validity depends on upstream modules now believed faulty are
discounted: an answered module's confidence in the view is the posterior
probability that its answer is right for the task, so an answer given over a faulty
upstream module (reason 2 of the issue) no longer looks trustworthy, and the
selectors turn to the upstream module; once that is answered, the existing
invalidation returns the downstream module to its own output, to be asked again.
With the option off, nothing here runs and the paper's behaviour is unchanged.
"""

from __future__ import annotations

from modularhil.belief import Answered, ExactBelief, Executed, SampledBelief, posterior_view
from modularhil.driver import Outcome, drive
from modularhil.querying import KnownFailureGuard, QueryingAlgorithm
from modularhil.selectors.base import ModuleSelector
from modularhil.sim.engine import HistoryWorkload, LogicEpisode, LogicTrial
from modularhil.view import SelectionView

__all__ = ["EvidenceEpisode", "KnownFailureGuard", "play_evidence"]

EXACT_UP_TO = 14
"""Enumerate fault vectors while at most this many modules are uncertain."""


class EvidenceEpisode(LogicEpisode):
    """A logic-gate episode whose view carries the posterior confidences."""

    def __init__(
        self,
        trial: LogicTrial,
        workload: HistoryWorkload | None = None,
        particles: int = 2048,
        seed: int = 0,
    ) -> None:
        super().__init__(trial, workload)
        g = trial.graph
        uncertain = int(((trial.prior > 0.0) & (trial.prior < 1.0)).sum())
        if uncertain <= EXACT_UP_TO:
            self.belief: ExactBelief | SampledBelief = ExactBelief(g, trial.prior, trial.expert)
        else:
            self.belief = SampledBelief(g, trial.prior, trial.expert, particles, seed)

    def _cache(self) -> dict[int, bool]:
        return {i: a for i, a in enumerate(self.answer) if a is not None}

    def view(self) -> SelectionView:
        return posterior_view(super().view(), self.belief)

    def query(self, module: int, cost: float, compute_s: float) -> None:
        before = self._cache()
        # the module's own output now (the robot runs its policy; it sees the value,
        # not whether it is right)
        own = self.correct[module] and self._gate(module)
        super().query(module, cost, compute_s)
        value = bool(self.answer[module])
        self.belief.update(Answered(module, value, bool(own) != value, before))

    def success_now(self) -> float:
        """P(executing now succeeds | evidence)."""
        return float(self.belief.success_probability(self._cache()))

    def execute(self, compute_s: float) -> bool:
        ok = super().execute(compute_s)
        self.belief.update(Executed(ok, self._cache()))
        return ok


def play_evidence(
    trial: LogicTrial,
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
    workload: HistoryWorkload | None = None,
) -> Outcome:
    """One evidence-aware episode: posterior view plus the known-failure guard
    (``workload``: time-varying query costs, as in the paper's engine)."""
    ep = EvidenceEpisode(trial, workload)
    return drive(ep, selector, KnownFailureGuard(algorithm, ep.success_now), horizon)
