"""Calibration datasets: the documented format and a loader that names bad rows.

Long format, one row per ranked candidate output of one calibration instance
(CSV or Parquet):

=============  ==============================================================
column         meaning
=============  ==============================================================
module         the module's name (one file may hold several modules)
instance       instance id (rows of one instance share it)
rank           1 for the module's top choice, 2 for the second, ...
candidate      the candidate output (a label, a skill; empty for score-only rows)
score          the raw score (probability in %, detector score, variance, ...)
ground_truth   the correct output (label modules; empty for score-only modules)
success        1/0 for score-only modules (detectors, variance-based modules):
               whether this output was right; empty for label modules
=============  ==============================================================

A label module's instance has ranks 1..k with candidates and one ground truth; a
score-only module's instance has one row (rank 1) with a success flag. The simplest
format is also accepted: a CSV with columns ``top_score,second_score``, one row per
instance (a label module whose top choice was right, as in the paper's M1 rule).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

F = npt.NDArray[np.float64]
COLUMNS = ("module", "instance", "rank", "candidate", "score", "ground_truth", "success")
SIMPLE_COLUMNS = ("top_score", "second_score")


class CalibrationDataError(ValueError):
    """A calibration file is malformed; the message names the row and the reason."""


@dataclass
class Instance:
    """One calibration instance of one module."""

    instance: str
    scores: list[float] = field(default_factory=list)  # by rank
    candidates: list[str] = field(default_factory=list)
    ground_truth: str | None = None
    success: bool | None = None

    @property
    def correct(self) -> bool:
        if self.success is not None:
            return self.success
        return bool(self.candidates) and self.candidates[0] == self.ground_truth


@dataclass
class ModuleData:
    """All instances of one module, with the views the calibrators need."""

    module: str
    instances: list[Instance]

    @property
    def score_only(self) -> bool:
        return all(i.success is not None for i in self.instances)

    @property
    def top(self) -> F:
        return np.array([i.scores[0] for i in self.instances], dtype=float)

    @property
    def second(self) -> F:
        """Second-choice scores (label modules; instances with one candidate skipped)."""
        return np.array([i.scores[1] for i in self.instances if len(i.scores) > 1], dtype=float)

    @property
    def correct(self) -> npt.NDArray[np.bool_]:
        return np.array([i.correct for i in self.instances], dtype=bool)

    def top_and_counterpart(self) -> tuple[F, F]:
        """The interval rule's two score lists: (top, second) for label modules,
        (successes, failures) for score-only ones."""
        if self.score_only:
            ok = self.correct
            return self.top[ok], self.top[~ok]
        return self.top, self.second


def _num(value: Any, row: int, column: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise CalibrationDataError(f"row {row}: {column} {value!r} is not a number") from None
    if math.isnan(x) or math.isinf(x):
        raise CalibrationDataError(f"row {row}: {column} must be finite, got {value!r}")
    return x


def _blank(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v)) or str(v).strip() == ""


def read_rows(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """Header and rows of a CSV or Parquet file (row numbers count the header as 1)."""
    p = Path(path)
    if not p.exists():
        raise CalibrationDataError(f"{p}: no such file")
    if p.suffix.lower() == ".parquet":
        import pandas as pd

        df = pd.read_parquet(p)
        return list(df.columns), df.to_dict("records")
    with p.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or [])
        return header, list(reader)


def load_calibration(path: str | Path) -> dict[str, ModuleData]:
    """Read a calibration file (full or simple format) into per-module data."""
    header, rows = read_rows(path)
    if set(SIMPLE_COLUMNS) <= set(header) and "module" not in header:
        return {"module": _simple(rows)}
    missing = [c for c in ("module", "instance", "rank", "score") if c not in header]
    if missing:
        raise CalibrationDataError(
            f"{path}: missing column {missing[0]!r} (need {', '.join(COLUMNS)}, or the "
            f"simple format {', '.join(SIMPLE_COLUMNS)})"
        )
    return parse_rows(rows)


def _simple(rows: Iterable[Mapping[str, Any]]) -> ModuleData:
    out = []
    for n, r in enumerate(rows, start=2):
        top = _num(r.get("top_score"), n, "top_score")
        second = _num(r.get("second_score"), n, "second_score")
        if second > top:
            raise CalibrationDataError(f"row {n}: second_score {second} above top_score {top}")
        out.append(Instance(str(n - 1), [top, second], ["top", "second"], "top"))
    if not out:
        raise CalibrationDataError("no calibration rows")
    return ModuleData("module", out)


def parse_rows(rows: Iterable[Mapping[str, Any]]) -> dict[str, ModuleData]:
    by: dict[tuple[str, str], Instance] = {}
    ranks: dict[tuple[str, str], list[int]] = {}
    order: list[tuple[str, str]] = []
    for n, r in enumerate(rows, start=2):
        module = r.get("module")
        if _blank(module):
            raise CalibrationDataError(f"row {n}: empty module")
        inst = r.get("instance")
        if _blank(inst):
            raise CalibrationDataError(f"row {n}: empty instance id")
        rank_f = _num(r.get("rank"), n, "rank")
        if rank_f != int(rank_f) or rank_f < 1:
            raise CalibrationDataError(
                f"row {n}: rank must be a positive integer, got {r.get('rank')!r}"
            )
        score = _num(r.get("score"), n, "score")
        key = (str(module), str(inst))
        if key not in by:
            by[key] = Instance(str(inst))
            ranks[key] = []
            order.append(key)
        it = by[key]
        if int(rank_f) in ranks[key]:
            raise CalibrationDataError(
                f"row {n}: rank {int(rank_f)} repeated for instance {inst!r}"
            )
        ranks[key].append(int(rank_f))
        success = r.get("success")
        gt = r.get("ground_truth")
        if not _blank(success):
            flag = str(success).strip().lower()
            if flag not in ("1", "0", "true", "false", "1.0", "0.0"):
                raise CalibrationDataError(f"row {n}: success must be 1/0, got {success!r}")
            it.success = flag in ("1", "true", "1.0")
        elif _blank(gt):
            raise CalibrationDataError(
                f"row {n}: needs a ground_truth (label module) or a success flag (score-only)"
            )
        if not _blank(gt):
            if it.ground_truth is not None and it.ground_truth != str(gt):
                raise CalibrationDataError(
                    f"row {n}: ground_truth differs within instance {inst!r}"
                )
            it.ground_truth = str(gt)
        it.scores.append(score)
        it.candidates.append("" if _blank(r.get("candidate")) else str(r.get("candidate")))
    out: dict[str, ModuleData] = {}
    for key in order:
        it = by[key]
        rk = ranks[key]
        perm = sorted(range(len(rk)), key=lambda i: rk[i])
        if sorted(rk) != list(range(1, len(rk) + 1)):
            raise CalibrationDataError(
                f"instance {key[1]!r} of {key[0]!r}: ranks must be 1..{len(rk)}"
            )
        it.scores = [it.scores[i] for i in perm]
        it.candidates = [it.candidates[i] for i in perm]
        out.setdefault(key[0], ModuleData(key[0], [])).instances.append(it)
    if not out:
        raise CalibrationDataError("no calibration rows")
    return out
