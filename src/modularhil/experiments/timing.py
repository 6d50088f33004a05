"""Computation Time measured robustly enough to support a verdict.

One run's per-trial median moves by several times under load on a shared machine
(microseconds per trial), so a claim that compares two methods' Computation Time
would flip between runs with the same seed. :func:`repeated_timing` replays the cells
a claim compares several times and keeps, per method, the minimum of the per-trial
medians: the run least disturbed by other processes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from modularhil.experiments.cells import play_world
from modularhil.experiments.figures import Summary
from modularhil.method import Method
from modularhil.sim.generator import WorldSetting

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
        for _ in range(repeats):
            cols = play_world(asdict(w), [m.to_dict() for m in methods], trials, seed)
            for m, col in zip(methods, cols, strict=True):
                t = float(np.median(col["computation_time_s"]))
                key = Summary.key(w, m)
                best[key] = min(best.get(key, t), t)
    return best
