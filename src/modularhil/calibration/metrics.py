"""Reliability metrics: expected calibration error, Brier score, reliability bins."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F = npt.NDArray[np.float64]


def _check(conf: npt.ArrayLike, correct: npt.ArrayLike) -> tuple[F, F]:
    c = np.asarray(conf, dtype=float).reshape(-1)
    y = np.asarray(correct, dtype=float).reshape(-1)
    if c.size != y.size or c.size == 0:
        raise ValueError("one correctness flag per confidence, at least one")
    if np.any((c < 0) | (c > 1)) or not np.all(np.isfinite(c)):
        raise ValueError("confidences must be in [0, 1]")
    return c, y


def reliability_bins(
    conf: npt.ArrayLike, correct: npt.ArrayLike, bins: int = 10
) -> list[dict[str, float]]:
    """Equal-width bins over [0, 1]: count, mean confidence and accuracy per bin."""
    c, y = _check(conf, correct)
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, bins - 1)
    out = []
    for b in range(bins):
        m = which == b
        n = int(m.sum())
        out.append(
            {
                "lo": float(edges[b]),
                "hi": float(edges[b + 1]),
                "count": float(n),
                "confidence": float(c[m].mean()) if n else float("nan"),
                "accuracy": float(y[m].mean()) if n else float("nan"),
            }
        )
    return out


def expected_calibration_error(
    conf: npt.ArrayLike, correct: npt.ArrayLike, bins: int = 10
) -> float:
    """sum over bins of (bin count / n) * |accuracy - mean confidence|."""
    c, _ = _check(conf, correct)
    total = 0.0
    for b in reliability_bins(conf, correct, bins):
        if b["count"]:
            total += b["count"] / c.size * abs(b["accuracy"] - b["confidence"])
    return total


def brier_score(conf: npt.ArrayLike, correct: npt.ArrayLike) -> float:
    """Mean squared difference between confidence and the 0/1 outcome."""
    c, y = _check(conf, correct)
    return float(np.mean((c - y) ** 2))
