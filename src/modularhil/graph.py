"""Module graphs: the structure of a modular robot policy.

A policy is a DAG of modules fed by an implicit source module ``state`` (never
faulty, never queried) and ending in exactly one action module (the only leaf).
Each module combines its parents' outputs with a gate: AND (non-redundant, every
parent must be right) or OR (redundant, one right parent suffices). Each module
carries its calibrated confidence, the cost of asking a person about it (a number
or a function of time and query history), and the confidence of the person's
answer (``expert_confidence``).

Topological order (docs/semantics.md#topological-order): breadth-first from ``state``, FIFO queue;
a module is appended when its last parent has been placed; children are visited in
the order the modules were given. Every tie between equally good modules goes to
the one earliest in this order.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol, TypeVar, overload, runtime_checkable

import numpy as np
import numpy.typing as npt

STATE = "state"

OBSERVATION_MODELS = ("changed-only", "answers-reveal-inputs")
"""What an expert answer reveals to the robot's belief, by graph-file name.

``changed-only`` (the default: a real robot's view): whether the answer changed the
module's output, nothing about whether that output is right for the task.
``answers-reveal-inputs``: also the answer's truth value in the logic-gate world, i.e.
whether the module's inputs were right (the synthetic expert's semantics; an
application may declare it for answers such as "that food is not on the plate")."""
"""Name of the implicit source module that carries the state ``s``."""


Rows = TypeVar("Rows", int, npt.NDArray[np.bool_])
"""Many worlds' Boolean values of one module at once: a Python integer used as a bit
set (bit p: world p) or a numpy Boolean array (element p: world p)."""


@overload
def gate_value(
    is_and: bool,
    takes_state: bool,
    parents: Iterable[int],
    outputs: Sequence[object],
    state: bool = True,
) -> bool: ...


@overload
def gate_value(
    is_and: bool, takes_state: bool, parents: Iterable[int], outputs: Sequence[Rows], state: Rows
) -> Rows: ...


def gate_value(
    is_and: bool,
    takes_state: bool,
    parents: Iterable[int],
    outputs: Sequence[Any],
    state: Any = True,
) -> Any:
    """A module's gate applied to its inputs: the one AND/OR rule of the logic-gate world.

    The inputs are ``outputs[p]`` for every ``p`` in ``parents`` (indices in the
    topological order, ``state`` left out) and, when ``takes_state``, the state.
    AND is true iff every input is; OR iff at least one is
    (docs/semantics.md#synthetic-world).

    Scalar form (``state`` a ``bool``, True by default: the state is ``True``):
    ``outputs`` are truth values and the result is a ``bool``.

    Packed form (``state`` an ``int`` or a numpy Boolean array): ``outputs`` are
    :data:`Rows`, many worlds evaluated at once, and ``state`` is the all-true row
    (the state is True in every world: every bit of the rows in use set, or an
    all-True array); the rule is applied world by world with ``&`` and ``|`` and the
    result is a row of the same kind. Nothing is modified in place.
    """
    if state is True or state is False:  # the scalar form (a bool: one of these two)
        get = outputs.__getitem__  # map(get, ...) keeps the loop in C (the engine's hot path)
        if is_and:
            return (state or not takes_state) and all(map(get, parents))
        return (takes_state and state) or any(map(get, parents))
    if is_and:
        v = state  # the all-true row: the identity of &, and the state's value
        for p in parents:
            v = v & outputs[p]
        return v
    if takes_state:
        return state
    v = state ^ state  # the all-false row
    for p in parents:
        v = v | outputs[p]
    return v


class GraphError(ValueError):
    """A module graph (or its file) is invalid; the message names the culprit."""


class Gate(StrEnum):
    """How a module combines its parents: AND (all must be right) or OR (one suffices)."""

    AND = "AND"
    OR = "OR"

    @classmethod
    def parse(cls, value: object, *, module: str = "?") -> Gate:
        if isinstance(value, Gate):
            return value
        if isinstance(value, str) and value.strip().upper() in ("AND", "OR"):
            return cls(value.strip().upper())
        raise GraphError(f"module {module!r}: unknown gate {value!r} (expected 'AND' or 'OR')")


@dataclass(frozen=True, slots=True)
class PastQuery:
    """One earlier query, as a query-cost function sees the history."""

    module: str
    t: int
    cost: float


@runtime_checkable
class QueryCostFunction(Protocol):
    """q_i(t): the cost of asking about a module at timestep ``t`` given earlier queries."""

    def __call__(self, t: int, history: Sequence[PastQuery]) -> float: ...


QueryCost = float | QueryCostFunction


def _check_unit(value: object, what: str, module: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise GraphError(f"module {module!r}: {what} must be a number, got {value!r}")
    x = float(value)
    if math.isnan(x) or not 0.0 <= x <= 1.0:
        raise GraphError(f"module {module!r}: {what} must be in [0, 1], got {value!r}")
    return x


def check_cost(value: object, module: str) -> float:
    """Validate one query cost value (finite or +inf, non-negative, not NaN)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise GraphError(f"module {module!r}: query_cost must be a number, got {value!r}")
    x = float(value)
    if math.isnan(x) or x < 0.0:
        raise GraphError(f"module {module!r}: query_cost must be >= 0, got {value!r}")
    return x


@dataclass(frozen=True, slots=True)
class Module:
    """One module M = (pi, X, Y, c, q(t)) of the policy, as far as recovery needs it.

    ``expert_confidence`` of None means "the graph's default". The callable pi is
    bound separately (see :class:`modularhil.recovery.RecoveryLoop`), so a graph can
    be described in a file.
    """

    name: str
    parents: tuple[str, ...]
    gate: Gate = Gate.AND
    confidence: float = 1.0
    query_cost: QueryCost = 0.0
    expert_confidence: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise GraphError(f"module name must be a non-empty string, got {self.name!r}")
        if self.name == STATE:
            raise GraphError(f"module {STATE!r}: the name is reserved for the implicit state")
        parents = self.parents
        if isinstance(parents, str) or not isinstance(parents, Iterable):
            raise GraphError(f"module {self.name!r}: parents must be a list of names")
        parents = tuple(parents)
        if not parents:
            raise GraphError(
                f"module {self.name!r}: missing parents (list {STATE!r} to take the state)"
            )
        for p in parents:
            if not isinstance(p, str):
                raise GraphError(f"module {self.name!r}: parent {p!r} is not a name")
        if len(set(parents)) != len(parents):
            raise GraphError(f"module {self.name!r}: a parent is listed twice")
        if self.name in parents:
            raise GraphError(f"module {self.name!r}: cycle (the module is its own parent)")
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "gate", Gate.parse(self.gate, module=self.name))
        object.__setattr__(
            self, "confidence", _check_unit(self.confidence, "confidence", self.name)
        )
        if not callable(self.query_cost):
            object.__setattr__(self, "query_cost", check_cost(self.query_cost, self.name))
        if self.expert_confidence is not None:
            object.__setattr__(
                self,
                "expert_confidence",
                _check_unit(self.expert_confidence, "expert_confidence", self.name),
            )

    def cost_at(self, t: int, history: Sequence[PastQuery] = ()) -> float:
        """q_i(t) for this module."""
        if callable(self.query_cost):
            return check_cost(self.query_cost(t, history), self.name)
        return float(self.query_cost)


@dataclass(frozen=True, eq=False)
class ModuleGraph:
    """A validated DAG of modules with one leaf (the action module).

    Array-valued properties (``prior_confidence``, ``is_and``, ...) are indexed by
    position in :attr:`order`, the topological order without ``state``.
    """

    modules: tuple[Module, ...]
    expert_confidence: float = 1.0
    name: str = ""
    observations: str = "changed-only"
    """What an answer reveals to the robot (:data:`OBSERVATION_MODELS`): only whether it
    changed the module's output (``changed-only``, a real robot's view), or also whether
    the module's inputs were right (``answers-reveal-inputs``, the synthetic expert)."""
    order: tuple[str, ...] = field(init=False)
    _index: dict[str, int] = field(init=False, repr=False)
    _in_order: tuple[Module, ...] = field(init=False, repr=False)
    _parents_idx: tuple[tuple[int, ...], ...] = field(init=False, repr=False)
    _children_idx: tuple[tuple[int, ...], ...] = field(init=False, repr=False)
    _desc_cache: dict[int, tuple[int, ...]] = field(init=False, repr=False)
    _desc_bits: list[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        modules = tuple(self.modules)
        object.__setattr__(self, "modules", modules)
        object.__setattr__(
            self,
            "expert_confidence",
            _check_unit(self.expert_confidence, "expert_confidence", "<graph>"),
        )
        if self.observations not in OBSERVATION_MODELS:
            raise GraphError(
                f"unknown observations {self.observations!r} "
                f"(choose from {', '.join(OBSERVATION_MODELS)})"
            )
        if not modules:
            raise GraphError("empty graph: at least one module is needed")
        by_name: dict[str, Module] = {}
        for m in modules:
            if not isinstance(m, Module):
                raise GraphError(f"not a Module: {m!r}")
            if m.name in by_name:
                raise GraphError(f"module {m.name!r}: duplicate name")
            by_name[m.name] = m
        for m in modules:
            for p in m.parents:
                if p != STATE and p not in by_name:
                    raise GraphError(f"module {m.name!r}: unknown parent {p!r}")
        order = _topological_order(modules)
        object.__setattr__(self, "order", order)
        index = {name: i for i, name in enumerate(order)}
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_in_order", tuple(by_name[n] for n in order))
        parents_idx = tuple(
            tuple(index[p] for p in by_name[name].parents if p != STATE) for name in order
        )
        children: list[list[int]] = [[] for _ in order]
        for i, ps in enumerate(parents_idx):
            for pi in ps:
                children[pi].append(i)
        leaves = [order[i] for i, ch in enumerate(children) if not ch]
        if len(leaves) != 1:
            raise GraphError(
                f"module {leaves[1]!r}: more than one leaf ({', '.join(map(repr, leaves))}); "
                "exactly one module (the action) may have no children"
            )
        object.__setattr__(self, "_parents_idx", parents_idx)
        object.__setattr__(self, "_children_idx", tuple(tuple(c) for c in children))
        object.__setattr__(self, "_desc_cache", {})
        object.__setattr__(self, "_desc_bits", [])

    # ---- structure -------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.modules)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def module(self, name: str) -> Module:
        """The module called ``name`` (KeyError with the known names otherwise)."""
        return self.modules_in_order[self.index(name)]

    @property
    def modules_in_order(self) -> tuple[Module, ...]:
        """The modules in topological order."""
        return self._in_order

    def index(self, name: str) -> int:
        """Position of ``name`` in the topological order."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no module {name!r} (modules: {', '.join(self.order)})") from None

    @property
    def action(self) -> str:
        """The action module (the only leaf)."""
        return next(self.order[i] for i, c in enumerate(self._children_idx) if not c)

    def parents(self, name: str) -> tuple[str, ...]:
        return self.module(name).parents

    def children(self, name: str) -> tuple[str, ...]:
        return tuple(self.order[c] for c in self._children_idx[self.index(name)])

    def descendants(self, name: str) -> frozenset[str]:
        """Every module downstream of ``name`` (not ``name`` itself)."""
        return frozenset(self.order[d] for d in self.descendant_indices(self.index(name)))

    def descendant_indices(self, i: int) -> tuple[int, ...]:
        """Indices of every module downstream of module ``i``, in topological order."""
        cached = self._desc_cache.get(i)
        if cached is not None:
            return cached
        bits = self._desc_bits
        if not bits:  # one pass in reverse topological order, as integer bit sets
            acc = [0] * len(self.order)
            for j in reversed(range(len(self.order))):
                b = 0
                for c in self._children_idx[j]:
                    b |= (1 << c) | acc[c]
                acc[j] = b
            bits.extend(acc)
        b = bits[i]
        out = tuple(j for j in range(i + 1, len(self.order)) if (b >> j) & 1)
        self._desc_cache[i] = out
        return out

    def parent_indices(self, i: int) -> tuple[int, ...]:
        """Parents of module ``i`` by topological index (``state`` left out)."""
        return self._parents_idx[i]

    def takes_state(self, i: int) -> bool:
        return STATE in self.modules_in_order[i].parents

    # ---- numbers ---------------------------------------------------------------
    @property
    def prior_confidence(self) -> npt.NDArray[np.float64]:
        return np.array([m.confidence for m in self.modules_in_order], dtype=np.float64)

    @property
    def is_and(self) -> npt.NDArray[np.bool_]:
        return np.array([m.gate is Gate.AND for m in self.modules_in_order], dtype=bool)

    @property
    def expert_confidences(self) -> npt.NDArray[np.float64]:
        """Per-module expert confidence (the graph's default where a module sets none)."""
        return np.array(
            [
                self.expert_confidence if m.expert_confidence is None else m.expert_confidence
                for m in self.modules_in_order
            ],
            dtype=np.float64,
        )

    def costs(self, t: int = 0, history: Sequence[PastQuery] = ()) -> npt.NDArray[np.float64]:
        """q_i(t) for every module, in topological order."""
        return np.array([m.cost_at(t, history) for m in self.modules_in_order])

    # ---- logic-gate evaluation ---------------------------------------------------
    def evaluate_gates(
        self,
        correct: Mapping[str, bool] | npt.NDArray[np.bool_],
        answers: Mapping[str, bool] | None = None,
        state: bool = True,
    ) -> dict[str, bool]:
        """Forward pass of the Boolean logic-gate world (docs/semantics.md#synthetic-world).

        A correct module outputs its gate applied to its parents' outputs, a faulty
        one outputs False, and an answered module outputs its (cached) answer.
        ``correct`` is a mapping name -> bool or an array in topological order.
        """
        answers = answers or {}
        if isinstance(correct, np.ndarray):
            ok = [bool(x) for x in correct]
        else:
            ok = [bool(correct[n]) for n in self.order]
        out: list[bool] = []
        for i, name in enumerate(self.order):
            if name in answers:
                out.append(bool(answers[name]))
                continue
            out.append(ok[i] and self.gate_value(i, out, state))
        return dict(zip(self.order, out, strict=True))

    def gate_value(self, i: int, outputs: Sequence[bool], state: bool = True) -> bool:
        """Module ``i``'s gate applied to its parents' current Boolean outputs
        (:func:`gate_value` with this graph's structure)."""
        return gate_value(
            self._in_order[i].gate is Gate.AND,
            self.takes_state(i),
            self._parents_idx[i],
            outputs,
            state,
        )

    # ---- (de)serialisation -----------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The graph as plain data (callable query costs cannot be written)."""
        mods: list[dict[str, Any]] = []
        for m in self.modules:
            if callable(m.query_cost):
                raise GraphError(f"module {m.name!r}: a query-cost function cannot be saved")
            d: dict[str, Any] = {
                "name": m.name,
                "parents": list(m.parents),
                "gate": m.gate.value,
                "confidence": m.confidence,
                "query_cost": m.query_cost,
            }
            if m.expert_confidence is not None:
                d["expert_confidence"] = m.expert_confidence
            if m.description:
                d["description"] = m.description
            mods.append(d)
        out: dict[str, Any] = {"expert_confidence": self.expert_confidence, "modules": mods}
        if self.observations != OBSERVATION_MODELS[0]:
            out = {"observations": self.observations, **out}
        if self.name:
            out = {"name": self.name, **out}
        return out

    def replace(
        self,
        *,
        confidence: Mapping[str, float] | None = None,
        query_cost: Mapping[str, QueryCost] | None = None,
        expert_confidence: float | None = None,
        observations: str | None = None,
    ) -> ModuleGraph:
        """A copy with some numbers (or the observation model) changed; the structure stays."""
        confidence = confidence or {}
        query_cost = query_cost or {}
        for n in [*confidence, *query_cost]:
            self.index(n)
        mods = tuple(
            Module(
                name=m.name,
                parents=m.parents,
                gate=m.gate,
                confidence=confidence.get(m.name, m.confidence),
                query_cost=query_cost.get(m.name, m.query_cost),
                expert_confidence=m.expert_confidence,
                description=m.description,
            )
            for m in self.modules
        )
        ce = self.expert_confidence if expert_confidence is None else expert_confidence
        obs = self.observations if observations is None else observations
        return ModuleGraph(mods, expert_confidence=ce, name=self.name, observations=obs)


def _topological_order(modules: Sequence[Module]) -> tuple[str, ...]:
    """Kahn's algorithm from ``state`` with a FIFO queue, children in input order."""
    children: dict[str, list[str]] = {STATE: []}
    for m in modules:
        children.setdefault(m.name, [])
    remaining = {m.name: len(m.parents) for m in modules}
    for m in modules:
        for p in m.parents:
            children[p].append(m.name)
    order: list[str] = []
    queue: deque[str] = deque([STATE])
    while queue:
        u = queue.popleft()
        for v in children[u]:
            remaining[v] -= 1
            if remaining[v] == 0:
                order.append(v)
                queue.append(v)
    if len(order) != len(modules):
        placed = set(order)
        stuck = [m for m in modules if m.name not in placed]
        raise GraphError(_describe_cycle(stuck))
    return tuple(order)


def _describe_cycle(stuck: Sequence[Module]) -> str:
    by_name = {m.name: m for m in stuck}
    # Walk parents inside the stuck set until a name repeats: that is a cycle.
    start = stuck[0].name
    path: list[str] = [start]
    seen = {start: 0}
    cur = start
    while True:
        nxt = next(p for p in by_name[cur].parents if p in by_name)
        if nxt in seen:
            cyc = [*path[seen[nxt] :], nxt]
            cyc.reverse()  # parent -> child direction
            return f"module {nxt!r}: cycle {' -> '.join(cyc)}"
        seen[nxt] = len(path)
        path.append(nxt)
        cur = nxt


def chain(
    names: Sequence[str],
    confidence: Sequence[float] | float = 1.0,
    query_cost: Sequence[QueryCost] | QueryCost = 0.0,
    gate: Gate | str = Gate.AND,
    expert_confidence: float = 1.0,
    name: str = "",
) -> ModuleGraph:
    """A chain state -> names[0] -> ... -> names[-1] (e.g. the feeding pipeline)."""
    n = len(names)
    confs = [confidence] * n if isinstance(confidence, int | float) else list(confidence)
    costs: list[QueryCost]
    if isinstance(query_cost, int | float) or callable(query_cost):
        costs = [query_cost] * n
    else:
        costs = list(query_cost)
    if len(confs) != n or len(costs) != n:
        raise GraphError("chain: one confidence and one query cost per module")
    mods = tuple(
        Module(
            name=nm,
            parents=(STATE,) if i == 0 else (names[i - 1],),
            gate=Gate.parse(gate, module=nm),
            confidence=confs[i],
            query_cost=costs[i],
        )
        for i, nm in enumerate(names)
    )
    return ModuleGraph(mods, expert_confidence=expert_confidence, name=name)
