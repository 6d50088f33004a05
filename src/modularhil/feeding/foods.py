"""The foods of the paper's plates and more: appearance, skill, parameter geometry.

Appearance is what the offline perception backends see: base colours (RGB, with
weights), a texture (noise amplitude and pattern), a shape and a size range in
pixels (semi-axes of the item at the plate's scale). Look-alikes are deliberate
(cantaloupe and mashed potatoes, honeydew and lettuce, cherry tomato and
strawberry), so errors come from appearance, not from injected coin flips.
"""

from __future__ import annotations

from dataclasses import dataclass

SKILLS = ("skewer", "scoop", "twirl")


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

    def __post_init__(self) -> None:
        if self.skill not in SKILLS:
            raise ValueError(f"{self.name}: unknown skill {self.skill!r}")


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
        ),
        Food(
            "lettuce",
            ((120, 185, 80), (160, 210, 110)),
            0.12,
            "striped",
            "blob",
            (40, 26),
            "skewer",
        ),
        Food(
            "cherry tomato",
            ((205, 40, 35), (230, 70, 55)),
            0.04,
            "smooth",
            "round",
            (17, 16),
            "skewer",
        ),
        Food(
            "green beans",
            ((70, 140, 55), (95, 160, 70)),
            0.05,
            "smooth",
            "ellipse",
            (36, 6),
            "skewer",
        ),
        Food(
            "mashed potatoes",
            ((236, 222, 180), (225, 210, 165)),
            0.05,
            "speckled",
            "blob",
            (38, 30),
            "scoop",
        ),
        Food(
            "watermelon",
            ((232, 70, 85), (245, 95, 105)),
            0.07,
            "speckled",
            "ellipse",
            (26, 20),
            "skewer",
        ),
        Food(
            "cantaloupe",
            ((240, 160, 80), (230, 175, 105)),
            0.06,
            "smooth",
            "ellipse",
            (26, 19),
            "skewer",
        ),
        Food(
            "honeydew",
            ((175, 215, 120), (190, 225, 140)),
            0.05,
            "smooth",
            "ellipse",
            (26, 19),
            "skewer",
        ),
        Food(
            "banana",
            ((240, 225, 140), (225, 205, 110)),
            0.04,
            "smooth",
            "round",
            (20, 18),
            "skewer",
        ),
        Food(
            "broccoli", ((45, 115, 45), (70, 140, 60)), 0.18, "speckled", "blob", (28, 24), "skewer"
        ),
        Food(
            "grape", ((110, 60, 120), (140, 85, 150)), 0.04, "smooth", "round", (14, 12), "skewer"
        ),
        Food(
            "meatball",
            ((120, 70, 45), (100, 55, 35)),
            0.12,
            "speckled",
            "round",
            (22, 21),
            "skewer",
        ),
        Food(
            "rice", ((245, 242, 232), (232, 228, 215)), 0.06, "speckled", "blob", (40, 32), "scoop"
        ),
        Food(
            "spaghetti",
            ((235, 200, 120), (220, 180, 95)),
            0.1,
            "strands",
            "strands",
            (42, 32),
            "twirl",
        ),
        Food(
            "strawberry",
            ((200, 30, 45), (220, 55, 60)),
            0.08,
            "speckled",
            "round",
            (19, 16),
            "skewer",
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
