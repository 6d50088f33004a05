"""Planning recovery: policies that decide which module to ask and whether, by looking ahead
over the belief (beyond the paper). A shared layer beside :mod:`modularhil.belief`."""

from __future__ import annotations

from modularhil.planning.exact import (
    ExactPlanner,
    OptimumPoint,
    PlanningTooLarge,
    PlanValue,
    optimum_at,
)
from modularhil.planning.policy import PlannerPolicy

__all__ = [
    "ExactPlanner",
    "OptimumPoint",
    "PlanValue",
    "PlannerPolicy",
    "PlanningTooLarge",
    "optimum_at",
]
