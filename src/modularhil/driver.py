"""The round structure every recovery episode follows, in one place.

Each round: ask the selector for a module; let the querying algorithm decide
whether to ask about it; after an answer, let it decide whether to stop; then
execute. A question the person leaves unanswered (a real interface's timeout) ends
the round's querying: the robot acts on what it has. The episode ends at a
successful execution, at the horizon (each query and each execution is one
timestep) or after ``max_executions`` attempts.

:func:`drive` runs this against any :class:`EpisodeWorld`: the real-robot loop
(:class:`~modularhil.recovery.RecoveryLoop`) and the fast synthetic engine both use
it, so they cannot drift apart. Computation time is the wall time spent in the
selector and the querying algorithm (building the view included), measured here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from modularhil.querying import QueryingAlgorithm, RoundState
from modularhil.selectors.base import ModuleSelector
from modularhil.view import SelectionView


class EpisodeWorld(Protocol):
    """What :func:`drive` needs from an episode in progress."""

    t: int

    def view(self) -> SelectionView:
        """The selector's view now (current confidences, costs at ``t``, answered)."""
        ...

    def query(self, module: int, cost: float, compute_s: float) -> bool:
        """Ask about ``module``. True: answered; the answer is applied and ``t``
        advanced by one. False: the person gave no answer in time (``t`` stays); the
        robot then acts."""
        ...

    def execute(self, compute_s: float) -> bool:
        """Execute the current action, advance ``t`` by one, return success."""
        ...


class RecoveryPolicy(Protocol):
    """Both decisions of a round: which module to ask about now, or None to act; and,
    after an answer, whether to stop asking. A selector with a querying algorithm
    (:class:`SelectThenAsk`) is one such policy; a planner that weighs both at once
    is another."""

    def next_query(self, state: RoundState, view: SelectionView) -> int | None: ...

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool: ...


class SelectThenAsk:
    """The paper's policy: the selector names a module, the algorithm decides whether."""

    __slots__ = ("algorithm", "selector")

    def __init__(self, selector: ModuleSelector, algorithm: QueryingAlgorithm) -> None:
        self.selector = selector
        self.algorithm = algorithm

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        m = self.selector.select(view)
        return m if m is not None and self.algorithm.ask(state, view, m) else None

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return self.algorithm.stop_after_query(state, view)

    def __repr__(self) -> str:
        return f"SelectThenAsk({self.selector!r}, {self.algorithm!r})"


class EndReason(StrEnum):
    """Why an episode ended (the values are what event logs and results store)."""

    SUCCESS = "success"
    """An execution succeeded."""
    HORIZON = "horizon"
    """The clock reached the horizon T."""
    MAX_EXECUTIONS = "max_executions"
    """The maximum number of executions was spent."""


METRICS = ("task_cost", "query_cost", "failed_attempts", "computation_time_s", "total_timesteps")
"""The paper's five per-trial metrics, by their JSON/column names."""


def paper_metrics(
    *,
    success: bool,
    query_cost: float,
    failed_attempts: int,
    computation_time_s: float,
    total_timesteps: int,
) -> dict[str, float]:
    """The paper's five metrics of one episode (docs/semantics.md#metrics), keyed by
    :data:`METRICS`: Task Cost 0 on success else 1, Query Cost, Failed Attempts,
    Computation Time and Total Timesteps (queries plus executions)."""
    return {
        "task_cost": 0.0 if success else 1.0,
        "query_cost": query_cost,
        "failed_attempts": float(failed_attempts),
        "computation_time_s": computation_time_s,
        "total_timesteps": float(total_timesteps),
    }


@dataclass(frozen=True, slots=True)
class Outcome:
    """How an episode ended, with the paper's per-trial counts."""

    success: bool
    reason: EndReason
    queries: int
    executions: int
    failed_attempts: int
    query_cost: float
    computation_time_s: float
    timesteps: int

    def metrics(self) -> dict[str, float]:
        """The paper's five metrics (:func:`paper_metrics`)."""
        return paper_metrics(
            success=self.success,
            query_cost=self.query_cost,
            failed_attempts=self.failed_attempts,
            computation_time_s=self.computation_time_s,
            total_timesteps=self.queries + self.executions,
        )


def drive(
    world: EpisodeWorld,
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
    max_executions: int | None = None,
) -> Outcome:
    """Play one episode on ``world`` with ``selector`` and ``algorithm``."""
    return drive_policy(world, SelectThenAsk(selector, algorithm), horizon, max_executions)


def drive_policy(
    world: EpisodeWorld,
    policy: RecoveryPolicy,
    horizon: int,
    max_executions: int | None = None,
) -> Outcome:
    """Play one episode on ``world``, every decision taken by ``policy``."""
    clock = time.perf_counter
    executions = failed = queries = 0
    query_cost = compute_total = 0.0
    success = False
    reason = EndReason.HORIZON
    while world.t < horizon:
        if max_executions is not None and executions >= max_executions:
            reason = EndReason.MAX_EXECUTIONS
            break
        round_queries = 0
        compute = 0.0
        while world.t < horizon:
            tic = clock()
            v = world.view()
            m = policy.next_query(RoundState(executions, round_queries), v)
            compute += clock() - tic
            if m is None:
                break
            cost = float(v.cost[m])
            answered = world.query(m, cost, compute)
            compute_total += compute
            compute = 0.0
            if not answered:
                break  # no answer in time: act on the current outputs
            queries += 1
            query_cost += cost
            round_queries += 1
            tic = clock()
            stop = policy.stop_after_query(RoundState(executions, round_queries), world.view())
            compute += clock() - tic
            if stop:
                break
        compute_total += compute
        if world.t >= horizon:
            break
        ok = world.execute(compute)
        executions += 1
        if ok:
            success = True
            reason = EndReason.SUCCESS
            break
        failed += 1
    return Outcome(
        success=success,
        reason=reason,
        queries=queries,
        executions=executions,
        failed_attempts=failed,
        query_cost=query_cost,
        computation_time_s=compute_total,
        timesteps=world.t,
    )
