"""Temperature scaling of a probability-like top score: p_T = sigmoid(logit(p) / T).

T is fitted by minimising the binary negative log-likelihood of "the top output was
right" (golden-section search on log T); T > 1 softens over-confident scores.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.base import Calibrator, F, NotFittedError
from modularhil.calibration.dataset import ModuleData
from modularhil.calibration.probabilities import as_probability, probability_scale

EPS = 1e-6


def _logit(p: F) -> F:
    q = np.clip(p, EPS, 1 - EPS)
    out: F = np.log(q / (1 - q))
    return out


def _nll(z: F, y: F, t: float) -> float:
    p = np.clip(1 / (1 + np.exp(-z / t)), EPS, 1 - EPS)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


class TemperatureCalibrator(Calibrator):
    method = "temperature"

    def __init__(self, direction: str = "higher") -> None:
        if direction != "higher":
            raise ValueError(
                "temperature scaling needs probability-like scores (direction 'higher')"
            )
        super().__init__(direction)
        self.temperature: float | None = None
        self.scale = 1.0

    def fit(self, data: ModuleData) -> Self:
        return self.fit_scores(data.top, data.correct, module=data.module)

    def fit_scores(self, scores: npt.ArrayLike, correct: npt.ArrayLike, module: str = "") -> Self:
        s = self._scores(scores)
        y = np.asarray(correct, dtype=float).reshape(-1)
        if s.size == 0 or s.size != y.size:
            raise ValueError("one correctness flag per score, at least one")
        self.scale = probability_scale(s)
        z = _logit(as_probability(s, self.scale))
        lo, hi = math.log(0.05), math.log(20.0)
        g = (math.sqrt(5) - 1) / 2
        a, b = lo, hi
        for _ in range(80):
            c, d = b - g * (b - a), a + g * (b - a)
            if _nll(z, y, math.exp(c)) <= _nll(z, y, math.exp(d)):
                b = d
            else:
                a = c
        self.temperature = math.exp((a + b) / 2)
        self.module = module
        return self

    def transform(self, scores: npt.ArrayLike) -> F:
        if self.temperature is None:
            raise NotFittedError("TemperatureCalibrator is not fitted")
        z = _logit(as_probability(self._scores(scores), self.scale))
        out: F = 1 / (1 + np.exp(-z / self.temperature))
        return out

    def params(self) -> dict[str, Any]:
        return {"temperature": self.temperature, "scale": self.scale}

    @classmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self:
        cal = cls(direction)
        cal.temperature = float(params["temperature"])
        cal.scale = float(params.get("scale", 1.0))
        return cal
