"""Proxy objectives and the reward estimate r_hat (Eqs. 2-4, docs/semantics.md#proxy-objectives).

The selectors cannot know which modules are faulty, so they minimise proxies of the
one-step objective ``w * query cost + (1 - w) * (1 - r)``. With w = 0.5 the argmin is
that of ``query cost + task proxy``. Confidences are the current ones: a module that
has been answered (or is the candidate of a hypothetical query) counts with its
expert confidence. Products are taken in log space, so N = 100 modules at c = 0.1
neither underflow nor lose precision; a confidence of exactly 0 makes the product 0.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def log_product(c: FloatArray) -> float:
    """prod(c) computed as exp(sum(log c)); 0 when any entry is 0; 1 when empty."""
    if c.size == 0:
        return 1.0
    if np.any(c <= 0.0):
        return 0.0
    return float(np.exp(np.sum(np.log(c))))


def product_of_confidences(c: FloatArray) -> float:
    """P1 task proxy: 1 - prod c."""
    return 1.0 - log_product(np.asarray(c, dtype=np.float64))


def sum_of_uncertainties(c: FloatArray) -> float:
    """P2 task proxy: sum (1 - c) (a union bound on the failure probability)."""
    return float(np.sum(1.0 - np.asarray(c, dtype=np.float64)))


def redundancy_dependent(c: FloatArray, is_and: BoolArray) -> float:
    """P3 task proxy: (1 - prod over AND modules of c) + sum over OR modules of (1 - c).

    Each module is classed by its own gate, also in mixed structures.
    """
    c = np.asarray(c, dtype=np.float64)
    is_and = np.asarray(is_and, dtype=bool)
    return (1.0 - log_product(c[is_and])) + float(np.sum(1.0 - c[~is_and]))


def reward_estimate(c: FloatArray, is_and: BoolArray) -> float:
    """r_hat = 1 - P3 (not clipped: it may be negative when many OR modules are unsure)."""
    return 1.0 - redundancy_dependent(c, is_and)


TASK_PROXIES = ("product", "sum", "redundancy")
"""Names of the three task proxies P1, P2, P3 for :func:`proxy_objective`."""


def proxy_objective(
    kind: str,
    confidence: FloatArray,
    cost: FloatArray,
    queried: BoolArray,
    expert_confidence: FloatArray | float,
    is_and: BoolArray | None = None,
    w: float = 0.5,
) -> float:
    """The full proxy objective for querying the set ``queried`` now.

    ``w * sum(q over queried) + (1 - w) * task_proxy(c with queried -> c_expert)``.
    ``kind`` is ``product`` (P1), ``sum`` (P2) or ``redundancy`` (P3, needs ``is_and``).
    """
    c = np.array(confidence, dtype=np.float64)
    queried = np.asarray(queried, dtype=bool)
    ce = np.broadcast_to(np.asarray(expert_confidence, dtype=np.float64), c.shape)
    c[queried] = ce[queried]
    if kind == "product":
        task = product_of_confidences(c)
    elif kind == "sum":
        task = sum_of_uncertainties(c)
    elif kind == "redundancy":
        if is_and is None:
            raise ValueError("the redundancy-dependent proxy needs is_and")
        task = redundancy_dependent(c, is_and)
    else:
        raise ValueError(f"unknown proxy {kind!r} (use {', '.join(TASK_PROXIES)})")
    return w * float(np.sum(np.asarray(cost, dtype=np.float64)[queried])) + (1.0 - w) * task


def episode_objective(
    query_costs_per_step: list[float] | FloatArray,
    rewards_per_step: list[float] | FloatArray,
    w: float = 0.5,
) -> float:
    """The paper's J = (1/T) sum_t [w * (query costs at t) + (1 - w) * (1 - r(t))]."""
    q = np.asarray(query_costs_per_step, dtype=np.float64)
    r = np.asarray(rewards_per_step, dtype=np.float64)
    if q.shape != r.shape:
        raise ValueError("one query cost and one reward per timestep")
    if q.size == 0:
        return 0.0
    return float(np.mean(w * q + (1.0 - w) * (1.0 - r)))
