"""The exact belief under a declared observation model, kept by forward filtering.

:class:`ExactBelief` replays each item with the answers in effect as *known* values,
which is right only when an answer's truth value is observed (the synthetic
expert's semantics, ``answers-reveal-inputs``). A real robot sees less: that an
answer changed its module's output, or did not (``changed-only``,
:data:`~modularhil.graph.OBSERVATION_MODELS`). The answer's value is then a latent
quantity of each world: the gate of the module's inputs at that moment, flipped
when the expert erred.

:class:`FilteredBelief` keeps, for every fault vector (one bit position, as in
:mod:`modularhil.belief.evidence`), the current output of every module and the
latent value of every answer in effect, and updates them item by item in the order
they happen. The expert's error is not a new unknown: given a world and what was
observed it is determined (changed-only: the answer changed the output iff the
expert erred XOR the module was faulty with its inputs right; answers-reveal-inputs:
the answer's value is observed, so it erred iff that value is not the gate), so an
item multiplies each world's weight by c_expert or 1 - c_expert, or zeroes it when
the item is impossible there. The posterior is exact for either model and any
c_expert. Copies are cheap (rows are Python integers), which is what the exact
planner (:mod:`modularhil.planning`) branches on.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from modularhil.belief.evidence import (
    BeliefRecord,
    Evidence,
    Executed,
    FloatArray,
    InconsistentEvidenceError,
    PackedWorld,
    bool_to_rows,
    row_to_bool,
    rows_to_bool,
)
from modularhil.belief.exact import enumerate_faults
from modularhil.graph import OBSERVATION_MODELS, ModuleGraph, gate_value


@dataclass(frozen=True, slots=True)
class Branch:
    """One possible observation of an action: its probability, what a robot would
    see (``value`` None under changed-only), and the belief after it."""

    probability: float
    value: bool | None
    differed: bool
    belief: FilteredBelief


class FilteredBelief(BeliefRecord):
    """P(fault vector, latent answer values | evidence) by enumeration, for either
    observation model.

    ``observations``: what an answer reveals (default: the graph's own declaration).
    ``prior`` and ``expert``: confidences per module in topological order (default the
    graph's). Raises ValueError above ``max_modules`` uncertain modules (2^k vectors).
    """

    def __init__(
        self,
        graph: ModuleGraph,
        prior: npt.ArrayLike | None = None,
        expert: npt.ArrayLike | None = None,
        observations: str | None = None,
        max_modules: int = 14,
    ) -> None:
        obs = graph.observations if observations is None else observations
        if obs not in OBSERVATION_MODELS:
            raise ValueError(
                f"unknown observations {obs!r} (choose from {', '.join(OBSERVATION_MODELS)})"
            )
        self.observations = obs
        self.world = PackedWorld(graph, prior, expert)
        self.free, self._faulty, self._prior_w = enumerate_faults(
            self.world, max_modules, "FilteredBelief"
        )
        self._width = int(self._prior_w.size)
        self._full = (1 << self._width) - 1
        self._notz = [~f & self._full for f in self._faulty]
        self._fault_bits = rows_to_bool([self._faulty[int(i)] for i in self.free], self._width)
        self._desc = [graph.descendant_indices(i) for i in range(self.world.n)]
        ce = self.world.expert
        self._noisy = bool(np.any((ce > 0.0) & (ce < 1.0)))
        # Without expert noise every world is possible or not: the belief is a bit set,
        # and a mass is a weighted popcount over the few distinct prior weights.
        self._classes: list[tuple[float, int]] | None = None
        self._masses: dict[int, float] = {}  # shared by every copy
        if not self._noisy:
            levels, inverse = np.unique(np.round(self._prior_w, 15), return_inverse=True)
            if levels.size <= 64:
                members = [inverse == j for j in range(levels.size)]
                self._classes = [
                    (float(self._prior_w[mask][0]), bool_to_rows(mask[None, :])[0])
                    for mask in members
                ]
        self.reset()

    # ---- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all evidence (back to the prior, no answers in effect)."""
        self._w_cache: FloatArray | None = self._prior_w.copy()
        self._alive = self._full
        self._alive_mass = 1.0
        self._values: dict[int, int] = {}
        self._out = [0] * self.world.n
        self._recompute(range(self.world.n))
        self._evidence: list[Evidence] = []

    def copy(self) -> FilteredBelief:
        """An independent copy (the static parts shared)."""
        new = object.__new__(FilteredBelief)
        new.__dict__.update(self.__dict__)
        new._values = dict(self._values)
        new._out = list(self._out)
        new._evidence = list(self._evidence)
        new._view_memo = None
        return new

    @property
    def cached(self) -> tuple[int, ...]:
        """The modules whose answers are in effect, in topological order."""
        return tuple(sorted(self._values))

    def key(self) -> tuple[object, ...]:
        """Equal for beliefs that predict the same future (weights to 1e-12, the answers
        in effect and their latent values in every possible world)."""
        alive = self._alive
        vals = tuple((m, v & alive) for m, v in sorted(self._values.items()))
        if not self._noisy:
            return (vals, alive)
        return (vals, np.round(self._weights(), 12).tobytes())

    def _weights(self) -> FloatArray:
        """Posterior weight of every world (summing to 1)."""
        if self._w_cache is None:
            w = self._prior_w * row_to_bool(self._alive, self._width)
            self._w_cache = w / w.sum()
        return self._w_cache

    def _prior_mass(self, row: int) -> float:
        """Prior mass of the worlds in ``row`` (deterministic mode; remembered, since a
        planner asks for the same sets of worlds over and over)."""
        hit = self._masses.get(row)
        if hit is not None:
            return hit
        if self._classes is not None:
            mass = sum(w * (row & m).bit_count() for w, m in self._classes)
        else:
            mass = float(self._prior_w[row_to_bool(row, self._width)].sum())
        if len(self._masses) < 1_000_000:
            self._masses[row] = mass
        return mass

    def same_outputs(self, other: FilteredBelief) -> bool:
        """Whether ``other`` holds the same possible worlds, with every module's output
        the same in each of them (what the next execution and answers read)."""
        alive = self._alive
        return other._alive == alive and all(
            (a ^ b) & alive == 0 for a, b in zip(self._out, other._out, strict=True)
        )

    def _recompute(self, modules: range | list[int]) -> None:
        w, out, full = self.world, self._out, self._full
        for i in modules:
            if i in self._values:
                out[i] = self._values[i]
            else:
                out[i] = gate_value(w.is_and[i], w.takes_state[i], w.parents[i], out, full)
                out[i] &= self._notz[i]

    def _inputs_right(self, m: int) -> int:
        """The worlds where module ``m``'s gate of its inputs now is True (what a sure
        expert answers)."""
        w = self.world
        return gate_value(w.is_and[m], w.takes_state[m], w.parents[m], self._out, self._full)

    def _mass(self, row: int) -> float:
        """Posterior probability of the worlds in ``row``."""
        alive = self._alive
        if row & alive == alive:
            return 1.0
        if not row & alive:
            return 0.0
        if not self._noisy:
            p = self._prior_mass(row & alive) / self._alive_mass
        else:
            p = float(self._weights()[row_to_bool(row, self._width)].sum())
        return float(min(1.0, max(0.0, p)))

    # ---- conditioning ----------------------------------------------------------------------
    def _answer_rows(self, m: int, value: bool | None, differed: bool) -> tuple[int, int, int]:
        """For an answer for ``m`` seen as (``value``, ``differed``) (``value`` None: not
        seen): the worlds where it is possible, those where the expert erred, and the
        answer's value in each world."""
        full, c = self._full, float(self.world.expert[m])
        g = self._inputs_right(m)
        if value is None:  # changed-only: the error is whatever makes `differed` true
            flip = (full if differed else 0) ^ (g & self._faulty[m])
            possible = self._alive
        else:
            own = g & self._notz[m]
            a = full if value else 0
            flip = a ^ g
            possible = ~(own ^ a ^ (full if differed else 0)) & self._alive
        if c >= 1.0:
            possible &= ~flip
        elif c <= 0.0:
            possible &= flip
        return possible, flip, g ^ flip

    def _answer_weights(self, m: int, possible: int, flip: int) -> FloatArray:
        """Posterior weights times an answer's likelihood (noisy mode; not normalised)."""
        c = float(self.world.expert[m])
        w = self._weights() * row_to_bool(possible, self._width)
        if 0.0 < c < 1.0:
            w = w * np.where(row_to_bool(flip, self._width), 1.0 - c, c)
        return w

    def _answer_mass(self, m: int, possible: int, flip: int) -> tuple[float, FloatArray | None]:
        """P(the answer) and, in noisy mode, the unnormalised posterior weights after it."""
        if not self._noisy:
            return self._prior_mass(possible) / self._alive_mass, None
        w = self._answer_weights(m, possible, flip)
        return float(w.sum()), w

    def _apply_answer(
        self, m: int, answer: int, possible: int, mass: float, weights: FloatArray | None
    ) -> None:
        self._view_memo = None  # changed without new evidence (a planner's branch)
        self._alive = possible
        self._alive_mass *= mass
        if weights is not None:
            self._w_cache = weights / float(weights.sum())
        else:
            self._w_cache = None
        for d in self._desc[m]:
            self._values.pop(d, None)
        self._values[m] = answer
        self._recompute([m, *self._desc[m]])

    def _apply_execution(self, success: bool) -> float:
        """Condition on an execution outcome; returns its probability (0: unchanged)."""
        self._view_memo = None
        leaf = self._out[self.world.leaf]
        row = (leaf if success else ~leaf & self._full) & self._alive
        p = self._mass(row) if row != self._alive else 1.0
        if p > 0.0:
            if self._noisy:
                w = self._weights() * row_to_bool(row, self._width)
                self._w_cache = w / float(w.sum())
            else:
                self._w_cache = None
            self._alive = row
            self._alive_mass *= p
        return p

    def _check_cache(self, item: Evidence) -> None:
        if set(item.cache) != set(self._values):
            raise ValueError(
                f"{item!r}: the answers in effect ({sorted(item.cache)}) are not the ones this "
                f"belief holds ({sorted(self._values)}); give it every item, in order"
            )
        if self.observations == "answers-reveal-inputs":
            for k, v in item.cache.items():
                if self._values[k] != (self._full if v else 0):
                    raise ValueError(f"{item!r}: module {k}'s answer value is not the one given")

    def update(self, item: Evidence) -> None:
        """Condition on one more item, in the order items happen. Under ``changed-only``
        an answer's ``value`` is ignored (a robot cannot judge it); only ``differed``.

        Raises :class:`InconsistentEvidenceError` (and keeps the belief as it was) if
        the item is impossible given the evidence so far.
        """
        self.world.check(item)
        self._check_cache(item)
        if isinstance(item, Executed):
            if not self._apply_execution(item.success) > 0.0:
                self._inconsistent(item)
        else:
            m = item.module
            seen = None if self.observations == "changed-only" else item.value
            possible, flip, answer = self._answer_rows(m, seen, item.differed)
            mass, weights = self._answer_mass(m, possible, flip)
            if not mass > 0.0:
                self._inconsistent(item)
            self._apply_answer(m, answer, possible, mass, weights)
        self._evidence.append(item)

    def _inconsistent(self, item: Evidence) -> None:
        raise InconsistentEvidenceError(
            f"evidence item {len(self._evidence)} ({item!r}) has probability 0 given the "
            "world model and the earlier evidence"
        )

    # ---- what could happen next (the exact planner branches on these) --------------------
    def answer_branches(self, m: int) -> list[Branch]:
        """Every observation asking ``m`` now could give, with its probability (> 0) and
        the belief after it."""
        if not 0 <= m < self.world.n:
            raise ValueError(f"module {m} out of range 0..{self.world.n - 1}")
        values: tuple[bool | None, ...] = (
            (None,) if self.observations == "changed-only" else (False, True)
        )
        out: list[Branch] = []
        for value in values:
            for differed in (False, True):
                possible, flip, answer = self._answer_rows(m, value, differed)
                if not possible:
                    continue
                p, weights = self._answer_mass(m, possible, flip)
                if p > 1e-15:
                    child = self.copy()
                    child._apply_answer(m, answer, possible, p, weights)
                    out.append(Branch(p, value, differed, child))
        return out

    def execution_branch(self) -> tuple[float, FilteredBelief | None]:
        """P(executing now succeeds), and the belief after a failure (None if it cannot fail)."""
        p = self.success_probability()
        if p >= 1.0:
            return 1.0, None
        child = self.copy()
        child._apply_execution(False)
        return p, child

    # ---- what the selectors read (modularhil.belief.posterior.FaultBelief) ------------------
    def fault_probability(self) -> FloatArray:
        """Posterior P(module i faulty | evidence), topological order."""
        fp = self.world.fault_prior
        p = np.where(fp >= 1.0, 1.0, 0.0)
        if self.free.size:
            p[self.free] = self._fault_bits.astype(np.float64) @ self._weights()
        return np.clip(p, 0.0, 1.0)

    def output_probability(self) -> FloatArray:
        """Posterior P(module i's output now is True, i.e. right for the task)."""
        return np.array([self._mass(r) for r in self._out])

    def answer_validity(self, cache: Mapping[int, bool] | None = None) -> dict[int, float]:
        """For every answer in effect, the posterior probability that its value is the
        task-correct one (True). Under changed-only the value is latent, so this is a
        probability; under answers-reveal-inputs it is 0 or 1. ``cache`` must be None
        (or the answers in effect): the latent values exist only for those."""
        if cache is not None and set(cache) != set(self._values):
            raise ValueError("FilteredBelief knows only the answers in effect now")
        return {m: self._mass(v) for m, v in sorted(self._values.items())}

    def success_probability(self, cache: Mapping[int, bool] | None = None) -> float:
        """Posterior probability that executing now succeeds (``cache`` must be None or
        the answers in effect)."""
        if cache is not None and set(cache) != set(self._values):
            raise ValueError("FilteredBelief knows only the answers in effect now")
        return self._mass(self._out[self.world.leaf])

    def success_if_asked(self, module: int, cache: Mapping[int, bool] | None = None) -> float:
        """P(an execution right after asking ``module`` succeeds), before the answer:
        exact, a flipped answer counted with its own value."""
        if cache is not None and set(cache) != set(self._values):
            raise ValueError("FilteredBelief knows only the answers in effect now")
        if not 0 <= module < self.world.n:
            raise ValueError(f"module {module} out of range 0..{self.world.n - 1}")
        c = float(self.world.expert[module])
        g = self._inputs_right(module)
        total = 0.0
        for answer, weight in ((g, c), (~g & self._full, 1.0 - c)):
            if weight <= 0.0:
                continue
            child = self.copy()
            w = self._weights().copy() if self._noisy else None
            child._apply_answer(module, answer, self._alive, 1.0, w)
            total += weight * child.success_probability()
        return float(min(1.0, max(0.0, total)))
