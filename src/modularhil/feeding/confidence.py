"""The four modules' confidence layer: one interval calibrator per module.

The paper calibrates every module with its interval rule (binary confidences) and,
in the heterogeneity study, uses c*/c_max for M1-M3 instead. One
:class:`ModuleConfidences` holds the four fitted calibrators and answers both; it is
saved as JSON (the fitted intervals are plain numbers), and the package ships one
fitted on the plate world (see :mod:`modularhil.feeding.calibration_data`).

The interval rule has two readings (:data:`~modularhil.calibration.intervals.RULES`):
the paper's (the default, and what a file without a ``rule`` holds) and the
one-sided one; :meth:`ModuleConfidences.with_rule` and ``load(path, rule=...)`` read
a fitted calibration by either.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from modularhil.calibration import IntervalCalibrator
from modularhil.calibration.intervals import check_rule
from modularhil.feeding.modules import MODULES, FeedingModule

__all__ = ["DIRECTIONS", "MODULES", "SHIPPED", "ModuleConfidences", "variance_score"]

DIRECTIONS: dict[FeedingModule, str] = {
    FeedingModule.FOOD_TYPE: "higher",
    FeedingModule.BOUNDING_BOX: "higher",
    FeedingModule.SKILL: "higher",
    FeedingModule.SKILL_PARAMETERS: "lower",  # MC-dropout variance: smaller is surer
}
SHIPPED = "feeding_calibration.json"


def variance_score(variance: float) -> float:
    """M4's raw score: log10 of the MC-dropout variance.

    Variance is heavy-tailed: on the raw values, mean - sd of the failures' variances
    falls below zero, so the failure interval swallows the success interval and the
    interval rule would never call M4 confident. The rule on log-variance is the same
    rule on a monotone transform (ours, not the paper's; docs/semantics.md#interval-rule).
    """
    return math.log10(max(float(variance), 1e-12))


class ModuleConfidences:
    """Raw module score -> confidence, by the paper's interval rule or normalised."""

    def __init__(self, calibrators: Mapping[str, IntervalCalibrator]) -> None:
        missing = [m for m in MODULES if m not in calibrators]
        if missing:
            raise ValueError(f"no calibrator for module {missing[0].value!r}")
        for m in MODULES:
            if calibrators[m].direction != DIRECTIONS[m]:
                raise ValueError(
                    f"module {m.value!r}: calibrator direction must be {DIRECTIONS[m]!r}"
                )
        self.calibrators = dict(calibrators)

    @property
    def rule(self) -> str:
        """The interval rule's reading: ``paper`` or ``one-sided`` (``mixed`` when the
        modules' calibrators disagree, as only a hand-edited file can make them)."""
        rules = {self.calibrators[m].rule for m in MODULES}
        return rules.pop() if len(rules) == 1 else "mixed"

    def with_rule(self, rule: str) -> ModuleConfidences:
        """The same fit, every module read by ``rule`` (``paper`` or ``one-sided``)."""
        check_rule(rule)
        return ModuleConfidences({m.value: self.calibrators[m].with_rule(rule) for m in MODULES})

    def binary(self, module: str, score: float) -> float:
        """The paper's calibrated confidence: 0 or 1."""
        return float(self.calibrators[module].transform([score])[0])

    def normalised(self, module: str, score: float) -> float:
        """c*/c_max (or c_min/c* for variance), clipped to [0, 1] (heterogeneity study)."""
        return float(self.calibrators[module].normalised([score])[0])

    def to_dict(self) -> dict[str, Any]:
        return {m.value: self.calibrators[m].to_dict() for m in MODULES}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], rule: str | None = None) -> ModuleConfidences:
        """From :meth:`to_dict`'s form; ``rule`` overrides the file's reading."""
        cals = {}
        for m in MODULES:
            if m not in data:
                raise ValueError(f"calibration file has no entry for module {m.value!r}")
            d = data[m]
            cal = IntervalCalibrator.from_params(d["params"], d.get("direction", DIRECTIONS[m]))
            cal.module = m.value
            cals[m.value] = cal
        conf = cls(cals)
        return conf if rule is None else conf.with_rule(rule)

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, p)
        return p

    @classmethod
    def load(cls, path: str | Path | None = None, rule: str | None = None) -> ModuleConfidences:
        """A saved calibration; None loads the one shipped with the package. ``rule``
        (``paper`` or ``one-sided``) overrides the reading the file holds."""
        if rule is not None:
            check_rule(rule)
        if path is None:
            text = resources.files("modularhil").joinpath("data", SHIPPED).read_text()
        else:
            p = Path(path)
            if not p.exists():
                raise FileNotFoundError(f"{p}: no such calibration file")
            text = p.read_text()
        return cls.from_dict(json.loads(text), rule)

    def describe(self) -> dict[str, dict[str, Any]]:
        return {m.value: self.calibrators[m].params() for m in MODULES}
