"""Split-conformal calibration: prediction sets with a coverage guarantee.

Nonconformity of a calibration instance is 1 - p(true output) for probability-like
scores (the true output's probability among the candidates; 0 if it is absent) or
the raw score itself for lower-is-better scores (a failure counts as infinitely
nonconforming). q_hat is the ceil((n + 1)(1 - alpha)) / n empirical quantile, so a
new instance's set {outputs with nonconformity <= q_hat} holds the true output with
probability >= 1 - alpha. The confidence of a top output is 1 when it is in the set
on its own, 1/|set| when others share the set, and 0 when it is outside it; with a
top score alone (``transform``), other candidates are unknown, so it is 1 when the
top output is in the set.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.base import Calibrator, F, NotFittedError
from modularhil.calibration.dataset import ModuleData
from modularhil.calibration.probabilities import as_probability, probability_scale


class ConformalCalibrator(Calibrator):
    method = "conformal"

    def __init__(self, direction: str = "higher", alpha: float = 0.1) -> None:
        super().__init__(direction)
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
        self.alpha = float(alpha)
        self.q_hat: float | None = None
        self.scale = 1.0

    def _nonconformity(self, s: F) -> F:
        if self.direction == "lower":
            return s
        out: F = 1.0 - as_probability(s, self.scale)
        return out

    def fit(self, data: ModuleData) -> Self:
        all_scores = np.concatenate([np.asarray(i.scores, dtype=float) for i in data.instances])
        if self.direction == "higher":
            self.scale = probability_scale(all_scores)
        r = []
        for inst in data.instances:
            if inst.success is not None:  # score-only module: the output was right or not
                ok = inst.success
                r.append(
                    float(self._nonconformity(np.array([inst.scores[0]]))[0]) if ok else math.inf
                )
            elif inst.ground_truth in inst.candidates:
                k = inst.candidates.index(inst.ground_truth)
                r.append(float(self._nonconformity(np.array([inst.scores[k]]))[0]))
            else:
                r.append(1.0 if self.direction == "higher" else math.inf)
        self._set_quantile(np.array(r))
        self.module = data.module
        return self

    def fit_nonconformity(self, values: npt.ArrayLike) -> Self:
        self._set_quantile(np.asarray(values, dtype=float).reshape(-1))
        return self

    def _set_quantile(self, r: F) -> None:
        n = r.size
        if n == 0:
            raise ValueError("no calibration instances")
        level = math.ceil((n + 1) * (1 - self.alpha)) / n
        self.q_hat = math.inf if level > 1 else float(np.quantile(r, level, method="higher"))

    def transform(self, scores: npt.ArrayLike) -> F:
        if self.q_hat is None:
            raise NotFittedError("ConformalCalibrator is not fitted")
        out: F = (self._nonconformity(self._scores(scores)) <= self.q_hat).astype(np.float64)
        return out

    def prediction_set(self, candidate_scores: Sequence[float]) -> list[int]:
        """Indices of the candidates in the conformal set."""
        if self.q_hat is None:
            raise NotFittedError("ConformalCalibrator is not fitted")
        r = self._nonconformity(self._scores(candidate_scores))
        return [int(i) for i in np.flatnonzero(r <= self.q_hat)]

    def set_confidence(self, candidate_scores: Sequence[float]) -> float:
        """Confidence of the top candidate (index 0) from its set: 1/|set| or 0."""
        members = self.prediction_set(candidate_scores)
        return 1.0 / len(members) if 0 in members else 0.0

    def params(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "q_hat": self.q_hat, "scale": self.scale}

    @classmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self:
        cal = cls(direction, float(params.get("alpha", 0.1)))
        q = params.get("q_hat")
        cal.q_hat = None if q is None else float(q)
        cal.scale = float(params.get("scale", 1.0))
        return cal
