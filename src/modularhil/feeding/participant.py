"""Simulated study participants: answer the four query types as a person would.

A person sees the plate in front of them and the robot's current state
(docs/semantics.md#what-a-person-answers). Asked for a food, they name one that is
on the plate (the robot's own choice
if it is there, else one they pick); asked for a box, they tap two corners around an
item of the food the robot is after (or, if that food is not on the plate, of a food
they choose, and say which); asked for a skill, they name the right one for the item
in the current box; asked for points, they tap two points on the item in the crop.
Taps land with Gaussian jitter; each participant has their own accuracy, jitter and
workload scaling (how demanding they find queries), drawn from a seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.foods import FOODS, SKILLS
from modularhil.feeding.modules import FeedingModule
from modularhil.feeding.plate import Item, Plate
from modularhil.recovery import Query


@dataclass(frozen=True)
class ParticipantProfile:
    """How one simulated person answers (all fixed for the whole study)."""

    id: str
    label_accuracy: float = 0.99
    """P(naming the right food / skill when asked)."""
    box_jitter_px: float = 4.0
    """sd of each tapped corner (plate image pixels)."""
    point_jitter_px: float = 3.0
    """sd of each tapped skill-parameter point."""
    workload_scale: float = 1.0
    """Multiplies every query cost (how demanding this person finds queries)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def sample_profiles(n: int, seed: int) -> list[ParticipantProfile]:
    """``n`` participants with seeded individual differences."""
    if n < 1:
        raise ValueError(f"need at least one participant, got {n}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A7]))
    return [
        ParticipantProfile(
            id=f"P{k + 1:02d}",
            label_accuracy=float(rng.uniform(0.96, 1.0)),
            box_jitter_px=float(rng.uniform(2.0, 7.0)),
            point_jitter_px=float(rng.uniform(1.5, 5.0)),
            workload_scale=float(rng.uniform(0.8, 1.2)),
        )
        for k in range(n)
    ]


class SimulatedParticipant:
    """A :class:`~modularhil.recovery.Human` over the plate currently in front of them."""

    def __init__(self, profile: ParticipantProfile, plate: Plate, rng: np.random.Generator):
        self.profile = profile
        self.plate = plate
        self.rng = rng
        self._answer_about: dict[FeedingModule, Callable[[Query], dict[str, Any]]] = {
            FeedingModule.FOOD_TYPE: self._food_type,
            FeedingModule.BOUNDING_BOX: self._bounding_box,
            FeedingModule.SKILL: self._skill,
            FeedingModule.SKILL_PARAMETERS: self._skill_parameters,
        }

    def _remaining_foods(self) -> list[str]:
        return [f for f in self.plate.foods if self.plate.visible_items(f)]

    def _pick_item(self, food: str) -> Item | None:
        items = self.plate.visible_items(food)
        return max(items, key=lambda i: i.visible) if items else None

    def _maybe_wrong(self, right: str, options: list[str]) -> str:
        others = [o for o in options if o != right]
        if others and self.rng.random() > self.profile.label_accuracy:
            return str(others[int(self.rng.integers(len(others)))])
        return right

    def answer(self, query: Query) -> Any:
        try:
            module = FeedingModule(query.module)
        except ValueError:
            raise ValueError(f"a participant cannot answer about module {query.module!r}") from None
        return self._answer_about[module](query)

    def _food_type(self, query: Query) -> dict[str, Any]:
        remaining = self._remaining_foods()
        current = (query.output or {}).get("food")
        if current in remaining:
            food = current
        elif remaining:
            food = remaining[int(self.rng.integers(len(remaining)))]
        else:
            food = current
        return {"food": self._maybe_wrong(food, remaining or [food]), "ranked": [[food, 100.0]]}

    def _bounding_box(self, query: Query) -> dict[str, Any]:
        food = query.inputs[FeedingModule.FOOD_TYPE].get("food")
        remaining = self._remaining_foods()
        if food not in remaining and remaining:
            food = remaining[int(self.rng.integers(len(remaining)))]
        item = self._pick_item(food) if food else None
        if item is None:
            return {"food": food, "box": None, "score": 1.0}
        x1, y1, x2, y2 = item.bbox
        j = self.rng.normal(0.0, self.profile.box_jitter_px, 4)
        h, w = self.plate.labels.shape
        box = [
            float(min(max(x1 + j[0], 0), w - 1)),
            float(min(max(y1 + j[1], 0), h - 1)),
            float(min(max(x2 + j[2], 1), w)),
            float(min(max(y2 + j[3], 1), h)),
        ]
        return {"food": food, "box": box, "score": 1.0}

    def _item_in_current_box(self, parent: dict[str, Any]) -> Item | None:
        box = parent.get("box")
        return None if box is None else self.plate.item_in_box(tuple(box))

    def _skill(self, query: Query) -> dict[str, Any]:
        parent = dict(query.inputs[FeedingModule.BOUNDING_BOX])
        item = self._item_in_current_box(parent)
        food = parent.get("food")
        if item is not None:
            right = right_skill(self.plate, item)
        else:
            right = FOODS[food].skill if food in FOODS else "skewer"
        return {**parent, "skill": self._maybe_wrong(right, list(SKILLS)), "ranked": []}

    def _skill_parameters(self, query: Query) -> dict[str, Any]:
        parent = dict(query.inputs[FeedingModule.SKILL])
        parent.pop("ranked", None)
        parent.pop("retrieved", None)
        item = self._item_in_current_box(parent)
        skill = parent.get("skill") or "skewer"
        if item is None:
            box = parent.get("box") or [0, 0, 1, 1]
            cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            ref = (cx - 5.0, cy, cx + 5.0, cy)
        else:
            ref = correct_parameters(self.plate, item, skill)
        j = self.rng.normal(0.0, self.profile.point_jitter_px, 4)
        params = [float(ref[k] + j[k]) for k in range(4)]
        if math.hypot(params[2] - params[0], params[3] - params[1]) < 1e-6:
            params[2] += 1.0
        return {**parent, "params": params, "variance": 0.0}
