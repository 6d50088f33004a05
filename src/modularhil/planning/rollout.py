"""Rollout over a base policy: a planner that scales past the exact one (beyond the paper).

The exact planner (:mod:`modularhil.planning.exact`) stops near 10 uncertain modules
with a sure expert and 6-7 with a noisy one. :class:`RolloutPolicy` is the classic
rollout algorithm: a one-step lookahead whose cost-to-go is that of a cheap base
policy, estimated on worlds sampled from the belief. At each decision it tries
"execute now", the base's own choice and the few unanswered modules most likely
faulty; each is applied in a clone of what the robot can observe, and the base
plays on to the horizon in K sampled worlds; the candidate with the least mean
Query Cost + task weight x Task Cost is taken.

Why it does at least as well as its base: the base's choice is always a candidate,
so the chosen action's value is at most the base's value from this state; doing
that at every decision (and following the base afterwards never costs more than
the base) is policy improvement, so with exact cost-to-go estimates the rollout's
expected cost never exceeds the base's. With K sampled worlds the values are
estimates, and the guarantee holds only up to their error.

Why it is cheap: both bases are belief-free (they read the paper's view: prior
confidences, c_expert for answered modules, costs, which modules are answered), and
none of that depends on an answer's value. So from a given state the base's actions
are the same in every world until the world's execution succeeds: they are computed
once per candidate by the real selector and querying algorithm (the round logic of
:func:`~modularhil.driver.drive_policy`), and all K worlds are played along them at
once, one bit per world in Python-integer rows (as in :mod:`modularhil.belief.evidence`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from modularhil.answers import record_answer
from modularhil.belief.evidence import Answered, PackedBelief, bool_to_rows
from modularhil.belief.filtered import FilteredBelief
from modularhil.driver import RecoveryPolicy
from modularhil.graph import ModuleGraph, gate_value
from modularhil.method import Method
from modularhil.querying import RoundState
from modularhil.view import SelectionView

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

BASES = ("topo-qte", "graph-quc-wa")
"""Base policies: TopoQuery + Query-then-Execute, the paper's GraphQuery + QUC-WA
(both on the paper's prior view, not the posterior)."""

ROLLOUT_SAMPLES = 32
"""Sampled worlds per decision by default."""

ROLLOUT_CANDIDATES = 16
"""Unanswered modules tried per decision by default (besides executing and the base's
choice)."""

EXECUTE = -1
"""The action "execute now" in a base action sequence."""


class CostSchedule(Protocol):
    """Time-varying query costs: q_i(t) = q_i x multiplier (e.g.
    :class:`~modularhil.sim.episode.HistoryWorkload`)."""

    def multiplier(self, t: int, query_times: Sequence[int]) -> float: ...


def base_policy(name: str) -> RecoveryPolicy:
    """The base policy ``name`` (:data:`BASES`), built from the existing selectors."""
    if name == "topo-qte":
        return Method("topo", "query-then-execute").policy()
    if name == "graph-quc-wa":
        return Method("graph", "quc-wa").policy()
    raise ValueError(f"unknown rollout base {name!r} (choose from {', '.join(BASES)})")


@dataclass(frozen=True, slots=True)
class GraphModel:
    """What the rollout needs of one graph, computed once: gates, descendants, the
    paper view's fixed parts, and a digest that seeds the sampled worlds."""

    graph: ModuleGraph
    parents: tuple[tuple[int, ...], ...]
    is_and: tuple[bool, ...]
    takes_state: tuple[bool, ...]
    descendants: tuple[tuple[int, ...], ...]
    down: tuple[int, ...]
    """Bit set of each module's descendants."""
    children: tuple[int, ...]
    """Bit set of each module's children."""
    prior: FloatArray
    expert: FloatArray
    digest: tuple[int, ...]

    @classmethod
    def of(cls, graph: ModuleGraph, prior: FloatArray, expert: FloatArray) -> GraphModel:
        n = len(graph.order)
        parents = tuple(graph.parent_indices(i) for i in range(n))
        is_and = tuple(bool(x) for x in graph.is_and)
        state = tuple(graph.takes_state(i) for i in range(n))
        text = repr((graph.order, parents, is_and, state, prior.tolist(), expert.tolist()))
        h = hashlib.sha256(text.encode()).digest()
        return cls(
            graph,
            parents,
            is_and,
            state,
            tuple(graph.descendant_indices(i) for i in range(n)),
            tuple(sum(1 << d for d in graph.descendant_indices(i)) for i in range(n)),
            tuple(sum(1 << c for c in range(n) if i in parents[c]) for i in range(n)),
            prior.copy(),
            expert.copy(),
            tuple(int.from_bytes(h[i : i + 4], "little") for i in range(0, 16, 4)),
        )

    @property
    def n(self) -> int:
        return len(self.parents)


@dataclass(frozen=True, slots=True)
class RolloutStart:
    """The observable state a rollout starts from: the modules answered (the paper's
    ``asked`` mask), the time, the query times (for a workload), executions so far
    and queries made in the current round."""

    asked: BoolArray
    t: int
    query_times: tuple[int, ...] = ()
    executions: int = 0
    round_queries: int = 0


@dataclass(frozen=True, slots=True)
class RolloutTotals:
    """Sums over the sampled worlds of one rollout's metrics from its start."""

    worlds: int
    query_cost: float
    failures: int
    failed_attempts: int
    timesteps: int

    def value(self, task_weight: float, attempt_weight: float = 0.0) -> float:
        """Mean Query Cost + task_weight x Task Cost + attempt_weight x Failed
        Attempts over the worlds."""
        cost = self.query_cost + task_weight * self.failures
        return (cost + attempt_weight * self.failed_attempts) / self.worlds


@dataclass(frozen=True, slots=True)
class RolloutDecision:
    """One decision: the candidates tried (None: execute now), their estimated
    cost-to-go, the base's own choice and the one taken."""

    candidates: tuple[int | None, ...]
    values: tuple[float, ...]
    base: int | None
    chosen: int | None
    totals: tuple[RolloutTotals, ...] = field(default=())

    @property
    def base_value(self) -> float:
        return self.values[self.candidates.index(self.base)]

    @property
    def chosen_value(self) -> float:
        return self.values[self.candidates.index(self.chosen)]


def _members(bits: int) -> list[int]:
    """The positions of the set bits, lowest first."""
    out = []
    while bits:
        low = bits & -bits
        out.append(low.bit_length() - 1)
        bits ^= low
    return out


def _bits_at(rows: Sequence[int], width: int, idx: npt.NDArray[np.intp]) -> list[int]:
    """Rows over the columns ``idx`` of bit rows of ``width`` bits: bit k of the result
    is bit ``idx[k]`` of the row."""
    if not rows:
        return []
    nbytes = max(1, (width + 7) // 8)
    buf = b"".join(r.to_bytes(nbytes, "little") for r in rows)
    raw = np.frombuffer(buf, dtype=np.uint8).reshape(len(rows), nbytes)
    bits = (raw[:, idx >> 3] >> (idx & 7).astype(np.uint8)) & 1
    return bool_to_rows(bits.astype(bool))


def belief_columns(
    belief: object,
) -> tuple[list[int], dict[int, int], int, FloatArray]:
    """The belief's worlds as bit columns: rows of "module correct" (one bit per
    world), the answers in effect as rows of their value in each world, the number of
    worlds and their posterior weights.

    Under ``answers-reveal-inputs`` (:class:`~modularhil.belief.ExactBelief`,
    :class:`~modularhil.belief.SampledBelief`) an answer's value is known, the same in
    every world. :class:`~modularhil.belief.filtered.FilteredBelief` keeps each
    answer's latent value per world (``changed-only``), which a sampled world then
    carries: that is what lets the rollout run under either observation model.
    """
    if isinstance(belief, FilteredBelief):
        return list(belief._notz), dict(belief._values), belief._width, belief._weights()
    if isinstance(belief, PackedBelief):
        full = belief._full
        values = {m: full if v else 0 for m, v in belief.current_cache.items()}
        return list(belief._notz), values, belief._width, belief._weights()
    raise ValueError(
        "the rollout planner samples worlds from the belief in the view: it needs the "
        "evidence-aware option with an ExactBelief or SampledBelief (answers-reveal-inputs "
        f"observation model) or a FilteredBelief (either model), got {type(belief).__name__}"
    )


class WorldBits:
    """K worlds played along a common action sequence, one bit per world.

    ``notz``: row i has bit k set iff world k has module i correct; ``cache``: the
    answers in effect, as rows of their value per world; ``flips``: per module, the
    rows of worlds whose expert errs on the j-th query of the rollout (the same for
    every candidate: common random numbers).
    """

    __slots__ = ("cache", "flips", "full", "model", "notz", "out", "worlds")

    def __init__(
        self,
        model: GraphModel,
        notz: list[int],
        cache: Mapping[int, int],
        flips: Sequence[Sequence[int]],
        worlds: int,
    ) -> None:
        self.model = model
        self.notz = notz
        self.cache = dict(cache)
        self.flips = flips
        self.worlds = worlds
        self.full = (1 << worlds) - 1
        out = [0] * model.n
        self._recompute(out, self.cache, range(model.n))
        self.out = out

    def _recompute(self, out: list[int], cache: Mapping[int, int], modules: Sequence[int]) -> None:
        m, full, notz = self.model, self.full, self.notz
        for i in modules:
            a = cache.get(i)
            if a is not None:
                out[i] = a
            else:
                out[i] = (
                    gate_value(m.is_and[i], m.takes_state[i], m.parents[i], out, full) & notz[i]
                )

    def play(self, actions: Iterator[tuple[int, float]]) -> RolloutTotals:
        """Play every world along ``actions`` ((module, cost) or (EXECUTE, 0)) until it
        succeeds or the actions end; sum the metrics."""
        model, full = self.model, self.full
        out = list(self.out)
        cache = dict(self.cache)
        leaf = model.n - 1
        is_and, state, parents = model.is_and, model.takes_state, model.parents
        down, children = model.down, model.children
        notz = self.notz
        cached = 0
        for k in cache:
            cached |= 1 << k
        alive = full
        qc = 0.0
        fa = ts = j = 0
        for m, cost in actions:
            live = alive.bit_count()
            ts += live
            if m == EXECUTE:
                alive &= ~out[leaf]
                fa += alive.bit_count()
                if not alive:
                    break
                continue
            qc += cost * live
            g = gate_value(is_and[m], state[m], parents[m], out, full)
            answer = g ^ self.flips[m][j]
            j += 1
            # Only what changed propagates: a module is recomputed when its cached answer
            # is dropped (every answered descendant's) or one of its parents' rows changed,
            # lowest topological index first.
            todo = cached & down[m]
            for d in _members(todo):
                del cache[d]
            cached = (cached & ~todo) | (1 << m)
            if answer != out[m]:
                todo |= children[m]
            cache[m] = answer
            out[m] = answer
            while todo:
                low = todo & -todo
                todo ^= low
                d = low.bit_length() - 1
                if (cached >> d) & 1:
                    continue
                v = gate_value(is_and[d], state[d], parents[d], out, full) & notz[d]
                if v != out[d]:
                    out[d] = v
                    todo |= children[d]
        return RolloutTotals(self.worlds, qc, alive.bit_count(), fa, ts)


class BaseActions:
    """The base policy's actions from a start state, as :func:`~modularhil.driver.drive_policy`
    would take them on the paper's view, which no answer's value changes."""

    def __init__(
        self,
        model: GraphModel,
        base: RecoveryPolicy,
        costs: FloatArray,
        horizon: int,
        max_executions: int | None = None,
        workload: CostSchedule | None = None,
    ) -> None:
        self.model = model
        self.base = base
        self.costs = np.asarray(costs, dtype=np.float64)
        self.horizon = horizon
        self.max_executions = max_executions
        self.workload = workload

    def _cost(self, t: int, query_times: Sequence[int]) -> FloatArray:
        if self.workload is None:
            return self.costs
        return self.costs * self.workload.multiplier(t, query_times)

    def view(self, start: RolloutStart) -> SelectionView:
        """The paper's view at ``start`` (a fresh copy the caller may change)."""
        m = self.model
        asked = start.asked.copy()
        conf = np.where(asked, m.expert, m.prior)
        return SelectionView(
            m.graph.order,
            conf,
            self._cost(start.t, start.query_times).copy(),
            m.graph.is_and.copy(),
            asked,
            m.expert.copy(),
            start.t,
        )

    def choice(self, start: RolloutStart) -> int | None:
        """The base's own next action at ``start`` (None: execute): after a query of
        this round it first decides whether to stop, as the driver asks it."""
        v = self.view(start)
        state = RoundState(start.executions, start.round_queries)
        if start.round_queries > 0 and self.base.stop_after_query(state, v):
            return None
        return self.base.next_query(state, v)

    def actions(self, start: RolloutStart, first: int | None) -> Iterator[tuple[int, float]]:
        """``first`` (a module to ask, None to execute), then the base to the end."""
        model, horizon, cap = self.model, self.horizon, self.max_executions
        v = self.view(start)
        asked, conf = v.asked, v.confidence
        t, ex, rq = start.t, start.executions, start.round_queries
        qt = list(start.query_times)
        step: int | None = first
        own = False  # whether the base takes the next decision
        while True:
            m = self.base.next_query(RoundState(ex, rq), v) if own else step
            own = True
            if m is not None:
                yield m, float(v.cost[m])
                qt.append(t)
                conf[m] = model.expert[m]
                for d in record_answer(m, model.descendants[m], asked):
                    conf[d] = model.prior[d]
                t += 1
                rq += 1
                v.t = t
                if self.workload is not None:
                    v.cost = self._cost(t, qt)
                if t >= horizon:
                    return
                if not self.base.stop_after_query(RoundState(ex, rq), v):
                    continue
            yield EXECUTE, 0.0
            t += 1
            ex += 1
            rq = 0
            v.t = t
            if self.workload is not None:
                v.cost = self._cost(t, qt)
            if t >= horizon or (cap is not None and ex >= cap):
                return


class RolloutPolicy:
    """Rollout over a base policy (:data:`BASES`) with ``samples`` sampled worlds.

    ``task_weight``: the price of a failed task in query-cost units;
    ``attempt_weight``: the price of each failed attempt (0: executions are free
    tests, and the rollout spends many of them); ``candidates``:
    how many unanswered modules of highest posterior fault probability are tried
    besides "execute now" and the base's choice; ``horizon``: the episode's T
    (default 2N, N counting the state, as in the synthetic study);
    ``max_executions``: the episode's cap, if any; ``workload``: time-varying query
    costs (a :class:`~modularhil.sim.episode.HistoryWorkload`), None for static costs.

    Seeding rule: the worlds and their expert-noise streams at a decision are drawn
    from ``SeedSequence([seed, *graph digest, t])``; the posterior is a function of
    the episode's observations, so the same seed and the same episode give the same
    decisions, whatever was played before (other trials, other chunks).
    """

    def __init__(
        self,
        task_weight: float = 10.0,
        base: str = "topo-qte",
        samples: int = ROLLOUT_SAMPLES,
        candidates: int = ROLLOUT_CANDIDATES,
        seed: int = 0,
        horizon: int | None = None,
        max_executions: int | None = None,
        workload: CostSchedule | None = None,
        attempt_weight: float = 0.0,
    ) -> None:
        if not task_weight >= 0:
            raise ValueError(f"task_weight must be >= 0, got {task_weight}")
        if not 0 <= attempt_weight < float("inf"):
            raise ValueError(f"attempt_weight must be a finite number >= 0, got {attempt_weight}")
        if samples < 1 or candidates < 0:
            raise ValueError("samples must be >= 1 and candidates >= 0")
        base_policy(base)  # validates the name
        self.task_weight = float(task_weight)
        self.attempt_weight = float(attempt_weight)
        self.base = base
        self.samples = int(samples)
        self.candidates = int(candidates)
        self.seed = int(seed)
        self.horizon = horizon
        self.max_executions = max_executions
        self.workload = workload
        self.last: RolloutDecision | None = None
        """The last decision taken (candidates and their values)."""
        self._model: GraphModel | None = None
        self._base = base_policy(base)

    def model_for(self, belief: Any) -> GraphModel:
        """The graph model of the belief's graph (kept while the graph stays the same)."""
        world = belief.world
        m = self._model
        if m is None or m.graph is not world.graph:
            m = GraphModel.of(world.graph, world.prior_confidence, world.expert)
            self._model = m
        return m

    def actions_for(self, model: GraphModel, view: SelectionView) -> BaseActions:
        """The base's action generator for this graph (costs: the view's, or the graph's
        base costs under a workload)."""
        costs = view.cost if self.workload is None else model.graph.costs()
        horizon = self.horizon if self.horizon is not None else 2 * (model.n + 1)
        return BaseActions(model, self._base, costs, horizon, self.max_executions, self.workload)

    def decide(self, state: RoundState, view: SelectionView) -> RolloutDecision:
        """Estimate every candidate's cost-to-go and pick the least (ties: the base's)."""
        belief = view.belief
        notz_rows, value_rows, width, weights = belief_columns(belief)
        model = self.model_for(belief)
        gen = self.actions_for(model, view)
        qtimes: tuple[int, ...] = ()
        if self.workload is not None:
            # every query and execution is one timestep and one evidence item, in order
            qtimes = tuple(k for k, e in enumerate(belief.evidence) if isinstance(e, Answered))
            if not np.allclose(gen._cost(view.t, qtimes), view.cost):
                raise ValueError(
                    "the rollout's workload does not give the view's query costs: pass it "
                    "the episode's workload (and one evidence item per timestep)"
                )
        start = RolloutStart(
            view.asked.copy(), view.t, qtimes, state.executions, state.queries_this_round
        )
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, *model.digest, view.t]))
        k = self.samples
        idx = rng.choice(width, size=k, p=weights) if width > 1 else np.zeros(k, dtype=np.intp)
        idx = idx.astype(np.intp)
        notz = _bits_at(notz_rows, width, idx)
        keys = sorted(value_rows)
        cache = dict(zip(keys, _bits_at([value_rows[m] for m in keys], width, idx), strict=True))
        flips = noise_flips(model.expert, rng.random((k, max(1, gen.horizon - view.t))))
        worlds = WorldBits(model, notz, cache, flips, k)
        base = gen.choice(start)
        fault = 1.0 - view.confidence
        order = [int(i) for i in np.argsort(-fault, kind="stable") if not view.asked[i]]
        top = [i for i in order if fault[i] > 0.0][: self.candidates]
        cands: list[int | None] = []
        for c in (None, base, *top):
            if c not in cands:
                cands.append(c)
        totals = tuple(worlds.play(gen.actions(start, c)) for c in cands)
        values = tuple(tot.value(self.task_weight, self.attempt_weight) for tot in totals)
        best_i = cands.index(base)
        for i, v in enumerate(values):
            if v < values[best_i] - 1e-12:
                best_i = i
        return RolloutDecision(tuple(cands), values, base, cands[best_i], totals)

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        self.last = self.decide(state, view)
        return self.last.chosen

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return False  # next_query decides: ask again, or None to execute

    def describe(self) -> dict[str, object]:
        """What ran, for result files."""
        return {
            "planner": "rollout",
            "base": self.base,
            "samples": self.samples,
            "candidates": self.candidates,
            "seed": self.seed,
            "attempt_weight": self.attempt_weight,
        }

    def __repr__(self) -> str:
        return (
            f"RolloutPolicy(task_weight={self.task_weight!r}, "
            f"attempt_weight={self.attempt_weight!r}, base={self.base!r}, "
            f"samples={self.samples!r}, candidates={self.candidates!r}, seed={self.seed!r})"
        )


def noise_flips(expert: FloatArray, uniforms: FloatArray) -> list[list[int]]:
    """Per module, the rows of worlds whose expert errs on each query index: world k's
    j-th query errs iff ``uniforms[k, j] >= c_expert`` (the synthetic world's rule,
    one uniform per query from the world's own stream)."""
    by_c: dict[float, list[int]] = {}
    out: list[list[int]] = []
    for c in expert.tolist():
        rows = by_c.get(c)
        if rows is None:
            rows = bool_to_rows((uniforms >= c).T) if c < 1.0 else [0] * uniforms.shape[1]
            by_c[c] = rows
        out.append(rows)
    return out
