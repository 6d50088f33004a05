"""Computation Time measured robustly enough to support a verdict.

One run's per-trial median moves by several times under load on a shared machine
(microseconds per trial), so a claim that compares two methods' Computation Time
would flip between runs with the same seed. :func:`repeated_timing` replays the cells
a claim compares several times and keeps, per method, the minimum of the per-trial
medians: the run least disturbed by other processes. Each replay measures exactly as
the grid does (:func:`~modularhil.sim.engine.play_trials`: every trial's own selector
and algorithm time); the trials are sampled once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from modularhil.experiments.figures import Summary
from modularhil.method import Method
from modularhil.sim.engine import LogicTrial, horizon_for, play_trials
from modularhil.sim.generator import WorldSetting, sample_trial

REPEATS = 5
"""Replays of every timed cell (the grid's own run is not one of them)."""


def repeated_timing(
    cells: Sequence[tuple[WorldSetting, Method]], trials: int, seed: int, repeats: int = REPEATS
) -> dict[tuple[Any, ...], float]:
    """Per cell (keyed like :meth:`Summary.key`), the minimum over ``repeats`` replays
    of the median per-trial Computation Time, in seconds."""
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    groups: dict[WorldSetting, list[Method]] = {}
    for w, m in dict.fromkeys(cells):
        groups.setdefault(w, []).append(m)
    best: dict[tuple[Any, ...], float] = {}
    for w, methods in groups.items():
        lts = [LogicTrial(sample_trial(w, seed, k)) for k in range(trials)]
        built = [(m, *m.build()) for m in methods]
        for _ in range(repeats):
            for m, sel, alg in built:
                outcomes = play_trials(lts, sel, alg, horizon_for(w), evidence=m.evidence)
                t = float(np.median([o.computation_time_s for o in outcomes]))
                key = Summary.key(w, m)
                best[key] = min(best.get(key, t), t)
    return best
