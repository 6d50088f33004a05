"""Expected metrics of a method on one graph, over every fault vector (small graphs).

A played trial draws which modules are faulty; its metrics are one sample. For a
graph with few uncertain modules the expectation itself is a finite sum: play the
method once in every fault vector and weight each by its prior probability. This is
what the exact optimum (:mod:`modularhil.planning`) is compared with: both are then
exact expectations on the same graph, with no sampling error between them. With a
noisy expert each vector is played with ``noise_draws`` expert-noise streams.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import product

import numpy as np

from modularhil.driver import METRICS, Outcome
from modularhil.graph import ModuleGraph
from modularhil.sim.episode import LogicTrial
from modularhil.sim.generator import Trial

MAX_UNCERTAIN = 14
"""Most uncertain modules enumerated (2^14 plays)."""


def expected_metrics(
    graph: ModuleGraph,
    play: Callable[[LogicTrial], Outcome],
    noise_draws: int = 1,
    seed: int = 0,
) -> dict[str, float]:
    """The prior-weighted mean of each of the paper's metrics over every fault vector.

    ``play`` plays one trial (a method on a :class:`LogicTrial`). Expert noise, when the
    expert is not sure, comes from ``noise_draws`` streams per vector seeded by
    ``seed``, vector and draw.
    """
    prior = graph.prior_confidence
    free = [i for i, c in enumerate(prior) if 0.0 < c < 1.0]
    if len(free) > MAX_UNCERTAIN:
        raise ValueError(
            f"{len(free)} uncertain modules: enumerating 2^{len(free)} fault vectors is "
            f"beyond {MAX_UNCERTAIN}"
        )
    noisy = bool(np.any(graph.expert_confidences < 1.0))
    draws = noise_draws if noisy else 1
    base = prior >= 1.0
    totals = dict.fromkeys(METRICS, 0.0)
    for v, bits in enumerate(product((True, False), repeat=len(free))):
        correct = base.copy()
        weight = 1.0
        for i, ok in zip(free, bits, strict=True):
            correct[i] = ok
            weight *= prior[i] if ok else 1.0 - prior[i]
        if weight == 0.0:
            continue
        for d in range(draws):
            trial = Trial(graph, correct, np.random.SeedSequence([seed, v, d]))
            for m, x in play(LogicTrial(trial)).metrics().items():
                totals[m] += weight * x / draws
    return totals
