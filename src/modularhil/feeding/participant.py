"""Simulated study participants: answer the four query types as a person would,
with a person's slips, response times, fatigue and timeouts.

A person sees the plate in front of them and the robot's current state
(docs/semantics.md#what-a-person-answers). Asked for a food, they name one that is
on the plate (the robot's own choice
if it is there, else one they pick); asked for a box, they tap two corners around an
item of the food the robot is after (or, if that food is not on the plate, of a food
they choose, and say which); asked for a skill, they name the right one for the item
in the current box; asked for points, they tap two points on the item in the crop.
Taps land with Gaussian jitter. People also slip (a wrong label, a tap on the wrong
item, a sloppy box or points), take time to answer, tire over a method block and now
and then give no answer in time (:class:`~modularhil.recovery.NoAnswer`). Each
participant's rates come from the population in
:class:`~modularhil.feeding.participant_model.ParticipantModel` (docs/participant-model.md).
Response times are virtual: nothing sleeps; with ``timed`` the answer carries its
time (:class:`~modularhil.recovery.TimedAnswer`) for the loop to log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import InitVar, asdict, dataclass
from typing import Any

import numpy as np

from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.foods import FOODS, SKILLS
from modularhil.feeding.modules import FeedingModule
from modularhil.feeding.participant_model import DEFAULT_MODEL, ParticipantModel
from modularhil.feeding.plate import Item, Plate
from modularhil.recovery import NoAnswer, Query, TimedAnswer


@dataclass(frozen=True)
class ParticipantProfile:
    """How one simulated person answers (all fixed for the whole study). The defaults
    are a flawless, never-lapsing person of average speed."""

    id: str
    food_slip: float = 0.0
    """P(naming a wrong food when asked)."""
    box_slip: float = 0.0
    """P(a wrong box: another item, or a sloppy one)."""
    skill_slip: float = 0.0
    """P(naming a wrong skill)."""
    points_slip: float = 0.0
    """P(sloppy skill-parameter points)."""
    lapse: float = 0.0
    """P(no answer at all to a question: a timeout)."""
    box_jitter_px: float = 4.0
    """sd of each tapped corner (plate image pixels)."""
    point_jitter_px: float = 3.0
    """sd of each tapped skill-parameter point."""
    workload_scale: float = 1.0
    """Multiplies every query cost (how demanding this person finds queries)."""
    speed: float = 1.0
    """Multiplies every response time (above 1: slower than the typical person)."""
    label_accuracy: InitVar[float | None] = None
    """Shorthand: P(naming the right food / skill), i.e. both label slips 1 - it."""

    def __post_init__(self, label_accuracy: float | None) -> None:
        if label_accuracy is not None:
            object.__setattr__(self, "food_slip", 1.0 - float(label_accuracy))
            object.__setattr__(self, "skill_slip", 1.0 - float(label_accuracy))
        for name in ("food_slip", "box_slip", "skill_slip", "points_slip", "lapse"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a probability, got {v!r}")
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed!r}")

    def slip(self, module: FeedingModule) -> float:
        return {
            FeedingModule.FOOD_TYPE: self.food_slip,
            FeedingModule.BOUNDING_BOX: self.box_slip,
            FeedingModule.SKILL: self.skill_slip,
            FeedingModule.SKILL_PARAMETERS: self.points_slip,
        }[module]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def sample_profiles(
    n: int, seed: int, model: ParticipantModel = DEFAULT_MODEL
) -> list[ParticipantProfile]:
    """``n`` participants with seeded individual differences drawn from ``model``."""
    if n < 1:
        raise ValueError(f"need at least one participant, got {n}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A7]))
    out = []
    for k in range(n):
        out.append(
            ParticipantProfile(
                id=f"P{k + 1:02d}",
                food_slip=model.draw_rate(model.food_slip_mean, rng),
                box_slip=model.draw_rate(model.box_slip_mean, rng),
                skill_slip=model.draw_rate(model.skill_slip_mean, rng),
                points_slip=model.draw_rate(model.points_slip_mean, rng),
                lapse=model.draw_rate(model.lapse_mean, rng),
                box_jitter_px=float(rng.uniform(*model.box_jitter_px)),
                point_jitter_px=float(rng.uniform(*model.point_jitter_px)),
                workload_scale=float(rng.uniform(*model.workload_scale)),
                speed=float(np.exp(model.speed_sigma * rng.standard_normal())),
            )
        )
    return out


class QuestionCount:
    """The questions put to one participant in one method block (across its plates
    and bites): what their fatigue grows with."""

    def __init__(self) -> None:
        self.asked = 0


class SimulatedParticipant:
    """A :class:`~modularhil.recovery.Human` over the plate currently in front of
    them: ``plate`` is the plate, or a callable giving it (read at every answer, as
    the plate changes after attempts). ``model`` gives the population-level constants
    (response-time laws, fatigue, timeout); ``fatigue`` counts the block's questions
    (shared across the block's plates; a fresh count if None). With ``timed`` each
    answer is a :class:`~modularhil.recovery.TimedAnswer` carrying its virtual
    response time; :attr:`last_response_time_s` holds it either way."""

    def __init__(
        self,
        profile: ParticipantProfile,
        plate: Plate | Callable[[], Plate],
        rng: np.random.Generator,
        model: ParticipantModel = DEFAULT_MODEL,
        fatigue: QuestionCount | None = None,
        timed: bool = False,
    ):
        self.profile = profile
        self._plate = plate
        self.rng = rng
        self.model = model
        self.fatigue = fatigue if fatigue is not None else QuestionCount()
        self.timed = timed
        self.last_response_time_s: float | None = None
        self._slipped = False
        self._answer_about: dict[FeedingModule, Callable[[Query], dict[str, Any]]] = {
            FeedingModule.FOOD_TYPE: self._food_type,
            FeedingModule.BOUNDING_BOX: self._bounding_box,
            FeedingModule.SKILL: self._skill,
            FeedingModule.SKILL_PARAMETERS: self._skill_parameters,
        }

    @property
    def plate(self) -> Plate:
        """The plate as it is now."""
        return self._plate if isinstance(self._plate, Plate) else self._plate()

    def _remaining_foods(self) -> list[str]:
        return [f for f in self.plate.foods if self.plate.visible_items(f)]

    def _pick_item(self, food: str) -> Item | None:
        items = self.plate.visible_items(food)
        return max(items, key=lambda i: i.visible) if items else None

    def _maybe_wrong(self, right: str, options: list[str]) -> str:
        others = [o for o in options if o != right]
        if others and self._slipped:
            return str(others[int(self.rng.integers(len(others)))])
        return right

    def response_time_s(self, module: FeedingModule, z: float, asked: int) -> float:
        """This person's (virtual) time for a question about ``module`` after
        ``asked`` questions in the block, at standard-normal draw ``z``."""
        plate, m = self.plate, self.model
        options = len(SKILLS) if module == FeedingModule.SKILL else len(plate.foods)
        median = m.median_s(module, options, len(plate.visible_items()))
        return median * self.profile.speed * m.time_factor(asked) * math.exp(m.rt_sigma * z)

    def answer(self, query: Query) -> Any:
        """The answer (timed or not); :class:`~modularhil.recovery.NoAnswer` after a
        lapse or when the person would take longer than the timeout. Every answer
        draws the same three numbers first (lapse, slip, time), so methods that ask
        the same questions share them."""
        try:
            module = FeedingModule(query.module)
        except ValueError:
            raise ValueError(f"a participant cannot answer about module {query.module!r}") from None
        asked = self.fatigue.asked
        self.fatigue.asked += 1
        u_lapse, u_slip = self.rng.random(2)
        z = float(self.rng.standard_normal())
        seconds = self.response_time_s(module, z, asked)
        m = self.model
        if u_lapse < m.fatigued(self.profile.lapse, asked) or seconds > m.timeout_s:
            self.last_response_time_s = None
            raise NoAnswer("timeout", m.timeout_s)
        self._slipped = bool(u_slip < m.fatigued(self.profile.slip(module), asked))
        value = self._answer_about[module](query)
        self.last_response_time_s = seconds
        return TimedAnswer(value, seconds) if self.timed else value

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
        plate = self.plate
        sd = self.profile.box_jitter_px
        if self._slipped:  # a tap on another item, or a sloppy box
            others = [i for i in plate.visible_items() if i.index != item.index]
            if others and self.rng.random() < self.model.wrong_item_share:
                item = others[int(self.rng.integers(len(others)))]
            else:
                sd *= self.model.sloppy_factor
        x1, y1, x2, y2 = item.bbox
        j = self.rng.normal(0.0, sd, 4)
        h, w = plate.labels.shape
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
        sd = self.profile.point_jitter_px
        if self._slipped:
            sd *= self.model.sloppy_factor
        j = self.rng.normal(0.0, sd, 4)
        params = [float(ref[k] + j[k]) for k in range(4)]
        if math.hypot(params[2] - params[0], params[3] - params[1]) < 1e-6:
            params[2] += 1.0
        return {**parent, "params": params, "variance": 0.0}
