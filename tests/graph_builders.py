"""Small graph builders shared by the tests (not the simulation's generator)."""

from __future__ import annotations

import numpy as np

from modularhil import STATE, Gate, Module, ModuleGraph


def random_graph(
    n_total: int,
    rng: np.random.Generator,
    gate: str = "AND",
    low: int = 3,
    c_high: float = 1.0,
    c_low: float = 0.1,
    q: float = 0.32,
    expert: float = 1.0,
) -> ModuleGraph:
    """All-AND/all-OR random DAG as in docs/semantics.md#random-graphs (``n_total`` counts the state)."""
    n = n_total - 1
    names = [f"M{i}" for i in range(1, n + 1)]
    parents: list[list[str]] = []
    has_child = {STATE: False, **{m: False for m in names}}
    for i in range(n - 1):
        earlier = [STATE, *names[:i]]
        ps = [e for e in earlier if rng.random() < 0.3]
        if not ps:
            ps = [earlier[int(rng.integers(len(earlier)))]]
        for p in ps:
            has_child[p] = True
        parents.append(ps)
    last = [m for m in [STATE, *names[:-1]] if not has_child[m]] or [names[-2] if n > 1 else STATE]
    parents.append(last)
    lows = set(rng.choice(n, size=min(low, n), replace=False).tolist())
    mods = tuple(
        Module(
            name=names[i],
            parents=tuple(parents[i]),
            gate=Gate(gate),
            confidence=c_low if i in lows else c_high,
            query_cost=q,
        )
        for i in range(n)
    )
    return ModuleGraph(mods, expert_confidence=expert)
