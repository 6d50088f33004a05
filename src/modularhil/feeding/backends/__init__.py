"""Backends of the four bite-acquisition modules (offline trained, and real)."""

from modularhil.feeding.backends.base import (
    BoxBackend,
    Detection,
    FoodTypeBackend,
    ParamsBackend,
    ParamsPrediction,
    Ranked,
    SkillBackend,
    percentages,
)

__all__ = [
    "BoxBackend",
    "Detection",
    "FoodTypeBackend",
    "ParamsBackend",
    "ParamsPrediction",
    "Ranked",
    "SkillBackend",
    "percentages",
]
