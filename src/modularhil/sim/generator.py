"""Random module graphs and trials of the synthetic study (docs/semantics.md#random-graphs).

A :class:`WorldSetting` holds what defines the synthetic world of one cell (number
of modules N counting the state, redundancy structure, confidences, number of low
modules, query cost Q and its spread beta, expert confidence). :func:`sample_trial`
draws trial ``k`` of a setting: the random graph, which modules are low, the query
costs, which modules are correct, and the expert's noise stream.

Seeding rule: every draw of trial ``k`` comes from
``SeedSequence([seed, *setting digest, k])``, so a trial depends only on the seed,
the world setting and its index, never on which cells or trials ran before, and
every selector and algorithm compared in a setting sees the same trials. numpy's
``PCG64`` streams are the same on every platform.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from modularhil.graph import STATE, Gate, Module, ModuleGraph

STRUCTURES = ("all-and", "all-or", "and-then-or", "or-then-and")
"""Redundancy structures: fully non-redundant, fully redundant, and the two hybrids."""

EDGE_PROBABILITY = 0.3


@dataclass(frozen=True)
class WorldSetting:
    """The world-defining parameters of one cell (selector and algorithm excluded)."""

    modules: int = 10
    structure: str = "all-and"
    c_high: float = 1.0
    c_low: float = 0.1
    low: int = 3
    query_cost: float = 0.32
    beta: float = 0.0
    expert: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.modules, int) or self.modules < 2:
            raise ValueError(
                f"modules must be an integer >= 2 (it counts the state), got {self.modules!r}"
            )
        if self.structure not in STRUCTURES:
            raise ValueError(
                f"unknown structure {self.structure!r} (choose from {', '.join(STRUCTURES)})"
            )
        for name in ("c_high", "c_low", "expert"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v!r}")
        if self.low < 0:
            raise ValueError(f"low must be >= 0, got {self.low!r}")
        if not self.query_cost >= 0:
            raise ValueError(f"query_cost must be >= 0, got {self.query_cost!r}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {self.beta!r}")

    @property
    def uncertain(self) -> int:
        """Modules whose confidence is strictly between 0 and 1 (what an exact belief
        enumerates); the low ones are clamped to N - 1, as the trials draw them."""
        k = min(self.low, self.modules - 1)
        return (self.modules - 1 - k) * (0.0 < self.c_high < 1.0) + k * (0.0 < self.c_low < 1.0)

    @cached_property
    def digest(self) -> tuple[int, ...]:
        """A stable 128-bit digest of the setting, as four 32-bit words."""
        canon = json.dumps(
            {k: (float(v) if isinstance(v, float) else v) for k, v in asdict(self).items()},
            sort_keys=True,
        )
        h = hashlib.sha256(canon.encode()).digest()
        return tuple(int.from_bytes(h[i : i + 4], "little") for i in range(0, 16, 4))


def random_parents(
    n_total: int, structure: str, rng: np.random.Generator
) -> tuple[list[list[int]], list[Gate]]:
    """Parents (0 is the state) and gate of modules 1..N-1; module N-1 is the action."""
    if structure not in STRUCTURES:
        raise ValueError(f"unknown structure {structure!r}")
    last = n_total - 1
    parents: list[list[int]] = [[] for _ in range(n_total)]
    has_child = [False] * n_total

    def draw(i: int, pool: list[int]) -> None:
        hits = rng.random(len(pool)) < EDGE_PROBABILITY
        chosen = [p for p, h in zip(pool, hits, strict=True) if h]
        if not chosen:
            chosen = [pool[int(rng.integers(len(pool)))]]
        link(i, chosen)

    def link(i: int, chosen: list[int]) -> None:
        parents[i] = chosen
        for p in chosen:
            has_child[p] = True

    def sinks(pool: range) -> list[int]:
        return [j for j in pool if not has_child[j]]

    if structure in ("all-and", "all-or"):
        gate = Gate.AND if structure == "all-and" else Gate.OR
        for i in range(1, last):
            draw(i, list(range(i)))
        link(last, sinks(range(last)))
        return parents[1:], [gate] * last
    top, bottom = (Gate.AND, Gate.OR) if structure == "and-then-or" else (Gate.OR, Gate.AND)
    h = n_total // 2
    gates = [top if i < h else bottom for i in range(1, n_total)]
    if h - 1 >= 1:
        link(1, [0])
        for i in range(2, h - 1):
            draw(i, list(range(1, i)))
        if h - 1 >= 2:
            link(h - 1, sinks(range(1, h - 1)))
    link(h, [h - 1])  # the bridge (h - 1 is the state when there are no top modules)
    for i in range(h + 1, last):
        draw(i, list(range(h, i)))
    if last > h:
        link(last, sinks(range(h, last)))
    return parents[1:], gates


@dataclass(frozen=True, eq=False)
class Trial:
    """One synthetic trial: the graph, who is correct, and the expert's noise stream."""

    graph: ModuleGraph
    correct: npt.NDArray[np.bool_]
    """Correctness per module, in the graph's topological order."""
    noise_seed: np.random.SeedSequence
    """Seeds the expert's stream: one uniform draw per query, flipped if >= c_expert."""

    def noise(self) -> np.random.Generator:
        """A fresh expert-noise stream (the same for every method run on this trial)."""
        return np.random.default_rng(self.noise_seed)


def module_names(n_total: int) -> list[str]:
    return [f"M{i}" for i in range(1, n_total)]


def sample_trial(setting: WorldSetting, seed: int, trial: int) -> Trial:
    """Trial ``trial`` of ``setting`` under ``seed`` (see the module's seeding rule)."""
    ss = np.random.SeedSequence([int(seed), *setting.digest, int(trial)])
    graph_ss, noise_ss = ss.spawn(2)
    rng = np.random.default_rng(graph_ss)
    n_total = setting.modules
    n = n_total - 1
    parents, gates = random_parents(n_total, setting.structure, rng)
    k = min(setting.low, n)
    lows = rng.choice(n, size=k, replace=False) if k else np.array([], dtype=int)
    conf = np.full(n, setting.c_high)
    conf[lows] = setting.c_low
    q = setting.query_cost
    costs = rng.uniform((1 - setting.beta) * q, (1 + setting.beta) * q, size=n)
    if setting.beta == 0:
        costs = np.full(n, q)
    draws = rng.random(n)
    names = module_names(n_total)
    mods = tuple(
        Module(
            name=names[i],
            parents=tuple(STATE if p == 0 else names[p - 1] for p in parents[i]),
            gate=gates[i],
            confidence=float(conf[i]),
            query_cost=float(costs[i]),
        )
        for i in range(n)
    )
    name = f"synthetic-{setting.structure}"
    # The synthetic expert answers with the gate of the module's inputs: its answer's
    # value says whether they were right (docs/semantics.md#observation-models).
    graph = ModuleGraph(
        mods, expert_confidence=setting.expert, name=name, observations="answers-reveal-inputs"
    )
    correct_by_index = draws < conf
    order_idx = [int(name[1:]) - 1 for name in graph.order]
    return Trial(graph, correct_by_index[order_idx], noise_ss)
