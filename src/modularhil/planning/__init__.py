"""Planning recovery: policies that decide which module to ask and whether, by looking ahead
over the belief (beyond the paper). A shared layer beside :mod:`modularhil.belief`.

:class:`ExactPlanner` / :class:`PlannerPolicy`: the exact optimum on small worlds;
:class:`RolloutPolicy`: a one-step lookahead over a cheap base policy, estimated on
sampled worlds, for any size."""

from __future__ import annotations

from modularhil.planning.exact import (
    ExactPlanner,
    OptimumPoint,
    PlanningTooLarge,
    PlanValue,
    optimum_at,
)
from modularhil.planning.policy import PlannerPolicy
from modularhil.planning.rollout import RolloutDecision, RolloutPolicy

__all__ = [
    "ExactPlanner",
    "OptimumPoint",
    "PlanValue",
    "PlannerPolicy",
    "PlanningTooLarge",
    "RolloutDecision",
    "RolloutPolicy",
    "optimum_at",
]
