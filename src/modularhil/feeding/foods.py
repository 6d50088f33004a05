"""The foods of the paper's plates and more: appearance, skills, parameter geometry.

Appearance is what the offline perception backends see: base colours (RGB, with
weights), a texture (noise amplitude and pattern), a shape and a size range in
pixels (semi-axes of the item at the plate's scale), and how it catches the light
(``bulge``: how domed it is; ``shine``: the specular exponent, 0 for matte).
Look-alikes are deliberate (cantaloupe and mashed potatoes, honeydew and lettuce,
cherry tomato and strawberry), so errors come from appearance, not from injected
coin flips.

Which skill acquires an item depends on the item, not only on its food
(:meth:`Food.skill_for`): a whole melon cube is skewered, a broken piece of it is
scooped (a fork splits it further); mashed potatoes and rice are always scooped,
spaghetti always twirled; an item whose major semi-axis is below the food's
``small_below`` is scooped (too small for the tines). ``breaks``: whether a failed
attempt can break a whole item into pieces (soft fruit, meat; not a tomato's skin,
a lettuce leaf or a heap of mash).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

SKILLS = ("skewer", "scoop", "twirl")
FORMS = ("whole", "piece")
"""An item's form: as served, or a piece broken off (smaller, irregular, one cut side)."""
PIECE_SCALE = 0.62
"""A piece's semi-axes relative to the whole item it was broken from."""


@dataclass(frozen=True)
class Food:
    name: str
    colours: tuple[tuple[int, int, int], ...]
    texture: float
    """Noise amplitude (0..1 of full scale)."""
    pattern: str
    """``smooth``, ``speckled``, ``striped`` or ``strands``."""
    shape: str
    """``ellipse``, ``round``, ``blob`` or ``strands``."""
    size: tuple[float, float]
    """(major, minor) semi-axis ranges' centres in pixels."""
    skill: str
    """The skill for a whole item of ordinary size."""
    skills: Mapping[str, str] = field(default_factory=dict, hash=False)
    """Form (``piece``) or ``small`` -> skill, where it differs from :attr:`skill`."""
    small_below: float = 0.0
    """Items with a major semi-axis below this (pixels) take ``skills['small']``."""
    breaks: bool = False
    bulge: float = 0.7
    """How domed the item is (0 flat .. 1 a half sphere): shading and shadow length."""
    shine: int = 8
    """Specular exponent (a power of two; 0: matte)."""

    def __post_init__(self) -> None:
        for s in (self.skill, *self.skills.values()):
            if s not in SKILLS:
                raise ValueError(f"{self.name}: unknown skill {s!r}")
        for k in self.skills:
            if k not in (*FORMS, "small"):
                raise ValueError(f"{self.name}: unknown skill rule {k!r}")
        if "small" in self.skills and self.small_below <= 0:
            raise ValueError(f"{self.name}: a 'small' rule needs small_below > 0")
        if self.shine and self.shine & (self.shine - 1):
            raise ValueError(f"{self.name}: shine must be a power of two")

    def skill_for(self, form: str = "whole", major_axis: float | None = None) -> str:
        """The skill that acquires an item of this food in ``form`` and size."""
        if major_axis is not None and major_axis < self.small_below:
            return self.skills.get("small", self.skill)
        return self.skills.get(form, self.skill)


SCOOP_PIECES: Mapping[str, str] = MappingProxyType({"piece": "scoop"})
"""Soft fruit and meat: a broken piece is scooped, not skewered."""

FOODS: dict[str, Food] = {
    f.name: f
    for f in (
        Food(
            "chicken",
            ((214, 170, 120), (190, 140, 95)),
            0.08,
            "speckled",
            "ellipse",
            (34, 20),
            "skewer",
            {"small": "scoop"},
            small_below=18.0,
            breaks=True,
            bulge=0.45,
            shine=4,
        ),
        Food(
            "lettuce",
            ((120, 185, 80), (160, 210, 110)),
            0.12,
            "striped",
            "blob",
            (40, 26),
            "skewer",
            bulge=0.25,
            shine=16,
        ),
        Food(
            "cherry tomato",
            ((205, 40, 35), (230, 70, 55)),
            0.04,
            "smooth",
            "round",
            (17, 16),
            "skewer",
            bulge=1.0,
            shine=64,
        ),
        Food(
            "green beans",
            ((70, 140, 55), (95, 160, 70)),
            0.05,
            "smooth",
            "ellipse",
            (36, 6),
            "skewer",
            {"piece": "scoop"},
            breaks=True,
            bulge=0.8,
            shine=16,
        ),
        Food(
            "mashed potatoes",
            ((236, 222, 180), (225, 210, 165)),
            0.05,
            "speckled",
            "blob",
            (38, 30),
            "scoop",
            bulge=0.5,
            shine=0,
        ),
        Food(
            "watermelon",
            ((232, 70, 85), (245, 95, 105)),
            0.07,
            "speckled",
            "ellipse",
            (26, 20),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.5,
            shine=16,
        ),
        Food(
            "cantaloupe",
            ((240, 160, 80), (230, 175, 105)),
            0.06,
            "smooth",
            "ellipse",
            (26, 19),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.5,
            shine=16,
        ),
        Food(
            "honeydew",
            ((175, 215, 120), (190, 225, 140)),
            0.05,
            "smooth",
            "ellipse",
            (26, 19),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.5,
            shine=16,
        ),
        Food(
            "banana",
            ((240, 225, 140), (225, 205, 110)),
            0.04,
            "smooth",
            "round",
            (20, 18),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.55,
            shine=8,
        ),
        Food(
            "broccoli",
            ((45, 115, 45), (70, 140, 60)),
            0.18,
            "speckled",
            "blob",
            (28, 24),
            "skewer",
            {"small": "scoop"},
            small_below=16.0,
            breaks=True,
            bulge=0.8,
            shine=0,
        ),
        Food(
            "grape",
            ((110, 60, 120), (140, 85, 150)),
            0.04,
            "smooth",
            "round",
            (14, 12),
            "skewer",
            bulge=1.0,
            shine=32,
        ),
        Food(
            "meatball",
            ((120, 70, 45), (100, 55, 35)),
            0.12,
            "speckled",
            "round",
            (22, 21),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.9,
            shine=8,
        ),
        Food(
            "rice",
            ((245, 242, 232), (232, 228, 215)),
            0.06,
            "speckled",
            "blob",
            (40, 32),
            "scoop",
            bulge=0.4,
            shine=0,
        ),
        Food(
            "spaghetti",
            ((235, 200, 120), (220, 180, 95)),
            0.1,
            "strands",
            "strands",
            (42, 32),
            "twirl",
            bulge=0.35,
            shine=16,
        ),
        Food(
            "strawberry",
            ((200, 30, 45), (220, 55, 60)),
            0.08,
            "speckled",
            "round",
            (19, 16),
            "skewer",
            SCOOP_PIECES,
            breaks=True,
            bulge=0.8,
            shine=32,
        ),
    )
}

PLATES: dict[str, tuple[str, ...]] = {
    "savory-salad": ("chicken", "lettuce", "cherry tomato"),
    "thanksgiving": ("chicken", "green beans", "mashed potatoes"),
    "mixed-salad": ("watermelon", "cantaloupe", "honeydew", "green beans"),
    "pasta": ("spaghetti", "meatball", "broccoli"),
    "fruit": ("banana", "grape", "strawberry", "cantaloupe"),
    "rice-bowl": ("rice", "chicken", "broccoli"),
}
"""The paper's three plates (savory salad, Thanksgiving meal, mixed salad) and more."""
