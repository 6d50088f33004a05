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
from typing import Any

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


def torch_dropout_predictor(
    model: object, device: str = "cpu"
) -> Callable[[npt.NDArray[np.float64]], npt.ArrayLike]:
    """A numpy predictor from a torch module with its dropout layers left on.

    The rest of the model stays in eval mode (batch norm etc. frozen), as MC dropout
    needs; gradients are off. Needs torch (the ``clip`` extra pins torch==2.13.0).
    """
    try:
        import torch
    except ImportError:
        raise ImportError(
            "torch_dropout_predictor needs torch: pip install torch==2.13.0"
        ) from None
    net: Any = model
    net.eval()
    for layer in net.modules():
        if isinstance(layer, torch.nn.modules.dropout._DropoutNd):
            layer.train()

    def predict(x: npt.NDArray[np.float64]) -> npt.ArrayLike:
        with torch.no_grad():
            out = net(torch.as_tensor(x, dtype=torch.float32, device=device))
        result: npt.NDArray[np.float64] = out.detach().cpu().numpy().astype(np.float64)
        return result

    return predict
