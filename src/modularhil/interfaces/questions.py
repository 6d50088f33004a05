"""The four bite-acquisition questions, as data every interface shows the same way.

A :class:`Question` is what a person is asked about one module (paper, appendix
"Query questions and feedback in user study"): its kind, the paper's wording, the
candidates (foods or skills), the image to point at, and the robot's own guess.
Every interface (tablet, voice, terminal) renders a question and hands back a *raw*
answer; :meth:`Question.parse` validates it at the boundary and turns it into the
module's corrected output in the pipeline's format (the same shape the simulated
participant gives), or raises :class:`AnswerError` with a message a person can act
on. Nothing is changed by a rejected answer.

The wording (prompt, instructions, messages) is the same for every interface, so it
says what to give, not how (no "tap", no "type"): each interface adds its own line
on how to answer (the tablet "Tap the first corner", the terminal "Type x1 y1 x2 y2").

=========  =====================  =================================================
kind       module                 raw answer
=========  =====================  =================================================
``food``   ``food_type``          ``{"food": name}`` (a candidate, or free text that
                                  names a known food; case and spaces are forgiven;
                                  on the plate, when the plate's foods are known)
``box``    ``bounding_box``       ``{"box": [x1, y1, x2, y2]}``: two opposite
                                  corners in plate-image pixels, any order;
                                  optionally ``"food"`` (a candidate) when the
                                  robot's food is not on the plate
``skill``  ``skill``              ``{"skill": name}`` (one of the skills)
``points`` ``skill_parameters``   ``{"points": [x1, y1, x2, y2]}``: two points in
                                  the *crop's* pixels (the crop is what is shown)
=========  =====================  =================================================
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from modularhil.feeding.foods import FOODS, SKILLS
from modularhil.feeding.pipeline import crop, crop_box
from modularhil.recovery import Query

Kind = Literal["food", "box", "skill", "points"]
KIND_OF_MODULE: dict[str, Kind] = {
    "food_type": "food",
    "bounding_box": "box",
    "skill": "skill",
    "skill_parameters": "points",
}
PROMPTS: dict[Kind, str] = {
    "food": "Could you tell me a food item that is on the plate?",
    "box": "Could you mark two opposite corners of a box around the {food}?",
    "skill": "For the food item on the plate, what skill should I use?",
    "points": "Could you mark two points on the {food} to show me how to pick it up?",
}
"""The paper's wording (questions 1 and 3 verbatim; 2 and 4 as prompts that fit any
interface: the tablet taps, the terminal types coordinates)."""
BOX_INSTRUCTIONS = "Any two opposite corners of the box, in either order."
POINT_INSTRUCTIONS: dict[str, str] = {
    "skewer": "Skewering: two points that define the longer edge of the food item.",
    "scoop": "Scooping: the start and then the end of the scoop.",
    "twirl": "Twirling: two points around where the fork should twirl the food item.",
}
MIN_BOX_SIDE_PX = 3.0
MAX_TEXT = 64


class AnswerError(ValueError):
    """A raw answer that cannot be used (the message says why, for the person)."""


def normalise_food(text: str) -> str | None:
    """The known food a person's free text names ("Cherry  Tomatoes" -> "cherry
    tomato"), or None."""
    words = " ".join(str(text).lower().replace("-", " ").replace("_", " ").split())
    if not words:
        return None
    for name in FOODS:
        if words in (name, name + "s", name + "es") or (name.endswith("s") and words == name[:-1]):
            return name
    return None


@dataclass(frozen=True)
class Question:
    """One question about one module, ready to show (see the module docstring)."""

    id: str
    kind: Kind
    module: str
    prompt: str
    choices: tuple[str, ...]
    """Candidate foods (food, box) or skills (skill); empty for points."""
    food: str | None
    """The food the robot is after (its current label), for the prompt and the box."""
    guess: Any
    """The robot's own output for this module (shown as "I think ...")."""
    image: np.ndarray | None = field(repr=False, compare=False, default=None)
    """What to point at: the plate (box; also shown for food) or the crop (points)."""
    offset: tuple[int, int] = (0, 0)
    """Where the shown image's (0, 0) lies in the plate image (the crop's corner)."""
    instructions: str = ""
    context: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The module's inputs' output (the parent's dict) the answer is built on."""
    on_plate: tuple[str, ...] = ()
    """The foods on the plate, when known (the menu): a food answer must name one of
    them. Empty: not known (any known food is accepted)."""

    @property
    def guess_text(self) -> str | None:
        """The robot's own answer in words ("chicken", "skewer"), if it has one."""
        return _guess_text(self.kind, self.guess)

    @property
    def size(self) -> tuple[int, int] | None:
        """(width, height) of the image to point at."""
        if self.image is None:
            return None
        return int(self.image.shape[1]), int(self.image.shape[0])

    def to_public(self) -> dict[str, Any]:
        """What an interface needs to show it (JSON; the image goes separately)."""
        return {
            "id": self.id,
            "kind": self.kind,
            "module": self.module,
            "prompt": self.prompt,
            "choices": list(self.choices),
            "food": self.food,
            "guess": self.guess_text,
            "instructions": self.instructions,
            "image_size": list(self.size) if self.size else None,
        }

    # -- validation ----------------------------------------------------------------
    def parse(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        """The module's corrected output from a raw answer, or :class:`AnswerError`."""
        if not isinstance(raw, Mapping):
            raise AnswerError("an answer must be an object")
        parse = {
            "food": self._parse_food,
            "box": self._parse_box,
            "skill": self._parse_skill,
            "points": self._parse_points,
        }[self.kind]
        return parse(raw)

    def _parse_food(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        text = raw.get("food")
        if not isinstance(text, str) or not text.strip():
            raise AnswerError("name a food item that is on the plate")
        if len(text) > MAX_TEXT:
            raise AnswerError(f"a food name has at most {MAX_TEXT} characters")
        food = text if text in self.choices else normalise_food(text)
        if food is None:
            known = ", ".join(self.choices) or ", ".join(FOODS)
            raise AnswerError(f"I don't know the food {text.strip()!r}; try one of: {known}")
        if self.on_plate and food not in self.on_plate:
            raise AnswerError(
                f"{food!r} is not on the plate; name a food that is: {', '.join(self.on_plate)}"
            )
        return {"food": food, "ranked": [[food, 100.0]]}

    def _parse_box(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        x1, y1, x2, y2 = self._coordinates(raw.get("box"), "box")
        if abs(x2 - x1) < MIN_BOX_SIDE_PX or abs(y2 - y1) < MIN_BOX_SIDE_PX:
            raise AnswerError("that box is too small: mark two opposite corners of the food item")
        food = raw.get("food", self.food)
        if food != self.food and food not in self.choices:
            raise AnswerError(f"{food!r} is not one of the foods: {', '.join(self.choices)}")
        box = [min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)]
        return {"food": food, "box": box, "score": 1.0}

    def _parse_skill(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        skill = raw.get("skill")
        if not isinstance(skill, str) or skill.strip().lower() not in SKILLS:
            raise AnswerError(f"choose a skill: {', '.join(SKILLS)}")
        return {**dict(self.context), "skill": skill.strip().lower(), "ranked": []}

    def _parse_points(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        x1, y1, x2, y2 = self._coordinates(raw.get("points"), "points")
        if math.hypot(x2 - x1, y2 - y1) < 1.0:
            raise AnswerError("mark two different points")
        ox, oy = self.offset
        parent = {k: v for k, v in self.context.items() if k not in ("ranked", "retrieved")}
        params = [x1 + ox, y1 + oy, x2 + ox, y2 + oy]
        return {**parent, "params": params, "variance": 0.0}

    def _coordinates(self, value: Any, what: str) -> tuple[float, float, float, float]:
        if (
            not isinstance(value, Sequence)
            or isinstance(value, str)
            or len(value) != 4
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise AnswerError(f"{what} must be four numbers: x1, y1, x2, y2")
        x1, y1, x2, y2 = (float(v) for v in value)
        if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
            raise AnswerError(f"{what} must be finite numbers")
        size = self.size
        if size is not None:
            w, h = size
            if not (0 <= x1 <= w and 0 <= x2 <= w and 0 <= y1 <= h and 0 <= y2 <= h):
                raise AnswerError(f"the {what} must be inside the picture ({w} x {h} pixels)")
        return x1, y1, x2, y2


def _guess_text(kind: Kind, guess: Any) -> str | None:
    if not isinstance(guess, Mapping):
        return None
    key = {"food": "food", "box": "food", "skill": "skill", "points": "skill"}[kind]
    value = guess.get(key)
    return None if value is None else str(value)


def make_question(
    query: Query, plate_image: np.ndarray, plate_foods: Sequence[str], qid: str
) -> Question:
    """The question for ``query`` on this plate. ``plate_foods``: the foods the person
    may name (the plate's menu, as the study staff know it): the food question's
    choices (the robot's top-5 when the menu is not known). Free text may name any
    known food that is on the plate (any known food when the menu is not known)."""
    kind = KIND_OF_MODULE.get(query.module)
    if kind is None:
        raise ValueError(f"no question for module {query.module!r}")
    output = query.output if isinstance(query.output, Mapping) else {}
    if kind == "food":
        ranked = [r[0] for r in output.get("ranked", []) if r and r[0] in FOODS]
        choices = tuple(plate_foods) or tuple(ranked)  # the menu if known, else the guesses
        return Question(
            qid,
            kind,
            query.module,
            PROMPTS[kind],
            choices,
            output.get("food"),
            output,
            image=plate_image,
            on_plate=tuple(plate_foods),
        )
    parent_name = {"box": "food_type", "skill": "bounding_box", "points": "skill"}[kind]
    parent = dict(query.inputs.get(parent_name) or {})
    food = parent.get("food")
    if kind == "box":
        choices = tuple(dict.fromkeys([*plate_foods] + ([food] if food in FOODS else [])))
        return Question(
            qid,
            kind,
            query.module,
            PROMPTS[kind].format(food=food or "food item"),
            choices,
            food,
            output,
            image=plate_image,
            context=parent,
            instructions=BOX_INSTRUCTIONS,
        )
    # skill and points show the crop of the current box (the whole plate without one)
    box = parent.get("box")
    shown = crop(plate_image, box) if box is not None else plate_image
    x0, y0 = crop_box(box, plate_image.shape)[:2] if box is not None else (0, 0)
    skill = parent.get("skill") or "skewer"
    points = kind == "points"
    return Question(
        qid,
        kind,
        query.module,
        PROMPTS[kind].format(food=food or "food item"),
        () if points else tuple(SKILLS),
        food,
        output,
        image=shown,
        offset=(int(x0), int(y0)),
        instructions=POINT_INSTRUCTIONS.get(skill, POINT_INSTRUCTIONS["skewer"]) if points else "",
        context=parent,
    )
