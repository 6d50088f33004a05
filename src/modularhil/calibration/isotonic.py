"""Isotonic calibration: P(correct | score) as a monotone step function (PAV)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.base import Calibrator, F, NotFittedError
from modularhil.calibration.dataset import ModuleData


def pool_adjacent_violators(y: F, w: F | None = None) -> F:
    """The non-decreasing sequence closest to ``y`` in weighted least squares."""
    w = np.ones_like(y) if w is None else w
    vals: list[float] = []
    weights: list[float] = []
    counts: list[int] = []
    for yi, wi in zip(y.tolist(), w.tolist(), strict=True):
        vals.append(yi)
        weights.append(wi)
        counts.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            v2, w2, c2 = vals.pop(), weights.pop(), counts.pop()
            v1, w1, c1 = vals.pop(), weights.pop(), counts.pop()
            vals.append((v1 * w1 + v2 * w2) / (w1 + w2))
            weights.append(w1 + w2)
            counts.append(c1 + c2)
    out: F = np.repeat(np.array(vals), counts)
    return out


class IsotonicCalibrator(Calibrator):
    method = "isotonic"

    def __init__(self, direction: str = "higher") -> None:
        super().__init__(direction)
        self.x: F | None = None
        self.y: F | None = None

    def _key(self, s: F) -> F:
        out: F = s if self.direction == "higher" else -s
        return out

    def fit(self, data: ModuleData) -> Self:
        return self.fit_scores(data.top, data.correct, module=data.module)

    def fit_scores(self, scores: npt.ArrayLike, correct: npt.ArrayLike, module: str = "") -> Self:
        s = self._key(self._scores(scores))
        c = np.asarray(correct, dtype=float).reshape(-1)
        if s.size == 0 or s.size != c.size:
            raise ValueError("one correctness flag per score, at least one")
        order = np.argsort(s, kind="stable")
        fitted = pool_adjacent_violators(c[order])
        xs, idx = np.unique(s[order], return_index=True)
        # the fitted value of a group of equal scores is its last (largest) member's
        ends = np.append(idx[1:], s.size) - 1
        self.x, self.y = xs, fitted[ends]
        self.module = module
        return self

    def transform(self, scores: npt.ArrayLike) -> F:
        if self.x is None or self.y is None:
            raise NotFittedError("IsotonicCalibrator is not fitted")
        out: F = np.interp(self._key(self._scores(scores)), self.x, self.y)
        return out

    def params(self) -> dict[str, Any]:
        return {
            "x": None if self.x is None else self.x.tolist(),
            "y": None if self.y is None else self.y.tolist(),
        }

    @classmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self:
        cal = cls(direction)
        cal.x = np.array(params["x"], dtype=float)
        cal.y = np.array(params["y"], dtype=float)
        return cal
