"""The recovery loop for real systems: forward pass, select, ask or act, repeat.

Bind a callable to each module of a :class:`~modularhil.graph.ModuleGraph` (its
policy pi: parents' outputs -> (output, confidence)), give a :class:`Human` who
answers queries and an :class:`Executor` that runs the action, pick a module
selector and a querying algorithm, and :meth:`RecoveryLoop.run` plays one episode:

1. a forward pass runs every module in topological order;
2. each round, the selector names a module and the querying algorithm decides
   whether to ask about it; an answer replaces the module's output (confidence
   becomes its expert confidence), invalidates answers downstream and re-runs the
   modules downstream;
3. when the algorithm stops querying, the action module's output is executed;
4. the episode ends at a successful execution, at the horizon T (each query and
   each execution takes one timestep), or at ``max_executions``;
5. optionally (``new_state``), a failed execution changes the world: before the next
   round the state is observed again, every answer is dropped (it was about the old
   state) and every module runs again (a :class:`~modularhil.events.NewState` event).

Every step is an :class:`~modularhil.events.Event`, handed to ``on_event`` as it
happens (e.g. a :class:`~modularhil.events.JsonlEventWriter`) and returned in an
:class:`~modularhil.events.EpisodeRecord`. The loop itself draws no random numbers:
all randomness lives in the policies, the human and the executor.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from modularhil.answers import AnswerCache
from modularhil.driver import EpisodeWorld, RecoveryPolicy, drive, drive_policy
from modularhil.events import (
    EpisodeEnd,
    EpisodeRecord,
    EpisodeStart,
    Event,
    ExecutionEvent,
    ForwardPass,
    NewState,
    QueryEvent,
    UnansweredQuery,
    jsonable,
)
from modularhil.evidence_aware import Belief, EvidenceAware
from modularhil.graph import STATE, GraphError, ModuleGraph, PastQuery
from modularhil.querying import QueryingAlgorithm
from modularhil.selectors.base import ModuleSelector
from modularhil.view import SelectionView


@dataclass(frozen=True, slots=True)
class ModuleOutput:
    """What a module's policy returns: its output and its confidence in [0, 1]."""

    value: Any
    confidence: float


ModulePolicy = Callable[[Mapping[str, Any]], "ModuleOutput | tuple[Any, float]"]
"""A module's policy pi: its parents' outputs by name (``state`` included) -> output."""


@dataclass(frozen=True, slots=True)
class Query:
    """What the person is asked: about ``module``, given its current inputs."""

    module: str
    t: int
    cost: float
    inputs: Mapping[str, Any]
    output: Any
    confidence: float


@dataclass(frozen=True, slots=True)
class TimedAnswer:
    """An answer together with how long the person took to give it, for a
    :class:`Human` whose clock is not the wall clock (a simulated participant answers
    in virtual seconds and never sleeps). The loop unwraps it: ``value`` is the answer
    and ``response_time_s`` is what the :class:`~modularhil.events.QueryEvent`
    records instead of the timed call. Any other answer is timed as before."""

    value: Any
    response_time_s: float

    def __post_init__(self) -> None:
        if not self.response_time_s >= 0:
            raise ValueError(f"response_time_s must be >= 0, got {self.response_time_s!r}")


class NoAnswer(Exception):
    """Raised by a :class:`Human` who gave no answer in time (an interface's timeout
    with the policy "act autonomously"): the loop records an
    :class:`~modularhil.events.UnansweredQuery`, learns nothing, and executes."""

    def __init__(self, reason: str = "timeout", waited_s: float = 0.0) -> None:
        super().__init__(reason)
        self.reason = reason
        self.waited_s = float(waited_s)


@runtime_checkable
class Human(Protocol):
    """Answers a query with the module's corrected output for its current inputs
    (or raises :class:`NoAnswer` when none came in time); a :class:`TimedAnswer`
    carries the answer with its own response time."""

    def answer(self, query: Query) -> Any: ...


@runtime_checkable
class Executor(Protocol):
    """Executes the action and reports whether the task succeeded."""

    def execute(self, action: Any) -> bool: ...


class RecoveryLoop:
    """One selector + one querying algorithm driving recovery on a module graph.

    ``horizon`` defaults to T = 2N with N counting the state (as in the paper's
    synthetic study). ``max_executions`` optionally caps attempts (the feeding
    protocol allows 3 per item). ``belief`` turns on the evidence-aware option: it
    observes every event, the selectors see its posterior confidences and the
    querying algorithm never executes while it says execution must fail
    (:class:`~modularhil.evidence_aware.EvidenceAware`). ``new_state`` (a robot whose
    camera sees the world change after an attempt) is called before the round after
    each failed execution; it returns the new state, or ``(state, source)`` with a
    JSON-able ``source`` (a frame id) that the :class:`~modularhil.events.NewState`
    event records.

    ``policy`` (a :class:`~modularhil.driver.RecoveryPolicy`, e.g. a planner that
    weighs which module to ask and whether at once) takes both decisions instead of
    a selector and an algorithm, which may then be left out (None; any given are
    unused). With a ``belief`` its views carry the posterior, and no
    known-failure guard is put around it: the policy decides when to execute. Its
    start event records ``repr(policy)`` as the selector and ``"planner"`` as the
    algorithm.
    """

    def __init__(
        self,
        graph: ModuleGraph,
        policies: Mapping[str, ModulePolicy],
        selector: ModuleSelector | None = None,
        algorithm: QueryingAlgorithm | None = None,
        horizon: int | None = None,
        max_executions: int | None = None,
        on_event: Callable[[Event], None] | None = None,
        belief: Belief[Event] | None = None,
        new_state: Callable[[], Any] | None = None,
        policy: RecoveryPolicy | None = None,
    ) -> None:
        if policy is None and (selector is None or algorithm is None):
            raise ValueError("give a selector and a querying algorithm, or a policy")
        missing = [n for n in graph.order if n not in policies]
        if missing:
            raise GraphError(f"module {missing[0]!r}: no policy bound to it")
        extra = sorted(set(policies) - set(graph.order))
        if extra:
            raise GraphError(
                f"module {extra[0]!r}: a policy is bound but the graph has no such module"
            )
        if horizon is None:
            horizon = 2 * (len(graph) + 1)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if max_executions is not None and max_executions < 1:
            raise ValueError(f"max_executions must be >= 1, got {max_executions}")
        self.graph = graph
        self.policies = dict(policies)
        self.selector = selector
        self.algorithm = algorithm
        self.horizon = int(horizon)
        self.max_executions = max_executions
        self.on_event = on_event
        self.belief = belief
        self.new_state = new_state
        self.policy = policy

    def run(self, state: Any, human: Human, executor: Executor, **meta: Any) -> EpisodeRecord:
        """Play one episode from ``state``; ``meta`` is stored in the start event."""
        return _Episode(self, state, human, executor).play(meta)


class _Episode:
    """The mutable state of one episode (kept out of RecoveryLoop so it is reusable)."""

    def __init__(self, loop: RecoveryLoop, state: Any, human: Human, executor: Executor):
        self.loop = loop
        self.g = loop.graph
        self.state = state
        self.human = human
        self.executor = executor
        self.record = EpisodeRecord()
        self.cache = AnswerCache(self.g)
        n = len(self.g.order)
        self.outputs: list[Any] = [None] * n
        self.conf = np.zeros(n)
        self.expert = self.g.expert_confidences
        self.is_and = self.g.is_and  # fixed for the episode; the view reads it every step
        self.history: list[PastQuery] = []
        self.t = 0
        self.stale = False  # a failed execution changed the world (new_state)

    # -- events --------------------------------------------------------------
    def emit(self, event: Event) -> None:
        self.record.events.append(event)
        if self.loop.belief is not None:
            self.loop.belief.observe(event)
        if self.loop.on_event is not None:
            self.loop.on_event(event)

    # -- modules ---------------------------------------------------------------
    def inputs_of(self, i: int) -> dict[str, Any]:
        mod = self.g.modules_in_order[i]
        return {
            p: (self.state if p == STATE else self.outputs[self.g.index(p)]) for p in mod.parents
        }

    def run_modules(self, indices: list[int]) -> None:
        tic = time.perf_counter()
        for i in indices:
            name = self.g.order[i]
            answer = self.cache.get(name)
            if answer is not None:
                self.outputs[i], self.conf[i] = answer.value, self.expert[i]
                continue
            result = self.loop.policies[name](self.inputs_of(i))
            value, c = (
                (result.value, result.confidence) if isinstance(result, ModuleOutput) else result
            )
            c = float(c)
            if not 0.0 <= c <= 1.0:
                raise ValueError(
                    f"module {name!r}: policy returned confidence {c!r}, not in [0, 1]"
                )
            self.outputs[i], self.conf[i] = jsonable(value), c
        names = [self.g.order[i] for i in indices]
        self.emit(
            ForwardPass(
                t=self.t,
                at=time.time(),
                outputs={n: self.outputs[self.g.index(n)] for n in names},
                confidences={n: float(self.conf[self.g.index(n)]) for n in names},
                recomputed=names,
                duration_s=time.perf_counter() - tic,
            )
        )

    def renew_state(self) -> None:
        """Observe the world again (see :class:`RecoveryLoop`'s ``new_state``)."""
        assert self.loop.new_state is not None
        self.stale = False
        got = self.loop.new_state()
        state, source = got if isinstance(got, tuple) and len(got) == 2 else (got, None)
        self.state = state
        dropped = self.cache.clear()
        self.emit(NewState(t=self.t, at=time.time(), dropped=dropped, source=jsonable(source)))
        self.run_modules(list(range(len(self.g.order))))

    def view(self) -> SelectionView:
        if self.stale:
            self.renew_state()  # the round starts on what the robot sees now
        return SelectionView(
            names=self.g.order,
            confidence=self.conf.copy(),
            cost=self.g.costs(self.t, self.history),
            is_and=self.is_and,
            asked=self.cache.asked,
            expert_confidence=self.expert,
            t=self.t,
        )

    # -- the loop --------------------------------------------------------------
    def play(self, meta: dict[str, Any]) -> EpisodeRecord:
        loop = self.loop
        self.emit(
            EpisodeStart(
                t=0,
                at=time.time(),
                graph=self.g.name,
                modules=list(self.g.order),
                selector=repr(loop.selector if loop.policy is None else loop.policy),
                algorithm=repr(loop.algorithm) if loop.policy is None else "planner",
                horizon=loop.horizon,
                max_executions=loop.max_executions,
                meta=jsonable(meta),
            )
        )
        self.run_modules(list(range(len(self.g.order))))
        world: EpisodeWorld = self
        if loop.policy is not None:
            if loop.belief is not None:
                world = EvidenceAware(self, loop.belief)
            outcome = drive_policy(world, loop.policy, loop.horizon, loop.max_executions)
        else:
            selector, algorithm = loop.selector, loop.algorithm
            assert selector is not None and algorithm is not None  # checked in __init__
            if loop.belief is not None:
                aware = EvidenceAware(self, loop.belief)
                world, algorithm = aware, aware.guard(algorithm)
            outcome = drive(world, selector, algorithm, loop.horizon, loop.max_executions)
        self.emit(EpisodeEnd.from_outcome(outcome, t=self.t, at=time.time()))
        return self.record

    def execute(self, compute_s: float) -> bool:
        action = self.outputs[self.g.index(self.g.action)]
        tic = time.perf_counter()
        ok = bool(self.executor.execute(action))
        duration = time.perf_counter() - tic
        self.emit(
            ExecutionEvent(
                t=self.t,
                at=time.time(),
                action=action,
                success=ok,
                compute_time_s=compute_s,
                duration_s=duration,
            )
        )
        self.t += 1
        if not ok and self.loop.new_state is not None:
            self.stale = True
        return ok

    def query(self, m: int, cost: float, compute_s: float) -> bool:
        name = self.g.order[m]
        query = Query(
            module=name,
            t=self.t,
            cost=cost,
            inputs=self.inputs_of(m),
            output=self.outputs[m],
            confidence=float(self.conf[m]),
        )
        tic = time.perf_counter()
        try:
            given = self.human.answer(query)
        except NoAnswer as e:
            self.emit(
                UnansweredQuery(
                    t=self.t,
                    at=time.time(),
                    module=name,
                    cost=cost,
                    waited_s=e.waited_s or time.perf_counter() - tic,
                    reason=e.reason,
                )
            )
            return False
        response = time.perf_counter() - tic
        if isinstance(given, TimedAnswer):  # the person's own (e.g. virtual) time
            given, response = given.value, given.response_time_s
        answer = jsonable(given)
        invalidated = self.cache.record(name, answer, self.t)
        self.emit(
            QueryEvent(
                t=self.t,
                at=time.time(),
                module=name,
                cost=cost,
                answer=answer,
                previous_output=query.output,
                previous_confidence=query.confidence,
                invalidated=invalidated,
                compute_time_s=compute_s,
                response_time_s=response,
            )
        )
        self.history.append(PastQuery(name, self.t, cost))
        self.t += 1
        self.run_modules([m, *self.g.descendant_indices(m)])
        return True
