"""Loading saved calibrators: the registry of methods by name."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from modularhil.calibration.base import Calibrator
from modularhil.calibration.conformal import ConformalCalibrator
from modularhil.calibration.intervals import IntervalCalibrator
from modularhil.calibration.isotonic import IsotonicCalibrator
from modularhil.calibration.temperature import TemperatureCalibrator

CALIBRATORS: dict[str, type[Calibrator]] = {
    c.method: c
    for c in (IntervalCalibrator, ConformalCalibrator, IsotonicCalibrator, TemperatureCalibrator)
}


def load_calibrator(source: str | Path | Mapping[str, Any]) -> Calibrator:
    """A calibrator saved with :meth:`Calibrator.save` (or its ``to_dict`` data)."""
    data = source if isinstance(source, Mapping) else json.loads(Path(source).read_text())
    method = data.get("method")
    if method not in CALIBRATORS:
        raise ValueError(
            f"unknown calibration method {method!r} (choose from {', '.join(CALIBRATORS)})"
        )
    cal = CALIBRATORS[method].from_params(data["params"], data.get("direction", "higher"))
    cal.module = str(data.get("module", ""))
    return cal
