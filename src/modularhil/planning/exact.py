"""The exact optimum of a recovery episode: dynamic programming over belief states.

A recovery episode is a partially observed decision problem: at each timestep the
robot asks about one module (paying its query cost) or executes (free; success ends
the episode), until the horizon T. Its state is the robot's belief
(:class:`~modularhil.belief.filtered.FilteredBelief`, under the graph's declared
observation model) and the time left. :class:`ExactPlanner` minimises

    E[Query Cost] + task_weight * E[Task Cost] (+ attempt_weight * E[Failed Attempts])

by backward induction over every reachable belief (memoised: two histories that
leave the same belief and the same time share one value). The Task Cost
constraint "Task Cost <= target" is the Lagrange dual of this: the weight is found
by bisection (:func:`optimum_at`), and because the expected costs of the optimal
policies move in steps as the weight grows, the point at the target is the mix of
the two policies around it (a lower convex envelope, reached by a coin flip at the
start of the episode).

Ties are broken toward fewer Failed Attempts, then toward executing, then toward the
earliest module. The search is exponential in the worst case; it is tractable for
N <= 10 with c_expert = 1 (every world is either possible or not) and slows with
noisy experts (beliefs no longer collapse): see docs/planning.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from modularhil.belief.filtered import FilteredBelief
from modularhil.graph import ModuleGraph


@dataclass(frozen=True, slots=True)
class PlanValue:
    """Expected costs from a belief state under the optimal policy, and its first action
    (a module to ask, or None to execute)."""

    objective: float
    query_cost: float
    task_cost: float
    failed_attempts: float
    """From :meth:`ExactPlanner.value`: the expected Failed Attempts. Inside the search:
    those before any give-up (see ``giveup``)."""
    action: int | None
    depth: int = 0
    """The most timesteps the policy needs from here (its deepest branch; giving up
    fits any time left)."""
    exact: bool = True
    """False: a bound from a cut-off search -- no plan from here costs less than
    ``objective`` (the other fields are then meaningless)."""
    giveup: float = 0.0
    """P(the policy gives up without a horizon): it then executes, failing, until the
    clock runs out, so its Failed Attempts depend on when it started."""
    giveup_steps: float = 0.0
    """E[timesteps taken before giving up; 0 if it does not]."""

    def scaled(self, p: float, extra_failure: float = 0.0) -> tuple[float, ...]:
        """This value one timestep later, weighted by ``p`` (with ``extra_failure``
        failed attempts in that step): objective, query and task cost, failed attempts,
        give-up probability and steps."""
        return (
            p * self.objective,
            p * self.query_cost,
            p * self.task_cost,
            p * (self.failed_attempts + extra_failure),
            p * self.giveup,
            p * (self.giveup_steps + self.giveup),
        )

    def at(self, left: int) -> PlanValue:
        """With ``left`` timesteps to go: give-ups' failed attempts counted in."""
        if not self.giveup:
            return self
        fa = self.failed_attempts + self.giveup * left - self.giveup_steps
        return PlanValue(
            self.objective, self.query_cost, self.task_cost, fa, self.action, self.depth
        )


class ExactPlanner:
    """The optimal recovery policy of one graph by dynamic programming.

    ``horizon``: T (timesteps: queries plus executions); ``task_weight``: the price of
    a failed task in query-cost units; ``costs``: query cost per module (default the
    graph's at t = 0); ``prior``/``expert``/``observations``: as for
    :class:`~modularhil.belief.filtered.FilteredBelief`. ``max_states`` bounds the
    memo: past it, :class:`PlanningTooLarge` is raised (say where exact planning stops).

    ``attempt_weight``: the price of each failed attempt in query-cost units (0: an
    execution is a free test). With a price, giving up is no longer free either (it
    executes, failing, until the clock runs out), so every belief is solved with the
    time in its key, and a question that tells nothing is an option too: when it costs
    less than a failed attempt, the optimum marks time by asking rather than failing.
    """

    def __init__(
        self,
        graph: ModuleGraph,
        horizon: int,
        task_weight: float,
        costs: npt.ArrayLike | None = None,
        prior: npt.ArrayLike | None = None,
        expert: npt.ArrayLike | None = None,
        observations: str | None = None,
        max_states: int = 2_000_000,
        lookahead: int | None = None,
        attempt_weight: float = 0.0,
    ) -> None:
        if horizon < 0:
            raise ValueError(f"horizon must be >= 0, got {horizon}")
        if not task_weight >= 0 or math.isinf(task_weight):
            raise ValueError(f"task_weight must be a finite number >= 0, got {task_weight}")
        if not attempt_weight >= 0 or math.isinf(attempt_weight):
            raise ValueError(f"attempt_weight must be a finite number >= 0, got {attempt_weight}")
        self.attempt_weight = float(attempt_weight)
        self.graph = graph
        self.horizon = int(horizon)
        self.task_weight = float(task_weight)
        c = graph.costs() if costs is None else np.asarray(costs, dtype=np.float64)
        if c.shape != (len(graph.order),) or np.any(c < 0):
            raise ValueError("costs: one query cost >= 0 per module")
        self.costs = [float(x) for x in c]
        self._floor = min([self.task_weight, *self.costs])
        self.root = FilteredBelief(graph, prior, expert, observations)
        self._sure = [bool(c >= 1.0) for c in self.root.world.expert]
        self.max_states = max_states
        self._memo: dict[tuple[object, ...], PlanValue] = {}  # keyed by (t, belief)
        self._free: dict[tuple[object, ...], PlanValue] = {}  # no horizon, keyed by belief
        # without a horizon only with free attempts: a priced give-up depends on the time
        self._acyclic = all(self._sure) and self.attempt_weight == 0.0
        if lookahead is not None and lookahead < 1:
            raise ValueError(f"lookahead must be >= 1 (or None: exact), got {lookahead}")
        self.lookahead = lookahead

    def forget(self) -> None:
        """Drop every solved belief (the next call plans afresh)."""
        self._memo.clear()
        self._free.clear()

    @property
    def states(self) -> int:
        """Belief states solved so far."""
        return len(self._memo) + len(self._free)

    def solve(self) -> PlanValue:
        """The optimum from the start of the episode (no evidence, t = 0)."""
        return self.value(self.root, 0)

    def value(self, belief: FilteredBelief, t: int) -> PlanValue:
        """The optimum from ``belief`` with ``t`` timesteps already used."""
        return self._value(belief, t, math.inf).at(self.horizon - t)

    def _value(self, belief: FilteredBelief, t: int, beta: float) -> PlanValue:
        """The optimum from ``belief`` with ``t`` timesteps already used.

        ``beta``: only plans cheaper than this matter (branch and bound): when none
        exists the result is a bound, ``exact`` False, ``objective`` >= ``beta``.

        With a noise-free expert no belief repeats along an episode (each answer moves
        the answers in effect up in a fixed order, each execution removes worlds), so
        the optimum without a horizon exists; it is the optimum at ``t`` whenever its
        deepest branch fits in the time left (and a bound on it always), and only the
        other beliefs are solved with the time in their key.
        """
        left = self.horizon - t
        if left <= 0:
            return PlanValue(self.task_weight, 0.0, 1.0, 0.0, None)
        if self.lookahead is not None:
            return self._limited(belief, t, self.lookahead)
        if self._acyclic:
            v = self._solve(belief, None, beta)
            if not v.exact or v.depth <= left:
                return v
        return self._solve(belief, t, beta)

    def _limited(self, belief: FilteredBelief, t: int, d: int) -> PlanValue:
        """The best plan of ``d`` more steps, each branch then executing and stopping
        (its value: the task weight times the chance that execution fails)."""
        if t >= self.horizon:
            return PlanValue(self.task_weight, 0.0, 1.0, 0.0, None)
        if d <= 0:
            fail = 1.0 - belief.success_probability()
            obj = (self.task_weight + self.attempt_weight) * fail
            return PlanValue(obj, 0.0, fail, fail, None, 1)
        key = (t, d, belief.key())
        hit = self._memo.get(key)
        if hit is None:
            hit = self._best(belief, t, d, math.inf)
            self._memo[key] = hit
        return hit

    def _solve(self, belief: FilteredBelief, t: int | None, beta: float) -> PlanValue:
        memo = self._free if t is None else self._memo
        key = belief.key() if t is None else (t, belief.key())
        hit = memo.get(key)
        if hit is not None and (hit.exact or hit.objective >= beta):
            return hit
        if self.states >= self.max_states:
            raise PlanningTooLarge(
                f"exact planning passed {self.max_states:,} belief states "
                f"({len(self.graph.order)} modules, horizon {self.horizon})"
            )
        best = self._best(belief, t, None, beta)
        memo[key] = best
        return best

    def _next(self, belief: FilteredBelief, t: int | None, d: int | None, beta: float) -> PlanValue:
        if d is not None:
            assert t is not None
            return self._limited(belief, t + 1, d - 1)
        return self._solve(belief, None, beta) if t is None else self._value(belief, t + 1, beta)

    def _lower_bound(self, belief: FilteredBelief) -> float:
        """A lower bound on a belief's value: where executing now fails, executing again
        with the same answers fails too (the world is deterministic given them), so
        success needs at least one more query, or the task fails."""
        return (1.0 - belief.success_probability()) * self._floor

    def _best(self, belief: FilteredBelief, t: int | None, d: int | None, beta: float) -> PlanValue:
        """The best action from ``belief`` if some plan costs less than ``beta``, else a
        bound (``t`` None: without a horizon; ``d``: steps of lookahead left, None: to
        the end). Ties go to the first plan found: executing, then the asks in order of
        their bounds."""
        p_ok, failed = belief.execution_branch()
        if failed is None:  # certain success: nothing can beat executing now
            return PlanValue(0.0, 0.0, 0.0, 0.0, None, 1)
        best: PlanValue | None = None

        def bar() -> float:
            return best.objective - 1e-12 if best is not None else beta

        price = self.attempt_weight
        if p_ok > 0.0 or price > 0.0:
            # (A priced certain failure is a step like any other: it costs the price and
            # leaves the same belief one timestep later; the memo is keyed by the time.)
            pf = 1.0 - p_ok
            after = self._next(failed, t, d, bar() / pf - price)
            if after.exact and pf * (after.objective + price) < bar():
                obj, qc, tc, fa, g, gs = after.scaled(pf, 1.0)
                obj += pf * price
                best = PlanValue(obj, qc, tc, fa, None, 1 + after.depth, True, g, gs)
        elif self.task_weight < bar():
            # Executing a certain failure tells nothing, but it is how a robot gives up:
            # it costs no query and the clock runs out. It is worth the task weight
            # whatever the time left, and wasting a step is never better than giving up
            # or than doing later's best now (the same belief, with more time).
            best = PlanValue(self.task_weight, 0.0, 1.0, 0.0, None, 0, True, 1.0, 0.0)
        here = belief.key()
        options = []
        cached = set(belief.cached)
        stall = price > 0.0  # a question that tells nothing may beat a failed attempt
        for m, q in enumerate(self.costs):
            if not stall and m in cached and self._sure[m]:
                # A noise-free expert answers a cached module as before (its inputs are
                # unchanged: an answer drops every cached one below it), so asking
                # again tells nothing and only drops the answers below it.
                continue
            branches = belief.answer_branches(m)
            if (
                not stall
                and len(branches) == 1
                and (branches[0].belief.key() == here or belief.same_outputs(branches[0].belief))
            ):
                # An answer known in advance that changes no output: it tells nothing,
                # and the answers it drops below it can only lower outputs.
                continue
            bounds = [b.probability * self._lower_bound(b.belief) for b in branches]
            options.append((q + sum(bounds), m, q, branches, bounds))
        options.sort(key=lambda o: (o[0], o[1]))
        for bound, m, q, branches, bounds in options:
            if bound >= bar():
                break  # no remaining ask can beat the best (sorted by their bounds)
            total, qc, tc, fa, g, gs = bound, q, 0.0, 0.0, 0.0, 0.0
            depth = 0
            order = sorted(range(len(branches)), key=lambda j: -branches[j].probability)
            for j in order:
                br = branches[j]
                rest = total - bounds[j]
                after = self._next(br.belief, t, d, (bar() - rest) / br.probability)
                if not after.exact:
                    break  # this ask costs at least the best so far
                v = after.scaled(br.probability)
                total = rest + v[0]
                qc, tc, fa, g, gs = qc + v[1], tc + v[2], fa + v[3], g + v[4], gs + v[5]
                depth = max(depth, after.depth)
            else:
                if total < bar():
                    best = PlanValue(total, qc, tc, fa, m, 1 + depth, True, g, gs)
        if best is None:
            return PlanValue(beta, 0.0, 0.0, 0.0, None, 0, exact=False)
        return best

    def action(self, belief: FilteredBelief, t: int) -> int | None:
        """The optimal action now: a module to ask, or None to execute."""
        return self.value(belief, t).action


class PlanningTooLarge(RuntimeError):
    """Exact planning passed its state budget (the message says where)."""


@dataclass(frozen=True, slots=True)
class OptimumPoint:
    """The optimum's expected costs at a Task Cost target, averaged over worlds: the
    mix of two task weights around the target (``weights``, ``mix`` the share of the
    higher weight)."""

    task_cost: float
    query_cost: float
    failed_attempts: float
    weights: tuple[float, float]
    mix: float
    states: int


def optimum_at(
    planners: Callable[[float], Sequence[ExactPlanner]],
    target_task_cost: float,
    low: float = 0.0,
    high: float = 1000.0,
    tolerance: float = 0.01,
    steps: int = 30,
) -> OptimumPoint:
    """Least mean Query Cost at mean Task Cost <= ``target_task_cost`` over a set of worlds.

    ``planners(w)`` builds one planner per world with task weight ``w``. One weight
    serves every world (the Lagrangian of a sum is the sum of the Lagrangians);
    bisection narrows [low, high] until the weights' mean Task Costs bracket the target
    within ``tolerance``, then the two policies are mixed to meet it exactly.
    """

    def measure(w: float) -> tuple[float, float, float, int]:
        ps = planners(w)
        vals = [p.solve() for p in ps]
        k = len(vals)
        return (
            sum(v.task_cost for v in vals) / k,
            sum(v.query_cost for v in vals) / k,
            sum(v.failed_attempts for v in vals) / k,
            sum(p.states for p in ps),
        )

    hi = measure(high)
    if hi[0] > target_task_cost + 1e-12:
        raise ValueError(
            f"even task weight {high:g} leaves Task Cost {hi[0]:.4f} above the target "
            f"{target_task_cost:.4f}: the target is out of reach in this horizon"
        )
    lo = measure(low)
    states = lo[3] + hi[3]
    if lo[0] <= target_task_cost:
        return OptimumPoint(lo[0], lo[1], lo[2], (low, low), 0.0, states)
    a, b = low, high
    for _ in range(steps):
        if lo[0] - hi[0] <= tolerance or (a > 0 and b / a < 1.0 + 1e-3):
            break  # bracketed, or the weights agree to 0.1%: the step between them is real
        mid = math.sqrt(a * b) if a > 0 else b / 2
        cur = measure(mid)
        states += cur[3]
        if cur[0] > target_task_cost:
            a, lo = mid, cur
        else:
            b, hi = mid, cur
    mix = 1.0 if lo[0] == hi[0] else (lo[0] - target_task_cost) / (lo[0] - hi[0])
    mix = min(1.0, max(0.0, mix))
    return OptimumPoint(
        (1 - mix) * lo[0] + mix * hi[0],
        (1 - mix) * lo[1] + mix * hi[1],
        (1 - mix) * lo[2] + mix * hi[2],
        (a, b),
        mix,
        states,
    )
