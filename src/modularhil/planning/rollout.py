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

Why it is fast enough at N = 50 (none of this changes a decision; the reference
path, ``RolloutPolicy(fast=False, prune=False)``, is kept and the tests compare them):

* every candidate is played at once, each on its own copy of the K worlds in wide
  rows (:meth:`WorldBits.play_many`): the candidates' sequences mostly ask the same
  module at the same step, which is then evaluated once for all of them;
* the default base, TopoQuery + Query-then-Execute, has a closed form (ask the first
  unanswered module, execute, repeat) on a bit set of the answered modules
  (:class:`TopoQte`), and candidates whose runs reach the same state share one
  (:meth:`WorldBits.play_topo_qte`);
* gates are evaluated inline, only the worlds where an input changed are
  recomputed, and worlds already done are left alone (:class:`CopyRows`);
* branch and bound: Query Cost and Failed Attempts only grow while the worlds play
  and failures count only at the end, so a candidate whose partial value reaches
  the base's (the rollout's best is never above it), less the tie margin, cannot be
  taken and is abandoned. Playing one candidate at a time, the bound is the best so
  far. At N = 50 few candidates stop early: their values are close, the base
  queries nearly every module, and the worlds succeed late.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from modularhil.answers import record_answer
from modularhil.belief.evidence import Answered, PackedBelief, bool_to_rows
from modularhil.belief.filtered import FilteredBelief
from modularhil.driver import RecoveryPolicy, SelectThenAsk
from modularhil.graph import ModuleGraph, gate_value
from modularhil.method import Method
from modularhil.querying import QueryThenExecute, RoundState
from modularhil.selectors.topo import TopoQuery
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

TIE_MARGIN = 1e-12
"""A candidate replaces the best so far only if its value is lower by more than this."""

AND_GATE, TRUE_GATE, OR_GATE = 0, 1, 2
"""How a module's gate reads its parents' rows: AND of them (and of the state, the
all-true row); an OR that takes the state (always true); OR of them."""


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
    kind: tuple[int, ...]
    """Each module's gate as :data:`AND_GATE`, :data:`TRUE_GATE` or :data:`OR_GATE`
    (:func:`~modularhil.graph.gate_value`'s rule on rows)."""
    deep_first: tuple[tuple[int, ...], ...]
    """Each module's parents, latest in topological order first: the rows most often
    all false, so an AND over them reaches zero soonest (the order changes no value)."""
    kids: tuple[tuple[int, ...], ...]
    """Each module's children, as indices."""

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
            tuple(
                AND_GATE if a else TRUE_GATE if s else OR_GATE
                for a, s in zip(is_and, state, strict=True)
            ),
            tuple(tuple(sorted(p, reverse=True)) for p in parents),
            tuple(tuple(c for c in range(n) if i in parents[c]) for i in range(n)),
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
    complete: bool = True
    """False: the rollout was abandoned (branch and bound) and these are partial sums,
    failures not yet counted; :meth:`value` is then a lower bound on the full value."""

    def value(self, task_weight: float, attempt_weight: float = 0.0) -> float:
        """Mean Query Cost + task_weight x Task Cost + attempt_weight x Failed
        Attempts over the worlds."""
        cost = self.query_cost + task_weight * self.failures
        return (cost + attempt_weight * self.failed_attempts) / self.worlds


@dataclass(frozen=True, slots=True)
class RolloutDecision:
    """One decision: the candidates tried (None: execute now), their estimated
    cost-to-go, the base's own choice and the one taken.

    A candidate abandoned by branch and bound (:attr:`pruned`) holds the lower bound
    reached, which is already at least the best value less :data:`TIE_MARGIN`; the
    base's value and the chosen one are always exact."""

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

    @property
    def pruned(self) -> tuple[bool, ...]:
        """Per candidate: whether its rollout was abandoned (its value a lower bound)."""
        return tuple(not t.complete for t in self.totals)


def mask_bits(mask: BoolArray) -> int:
    """A Boolean mask as a bit set (bit i set iff ``mask[i]``)."""
    bits = 0
    for i in np.flatnonzero(mask).tolist():
        bits |= 1 << i
    return bits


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

    __slots__ = ("cached", "flips", "full", "model", "notz", "out", "worlds")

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
        self.flips = flips
        self.worlds = worlds
        self.full = (1 << worlds) - 1
        out = [0] * model.n
        self._recompute(out, cache, range(model.n))
        self.out = out
        self.cached = sum(1 << k for k in cache)
        """Bit set of the modules whose answer is in effect."""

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

    def play(
        self,
        actions: Iterator[tuple[int, float]],
        stop_at: float = math.inf,
        attempt_weight: float = 0.0,
    ) -> RolloutTotals:
        """Play every world along ``actions`` ((module, cost) or (EXECUTE, 0)) until it
        succeeds or the actions end; sum the metrics.

        Branch and bound: the rollout is abandoned (partial totals, ``complete``
        False) as soon as its partial value, (Query Cost + ``attempt_weight`` x Failed
        Attempts) / K, reaches ``stop_at``. Both sums only grow and failures are
        counted at the end, so in floating point too the full value would be at least
        this partial one (rounding is monotone)."""
        k, full, flips = self.worlds, self.full, self.flips
        rows = CopyRows(self, 1)
        out, leaf = rows.out, self.model.n - 1
        bounded = stop_at < math.inf
        alive = full
        qc = 0.0
        fa = ts = j = 0
        for m, cost in actions:
            live = alive.bit_count()
            ts += live
            if m == EXECUTE:
                alive &= ~out[leaf]
                if not alive:
                    break
                fa += alive.bit_count()
                if bounded and (qc + attempt_weight * fa) / k >= stop_at:
                    return RolloutTotals(k, qc, 0, fa, ts, complete=False)
                continue
            qc += cost * live
            if bounded and (qc + attempt_weight * fa) / k >= stop_at:
                return RolloutTotals(k, qc, 0, fa, ts, complete=False)
            rows.ask(m, alive, flips[m][j] & alive)  # the worlds done with need no update
            j += 1
        return RolloutTotals(k, qc, alive.bit_count(), fa, ts)

    def play_many(
        self,
        sequences: Sequence[Iterator[tuple[int, float]]],
        base: int | None = None,
        task_weight: float = 0.0,
        attempt_weight: float = 0.0,
    ) -> list[RolloutTotals]:
        """:meth:`play` of every sequence, all at once: sequence i plays its own copy of
        the K worlds (:class:`CopyRows`). Worlds never interact and every action takes
        one timestep, so step s of every sequence is applied together, and a module
        that several sequences ask at a step (usually most of them ask one of two or
        three) is evaluated and propagated once for all their copies. Each copy's sums
        are :meth:`play`'s, added in the same order.

        ``base``: once sequence ``base`` is done, its value less :data:`TIE_MARGIN`
        bounds the others (``play``'s ``stop_at``): the rollout's best value never
        exceeds the base's, so a sequence reaching the bound cannot be chosen."""
        k, full, flips = self.worlds, self.full, self.flips
        c = len(sequences)
        rows = CopyRows(self, c)
        out, leaf = rows.out, self.model.n - 1
        offs = [k * i for i in range(c)]
        lanes = [full << o for o in offs]
        alive = full * rows.rep
        live = [k] * c
        qc = [0.0] * c
        fa = [0] * c
        ts = [0] * c
        j = [0] * c
        done: list[RolloutTotals | None] = [None] * c
        active = list(range(c))
        its = list(sequences)
        stop_at = math.inf
        aw = attempt_weight
        while active:
            asks: dict[int, list[int]] = {}  # module -> [copies asking it, their flips]
            execs = 0
            executing = []
            still = []
            for i in active:
                a = next(its[i], None)
                if a is None:
                    done[i] = RolloutTotals(k, qc[i], live[i], fa[i], ts[i])
                    continue
                still.append(i)
                m, cost = a
                li = live[i]
                ts[i] += li
                if m == EXECUTE:
                    execs |= lanes[i]
                    executing.append(i)
                    continue
                qc[i] += cost * li
                f = flips[m][j[i]] << offs[i]
                j[i] += 1
                ask = asks.get(m)
                if ask is None:
                    asks[m] = [lanes[i], f]
                else:
                    ask[0] |= lanes[i]
                    ask[1] |= f
            active = still
            for m, (mask, f) in asks.items():
                mask &= alive
                if mask:
                    rows.ask(m, mask, f & mask)
            if execs:
                alive &= ~(out[leaf] & execs)
                for i in executing:
                    li = ((alive >> offs[i]) & full).bit_count()
                    live[i] = li
                    if li:
                        fa[i] += li
                    else:
                        done[i] = RolloutTotals(k, qc[i], 0, fa[i], ts[i])
                        active.remove(i)
            finished = done[base] if base is not None else None
            if finished is not None and stop_at == math.inf:
                stop_at = finished.value(task_weight, aw) - TIE_MARGIN
            if stop_at < math.inf:
                for i in [i for i in active if (qc[i] + aw * fa[i]) / k >= stop_at]:
                    done[i] = RolloutTotals(k, qc[i], 0, fa[i], ts[i], complete=False)
                    active.remove(i)
        return _every(done)

    def play_topo_qte(
        self,
        gen: BaseActions,
        start: RolloutStart,
        firsts: Sequence[int | None],
        base: int | None = None,
        task_weight: float = 0.0,
        attempt_weight: float = 0.0,
    ) -> list[RolloutTotals]:
        """:meth:`play_many` of ``gen``'s TopoQuery + Query-then-Execute actions after
        each of ``firsts`` (:class:`TopoQte`), without the generators.

        Why it is faster: a run's future depends only on its state (answered
        modules, next action, executions, queries so far) and the time, which every
        run shares; runs that reach the same state go on as one cohort (soon after
        the first actions most candidates are in two or three cohorts), whose
        action and flips are computed once. Per candidate remain its sums: Query
        Cost (added query by query, in :meth:`play`'s order), Failed Attempts and
        timesteps (integers, added when its live worlds change)."""
        k, full, flips = self.worlds, self.full, self.flips
        c = len(firsts)
        rows = CopyRows(self, c)
        out, leaf = rows.out, self.model.n - 1
        offs = [k * i for i in range(c)]
        alive = full * rows.rep
        live = [k] * c
        qc = [0.0] * c
        fa = [0] * c
        ts = [0] * c
        since = [0] * c  # the first step whose live worlds are not yet in ts
        done: list[RolloutTotals | None] = [None] * c
        asked = mask_bits(start.asked)
        cohorts = [
            _Cohort(TopoQte(gen, start, f, asked), [i], 1 << offs[i], full << offs[i])
            for i, f in enumerate(firsts)
        ]
        stop_at = math.inf
        aw = attempt_weight
        workload = gen.workload
        s = 0  # steps played
        while cohorts:
            asks: dict[int, list[int]] = {}  # module -> [worlds asking it, their flips]
            execs = 0
            executing = []
            ended = []
            for co in cohorts:
                m, cost, end = co.run.step()
                if end:
                    ended.append(co)
                if m == EXECUTE:
                    execs |= co.lanes
                    executing.append(co)
                    continue
                for i in co.members:
                    qc[i] += cost * live[i]
                f = flips[m][co.queries] * co.rep  # the row in every member's copy
                co.queries += 1
                ask = asks.get(m)
                if ask is None:
                    asks[m] = [co.lanes, f]
                else:
                    ask[0] |= co.lanes
                    ask[1] |= f
            for m, (mask, f) in asks.items():
                mask &= alive
                if mask:
                    rows.ask(m, mask, f & mask)
            if execs:
                dead = alive & out[leaf] & execs
                alive ^= dead
                for co in executing:
                    members = co.members
                    if dead & co.lanes:
                        members = []
                        for i in co.members:
                            li = ((alive >> offs[i]) & full).bit_count()
                            if li != live[i]:
                                ts[i] += live[i] * (s + 1 - since[i])
                                since[i] = s + 1
                                live[i] = li
                                if not li:
                                    done[i] = RolloutTotals(k, qc[i], 0, fa[i], ts[i])
                                    co.lanes ^= full << offs[i]
                                    co.rep ^= 1 << offs[i]
                                    continue
                            members.append(i)
                        co.members = members
                    for i in members:
                        fa[i] += live[i]
            s += 1
            for co in ended:
                for i in co.members:
                    ts[i] += live[i] * (s - since[i])
                    done[i] = RolloutTotals(k, qc[i], live[i], fa[i], ts[i])
                co.members = []
            finished = done[base] if base is not None else None
            if finished is not None and stop_at == math.inf:
                stop_at = finished.value(task_weight, aw) - TIE_MARGIN
            if stop_at < math.inf:
                for co in cohorts:
                    members = []
                    for i in co.members:
                        if (qc[i] + aw * fa[i]) / k >= stop_at:
                            ts[i] += live[i] * (s - since[i])
                            done[i] = RolloutTotals(k, qc[i], 0, fa[i], ts[i], complete=False)
                            co.lanes ^= full << offs[i]
                            co.rep ^= 1 << offs[i]
                        else:
                            members.append(i)
                    co.members = members
            cohorts = [co for co in cohorts if co.members]
            if len({co.run.asked for co in cohorts}) < len(cohorts):  # some may merge
                merged: dict[tuple[object, ...], _Cohort] = {}
                for co in cohorts:
                    run = co.run
                    times = () if workload is None else tuple(run.query_times)
                    key = (run.asked, run.next, run.executions, co.queries, times)
                    other = merged.get(key)
                    if other is None:
                        merged[key] = co
                    else:
                        other.members += co.members
                        other.lanes |= co.lanes
                        other.rep |= co.rep
                cohorts = list(merged.values())
        return _every(done)


def _every(done: Sequence[RolloutTotals | None]) -> list[RolloutTotals]:
    """Every candidate's totals (each must be done by now)."""
    out = [t for t in done if t is not None]
    if len(out) != len(done):
        raise RuntimeError("a rollout ended before one of its candidates was done")
    return out


class CopyRows:
    """The module outputs in C copies of the K sampled worlds, copy i in bits
    iK..iK+K-1 of wide rows, and what an answer changes in them.

    ``cached[d]``: the bits where d's answer is in effect (its output there is the
    answer); elsewhere ``out[d]`` is d's gate on its parents' outputs where d is
    correct, and false where it is faulty. Bits are independent: the worlds an answer
    does not reach (already succeeded, or their candidate done) are left stale, and
    nothing reads them again."""

    __slots__ = ("anywhere", "cached", "model", "notz", "out", "pend", "rep")

    def __init__(self, worlds: WorldBits, copies: int) -> None:
        n = worlds.model.n
        self.rep = sum(1 << (worlds.worlds * i) for i in range(copies))
        """Bit 0 of every copy: a K-bit row times this is that row in every copy."""
        self.model = worlds.model
        self.out = [r * self.rep for r in worlds.out]
        self.notz = [r * self.rep for r in worlds.notz]
        everywhere = worlds.full * self.rep
        self.cached = [everywhere if (worlds.cached >> d) & 1 else 0 for d in range(n)]
        self.anywhere = worlds.cached
        """Bit set of the modules whose answer is in effect somewhere."""
        self.pend = [0] * n

    def ask(self, m: int, mask: int, flip: int) -> None:
        """Module ``m`` answered in the worlds ``mask``: the true output given its
        inputs (:func:`~modularhil.graph.gate_value`'s rule, inline), wrong where
        ``flip`` (within ``mask``) is set.

        The answer drops the answers in effect below ``m`` (in ``mask``), and only
        what changed propagates, lowest topological index first: ``pend[d]`` holds the
        worlds where an input of d changed (or its answer was dropped), and only those
        bits of d are recomputed. Every module reached is below ``m``, so no answer
        is in effect there any more."""
        model = self.model
        kind, parents, kids, children = model.kind, model.deep_first, model.kids, model.children
        out, notz, cached, pend = self.out, self.notz, self.cached, self.pend
        g = kind[m]
        if g == AND_GATE:
            g = mask
            for p in parents[m]:
                g &= out[p]
                if not g:
                    break
        elif g == TRUE_GATE:
            g = mask
        else:
            g = 0
            for p in parents[m]:
                g |= out[p]
            g &= mask
        answer = g ^ flip
        todo = 0
        anywhere = self.anywhere
        drop = anywhere & model.down[m]
        while drop:
            low = drop & -drop
            drop ^= low
            d = low.bit_length() - 1
            dm = cached[d] & mask
            if dm:
                cached[d] ^= dm
                pend[d] |= dm
                todo |= low
                if not cached[d]:
                    anywhere ^= low
        cached[m] |= mask
        self.anywhere = anywhere | (1 << m)
        ch = (answer ^ out[m]) & mask
        if ch:
            out[m] ^= ch
            for d in kids[m]:
                pend[d] |= ch
            todo |= children[m]
        while todo:
            low = todo & -todo
            todo ^= low
            d = low.bit_length() - 1
            delta = pend[d]
            pend[d] = 0
            g = kind[d]
            if g == AND_GATE:
                acc = delta & notz[d]
                if acc:
                    for p in parents[d]:
                        acc &= out[p]
                        if not acc:
                            break
            elif g == TRUE_GATE:
                acc = delta & notz[d]
            else:
                acc = 0
                for p in parents[d]:
                    acc |= out[p]
                acc &= delta & notz[d]
            ch = (out[d] ^ acc) & delta  # d's new value is acc on delta, the old one elsewhere
            if ch:
                out[d] ^= ch
                for e in kids[d]:
                    pend[e] |= ch
                todo |= children[d]


class _Cohort:
    """Runs of the base in one state: the candidates' indices and the bits of their
    copies of the worlds."""

    __slots__ = ("lanes", "members", "queries", "rep", "run")

    def __init__(self, run: TopoQte, members: list[int], rep: int, lanes: int) -> None:
        self.run = run
        self.members = members
        self.rep = rep
        """Bit 0 of each member's copy."""
        self.lanes = lanes
        self.queries = 0


class TopoQte:
    """TopoQuery + Query-then-Execute from a start, in closed form on a bit set of the
    answered modules: ``first``, then an execution after every query and, before
    each execution but the first after a query, a query of the first unanswered
    module in topological order (none when every module is answered). An answer
    drops its descendants' answers; the horizon ends the sequence after any action,
    the execution cap after an execution. (What :meth:`BaseActions.actions` does for
    this base, the selector and the view left out: none of it reads the rest.) The
    rest of the sequence depends only on the answered modules, the next action, the
    executions, the time and, under a workload, the query times."""

    __slots__ = ("asked", "executions", "gen", "next", "query_times", "t")

    def __init__(
        self, gen: BaseActions, start: RolloutStart, first: int | None, asked: int | None = None
    ) -> None:
        self.gen = gen
        self.asked = mask_bits(start.asked) if asked is None else asked
        """Bit set of the answered modules (``start.asked``'s, if not given)."""
        self.next = first
        self.t = start.t
        self.executions = start.executions
        self.query_times = list(start.query_times)

    def step(self) -> tuple[int, float, bool]:
        """Take the next action: (module or :data:`EXECUTE`, its cost, whether the
        sequence ends with it)."""
        gen, m, t = self.gen, self.next, self.t
        self.t = t + 1
        if m is not None:
            w = gen.workload
            cost = gen._cost_list[m]
            if w is not None:
                cost = float(cost * w.multiplier(t, self.query_times))
            self.asked = (self.asked & ~gen.model.down[m]) | (1 << m)
            self.query_times.append(t)
            self.next = None
            return m, cost, t + 1 >= gen.horizon
        self.executions += 1
        free = ~self.asked & gen.modules
        self.next = (free & -free).bit_length() - 1 if free else None
        cap = gen.max_executions
        return EXECUTE, 0.0, t + 1 >= gen.horizon or (cap is not None and self.executions >= cap)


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
        self._cost_list: list[float] = self.costs.tolist()
        self.modules = (1 << model.n) - 1
        """Bit set of every module."""
        b = base
        self.closed_form = (
            isinstance(b, SelectThenAsk)
            and type(b.selector) is TopoQuery
            and type(b.algorithm) is QueryThenExecute
        )
        """Whether the base is TopoQuery + Query-then-Execute, whose actions
        :class:`TopoQte` gives without the selector."""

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

    def topo_qte(self, start: RolloutStart, first: int | None) -> Iterator[tuple[int, float]]:
        """What :meth:`actions` yields for the base TopoQuery + Query-then-Execute
        (:attr:`closed_form`), by :class:`TopoQte`."""
        run = TopoQte(self, start, first)
        while True:
            m, cost, end = run.step()
            yield m, cost
            if end:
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
    costs (a :class:`~modularhil.sim.episode.HistoryWorkload`), None for static costs;
    ``prune``: abandon a candidate once it cannot be taken (branch and bound: the same
    decisions, but :attr:`RolloutDecision.values` holds lower bounds for the abandoned
    ones, :attr:`RolloutDecision.pruned`); ``fast``: every candidate played at once,
    by the base's closed form where it has one (:meth:`WorldBits.play_topo_qte`,
    else :meth:`WorldBits.play_many`), rather than one after another along the
    generic :meth:`BaseActions.actions`. ``fast=False, prune=False`` is the reference
    path: the same decisions, every value exact.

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
        prune: bool = True,
        fast: bool = True,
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
        self.prune = bool(prune)
        self.fast = bool(fast)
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
        keys = sorted(value_rows)
        sampled = _bits_at(notz_rows + [value_rows[m] for m in keys], width, idx)  # one pass
        notz = sampled[: len(notz_rows)]
        cache = dict(zip(keys, sampled[len(notz_rows) :], strict=True))
        flips = noise_flips(model.expert, rng.random((k, max(1, gen.horizon - view.t))))
        worlds = WorldBits(model, notz, cache, flips, k)
        base = gen.choice(start)
        fault = 1.0 - view.confidence
        fl, asked = fault.tolist(), view.asked.tolist()
        order = np.argsort(-fault, kind="stable").tolist()
        top = [i for i in order if not asked[i] and fl[i] > 0.0][: self.candidates]
        cands: list[int | None] = []
        for c in (None, base, *top):
            if c not in cands:
                cands.append(c)
        tw, aw = self.task_weight, self.attempt_weight
        base_i = best_i = cands.index(base)
        bound = base_i if self.prune else None
        if self.fast:
            if gen.closed_form:
                totals = worlds.play_topo_qte(gen, start, cands, bound, tw, aw)
            else:
                seqs = [gen.actions(start, c) for c in cands]
                totals = worlds.play_many(seqs, bound, tw, aw)
        else:  # the reference: the base first, then each candidate bounded by the best
            totals = [worlds.play(gen.actions(start, base))] * len(cands)
            best = totals[base_i].value(tw, aw)
            for i, c in enumerate(cands):
                if i != base_i:
                    stop_at = best - TIE_MARGIN if self.prune else math.inf
                    totals[i] = worlds.play(gen.actions(start, c), stop_at, aw)
                    if totals[i].complete and totals[i].value(tw, aw) < best - TIE_MARGIN:
                        best = totals[i].value(tw, aw)
        # Every candidate in order, replacing the best only when lower by more than the
        # margin (ties: the earlier best); an abandoned candidate could not have.
        best = totals[base_i].value(tw, aw)
        for i, tot in enumerate(totals):
            if tot.complete and tot.value(tw, aw) < best - TIE_MARGIN:
                best_i, best = i, tot.value(tw, aw)
        values = tuple(tot.value(tw, aw) for tot in totals)
        return RolloutDecision(tuple(cands), values, base, cands[best_i], tuple(totals))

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
