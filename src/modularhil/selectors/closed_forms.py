"""Closed forms shared by the proxy-based selectors (all vectorised, log space)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from modularhil.view import SelectionView

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def product_excluding_each(c: FloatArray, members: BoolArray) -> tuple[float, FloatArray]:
    """prod over ``members`` of c, and for every i the same product without c_i.

    Returned as (full product, array of products without i). For i outside
    ``members`` the second value is the full product. Exact zeros are counted
    rather than logged, so one zero makes every product that contains it 0.
    """
    zero = members & (c <= 0.0)
    nzero = int(np.count_nonzero(zero))
    logc = np.log(np.where(members & ~zero, c, 1.0))
    total = float(logc.sum())
    full = 0.0 if nzero else float(np.exp(total))
    rest_zero = nzero - zero.astype(np.int64)
    without = np.where(rest_zero > 0, 0.0, np.exp(total - logc))
    return full, np.where(members, without, full)


def p3_with_each_answered(view: SelectionView) -> FloatArray:
    """P3 (redundancy-dependent task proxy) if module i alone were answered now.

    P3 = (1 - prod_{AND} c) + sum_{OR} (1 - c), with c_i -> c_expert_i.
    """
    c, ce, g = view.confidence, view.expert_confidence, view.is_and
    _, and_without = product_excluding_each(c, g)
    and_prod = np.where(g, and_without * ce, and_without)
    unc = 1.0 - c
    or_sum = float(unc[~g].sum())
    or_term = np.where(g, or_sum, or_sum - unc + (1.0 - ce))
    out: FloatArray = 1.0 - and_prod + or_term
    return out


SAFE_PRODUCT = 1e-290
"""Below this the product is recomputed exactly in log space, one term at a time."""


def brute_force_objective(view: SelectionView) -> FloatArray:
    """q_i + P3 with i answered, for every module (BruteForce's and MIP's objective).

    Fast path: with P the product of the AND confidences (log space) and S the OR
    uncertainty sum, answering AND module i gives 1 - P c_expert_i / c_i + S, and
    OR module i gives 1 - P + S - (1 - c_i) + (1 - c_expert_i). Zeros or an
    underflowing P take the exact per-term path of :func:`p3_with_each_answered`.
    """
    c, ce, g = view.confidence, view.expert_confidence, view.is_and
    all_and = bool(g.all())
    c_and = c if all_and else np.where(g, c, 1.0)
    if c_and.min() <= 0.0:
        out: FloatArray = view.cost + p3_with_each_answered(view)
        return out
    p = math.exp(float(np.log(c_and).sum()))
    if p < SAFE_PRODUCT:
        out = view.cost + p3_with_each_answered(view)
        return out
    if all_and:
        out = view.cost - (p * ce / c) + 1.0
        return out
    s = float(np.sum(1.0 - c, where=~g))
    out = view.cost - np.where(g, p * ce / c_and, (p + ce) - c) + (1.0 + s)
    return out
