"""Computation Time per trial, as the paper defines it: each trial's own decisions.

The paper's Computation Time of a trial is the wall time its module selector and
querying algorithm spend deciding between executions, summed over the episode. The
batched engine (:mod:`modularhil.sim.batched`) decides for many trials in one array
call, so it cannot tell how much of a call was one trial's: splitting the call's time
evenly gave every trial of a step the same share and flat quartiles. Here each trial
is played on its own through :func:`~modularhil.driver.drive_policy` -- the loop and
timers of the one-episode engine and of the real-robot loop -- with a policy that
also counts the calls the trial is charged for. :func:`~modularhil.sim.engine.play_trials`
takes every other metric from the batched engine and Computation Time from here,
after checking that both engines played the same episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from modularhil.driver import Outcome, drive_policy
from modularhil.querying import QueryingAlgorithm, RoundState
from modularhil.selectors.base import ModuleSelector
from modularhil.sim.episode import HistoryWorkload, LogicEpisode, LogicTrial
from modularhil.view import SelectionView

QUERY_COST_REL = 1e-9
"""The two engines sum the same costs in the same order; this only absorbs rounding."""


class CountingPolicy:
    """The paper's select-then-ask policy (:class:`~modularhil.driver.SelectThenAsk`),
    counting the selector and algorithm calls the episode is charged for."""

    __slots__ = ("algorithm", "algorithm_calls", "selector", "selector_calls")

    def __init__(self, selector: ModuleSelector, algorithm: QueryingAlgorithm) -> None:
        self.selector = selector
        self.algorithm = algorithm
        self.selector_calls = 0
        self.algorithm_calls = 0

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        self.selector_calls += 1
        m = self.selector.select(view)
        if m is None:
            return None
        self.algorithm_calls += 1
        return m if self.algorithm.ask(state, view, m) else None

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        self.algorithm_calls += 1
        return self.algorithm.stop_after_query(state, view)


@dataclass(frozen=True, slots=True)
class TimedEpisode:
    """One trial played on its own: its outcome (Computation Time included) and the
    decisions it was charged for."""

    outcome: Outcome
    selector_calls: int
    algorithm_calls: int
    """``ask`` and ``stop_after_query`` calls together."""


def timed_episode(
    trial: LogicTrial,
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
    workload: HistoryWorkload | None = None,
) -> TimedEpisode:
    """Play one trial alone, timing and counting its own selector and algorithm calls."""
    policy = CountingPolicy(selector, algorithm)
    outcome = drive_policy(LogicEpisode(trial, workload), policy, horizon)
    return TimedEpisode(outcome, policy.selector_calls, policy.algorithm_calls)


def same_episode(a: Outcome, b: Outcome) -> bool:
    """Whether two outcomes describe the same episode (Computation Time aside)."""
    return (
        (a.success, a.reason, a.queries, a.executions, a.failed_attempts, a.timesteps)
        == (b.success, b.reason, b.queries, b.executions, b.failed_attempts, b.timesteps)
    ) and math.isclose(a.query_cost, b.query_cost, rel_tol=QUERY_COST_REL, abs_tol=1e-12)


def with_own_time(batched: Outcome, timed: TimedEpisode) -> Outcome:
    """The batched outcome carrying the trial's own measured Computation Time."""
    if not same_episode(batched, timed.outcome):
        raise RuntimeError(
            f"the batched and one-episode engines disagree: {batched} vs {timed.outcome}"
        )
    return replace(batched, computation_time_s=timed.outcome.computation_time_s)
