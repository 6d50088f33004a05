"""Calibration toolkit: raw module scores -> calibrated confidences.

Every calibrator has the same interface (``fit(data)``, ``transform(scores)``,
``save``/``load_calibrator``). The paper's procedure is :class:`IntervalCalibrator`;
conformal, isotonic and temperature calibration go beyond it (its discussion names
them as future work). :mod:`~modularhil.calibration.metrics` measures reliability.
"""

from modularhil.calibration.base import Calibrator, NotFittedError
from modularhil.calibration.conformal import ConformalCalibrator
from modularhil.calibration.dataset import (
    CalibrationDataError,
    Instance,
    ModuleData,
    load_calibration,
    parse_rows,
)
from modularhil.calibration.intervals import RULES as INTERVAL_RULES
from modularhil.calibration.intervals import IntervalCalibrator
from modularhil.calibration.isotonic import IsotonicCalibrator
from modularhil.calibration.loading import CALIBRATORS, load_calibrator
from modularhil.calibration.mc_dropout import (
    MCDropoutResult,
    mc_dropout,
    torch_dropout_predictor,
    variance_confidence,
)
from modularhil.calibration.metrics import brier_score, expected_calibration_error, reliability_bins
from modularhil.calibration.temperature import TemperatureCalibrator

__all__ = [
    "CALIBRATORS",
    "INTERVAL_RULES",
    "CalibrationDataError",
    "Calibrator",
    "ConformalCalibrator",
    "Instance",
    "IntervalCalibrator",
    "IsotonicCalibrator",
    "MCDropoutResult",
    "ModuleData",
    "NotFittedError",
    "TemperatureCalibrator",
    "brier_score",
    "expected_calibration_error",
    "load_calibration",
    "load_calibrator",
    "mc_dropout",
    "parse_rows",
    "reliability_bins",
    "torch_dropout_predictor",
    "variance_confidence",
]
