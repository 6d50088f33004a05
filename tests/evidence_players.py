"""Evidence from playing the synthetic world (docs/semantics.md#synthetic-world), for the belief
tests and benchmarks/belief.py: the answers and executions a robot would observe."""

from __future__ import annotations

import numpy as np

from modularhil.belief import Answered, Executed
from modularhil.sim.generator import Trial


def play(
    trial: Trial,
    rng: np.random.Generator,
    steps: int,
    p_query: float = 0.6,
    deep: bool = False,
    depth: float = 0.4,
    topo: bool = False,
) -> list[Answered | Executed]:
    """``steps`` items: a query with probability ``p_query`` (of a uniform module;
    ``deep``: biased to late modules, geometric(``depth``) from the action, whose answers
    constrain whole upstream cones), else an execution. ``topo``: TopoQuery +
    Query-then-Execute instead (the next module without an answer in effect, then an
    execution; ``rng`` unused). The expert's noise comes from the trial's own stream,
    one draw per query, as in the engine."""
    g = trial.graph
    n = len(g.order)
    ce = g.expert_confidences
    noise = trial.noise()
    cache: dict[int, bool] = {}
    items: list[Answered | Executed] = []
    for t in range(steps):
        outs = list(
            g.evaluate_gates(trial.correct, {g.order[k]: v for k, v in cache.items()}).values()
        )
        if topo:
            ask = t % 2 == 0 and len(cache) < n
            m = next((i for i in range(n) if i not in cache), 0)
        else:
            ask = rng.random() < p_query
            if ask:
                m = n - min(n, int(rng.geometric(depth))) if deep else int(rng.integers(n))
        if ask:
            expected = g.gate_value(m, outs)
            value = expected if noise.random() < ce[m] else not expected
            own = bool(trial.correct[m]) and expected
            items.append(Answered(m, value, own != value, dict(cache)))
            below = set(g.descendant_indices(m))
            cache = {k: v for k, v in cache.items() if k not in below}
            cache[m] = value
        else:
            items.append(Executed(outs[-1], dict(cache)))
    return items


def play_topo(trial: Trial, steps: int) -> list[Answered | Executed]:
    """TopoQuery + Query-then-Execute: ask the first module without an answer, execute."""
    return play(trial, np.random.default_rng(0), steps, topo=True)
