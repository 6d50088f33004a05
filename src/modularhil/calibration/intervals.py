"""The paper's interval calibration (appendix "Calibration Datasets and Confidence
Intervals", "Calibrated Confidence Scores").

From a module's calibration data: the top-choice scores give I_top = [mu* - sigma*,
mu* + sigma*]; the second-choice scores (label modules) or the failure scores
(detectors, variance-based modules) give I_second = [mu+ - sigma+, mu+ + sigma+];
sigma is the population standard deviation (docs/semantics.md#interval-rule). A raw score c* is
calibrated to 0 if it lies outside I_top or inside I_second, else to 1.

The rule has two readings (``rule``; docs/semantics.md#interval-rule):

- ``"paper"`` (the default): the paper's words, 0 outside I_top on either side. It
  reads the same whichever way the score points, and gives 0 to the scores beyond
  I_top's confident end, i.e. to the surest outputs.
- ``"one-sided"`` (*ours*): only I_top's unconfident end bounds the confident
  region. A score on the confident side of I_top counts as inside it: for
  ``direction="higher"`` c* is confident when c* >= mu* - sigma* (above I_top too),
  for ``direction="lower"`` when c* <= mu* + sigma* (below I_top too). The I_second
  test is the same in both readings: a score inside I_second is 0.

``direction`` also matters for the normalised confidence of the heterogeneity study:
c*/c_max (higher is better) or c_min/c* (lower is better, e.g. variance).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.base import Calibrator, F, NotFittedError
from modularhil.calibration.dataset import ModuleData

RULES = ("paper", "one-sided")
"""The interval rule's readings: ``paper`` (0 outside I_top on either side) and
``one-sided`` (beyond I_top's confident end counts as confident)."""
DEFAULT_RULE = "paper"


def check_rule(rule: str) -> str:
    """``rule`` if it is one of :data:`RULES`, else a ValueError naming them."""
    if rule not in RULES:
        raise ValueError(f"interval rule must be 'paper' or 'one-sided', got {rule!r}")
    return rule


def interval(values: F) -> tuple[float, float] | None:
    """[mean - sd, mean + sd] with the population sd; None for no values."""
    if values.size == 0:
        return None
    mu, sd = float(values.mean()), float(values.std(ddof=0))
    return mu - sd, mu + sd


class IntervalCalibrator(Calibrator):
    method = "intervals"

    def __init__(self, direction: str = "higher", rule: str = DEFAULT_RULE) -> None:
        super().__init__(direction)
        self.rule = check_rule(rule)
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
        if self.rule == "paper":
            conf = (c >= lo) & (c <= hi)
        elif self.direction == "higher":
            conf = c >= lo
        else:
            conf = c <= hi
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

    def beyond_top(self, scores: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Which scores lie beyond I_top's confident end (above it for ``higher``,
        below it for ``lower``): where the two readings can differ."""
        if self.top is None:
            raise NotFittedError("IntervalCalibrator is not fitted")
        c = self._scores(scores)
        out: npt.NDArray[np.bool_] = (
            c > self.top[1] if self.direction == "higher" else (c < self.top[0])
        )
        return out

    def with_rule(self, rule: str) -> IntervalCalibrator:
        """A copy with the same fit, read by ``rule``."""
        cal = IntervalCalibrator(self.direction, rule)
        cal.module = self.module
        cal.top, cal.second = self.top, self.second
        cal.c_max, cal.c_min = self.c_max, self.c_min
        return cal

    def params(self) -> dict[str, Any]:
        """The fit, and the rule when it is not the paper's (a file without ``rule``
        is read by the paper's rule, so the default output is unchanged)."""
        out: dict[str, Any] = {
            "top_interval": None if self.top is None else list(self.top),
            "second_interval": None if self.second is None else list(self.second),
            "c_max": self.c_max,
            "c_min": self.c_min,
        }
        if self.rule != DEFAULT_RULE:
            out["rule"] = self.rule
        return out

    @classmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self:
        cal = cls(direction, str(params.get("rule", DEFAULT_RULE)))
        t, s = params.get("top_interval"), params.get("second_interval")
        cal.top = None if t is None else (float(t[0]), float(t[1]))
        cal.second = None if s is None else (float(s[0]), float(s[1]))
        cal.c_max = params.get("c_max")
        cal.c_min = params.get("c_min")
        return cal
