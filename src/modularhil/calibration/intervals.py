"""The paper's interval calibration (appendix "Calibration Datasets and Confidence
Intervals", "Calibrated Confidence Scores").

From a module's calibration data: the top-choice scores give I_top = [mu* - sigma*,
mu* + sigma*]; the second-choice scores (label modules) or the failure scores
(detectors, variance-based modules) give I_second = [mu+ - sigma+, mu+ + sigma+];
sigma is the population standard deviation (docs/semantics.md#interval-rule). A raw score c* is
calibrated to 0 if it lies outside I_top or inside I_second, else to 1. The rule
reads the same whichever way the score points; ``direction`` matters for the
normalised confidence of the heterogeneity study: c*/c_max (higher is better) or
c_min/c* (lower is better, e.g. variance).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.base import Calibrator, F, NotFittedError
from modularhil.calibration.dataset import ModuleData


def interval(values: F) -> tuple[float, float] | None:
    """[mean - sd, mean + sd] with the population sd; None for no values."""
    if values.size == 0:
        return None
    mu, sd = float(values.mean()), float(values.std(ddof=0))
    return mu - sd, mu + sd


class IntervalCalibrator(Calibrator):
    method = "intervals"

    def __init__(self, direction: str = "higher") -> None:
        super().__init__(direction)
        self.top: tuple[float, float] | None = None
        self.second: tuple[float, float] | None = None
        self.c_max: float | None = None
        self.c_min: float | None = None

    def fit(self, data: ModuleData) -> Self:
        top, other = data.top_and_counterpart()
        if top.size == 0:
            raise ValueError(f"module {data.module!r}: no top-choice (or success) scores to fit")
        self.module = data.module
        self.top = interval(top)
        self.second = interval(other)
        self.c_max, self.c_min = float(top.max()), float(top.min())
        return self

    def fit_scores(self, top: npt.ArrayLike, second: npt.ArrayLike) -> Self:
        """Fit from the two score lists directly."""
        t, s = self._scores(top), self._scores(second)
        if t.size == 0:
            raise ValueError("no top-choice scores to fit")
        self.top, self.second = interval(t), interval(s)
        self.c_max, self.c_min = float(t.max()), float(t.min())
        return self

    def transform(self, scores: npt.ArrayLike) -> F:
        if self.top is None:
            raise NotFittedError("IntervalCalibrator is not fitted")
        c = self._scores(scores)
        lo, hi = self.top
        conf = (c >= lo) & (c <= hi)
        if self.second is not None:
            lo2, hi2 = self.second
            conf &= ~((c >= lo2) & (c <= hi2))
        out: F = conf.astype(np.float64)
        return out

    def normalised(self, scores: npt.ArrayLike) -> F:
        """c*/c_max (higher is better) or c_min/c* (lower is better), clipped to [0, 1]."""
        if self.c_max is None or self.c_min is None:
            raise NotFittedError("IntervalCalibrator is not fitted")
        c = self._scores(scores)
        with np.errstate(divide="ignore", invalid="ignore"):
            raw = c / self.c_max if self.direction == "higher" else self.c_min / c
        out: F = np.clip(np.nan_to_num(raw, nan=0.0, posinf=1.0), 0.0, 1.0)
        return out

    def params(self) -> dict[str, Any]:
        return {
            "top_interval": None if self.top is None else list(self.top),
            "second_interval": None if self.second is None else list(self.second),
            "c_max": self.c_max,
            "c_min": self.c_min,
        }

    @classmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self:
        cal = cls(direction)
        t, s = params.get("top_interval"), params.get("second_interval")
        cal.top = None if t is None else (float(t[0]), float(t[1]))
        cal.second = None if s is None else (float(s[0]), float(s[1]))
        cal.c_max = params.get("c_max")
        cal.c_min = params.get("c_min")
        return cal
