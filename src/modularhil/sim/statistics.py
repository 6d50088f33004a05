"""Summary statistics of per-trial metrics as the CLI and the report print them."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt


def describe(values: npt.NDArray[np.float64]) -> dict[str, float]:
    """mean, median and quartiles (numpy's default linear percentiles)."""
    if values.size == 0:
        nan = float("nan")
        return {"mean": nan, "median": nan, "q1": nan, "q3": nan}
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {"mean": float(values.mean()), "median": float(med), "q1": float(q1), "q3": float(q3)}


def describe_all(columns: Mapping[str, npt.NDArray[np.float64]]) -> dict[str, dict[str, float]]:
    return {k: describe(v) for k, v in columns.items()}
