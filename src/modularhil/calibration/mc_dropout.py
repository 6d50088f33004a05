"""Monte Carlo dropout: confidence from the spread of a stochastic predictor.

``predict`` is any stochastic function from a batch of inputs to a batch of outputs
(a network with dropout left on at inference, as the paper does for RT-1). The input
is repeated K times (default 16) in one batch, so the passes run together; the mean
over passes is the prediction and the variance (summed over output dimensions) the
uncertainty. :func:`variance_confidence` maps variance to (0, 1]; calibrate it with
an :class:`~modularhil.calibration.IntervalCalibrator` (direction ``lower``) or a
conformal one for a real module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MCDropoutResult:
    mean: F
    """Mean prediction per input, shape (n, *output)."""
    variance: F
    """Variance over passes summed over output dimensions, shape (n,)."""
    confidence: F
    """exp(-variance / scale), shape (n,)."""


def variance_confidence(variance: npt.ArrayLike, scale: float = 1.0) -> F:
    """exp(-variance / scale): 1 for no spread, falling as the passes disagree."""
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale!r}")
    out: F = np.exp(-np.asarray(variance, dtype=float) / scale)
    return out


def mc_dropout(
    predict: Callable[[npt.NDArray[np.float64]], npt.ArrayLike],
    inputs: npt.ArrayLike,
    passes: int = 16,
    scale: float = 1.0,
) -> MCDropoutResult:
    """Run ``passes`` stochastic passes over ``inputs`` (shape (n, ...)) in one batch."""
    if passes < 2:
        raise ValueError("MC dropout needs at least 2 passes")
    x = np.asarray(inputs, dtype=np.float64)
    n = x.shape[0]
    batch = np.repeat(x[None, ...], passes, axis=0).reshape(passes * n, *x.shape[1:])
    y = np.asarray(predict(batch), dtype=float)
    if y.shape[0] != passes * n:
        raise ValueError(f"predict returned {y.shape[0]} outputs for {passes * n} inputs")
    y = y.reshape(passes, n, *y.shape[1:])
    mean = y.mean(axis=0)
    var = y.var(axis=0, ddof=0).reshape(n, -1).sum(axis=1)
    return MCDropoutResult(mean, var, variance_confidence(var, scale))
