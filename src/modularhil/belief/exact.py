"""Exact posterior over fault vectors by enumeration (small graphs).

Every fault vector of the uncertain modules (prior confidence strictly between 0 and
1) is one bit position in the packed rows, so all 2^k vectors go through each gate in
one integer operation. Modules with confidence 1 (never faulty) or 0 (always faulty)
are fixed rows, so a graph with many certain modules stays cheap: the paper's
default world (3 modules at 0.1, the rest at 1.0) needs 8 vectors at any N.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from modularhil.belief.evidence import (
    Evidence,
    FloatArray,
    InconsistentEvidenceError,
    PackedBelief,
    PackedWorld,
)
from modularhil.graph import ModuleGraph


def enumerate_faults(
    world: PackedWorld, max_modules: int, who: str
) -> tuple[npt.NDArray[np.intp], list[int], FloatArray]:
    """Every fault vector of the uncertain modules, one bit position each.

    Returns the uncertain modules (``free``), one row per module (bit p set iff
    vector p has it faulty; certain modules are all-0 or all-1 rows) and the prior
    weight of every vector. Raises ValueError above ``max_modules`` uncertain modules.
    """
    fp = world.fault_prior
    free = np.flatnonzero((fp > 0.0) & (fp < 1.0))
    k = int(free.size)
    if k > max_modules:
        raise ValueError(
            f"{who} enumerates 2^k fault vectors; this graph has k = {k} modules "
            f"with confidence strictly between 0 and 1, above max_modules = {max_modules} "
            "(use SampledBelief, or raise max_modules if 2^k rows fit in memory)"
        )
    width = 1 << k
    full = (1 << width) - 1
    faulty = [full if fp[i] >= 1.0 else 0 for i in range(world.n)]
    patterns = _bit_patterns(k)
    prior_w = np.ones(1)
    for j, i in enumerate(free):
        faulty[int(i)] = patterns[j]
        # bit j of the row index is module i: the new bit goes above the old ones (the
        # Kronecker product [1 - p, p] x prior_w, each entry the same one product)
        f = fp[i]
        prior_w = np.concatenate(((1.0 - f) * prior_w, f * prior_w))
    return free, faulty, prior_w


@lru_cache(maxsize=32)
def _bit_patterns(k: int) -> tuple[int, ...]:
    """For each j < k, the row of the 2^k vectors with bit j of their index set: which
    vectors have the j-th uncertain module faulty (the same for every graph)."""
    rows = np.arange(1 << k, dtype=np.int64)
    out = []
    for j in range(k):
        bits = ((rows >> j) & 1).astype(bool)
        out.append(int.from_bytes(np.packbits(bits, bitorder="little").tobytes(), "little"))
    return tuple(out)


class ExactBelief(PackedBelief):
    """P(fault vector | evidence) by enumerating all 2^k vectors of the k uncertain modules.

    ``prior``: prior confidences (P(correct)) per module in topological order, default
    the graph's; ``expert``: expert confidences, default the graph's. Raises
    ValueError when more than ``max_modules`` modules are uncertain (2^k rows).
    """

    def __init__(
        self,
        graph: ModuleGraph,
        prior: npt.ArrayLike | None = None,
        expert: npt.ArrayLike | None = None,
        max_modules: int = 18,
    ) -> None:
        self.world = PackedWorld(graph, prior, expert)
        self.free, faulty, prior_w = enumerate_faults(self.world, max_modules, "ExactBelief")
        self.max_modules = max_modules
        self._width = prior_w.size
        self._full = (1 << self._width) - 1
        self._faulty = faulty
        self._notz = [~f & self._full for f in faulty]
        self._prior_w: FloatArray = prior_w
        self.reset()

    def reset(self) -> None:
        """Forget all evidence (back to the prior)."""
        self._w: FloatArray = self._prior_w.copy()
        self._log_evidence = 0.0
        self._evidence: list[Evidence] = []

    def _weights(self) -> FloatArray:
        return self._w

    def update(self, item: Evidence) -> None:
        """Condition on one more evidence item (multiply by its likelihood).

        Raises :class:`InconsistentEvidenceError` (and keeps the belief as it was) if
        the item is impossible given the evidence so far.
        """
        w = self.world
        w.check(item)
        value = w.item_value(item, self._notz, self._full)
        ok, agree = w.item_bits(item, value, self._notz, self._full)
        new = self._w * w.item_factor(item, ok, agree, self._width)
        total = float(new.sum())
        if not total > 0.0:
            raise InconsistentEvidenceError(
                f"evidence item {len(self._evidence)} ({item!r}) has probability 0 given the "
                "world model and the earlier evidence"
            )
        self._w = new / total
        self._log_evidence += math.log(total)
        self._evidence.append(item)

    def fault_probability(self) -> FloatArray:
        """Posterior P(module i faulty | evidence), topological order."""
        fp = self.world.fault_prior
        p = np.where(fp >= 1.0, 1.0, 0.0)
        for j, i in enumerate(self.free):
            p[i] = self._w.reshape(-1, 2, 1 << j)[:, 1, :].sum()
        return np.clip(p, 0.0, 1.0)

    def evidence_probability(self) -> float:
        """P(evidence so far) under the world model (1 before any evidence)."""
        return math.exp(self._log_evidence)

    def log_evidence(self) -> float:
        """log P(evidence so far)."""
        return self._log_evidence
