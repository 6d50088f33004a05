"""A planner for bite acquisition: the exact optimum over the chain posterior's model.

The synthetic study's planners (:mod:`modularhil.planning`) plan over the logic-gate
model, which is not how a person at the table answers. :class:`ChainPlanner` plans
over :class:`~modularhil.feeding.belief.ChainEvidence`'s own model, making the same
transitions the belief makes on the loop's events:

- asking module m (cost q_m): the answer says m was faulty with its posterior
  probability; m is then answered and right (its confidence becomes its expert
  confidence), the answers downstream are dropped and the modules downstream re-run
  -- fresh draws whose prior is the confidence the belief holds for them then (the
  planner cannot foresee new confidences: a module's current one, or the expert
  confidence of one answered before), their known faults cleared, and the weights
  recomputed from the confidences, so earlier execution outcomes are dropped as
  :class:`~modularhil.feeding.belief.ChainEvidence` drops them;
- executing: success with probability (1 - residual) x P(every unanswered module is
  right); a failure conditions the weights as the belief does (with ``renews``: the
  world gives a new frame after a failure, so every answer is dropped and every
  module is a fresh draw, as after a :class:`~modularhil.events.NewState`).

It minimises expected Query Cost + ``task_weight`` x P(bite not acquired) +
``attempt_weight`` x E[failed attempts] over the attempts and timesteps left, by an
expectimin recursion with memoisation (16 fault vectors and a depth of at most the
horizon: milliseconds per decision). The query costs are taken as they are at the
decision for the rest of the bite (the workload model's growth is ignored), and a
person who does not answer in time is not modelled. Ties go to executing, then to
the earliest module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from modularhil.feeding.belief import ChainEvidence
from modularhil.feeding.modules import MODULE_NAMES
from modularhil.querying import RoundState
from modularhil.view import SelectionView

N = len(MODULE_NAMES)
UNKNOWN = -1
"""A module's entry in :attr:`ChainState.fixed` when no answer pins its fault."""


@dataclass(frozen=True, slots=True)
class ChainState:
    """The belief's state as the planner tracks it, an exact key of the evidence.

    ``fresh``: False while the weights are still the belief's at the decision (no
    forward pass planned since), True after a planned forward pass (weights from the
    confidences); ``failures``: failed executions since then, all made with the same
    ``answered`` set (an answer is always followed by a forward pass); ``answered``:
    a bit mask; ``fixed``: per module 1 (faulty), 0 (right) or :data:`UNKNOWN`;
    ``touched``: a bit mask of the modules answered in the plan, whose confidence in
    the belief is now their expert confidence (their prior when they re-run).
    """

    fresh: bool
    failures: int
    answered: int
    fixed: tuple[int, ...]
    touched: int = 0


class ChainModel:
    """The transitions of :class:`ChainEvidence` from one decision on, over 16 vectors.

    ``evidence`` gives the residual, the floor, the current weights, answers and
    confidences; ``expert`` (default 1 each) is the confidence an answered module
    takes, which stays its prior if it re-runs later in the plan.
    """

    def __init__(
        self,
        evidence: ChainEvidence,
        renews: bool = False,
        expert: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        if evidence.log_w is None:
            raise ValueError("the chain belief has seen no forward pass yet: nothing to plan on")
        missing = [m for m in MODULE_NAMES if m not in evidence.confidences]
        if missing:
            raise ValueError(f"the chain belief has no confidence for module {missing[0]!r}")
        self.residual = evidence.residual
        self.renews = renews
        self.vectors = evidence.vectors
        self.base = evidence.log_w.copy()
        self.floor = evidence.floor
        self.now = np.array([evidence.confidences[m] for m in MODULE_NAMES], dtype=float)
        self.expert = np.ones(N) if expert is None else np.array(expert, dtype=float)
        if self.expert.shape != (N,):
            raise ValueError(f"one expert confidence per module ({N}), got {self.expert}")
        self._priors: dict[int, np.ndarray] = {}
        self._cache: dict[ChainState, tuple[np.ndarray, float]] = {}
        fixed = [UNKNOWN] * N
        for i, faulty in evidence.fixed.items():
            fixed[i] = int(faulty)
        self.start = ChainState(False, 0, sum(1 << i for i in evidence.answered), tuple(fixed))

    # -- the belief at a state ---------------------------------------------------------
    def prior(self, touched: int) -> np.ndarray:
        """The log weights a forward pass gives, ``touched`` modules at their expert
        confidence (ChainEvidence's forward pass)."""
        got = self._priors.get(touched)
        if got is None:
            bits = np.array([touched >> i & 1 for i in range(N)], dtype=bool)
            c = np.where(bits, self.expert, self.now)
            p = np.clip(1.0 - c, self.floor, 1.0 - self.floor)
            got = np.where(self.vectors, np.log(p), np.log1p(-p)).sum(axis=1)
            self._priors[touched] = got
        return got

    def _right(self, answered: int) -> np.ndarray:
        wrong = self.vectors.copy()
        for i in range(N):
            if answered >> i & 1:
                wrong[:, i] = False
        out: np.ndarray = np.logical_not(np.any(wrong, axis=1))
        return out

    def _weights_and_success(self, s: ChainState) -> tuple[np.ndarray, float]:
        got = self._cache.get(s)
        if got is not None:
            return got
        lw = (self.prior(s.touched) if s.fresh else self.base).copy()
        right = self._right(s.answered)
        like = np.where(right, self.residual, 1.0)
        for _ in range(s.failures):  # ChainEvidence._condition_on_execution(False)
            with np.errstate(divide="ignore"):
                lw = lw + np.log(like)
            if not np.isfinite(lw).any():
                lw = np.zeros(len(self.vectors))
        cond = lw.copy()  # ChainEvidence._weights
        for i, faulty in enumerate(s.fixed):
            if faulty != UNKNOWN:
                cond[self.vectors[:, i] != bool(faulty)] = -math.inf
        if not np.isfinite(cond).any():
            cond = lw
        w = np.exp(cond - cond[np.isfinite(cond)].max())
        w = w / w.sum()
        got = (w, float((1.0 - self.residual) * w[right].sum()))
        self._cache[s] = got
        return got

    def fault_probability(self, s: ChainState) -> np.ndarray:
        """P(module faulty) per module at ``s`` (ChainEvidence.fault_probability)."""
        out: np.ndarray = self.vectors.T.astype(float) @ self._weights_and_success(s)[0]
        return out

    def success_now(self, s: ChainState) -> float:
        """P(executing at ``s`` succeeds) (ChainEvidence.success_now)."""
        return self._weights_and_success(s)[1]

    # -- transitions ---------------------------------------------------------------------
    def after_answer(self, s: ChainState, m: int, faulty: bool) -> ChainState:
        """``s`` after an answer for ``m`` saying it was ``faulty``, and the re-run."""
        keep = (1 << m) - 1  # answers upstream stay, downstream ones are dropped
        # upstream: as they were; downstream: re-ran unanswered, their faults cleared
        fixed = [s.fixed[i] if i < m else UNKNOWN for i in range(N)]
        fixed[m] = int(faulty)
        answered = (s.answered & keep) | (1 << m)
        return ChainState(True, 0, answered, tuple(fixed), s.touched | 1 << m)

    def after_failure(self, s: ChainState) -> ChainState:
        """``s`` after a failed execution (with ``renews``: and a new frame)."""
        if self.renews:
            return ChainState(True, 0, 0, (UNKNOWN,) * N, s.touched)
        return ChainState(s.fresh, s.failures + 1, s.answered, s.fixed, s.touched)


Key = tuple[bool, int, int, int]
"""A state as the recursion keys it: (fresh, failures, answered, touched), see
:class:`_Solver`."""


@dataclass(frozen=True, slots=True)
class Plan:
    """The planner's decision: ``action`` (a module to ask, None to execute) and the
    expected objective of playing the bite on optimally from here."""

    action: int | None
    value: float


class ChainPlanner:
    """The exact expectimin over :class:`ChainModel` (a
    :class:`~modularhil.driver.RecoveryPolicy`).

    ``task_weight``: the price of a bite not acquired, in query-cost units;
    ``attempt_weight``: the price of each failed attempt; ``max_executions`` and
    ``horizon``: the loop's (the feeding study's 3 attempts and T = 2(N+1) = 10);
    ``renews``: the world gives a new frame after a failed attempt (the simulated
    plate and a camera do), so a failure drops every answer.
    """

    def __init__(
        self,
        task_weight: float = 10.0,
        attempt_weight: float = 0.0,
        max_executions: int = 3,
        horizon: int = 2 * (N + 1),
        renews: bool = False,
    ) -> None:
        for name, w in (("task_weight", task_weight), ("attempt_weight", attempt_weight)):
            if not (w >= 0 and math.isfinite(w)):
                raise ValueError(f"{name} must be a finite number >= 0, got {w!r}")
        if max_executions < 1:
            raise ValueError(f"max_executions must be >= 1, got {max_executions}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.task_weight = float(task_weight)
        self.attempt_weight = float(attempt_weight)
        self.max_executions = int(max_executions)
        self.horizon = int(horizon)
        self.renews = renews

    def plan(self, view: SelectionView, executions: int = 0) -> Plan:
        """The best action now and its value, from ``view.belief`` and ``view.cost``."""
        belief = view.belief
        if not isinstance(belief, ChainEvidence):
            raise ValueError(
                "ChainPlanner needs the chain belief in the view: run the loop with "
                "belief=ChainEvidence() (got view.belief = "
                f"{type(belief).__name__})"
            )
        if len(view) != N:
            raise ValueError(f"ChainPlanner plans over the {N} feeding modules, got {len(view)}")
        model = ChainModel(belief, self.renews, view.expert_confidence)
        start: Key = (False, 0, model.start.answered, 0)
        solver = _Solver(model, self, [float(q) for q in view.cost])
        return solver.best(start, executions, self.horizon - view.t)

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        return self.plan(view, state.executions).action

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return False  # next_query decides: ask again, or None to execute

    def __repr__(self) -> str:
        return (
            f"ChainPlanner(task_weight={self.task_weight!r}, "
            f"attempt_weight={self.attempt_weight!r}, "
            f"max_executions={self.max_executions!r}, horizon={self.horizon!r}, "
            f"renews={self.renews!r})"
        )


class _Solver:
    """One decision's memoised recursion (the weights at the decision are its base).

    Its states are keyed by (fresh, failures, answered, touched) alone. Before any
    planned answer the answers and known faults are the decision's own. After one,
    the weights are the confidences' product prior with the failures since: the known
    faults pin answered modules only, whose factor then says nothing about the
    others, and answered modules are right whatever they were -- so an answer's
    content (faulty or right) leads to the same future, and both outcomes share one
    entry (the tests check this against a plain recursion that branches on both).
    """

    def __init__(self, model: ChainModel, planner: ChainPlanner, costs: list[float]) -> None:
        self.model = model
        self.p = planner
        self.costs = costs
        self.memo: dict[tuple[Key, int, int], Plan] = {}
        self.stats: dict[Key, tuple[list[float], float]] = {}

    def _stats(self, key: Key) -> tuple[list[float], float]:
        got = self.stats.get(key)
        if got is None:
            fresh, failures, answered, touched = key
            if fresh:
                known = tuple(0 if answered >> i & 1 else UNKNOWN for i in range(N))
                s = ChainState(True, failures, answered, known, touched)
            else:
                start = self.model.start
                s = ChainState(False, failures, start.answered, start.fixed)
            faults = self.model.fault_probability(s).tolist()
            got = (faults, self.model.success_now(s))
            self.stats[key] = got
        return got

    def best(self, key: Key, executions: int, left: int) -> Plan:
        memo_key = (key, executions, left)
        got = self.memo.get(memo_key)
        if got is not None:
            return got
        p = self.p
        if left <= 0 or executions >= p.max_executions:
            got = Plan(None, p.task_weight)  # the bite is not acquired
            self.memo[memo_key] = got
            return got
        fresh, failures, answered, touched = key
        _, ok = self._stats(key)
        best = Plan(None, 0.0)
        if ok < 1.0:
            after: Key = (
                (True, 0, 0, touched) if p.renews else (fresh, failures + 1, answered, touched)
            )
            fail = self.best(after, executions + 1, left - 1).value
            best = Plan(None, (1.0 - ok) * (p.attempt_weight + fail))
        for m in range(N):
            if answered >> m & 1:
                continue
            child: Key = (True, 0, (answered & ((1 << m) - 1)) | (1 << m), touched | 1 << m)
            v = self.costs[m] + self.best(child, executions, left - 1).value
            if v < best.value - 1e-9 * max(1.0, abs(best.value)):
                best = Plan(m, v)
        self.memo[memo_key] = best
        return best


def planner_loop_options(
    task_weight: float = 10.0,
    attempt_weight: float = 0.0,
    *,
    max_executions: int = 3,
    horizon: int = 2 * (N + 1),
    renews: bool = False,
) -> dict[str, Any]:
    """The :class:`~modularhil.recovery.RecoveryLoop` keywords of one planner bite:
    ``policy`` (a :class:`ChainPlanner`) and a fresh ``belief``
    (:class:`ChainEvidence`), e.g. ``RecoveryLoop(graph, policies,
    max_executions=attempts, **planner_loop_options(renews=world.renews))``;
    ``max_executions`` and ``horizon`` must be the loop's."""
    planner = ChainPlanner(task_weight, attempt_weight, max_executions, horizon, renews)
    return {"policy": planner, "belief": ChainEvidence()}
