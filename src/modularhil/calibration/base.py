"""One interface for every calibrator: ``fit(data)``, ``transform(scores)``, JSON."""

from __future__ import annotations

import json
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
import numpy.typing as npt

from modularhil.calibration.dataset import ModuleData

F = npt.NDArray[np.float64]
DIRECTIONS = ("higher", "lower")
"""``higher``: a larger raw score means more confident (probabilities, detector
scores); ``lower``: a smaller one does (MC-dropout variance)."""


class NotFittedError(RuntimeError):
    pass


class Calibrator(ABC):
    """Maps a module's raw top-choice scores to calibrated confidences in [0, 1]."""

    method: ClassVar[str] = "custom"

    def __init__(self, direction: str = "higher") -> None:
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be 'higher' or 'lower', got {direction!r}")
        self.direction = direction
        self.module = ""

    @abstractmethod
    def fit(self, data: ModuleData) -> Self:
        """Learn from a module's calibration data; returns self."""

    @abstractmethod
    def transform(self, scores: npt.ArrayLike) -> F:
        """Calibrated confidences for raw top-choice scores."""

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """Fitted parameters as plain data."""

    @classmethod
    @abstractmethod
    def from_params(cls, params: Mapping[str, Any], direction: str) -> Self: ...

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "module": self.module,
            "direction": self.direction,
            "params": self.params(),
        }

    def save(self, path: str | Path) -> None:
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, p)

    @staticmethod
    def _scores(scores: npt.ArrayLike) -> F:
        s = np.asarray(scores, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(s)):
            raise ValueError("scores must be finite numbers")
        return s
