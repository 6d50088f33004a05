"""Reading raw scores as probabilities (shared by the probabilistic calibrators)."""

from __future__ import annotations

import numpy as np

from modularhil.calibration.base import F


def probability_scale(scores: F) -> float:
    """1 for scores already in [0, 1], 100 for percentages (the paper's M1/M3 format)."""
    if scores.size and scores.min() < 0:
        raise ValueError("probability-like scores must be >= 0")
    if scores.size and scores.max() > 1.0:
        if scores.max() > 100.0:
            raise ValueError("scores above 100 are neither probabilities nor percentages")
        return 100.0
    return 1.0


def as_probability(scores: F, scale: float) -> F:
    out: F = np.clip(scores / scale, 0.0, 1.0)
    return out
