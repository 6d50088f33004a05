"""The five querying algorithms: when to ask the person and when to act.

Every algorithm runs the same round: ask the selector for a module, decide whether
to ask about it, repeat until the algorithm stops querying, then execute. They
differ only in two decisions, which is all a :class:`QueryingAlgorithm` holds:

* :meth:`~QueryingAlgorithm.ask` -- given the selector's candidate, query it now?
  (False ends the round's queries without asking);
* :meth:`~QueryingAlgorithm.stop_after_query` -- after an answer, stop querying?

The round ends anyway when the selector returns None. Algorithms keep no state
between calls; :class:`RoundState` tells them where the episode is.
"""

from __future__ import annotations

from abc import ABC
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from modularhil.objectives import reward_estimate
from modularhil.selectors.base import TIE_TOL
from modularhil.view import SelectionView


@dataclass(frozen=True, slots=True)
class RoundState:
    """Where the episode is: executions so far, queries made in this round."""

    executions: int
    queries_this_round: int


class QueryingAlgorithm(ABC):  # noqa: B024 - both hooks have sensible defaults
    """Decides whether to query or to act (psi_q in the paper). Default: query all."""

    name: ClassVar[str] = "custom"

    def ask(self, state: RoundState, view: SelectionView, candidate: int) -> bool:
        """Query the selector's ``candidate`` now? False: stop querying, execute."""
        return True

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        """After an answer (``view`` already holds it): stop querying and execute?"""
        return False

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({params})"


class ExecuteFirst(QueryingAlgorithm):
    """Execute once autonomously; after each failure make one query, then execute."""

    name = "execute-first"

    def ask(self, state: RoundState, view: SelectionView, candidate: int) -> bool:
        return state.executions > 0 and state.queries_this_round == 0


class QueryThenExecute(QueryingAlgorithm):
    """Alternate one query (when the selector names a module) and one execution."""

    name = "query-then-execute"

    def ask(self, state: RoundState, view: SelectionView, candidate: int) -> bool:
        return state.queries_this_round == 0


class QueryUntilConfident(QueryingAlgorithm):
    """Query until the reward estimate r_hat exceeds ``tau``, then execute.

    As in the paper's repeat...until, every round makes at least one query while
    the selector returns modules.
    """

    name = "quc"

    def __init__(self, tau: float = 0.5) -> None:
        if not np.isfinite(tau):
            raise ValueError(f"Query-until-Confident: tau must be a number, got {tau!r}")
        self.tau = float(tau)

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return reward_estimate(view.confidence, view.is_and) > self.tau


class QueryUntilConfidentWorkloadAware(QueryingAlgorithm):
    """Query while the confidence gain c_expert - c_i is at least lambda * q_i(t).

    The paper stops when c_expert - c_i < lambda * q_i(t); values within TIE_TOL
    (1e-9) of equality are treated as equal, so rounding never decides.
    """

    name = "quc-wa"

    def __init__(self, lam: float = 1.0) -> None:
        if not (lam >= 0 and np.isfinite(lam)):
            raise ValueError(
                f"Query-until-Confident-Workload-Aware: lambda must be >= 0, got {lam!r}"
            )
        self.lam = float(lam)

    def ask(self, state: RoundState, view: SelectionView, candidate: int) -> bool:
        gain = view.expert_confidence[candidate] - view.confidence[candidate]
        # Equality (within rounding, e.g. 1 - 0.68 vs 0.32) counts as worth asking.
        return bool(gain >= self.lam * view.cost[candidate] - TIE_TOL)


class QueryForAll(QueryingAlgorithm):
    """Query until the selector returns no module, then execute (the Always baseline)."""

    name = "query-for-all"


class KnownFailureGuard(QueryingAlgorithm):
    """Wraps a querying algorithm: never execute when a belief says the execution
    cannot succeed (P(success | evidence) <= ``floor``, e.g. repeating a failed
    execution with the same answers); ask the selector's candidate instead.

    This is what unsticks the paper's rules when every remaining gain c_expert - c_i
    is below its cost: the failure itself says that some module is faulty (the
    evidence-aware option, beyond the paper).
    """

    name = "known-failure-guard"

    def __init__(
        self, inner: QueryingAlgorithm, success: Callable[[], float], floor: float = 1e-9
    ) -> None:
        self.inner = inner
        self.success = success
        self.floor = float(floor)

    def ask(self, state: RoundState, view: SelectionView, candidate: int) -> bool:
        return self.inner.ask(state, view, candidate) or self.success() <= self.floor

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return self.inner.stop_after_query(state, view) and self.success() > self.floor


ALGORITHMS: dict[str, type[QueryingAlgorithm]] = {
    cls.name: cls
    for cls in (
        ExecuteFirst,
        QueryThenExecute,
        QueryUntilConfident,
        QueryUntilConfidentWorkloadAware,
        QueryForAll,
    )
}
"""Querying-algorithm classes by their command-line name."""


def make_algorithm(
    name: str, *, tau: float | None = None, lam: float | None = None
) -> QueryingAlgorithm:
    """Build a querying algorithm by name (``execute-first``, ``query-then-execute``,
    ``quc``, ``quc-wa``, ``query-for-all``). ``tau`` is used by ``quc`` and ``lam``
    by ``quc-wa``; None keeps their defaults (0.5 and 1.0)."""
    if name not in ALGORITHMS:
        raise ValueError(
            f"unknown querying algorithm {name!r} (choose from {', '.join(ALGORITHMS)})"
        )
    if name == "quc":
        return QueryUntilConfident() if tau is None else QueryUntilConfident(tau)
    if name == "quc-wa":
        return (
            QueryUntilConfidentWorkloadAware()
            if lam is None
            else QueryUntilConfidentWorkloadAware(lam)
        )
    return ALGORITHMS[name]()
