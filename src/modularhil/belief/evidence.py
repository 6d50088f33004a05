"""What a robot observes during an episode, and its likelihood under the logic-gate world.

The world model (docs/semantics.md#synthetic-world): every non-state module i is faulty
independently with probability 1 - c_i, fixed for the episode; ``state`` is True; a correct module
outputs its gate of its parents' current outputs, a faulty one False; an answered
module outputs its cached answer. An expert answer for m is the gate of m's parents'
outputs at that moment, flipped with probability 1 - c_expert(m).

Evidence is what the world showed: each answer's value and whether it differed from
the module's own output at that moment (:class:`Answered`), and each execution's
outcome (:class:`Executed`), each with the answers in effect then; never the hidden
fault vector. The replay here (and :class:`~modularhil.belief.exact.ExactBelief` and
:class:`~modularhil.belief.sampled.SampledBelief`, built on it) reads an answer's value
as known, True being the task-correct value: that is the ``answers-reveal-inputs``
observation model (docs/semantics.md#observation-models), in which an answer tells
whether the module's inputs were right. A real robot sees only whether an answer
changed the module's output (``changed-only``);
:class:`~modularhil.belief.filtered.FilteredBelief` handles that model, keeping each
answer's value latent.

:class:`PackedWorld` evaluates the gates for many fault vectors at once: a set of
fault vectors is stored one row per module, one bit per vector (bit p of row i says
whether vector p has module i faulty), so a gate over P vectors is one ``&`` or ``|``
per parent. The rows are Python integers: at 2048 vectors (32 uint64 words) numpy's
per-call overhead (a few µs per call, several calls per topological level: 1.1 ms for
one pass over a 100-module graph, measured) dwarfs the bit operations, while an
integer ``&`` over 2048 bits costs well under a µs (0.16 ms for the same pass). The
beliefs convert to numpy for vector work (:func:`rows_to_bool`, :func:`bool_to_rows`;
:func:`rows_to_words` gives the uint64 words, as ``SampledBelief.packed`` shows them).
Only what an item reads is evaluated: the cone of uncached modules above its target,
and in all-AND regions one ``&`` per module of that cone instead of one per edge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from modularhil.answers import record_answer
from modularhil.belief.posterior import posterior_view
from modularhil.graph import ModuleGraph, gate_value
from modularhil.view import SelectionView

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class InconsistentEvidenceError(ValueError):
    """The evidence has probability 0 under the world model; the message names the item."""


def _read_only(cache: Mapping[int, bool], what: str) -> Mapping[int, bool]:
    return MappingProxyType(_check_cache(cache, what))


def _check_cache(cache: Mapping[int, bool], what: str) -> dict[int, bool]:
    out: dict[int, bool] = {}
    for k, v in dict(cache).items():
        if isinstance(k, bool) or not isinstance(k, int | np.integer):
            raise ValueError(f"{what}: cache key {k!r} is not a module index")
        if not isinstance(v, bool | np.bool_):
            raise ValueError(f"{what}: cached answer for module {k} must be a bool, got {v!r}")
        out[int(k)] = bool(v)
    return out


def _item_repr(item: Answered | Executed) -> str:
    parts = []
    for name in item.__dataclass_fields__:
        v = getattr(item, name)
        parts.append(f"{name}={dict(v) if isinstance(v, Mapping) else v!r}")
    return f"{type(item).__name__}({', '.join(parts)})"


@dataclass(frozen=True, eq=True)
class Answered:
    """An expert answer for ``module`` (topological index).

    ``value`` is the expert's answer, ``differed`` whether it differed from the
    module's own output at that moment (the robot sees both, not which is right),
    ``cache`` the answers in effect just before this answer (index -> value; stored
    read-only, since the beliefs keep the items).
    """

    module: int
    value: bool
    differed: bool
    cache: Mapping[int, bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.module, bool) or not isinstance(self.module, int | np.integer):
            raise ValueError(f"Answered.module must be a module index, got {self.module!r}")
        object.__setattr__(self, "module", int(self.module))
        for name in ("value", "differed"):
            v = getattr(self, name)
            if not isinstance(v, bool | np.bool_):
                raise ValueError(f"Answered.{name} must be a bool, got {v!r}")
            object.__setattr__(self, name, bool(v))
        object.__setattr__(self, "cache", _read_only(self.cache, "Answered"))

    def key(self) -> tuple[object, ...]:
        """Identifies items with the same likelihood (used to merge repeats)."""
        return ("a", self.module, self.value, self.differed, tuple(sorted(self.cache.items())))

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        return _item_repr(self)


@dataclass(frozen=True, eq=True)
class Executed:
    """An execution's outcome with the answers in effect at that moment (read-only)."""

    success: bool
    cache: Mapping[int, bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.success, bool | np.bool_):
            raise ValueError(f"Executed.success must be a bool, got {self.success!r}")
        object.__setattr__(self, "success", bool(self.success))
        object.__setattr__(self, "cache", _read_only(self.cache, "Executed"))

    def key(self) -> tuple[object, ...]:
        """Identifies items with the same likelihood (used to merge repeats)."""
        return ("x", self.success, tuple(sorted(self.cache.items())))

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        return _item_repr(self)


Evidence = Answered | Executed
"""One evidence item."""


def cache_after(graph: ModuleGraph, item: Evidence) -> dict[int, bool]:
    """The answers in effect after ``item`` (a new answer invalidates its descendants',
    by :func:`~modularhil.answers.record_answer`)."""
    if isinstance(item, Executed):
        return dict(item.cache)
    out = _without_answers_below(graph, item.cache, item.module)
    out[item.module] = item.value
    return out


def _without_answers_below(
    graph: ModuleGraph, cache: Mapping[int, bool], module: int
) -> dict[int, bool]:
    """``cache`` less the answers that a new answer for ``module`` invalidates
    (:func:`~modularhil.answers.record_answer`: every answer among its descendants)."""
    if not cache:
        return {}
    answered = np.zeros(len(graph.order), dtype=bool)
    answered[list(cache)] = True
    dropped = set(record_answer(module, graph.descendant_indices(module), answered))
    return {k: v for k, v in cache.items() if k not in dropped}


# ---- bit rows <-> numpy --------------------------------------------------------------


def rows_to_bool(rows: Sequence[int], width: int) -> BoolArray:
    """Bit rows (Python ints) as a (len(rows), width) boolean matrix."""
    nbytes = max(1, (width + 7) // 8)
    buf = b"".join(r.to_bytes(nbytes, "little") for r in rows)
    raw = np.frombuffer(buf, dtype=np.uint8).reshape(len(rows), nbytes)
    bits: BoolArray = np.unpackbits(raw, axis=1, count=width, bitorder="little").astype(bool)
    return bits


def row_to_bool(row: int, width: int) -> BoolArray:
    """One bit row as a boolean vector of length ``width``."""
    raw = np.frombuffer(row.to_bytes(max(1, (width + 7) // 8), "little"), dtype=np.uint8)
    bits: BoolArray = np.unpackbits(raw, count=width, bitorder="little").astype(bool)
    return bits


def bool_to_rows(matrix: BoolArray) -> list[int]:
    """A (rows, width) boolean matrix as bit rows (bit p of row i = matrix[i, p])."""
    packed = np.packbits(np.asarray(matrix, dtype=bool), axis=1, bitorder="little")
    return [int.from_bytes(r.tobytes(), "little") for r in packed]


def rows_to_words(rows: Sequence[int], width: int) -> npt.NDArray[np.uint64]:
    """Bit rows as a (len(rows), ceil(width / 64)) little-endian uint64 array."""
    words = max(1, (width + 63) // 64)
    buf = b"".join(r.to_bytes(8 * words, "little") for r in rows)
    return np.frombuffer(buf, dtype="<u8").reshape(len(rows), words).astype(np.uint64)


def words_to_rows(words: npt.NDArray[np.uint64]) -> list[int]:
    """The inverse of :func:`rows_to_words`."""
    w = np.ascontiguousarray(words, dtype="<u8")
    return [int.from_bytes(r.tobytes(), "little") for r in w]


# ---- the packed world -----------------------------------------------------------------


def _unit_array(values: object, n: int, what: str) -> FloatArray:
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{what} must have one value per module ({n}), got shape {arr.shape}")
    if np.any(~((arr >= 0.0) & (arr <= 1.0))):
        raise ValueError(f"{what} must be in [0, 1] (and not NaN)")
    return arr


Plan = tuple[tuple[int, int], ...]
"""Modules to (re)compute in order, each with -1 (evaluate its gate) or its cached 0/1."""

STEP_MEMO = 4096
"""How many compiled execution steps a world keeps (cleared when full)."""


@dataclass(frozen=True, slots=True)
class Step:
    """How to get the value one item's likelihood reads (the action's output for an
    execution, the answered module's gate for an answer).

    ``plan`` computes module outputs first. If ``cone`` is not None the value is the
    AND of "correct" over ``cone`` (or 0 if ``blocked``): in a region of AND gates a
    module's output is True iff every uncached module above it is correct and every
    cached answer bounding them is True, one operation per module instead of one per
    edge (the plan is then empty).
    """

    plan: Plan
    cone: tuple[int, ...] | None = None
    blocked: bool = False

    def cone_row(self, notz: Sequence[int], full: int) -> int:
        """The value of a ``cone`` step: the AND of "correct" over the cone (0 if
        ``blocked``)."""
        if self.blocked:
            return 0
        v = full
        for j in self.cone or ():
            v &= notz[j]
        return v


def _cache_bits(cache: Mapping[int, bool]) -> tuple[int, int]:
    """(bit set of modules cached True, bit set of modules cached False)."""
    t = f = 0
    for k, v in cache.items():
        if v:
            t |= 1 << k
        else:
            f |= 1 << k
    return t, f


def _members(bits: int) -> list[int]:
    """The indices of the set bits, ascending."""
    out = []
    while bits:
        low = bits & -bits
        out.append(low.bit_length() - 1)
        bits ^= low
    return out


def _dominates(x: tuple[int, int], y: tuple[int, int]) -> bool:
    """Whether every output under cache ``x`` is >= its output under ``y`` for every fault
    vector: rank each module cached False < uncached < cached True; x must rank every
    module at least as high as y (outputs are monotone in their inputs)."""
    return not (y[0] & ~x[0]) and not (x[1] & ~y[1])


class EvidenceLog:
    """The evidence as replayed for likelihoods.

    Repeats are merged (an item seen k times counts k times). An execution implied by
    another is dropped: outputs only grow when a cached answer rises (False < the
    module's own output < True), so a failure under answers that rank every module at
    least as high implies the failure under the lower ones, and a success implies the
    success under higher ones; the likelihood is unchanged and a Query-then-Execute
    loop replays one failure, not one per round. Each kept item carries a
    :class:`Step` whose plan only recomputes the modules its value reads (the cone of
    uncached modules above its target, bounded by cached answers) that are not still
    valid from earlier items (an output stays valid until a cached answer at or above
    it changes).
    """

    def __init__(self, world: PackedWorld) -> None:
        self.world = world
        self.items: list[Evidence] = []
        self.counts: list[int] = []
        self.steps: list[Step] = []
        self._keys: list[tuple[object, ...]] = []
        self._bits: list[tuple[bool, tuple[int, int]] | None] = []  # executions: outcome, cache
        self._before: list[tuple[int, Mapping[int, bool]]] = []  # replay state before each
        self._where: dict[tuple[object, ...], int] = {}
        self._valid = 0  # bit set of modules whose output row is valid after the last plan
        self._cache: Mapping[int, bool] = {}
        self.replayed: Replay | None = None  # PackedWorld.replay's memo, reset by add

    def __len__(self) -> int:
        return len(self.items)

    def copy(self) -> EvidenceLog:
        new = EvidenceLog(self.world)
        new.items, new.counts, new.steps = list(self.items), list(self.counts), list(self.steps)
        new._keys, new._bits, new._before = list(self._keys), list(self._bits), list(self._before)
        new._where = dict(self._where)
        new._valid, new._cache = self._valid, self._cache
        return new

    def add(self, item: Evidence) -> Step:
        """Add ``item`` to the log; returns its step computed from scratch (for
        evaluating it on fresh fault vectors)."""
        self.replayed = None
        key = item.key()
        fresh = self.world.compile(item)
        pos = self._where.get(key)
        if pos is not None:
            self.counts[pos] += 1
            return fresh
        if isinstance(item, Executed):
            bits = _cache_bits(item.cache)
            drop: list[int] = []
            for i, entry in enumerate(self._bits):
                if entry is None or entry[0] != item.success:
                    continue
                other = entry[1]
                hi, lo = (other, bits) if not item.success else (bits, other)
                if _dominates(hi, lo):  # the earlier execution implies this one
                    return fresh
                if _dominates(lo, hi):  # this one implies the earlier one
                    drop.append(i)
            if drop:
                self._rebuild(drop)
        self._append(item, 1, key, fresh)
        return fresh

    def _append(self, item: Evidence, count: int, key: tuple[object, ...], step: Step) -> None:
        w = self.world
        self._before.append((self._valid, self._cache))
        valid = self._valid
        for k in self._cache.keys() | item.cache.keys():
            if self._cache.get(k) != item.cache.get(k):
                valid &= ~w.down[k]
        if step.cone is None:
            plan = tuple(s for s in step.plan if not (valid >> s[0]) & 1)
            for i, _ in step.plan:
                valid |= 1 << i
            step = Step(plan)
        self._where[key] = len(self.items)
        self.items.append(item)
        self.counts.append(count)
        self.steps.append(step)
        self._keys.append(key)
        self._bits.append(
            (item.success, _cache_bits(item.cache)) if isinstance(item, Executed) else None
        )
        self._valid, self._cache = valid, item.cache

    def _rebuild(self, drop: list[int]) -> None:
        """Remove the items at ``drop``; recompile the plans of the items after them."""
        start = min(drop)
        gone = set(drop)
        tail = [
            (self.items[i], self.counts[i], self._keys[i])
            for i in range(start, len(self.items))
            if i not in gone
        ]
        for i in drop:
            del self._where[self._keys[i]]
        self._valid, self._cache = self._before[start]
        for lst in (self.items, self.counts, self.steps, self._keys, self._bits, self._before):
            del lst[start:]
        for it, count, key in tail:
            self._append(it, count, key, self.world.compile(it))


Term = tuple[tuple[int, ...] | None, bool, Plan, int, bool, bool, int]
"""One item of a :class:`Replay` read row by row: (AND cone or None, blocked, plan,
answered module or -1, own sense, agree sense, expert mode: 1 sure, 0 always wrong, -1
noisy, -2 noisy with its deterministic part already in the clauses), as
:meth:`PackedWorld.replay` builds it."""


@dataclass(frozen=True, slots=True)
class Replay:
    """An evidence log flattened for :meth:`PackedWorld.loglik`, which the Metropolis
    steps call many times per log.

    In a region of AND gates a value is True iff every module of a set (its cone) is
    correct, so each deterministic fact of an item says either "every module of this
    set is correct" (a success; a True own output) or "some module of this set is
    faulty" (a failure; a False own output). The conjunction of all the facts is one
    AND over the union of the first kind (``correct``) and, for each fact of the second
    kind, the set less those modules (``clauses``; a single module left is ``faulty``):
    the same bits in far fewer operations. What remains (items with OR gates, the noise
    terms of noisy answers) is read item by item in order (``terms``); the noise factors
    do not depend on the vectors."""

    correct: tuple[int, ...]  # modules every consistent vector has correct
    faulty: tuple[int, ...]  # modules every consistent vector has faulty
    clauses: tuple[tuple[int, ...], ...]  # sets with a fault in every consistent vector
    never: bool  # no vector is consistent (an empty clause, a blocked success)
    terms: tuple[Term, ...]
    gain: tuple[float, ...]  # per noisy answer: log c - log(1 - c), times its count
    base: float  # sum of count * log(1 - c): the log-likelihood if no answer agreed
    reads: tuple[int, ...]  # the modules whose rows loglik reads


@dataclass(frozen=True, slots=True)
class Constraint:
    """A deterministic fact one evidence item states: ``kind`` of ``module`` must be ``value``.

    kind "out": the action's output under the item's cache (executions);
    "own": the module's own policy output (its gate if correct, False if faulty);
    "gate": its gate of its parents' outputs (the noise-free expert answer).
    """

    kind: str
    module: int
    value: bool


class PackedWorld:
    """The logic-gate world of one graph, evaluated over many fault vectors at once.

    ``prior`` are the prior confidences (probability a module is correct) and
    ``expert`` the expert confidences, both in topological order. Rows: ``notz[i]``
    has bit p set iff vector p has module i correct; ``full`` has every bit set.
    """

    def __init__(
        self,
        graph: ModuleGraph,
        prior: npt.ArrayLike | None = None,
        expert: npt.ArrayLike | None = None,
    ) -> None:
        n = len(graph.order)
        self.graph = graph
        self.n = n
        self.prior_confidence = _unit_array(
            graph.prior_confidence if prior is None else prior, n, "prior"
        )
        self.fault_prior: FloatArray = 1.0 - self.prior_confidence
        self.expert = _unit_array(
            graph.expert_confidences if expert is None else expert, n, "expert"
        )
        self.parents: list[tuple[int, ...]] = [graph.parent_indices(i) for i in range(n)]
        self.is_and: list[bool] = [bool(x) for x in graph.is_and]
        self.takes_state: list[bool] = [graph.takes_state(i) for i in range(n)]
        self.leaf = n - 1  # the only leaf is last in topological order
        down = [1 << i for i in range(n)]
        for i in reversed(range(n)):
            for p in self.parents[i]:
                down[p] |= down[i]
        self.down = down  # bit set of i and its descendants
        self._parent_mask = [sum(1 << p for p in ps) for ps in self.parents]
        self._not_and = sum(1 << i for i in range(n) if not self.is_and[i])
        self._log_c = [math.log(c) if c > 0 else -math.inf for c in self.expert]
        self._log_1mc = [math.log1p(-c) if c < 1 else -math.inf for c in self.expert]
        # the same caches recur all episode long (every decision asks about each module
        # under the answers then in effect): compile each execution's step once
        self._leaf_steps: dict[tuple[int, int], Step] = {}
        self._down_plans: dict[int, Plan] = {}

    def check(self, item: Evidence) -> None:
        """Reject items that name modules the graph does not have."""
        if not isinstance(item, Answered | Executed):
            raise TypeError(f"not an evidence item: {item!r}")
        if isinstance(item, Answered) and not 0 <= item.module < self.n:
            raise ValueError(f"{item!r}: module index out of range 0..{self.n - 1}")
        for k in item.cache:
            if not 0 <= k < self.n:
                raise ValueError(f"{item!r}: cached module {k} out of range 0..{self.n - 1}")

    # ---- gates -----------------------------------------------------------------------
    def plan(self, cache: Mapping[int, bool]) -> Plan:
        """Every module in topological order, cached ones as constants."""
        return tuple((i, -1 if i not in cache else int(cache[i])) for i in range(self.n))

    def compile(self, item: Evidence) -> Step:
        """The step computing just what ``item``'s likelihood reads: the action (an
        execution) or the answered module's parents, the uncached modules above them,
        and the cached answers that bound them."""
        if isinstance(item, Executed):
            return self.leaf_step(item.cache)
        m = item.module
        return self._compile(_cache_bits(item.cache), self._parent_mask[m], self.is_and[m])

    def leaf_step(self, cache: Mapping[int, bool]) -> Step:
        """:meth:`compile` of an execution under ``cache`` (memoised: steps are immutable
        and depend on the cache only)."""
        return self.leaf_step_bits(_cache_bits(cache))

    def leaf_step_bits(self, bits: tuple[int, int]) -> Step:
        """:meth:`leaf_step` of the cache with these bits (modules cached True, False)."""
        step = self._leaf_steps.get(bits)
        if step is None:
            if len(self._leaf_steps) >= STEP_MEMO:
                self._leaf_steps.clear()
            leaf = self.leaf
            uncached = not ((bits[0] | bits[1]) >> leaf) & 1
            step = self._compile(bits, 1 << leaf, self.is_and[leaf] and uncached)
            self._leaf_steps[bits] = step
        return step

    def down_plan(self, module: int) -> Plan:
        """``module`` and its descendants in topological order, every one evaluated."""
        plan = self._down_plans.get(module)
        if plan is None:
            d = self.down[module]
            plan = tuple((i, -1) for i in range(module, self.n) if (d >> i) & 1)
            self._down_plans[module] = plan
        return plan

    def _compile(self, bits: tuple[int, int], todo: int, and_target: bool) -> Step:
        """The step reading the modules in ``todo`` under the cache with ``bits``."""
        true, false = bits
        cached = true | false
        parent_mask = self._parent_mask
        seen = 0
        while todo:  # highest index first: every parent comes later, each module once
            i = todo.bit_length() - 1
            bit = 1 << i
            todo ^= bit
            seen |= bit
            if not cached & bit:
                todo |= parent_mask[i] & ~seen
        cone = seen & ~cached
        if and_target and not cone & self._not_and:
            return Step((), tuple(_members(cone)), bool(seen & false))
        return Step(
            tuple((i, (true >> i) & 1 if (cached >> i) & 1 else -1) for i in _members(seen))
        )

    def run(self, out: list[int], notz: Sequence[int], full: int, plan: Plan) -> None:
        """Apply ``plan`` to the output rows ``out``."""
        parents, is_and, state = self.parents, self.is_and, self.takes_state
        for i, c in plan:
            if c >= 0:
                out[i] = full if c else 0
            else:
                out[i] = gate_value(is_and[i], state[i], parents[i], out, full) & notz[i]

    def forward(self, notz: Sequence[int], full: int, cache: Mapping[int, bool]) -> list[int]:
        """Every module's output row under ``cache``."""
        out = [0] * self.n
        self.run(out, notz, full, self.plan(cache))
        return out

    def value(
        self, item: Evidence, step: Step, out: list[int], notz: Sequence[int], full: int
    ) -> int:
        """Run ``step`` and return the row ``item`` reads (action output or answer gate)."""
        if step.cone is not None:
            return step.cone_row(notz, full)
        self.run(out, notz, full, step.plan)
        if isinstance(item, Executed):
            return out[self.leaf]
        m = item.module
        return gate_value(self.is_and[m], self.takes_state[m], self.parents[m], out, full)

    def item_value(self, item: Evidence, notz: Sequence[int], full: int) -> int:
        """The row ``item`` reads, computed from scratch."""
        return self.value(item, self.compile(item), [0] * self.n, notz, full)

    # ---- one evidence item -------------------------------------------------------------
    def constraints(self, item: Evidence) -> list[Constraint]:
        """The deterministic facts of ``item`` (a c_expert of 1 or 0 makes the answer one)."""
        if isinstance(item, Executed):
            return [Constraint("out", self.leaf, item.success)]
        m = item.module
        cons = [Constraint("own", m, item.value != item.differed)]
        c = self.expert[m]
        if c == 1.0:
            cons.append(Constraint("gate", m, item.value))
        elif c == 0.0:
            cons.append(Constraint("gate", m, not item.value))
        return cons

    def item_bits(
        self, item: Evidence, value: int, notz: Sequence[int], full: int
    ) -> tuple[int, int | None]:
        """From the row ``item`` reads: (vectors consistent with its deterministic facts,
        vectors whose noise-free answer equals the given one, or None if the answer
        carries no noise factor)."""
        if isinstance(item, Executed):
            return (value if item.success else ~value & full), None
        m = item.module
        own = value & notz[m]
        ok = own if item.value != item.differed else ~own & full
        agree = value if item.value else ~value & full
        c = self.expert[m]
        if c == 1.0:
            return ok & agree, None
        if c == 0.0:
            return ok & ~agree, None
        return ok, agree

    def item_loglik(self, item: Evidence, ok: int, agree: int | None, width: int) -> FloatArray:
        """Per-vector log-likelihood of ``item`` from its bits (-inf where impossible)."""
        okb = row_to_bool(ok, width)
        if agree is None or not isinstance(item, Answered):
            return np.where(okb, 0.0, -np.inf)
        m = item.module
        ll = np.where(row_to_bool(agree, width), self._log_c[m], self._log_1mc[m])
        return np.where(okb, ll, -np.inf)

    def item_factor(self, item: Evidence, ok: int, agree: int | None, width: int) -> FloatArray:
        """Per-vector likelihood of ``item`` (0 where impossible)."""
        okb = row_to_bool(ok, width).astype(np.float64)
        if agree is None or not isinstance(item, Answered):
            return okb
        c = float(self.expert[item.module])
        return okb * np.where(row_to_bool(agree, width), c, 1.0 - c)

    # ---- all evidence --------------------------------------------------------------------
    def replay(self, log: EvidenceLog) -> Replay:
        """``log`` as a :class:`Replay` (memoised on the log until its next item)."""
        if log.replayed is not None:
            return log.replayed
        terms: list[Term] = []
        gain: list[float] = []
        base = 0.0
        correct: set[int] = set()
        clauses: list[tuple[int, ...]] = []
        never = False

        def holds(cone: tuple[int, ...], sense: bool) -> None:
            """The fact "AND over ``cone`` (of correct) is ``sense``"."""
            if sense:
                correct.update(cone)
            else:
                clauses.append(cone)

        for item, count, step in zip(log.items, log.counts, log.steps, strict=True):
            cone = step.cone
            if isinstance(item, Executed):
                # the action's output must be the outcome; no noise
                if cone is None:
                    terms.append((None, False, step.plan, -1, item.success, True, 1))
                elif step.blocked:
                    never |= item.success
                else:
                    holds(cone, item.success)
                continue
            m = item.module
            c = self.expert[m]
            mode = 1 if c == 1.0 else 0 if c == 0.0 else -1  # sure, always wrong, noisy
            own = item.value != item.differed
            if mode < 0:
                gain.append(count * (self._log_c[m] - self._log_1mc[m]))
                base += count * self._log_1mc[m]
            if cone is None:
                terms.append((None, False, step.plan, m, own, item.value, mode))
                continue
            if step.blocked:  # the gate is False: own output False, noise-free answer False
                never |= own or (mode == 1 and item.value) or (mode == 0 and not item.value)
            else:
                holds((*cone, m), own)  # own output = the gate AND module m correct
                if mode >= 0:  # the noise-free answer is (mode 1) or is not the given one
                    holds(cone, item.value == (mode == 1))
            if mode < 0:
                terms.append((cone, step.blocked, (), m, own, item.value, -2))
        # a clause's correct members cannot hold its fault: drop them
        reduced = {tuple(j for j in cl if j not in correct) for cl in clauses}
        # a noise term is only read where the facts hold (elsewhere the log-likelihood is
        # -inf whatever it is, and each vector's sum of noise terms is its own column of
        # the product), where its cone's correct members are correct: drop them too
        terms = [
            (tuple(j for j in t[0] if j not in correct), *t[1:])
            if t[0] is not None and t[6] == -2
            else t
            for t in terms
        ]
        never |= () in reduced
        faulty = sorted({cl[0] for cl in reduced if len(cl) == 1})
        known = set(faulty)
        rest = sorted(cl for cl in reduced if len(cl) > 1 and known.isdisjoint(cl))
        reads = correct | known
        for cl in rest:
            reads.update(cl)
        for cone, _, plan, m, _, _, _ in terms:
            reads.update(cone if cone is not None else (i for i, c in plan if c < 0))
            if m >= 0:
                reads.add(m)
        log.replayed = Replay(
            tuple(sorted(correct)),
            tuple(faulty),
            tuple(rest),
            never,
            tuple(terms),
            tuple(gain),
            base,
            tuple(sorted(reads)),
        )
        return log.replayed

    def loglik(self, notz: Sequence[int], full: int, width: int, log: EvidenceLog) -> FloatArray:
        """Per-vector log-likelihood of all the evidence in ``log`` (-inf where impossible).

        The bits are those of :meth:`value` and :meth:`item_bits` item by item, read
        from the :meth:`replay`: the conjunction of every item's consistent set."""
        rep = self.replay(log)
        if rep.never:
            return np.full(width, -np.inf)
        ok_all = full  # vectors consistent with every item so far
        for j in rep.correct:
            ok_all &= notz[j]
        for j in rep.faulty:
            ok_all &= ~notz[j]
        for clause in rep.clauses:
            if not ok_all:
                break
            every = full
            for j in clause:
                every &= notz[j]
            ok_all &= ~every
        if not ok_all:
            return np.full(width, -np.inf)
        agrees: list[int] = []
        out = [0] * self.n
        leaf, parents, is_and, state = self.leaf, self.parents, self.is_and, self.takes_state
        for cone, blocked, plan, m, own_sense, agree_sense, mode in rep.terms:
            if cone is not None:
                if blocked:
                    v = 0
                else:
                    v = full
                    for j in cone:
                        v &= notz[j]
            else:
                self.run(out, notz, full, plan)
                v = out[leaf] if m < 0 else gate_value(is_and[m], state[m], parents[m], out, full)
            if m < 0:  # an execution: its output is the outcome
                ok_all &= v if own_sense else ~v
                continue
            agree = v if agree_sense else ~v & full  # the noise-free answer is the given one
            if mode == -2:
                agrees.append(agree)
                continue
            own = v & notz[m]
            ok_all &= own if own_sense else ~own
            if mode > 0:
                ok_all &= agree
            elif mode == 0:
                ok_all &= ~agree
            else:
                agrees.append(agree)
        total = np.full(width, rep.base)
        if agrees:
            total += np.asarray(rep.gain) @ rows_to_bool(agrees, width)
        return np.where(row_to_bool(~ok_all & full, width), -np.inf, total)

    def violations(
        self, notz: Sequence[int], full: int, log: EvidenceLog
    ) -> list[tuple[Evidence, Constraint, int]]:
        """Every (item, constraint, vectors violating it) with at least one violation."""
        found: list[tuple[Evidence, Constraint, int]] = []
        out = [0] * self.n
        for item, step in zip(log.items, log.steps, strict=True):
            value = self.value(item, step, out, notz, full)
            for con in self.constraints(item):
                val = value & notz[con.module] if con.kind == "own" else value
                bad = (~val & full) if con.value else val
                if bad:
                    found.append((item, con, bad))
        return found

    def support(self, con: Constraint, cache: Mapping[int, bool]) -> list[int]:
        """Modules whose faults can change the constrained value under ``cache``: the
        uncached modules above it (and the module itself for "own" and "out")."""
        if con.kind == "out" and con.module in cache:
            return []
        start = list(self.parents[con.module])
        seen: set[int] = set() if con.kind == "gate" else {con.module}
        stack = [p for p in start if p not in cache]
        while stack:
            j = stack.pop()
            if j in seen:
                continue
            seen.add(j)
            stack.extend(p for p in self.parents[j] if p not in cache)
        return sorted(seen)


# ---- what both beliefs share ------------------------------------------------------------


def _cone_rows(
    cone: tuple[int, ...],
    ks: list[int],
    mods: list[int],
    notz: Sequence[int],
    full: int,
    fixed: list[int],
    flipped: list[int],
) -> None:
    """For the modules ``mods[k]`` (k in ``ks``) asked under the AND ``cone``: the
    action's output if the answer makes the module output its gate (its own row is
    then all ones: the AND of the rest of the cone) and if it makes it output False
    (0 if it is in the cone), into ``fixed[k]`` and ``flipped[k]``."""
    pos = {j: i for i, j in enumerate(cone)}
    inside = [k for k in ks if mods[k] in pos]
    every = full
    for j in cone:
        every &= notz[j]
    for k in ks:
        if mods[k] not in pos:
            fixed[k] = flipped[k] = every
    if not inside:
        return
    if len(inside) < 3:  # directly: one AND per cone member each
        for k in inside:
            rest, m = full, mods[k]
            for j in cone:
                if j != m:
                    rest &= notz[j]
            fixed[k] = rest
        return
    # the AND of the cone less one member: the prefix before it and the suffix after it
    n = len(cone)
    prefix = [full] * (n + 1)
    for i, j in enumerate(cone):
        prefix[i + 1] = prefix[i] & notz[j]
    suffix = [full] * (n + 1)
    for i in range(n - 1, -1, -1):
        suffix[i] = suffix[i + 1] & notz[cone[i]]
    for k in inside:
        i = pos[mods[k]]
        fixed[k] = prefix[i] & suffix[i + 1]


class BeliefRecord:
    """What every belief over fault vectors shares: its world, the evidence it was given
    (in order), and the evidence-aware option's :class:`~modularhil.evidence_aware.Belief`
    face. Subclasses implement :meth:`update`, :meth:`fault_probability`,
    :meth:`success_probability` and :meth:`answer_validity`."""

    world: PackedWorld
    _evidence: list[Evidence]

    def fault_probability(self) -> FloatArray:
        """Posterior P(module i faulty | evidence), topological order."""
        raise NotImplementedError

    def success_probability(self, cache: Mapping[int, bool] | None = None) -> float:
        raise NotImplementedError

    def answer_validity(self, cache: Mapping[int, bool] | None = None) -> dict[int, float]:
        raise NotImplementedError

    def update(self, item: Evidence) -> None:
        raise NotImplementedError

    @property
    def graph(self) -> ModuleGraph:
        return self.world.graph

    @property
    def evidence(self) -> tuple[Evidence, ...]:
        """The evidence so far, in the order it was given."""
        return tuple(self._evidence)

    def observe(self, evidence: Evidence) -> None:
        """Condition on an answer or an execution outcome (:meth:`update`)."""
        self.update(evidence)

    # the last posterior view: (the evidence list, what it was made from, the view)
    _view_memo: tuple[list[Evidence], tuple[object, ...], SelectionView] | None = None

    def view(self, view: SelectionView) -> SelectionView:
        """:func:`~modularhil.belief.posterior.posterior_view` of ``view``.

        Remembered until the evidence or the view's contents change: a recovery loop
        asks for the view again after a query (should it stop?) and before the next
        one (which module?), with nothing observed in between."""
        ev = self._evidence
        key = (
            len(ev),
            view.t,
            view.names,
            view.asked.tobytes(),
            view.confidence.tobytes(),
            view.cost.tobytes(),
            view.is_and.tobytes(),
            view.expert_confidence.tobytes(),
        )
        memo = self._view_memo
        if memo is not None and memo[0] is ev and memo[1] == key:
            return memo[2]
        out = posterior_view(view, self)
        self._view_memo = (ev, key, out)
        return out

    def success_now(self) -> float:
        """P(executing now succeeds | evidence), with the answers now in effect."""
        return float(self.success_probability())

    def confidence(self) -> FloatArray:
        """Posterior P(module i correct | evidence): the posterior confidence."""
        return 1.0 - self.fault_probability()


class PackedBelief(BeliefRecord):
    """A weighted set of fault vectors stored as bit rows, replayed with known answer
    values (the common part of :class:`ExactBelief` and :class:`SampledBelief`).

    Subclasses set ``world``, ``_notz`` (row i: vectors with module i correct; a new
    list whenever the vectors change, never changed in place), ``_full`` (all
    ``_width`` bits set) and ``_evidence``, and implement :meth:`_weights` and
    :meth:`fault_probability`.
    """

    _notz: list[int]
    _full: int
    _width: int
    # memo of the current cache, keyed by the last evidence item (items are immutable)
    _current_item: Evidence | None = None
    _current: Mapping[int, bool] = MappingProxyType({})
    # memo of every output row under a cache: (the _notz list it was computed from,
    # the cache's bits, the rows)
    _base: tuple[list[int], tuple[int, int], list[int]] | None = None

    def _weights(self) -> FloatArray:
        """Posterior weight of every stored vector (summing to 1)."""
        raise NotImplementedError

    def _uniform(self) -> bool:
        """Whether every weight is exactly 1 / ``_width`` with ``_width`` a power of two:
        then a weighted sum over the set bits of a row is exactly its popcount over
        ``_width`` (every partial sum is a multiple of a power of two), whatever the
        summation order."""
        return False

    def _mass(self, row: int) -> float:
        """Total weight of the vectors whose bit is set in ``row``."""
        if self._uniform():
            return row.bit_count() / self._width
        return float(self._weights()[row_to_bool(row, self._width)].sum())

    def _current_cache(self) -> Mapping[int, bool]:
        """:attr:`current_cache`, memoised (the caller must not change it)."""
        if not self._evidence:
            return MappingProxyType({})
        last = self._evidence[-1]
        if last is not self._current_item:
            self._current = cache_after(self.world.graph, last)
            self._current_item = last
        return self._current

    @property
    def current_cache(self) -> dict[int, bool]:
        """The answers in effect after the last evidence item (none before any)."""
        return dict(self._current_cache())

    def _resolve_cache(self, cache: Mapping[int, bool] | None) -> Mapping[int, bool]:
        """``cache`` checked, or the current one (neither to be changed by the caller)."""
        if cache is None:
            return self._current_cache()
        c = _check_cache(cache, "cache")
        for k in c:
            if not 0 <= k < self.world.n:
                raise ValueError(f"cached module {k} out of range 0..{self.world.n - 1}")
        return c

    def output_probability(self, cache: Mapping[int, bool] | None = None) -> FloatArray:
        """Posterior P(module i's output is True, i.e. right for the task) under ``cache``
        (default: the answers in effect now)."""
        c = self._resolve_cache(cache)
        out = self.world.forward(self._notz, self._full, c)
        p = np.clip(rows_to_bool(out, self._width).astype(np.float64) @ self._weights(), 0, 1)
        for i, row in enumerate(out):  # certain outputs exactly (no rounding in the sum)
            if row == 0 or row == self._full:
                p[i] = 1.0 if row else 0.0
        return p

    def _leaf_row(self, cache: Mapping[int, bool], notz: Sequence[int]) -> int:
        """The action's output row under ``cache`` for the fault rows ``notz``."""
        w, full = self.world, self._full
        step = w.leaf_step(cache)
        if step.cone is not None:
            return step.cone_row(notz, full)
        out = [0] * w.n
        w.run(out, notz, full, step.plan)
        return out[w.leaf]

    def _probability(self, row: int) -> float:
        """The weight of ``row``'s vectors, certain rows exactly."""
        if row == 0 or row == self._full:
            return 1.0 if row else 0.0
        return self._mass(row)

    def success_probability(self, cache: Mapping[int, bool] | None = None) -> float:
        """Posterior probability that executing now, with ``cache`` in effect, succeeds."""
        row = self._leaf_row(self._resolve_cache(cache), self._notz)
        return float(min(1.0, max(0.0, self._probability(row))))

    def _outputs(self, cache: Mapping[int, bool]) -> list[int]:
        """Every module's output row under ``cache`` (memoised while the vectors and the
        cache stay the same; the caller must not change it)."""
        key = _cache_bits(cache)
        memo = self._base
        if memo is not None and memo[0] is self._notz and memo[1] == key:
            return memo[2]
        out = self.world.forward(self._notz, self._full, cache)
        self._base = (self._notz, key, out)
        return out

    def success_if_asked(self, module: int, cache: Mapping[int, bool] | None = None) -> float:
        """Posterior probability that an execution succeeds right after asking ``module``
        (with ``cache`` in effect, default: now), before knowing the answer.

        A noise-free answer makes ``module`` output its gate, exactly as if it were
        correct; a flipped one (probability 1 - c_expert) is counted as a False output,
        which slightly undercounts flips that happen to turn a False gate into True.
        """
        return float(self.success_if_asked_many([module], cache)[0])

    def success_if_asked_many(
        self,
        modules: Sequence[int] | npt.NDArray[np.integer],
        cache: Mapping[int, bool] | None = None,
    ) -> FloatArray:
        """:meth:`success_if_asked` of every module in ``modules``, the same numbers.

        Only what an answer can change is evaluated: in a region of AND gates the
        action's cone (:class:`Step`; the modules asked under the same cone share its
        AND, less one module each, by prefix and suffix ANDs), else the module and its
        descendants, the rest read from the outputs under ``cache`` (an answer drops
        only the answers below it).
        """
        w = self.world
        mods = [int(m) for m in modules]
        for m in mods:
            if not 0 <= m < w.n:
                raise ValueError(f"module {m} out of range 0..{w.n - 1}")
        base = self._resolve_cache(cache)
        t, f = _cache_bits(base)
        full, notz = self._full, self._notz
        fixed_rows = [0] * len(mods)
        flipped_rows = [0] * len(mods)
        by_cone: dict[tuple[int, ...], list[int]] = {}
        outputs: list[int] | None = None
        for k, m in enumerate(mods):
            down = w.down[m]
            # the answer drops the answers below it; its own old answer gives way to it
            step = w.leaf_step_bits((t & ~down, f & ~down))
            if step.cone is not None:
                if not step.blocked:  # else both rows stay 0
                    by_cone.setdefault(step.cone, []).append(k)
                continue
            if outputs is None:
                outputs = self._outputs(base)
            plan = w.down_plan(m)
            rows = list(notz)
            for sense, store in ((full, fixed_rows), (0, flipped_rows)):
                if sense == 0 and w.expert[m] >= 1.0:
                    continue
                out = list(outputs)
                rows[m] = sense
                w.run(out, rows, full, plan)
                store[k] = out[w.leaf]
        for cone, ks in by_cone.items():
            _cone_rows(cone, ks, mods, notz, full, fixed_rows, flipped_rows)
        result = np.empty(len(mods))
        for k, m in enumerate(mods):
            ce = float(w.expert[m])
            fixed = self._probability(fixed_rows[k])
            result[k] = (
                fixed if ce >= 1.0 else ce * fixed + (1.0 - ce) * self._probability(flipped_rows[k])
            )
        return result

    def answer_validity(self, cache: Mapping[int, bool] | None = None) -> dict[int, float]:
        """For every cached answer (default: those in effect now), the posterior probability
        that its value is the task-correct one (True, what a fully correct pipeline carries).

        This holds under ``answers-reveal-inputs``, the observation model this replay
        implements: an answer's value is observed, and under the gate semantics True is
        right for the task, so this is 1.0 for True answers and 0.0 for False ones (an
        answer given over a wrong upstream output, or a flipped one): it says which cached
        answers are known to be worthless and must be asked again once upstream is fixed.
        Under ``changed-only`` the value is latent and
        :meth:`~modularhil.belief.filtered.FilteredBelief.answer_validity` gives a
        probability instead.
        """
        c = self._resolve_cache(cache)
        # a cached module outputs its answer in every vector: read it, no forward pass
        return {m: 1.0 if c[m] else 0.0 for m in sorted(c)}
