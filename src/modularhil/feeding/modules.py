"""The four bite-acquisition modules, named once.

:class:`FeedingModule` is a :class:`~enum.StrEnum` whose values are the graph's
module names (``"food_type"``, ...): a member *is* that string (equal, same hash,
written as it in JSON and f-strings), so every file on disk (session logs,
calibration files, feedback stores) is unchanged, while code names a module by a
member instead of a literal. The graph itself is built on the plain strings
(:attr:`FeedingModule.value`), so events and logs carry ordinary strings.
"""

from __future__ import annotations

from enum import StrEnum


class FeedingModule(StrEnum):
    """M1-M4 of the bite-acquisition chain."""

    FOOD_TYPE = "food_type"
    """M1: which food to pick up (from the plate image)."""
    BOUNDING_BOX = "bounding_box"
    """M2: a box around an item of that food."""
    SKILL = "skill"
    """M3: skewer, scoop or twirl (from the box's crop)."""
    SKILL_PARAMETERS = "skill_parameters"
    """M4: two points on the crop that parametrise the skill."""


MODULES: tuple[FeedingModule, ...] = tuple(FeedingModule)
"""M1-M4 in pipeline order."""
MODULE_NAMES: tuple[str, ...] = tuple(m.value for m in MODULES)
"""The same as plain strings: the graph's module names."""

OUTPUT_KEY: dict[FeedingModule, str] = {
    FeedingModule.FOOD_TYPE: "food",
    FeedingModule.BOUNDING_BOX: "box",
    FeedingModule.SKILL: "skill",
    FeedingModule.SKILL_PARAMETERS: "params",
}
"""Each module's own part of the chain's output: every module passes its parent's
output dict on with its own key added (``{"food": ..., "box": ..., ...}``)."""
