"""A history-aware workload model, fitted by least squares from logged ratings.

The paper's workload depends on the query types and their timing: recent queries
raise the cost of the next one, and time since the last query lowers it. The model

    q(x, t | H) = b + b_hard [x hard] + sum_r b_r [x response r] + b_dist [x distracted]
                  + b_recent * sum_{k in H} exp(-(t - t_k) / tau)
                  + b_hard_recent * sum_{k in H, hard} exp(-(t - t_k) / tau)

is linear in its coefficients, so :meth:`HistoryAwareWorkload.fit` solves it by
least squares from (query type, t, history, rating) rows; predictions are clipped
at 0. ``tau`` (timesteps) sets how fast the effect of a past query fades.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from modularhil.workload.base import RESPONSES, QueryType, TimedQuery, WorkloadModel

FEATURES = (
    "intercept",
    "hard",
    *[f"response_{r}" for r in RESPONSES[1:]],
    "distraction",
    "recent",
    "recent_hard",
)


@dataclass(frozen=True)
class WorkloadRating:
    """One logged rating: the workload a person reported for a query."""

    query_type: QueryType
    t: int
    history: tuple[TimedQuery, ...]
    rating: float


class HistoryAwareWorkload(WorkloadModel):
    kind = "history"

    def __init__(self, coefficients: Mapping[str, float], tau: float = 3.0) -> None:
        unknown = set(coefficients) - set(FEATURES)
        if unknown:
            raise ValueError(
                f"unknown coefficient {sorted(unknown)[0]!r} (known: {', '.join(FEATURES)})"
            )
        if not (math.isfinite(tau) and tau > 0):
            raise ValueError(f"tau must be > 0, got {tau!r}")
        self.coefficients = {f: float(coefficients.get(f, 0.0)) for f in FEATURES}
        self.tau = float(tau)

    def features(self, x: QueryType, t: int, history: Sequence[TimedQuery]) -> np.ndarray[Any, Any]:
        recent = recent_hard = 0.0
        for h in history:
            if h.t > t:
                raise ValueError(f"history has a query at t={h.t} after t={t}")
            w = math.exp(-(t - h.t) / self.tau)
            recent += w
            if h.query_type.difficulty == "hard":
                recent_hard += w
        row = [1.0, float(x.difficulty == "hard")]
        row += [float(x.response == r) for r in RESPONSES[1:]]
        row += [float(x.distraction), recent, recent_hard]
        return np.array(row)

    def predict(self, query_type: QueryType, t: int, history: Sequence[TimedQuery] = ()) -> float:
        coef = np.array([self.coefficients[f] for f in FEATURES])
        return max(0.0, float(self.features(query_type, t, history) @ coef))

    @classmethod
    def fit(cls, ratings: Sequence[WorkloadRating], tau: float = 3.0) -> HistoryAwareWorkload:
        """Least-squares coefficients from logged ratings (minimum-norm when some
        features never vary in the data, e.g. no distraction was ever logged)."""
        if not ratings:
            raise ValueError("no ratings to fit")
        probe = cls({}, tau)
        x = np.stack([probe.features(r.query_type, r.t, r.history) for r in ratings])
        y = np.array([r.rating for r in ratings], dtype=float)
        if not np.all(np.isfinite(y)):
            raise ValueError("ratings must be finite numbers")
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        return cls(dict(zip(FEATURES, coef.tolist(), strict=True)), tau)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "tau": self.tau, "coefficients": dict(self.coefficients)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> HistoryAwareWorkload:
        return cls(dict(d["coefficients"]), float(d.get("tau", 3.0)))
