"""The execution model: does an attempt with this box, skill and parameters succeed?

An attempt succeeds when the item under the box is of the intended food, the skill
is the one that item needs (:func:`right_skill`: it depends on the item's form and
size, not only its food), and the parameters are within tolerance of the item's geometry, and
then still fails with a small residual probability (the physical world). Parameters
use the paper's (x1, y1, x2, y2) form: for skewering, the two points of the item's
longer edge (interaction point = midpoint, fork angle = their direction); for
twirling, two points around where to twirl; for scooping, start then end. A failed
attempt changes the plate (:mod:`modularhil.feeding.dynamics`): the
:class:`PlateExecutor` renders the next frame after every attempt.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from modularhil.feeding.dynamics import after_failure
from modularhil.feeding.foods import FOODS, SKILLS
from modularhil.feeding.plate import Box, Item, Plate
from modularhil.images import write_png

Params = tuple[float, float, float, float]
RESIDUAL_FAILURE = 0.05
ANGLE_TOLERANCE = math.radians(30)


@dataclass(frozen=True)
class AttemptResult:
    success: bool
    reason: str
    item: int | None
    kind: str = ""
    """How it ended: ``acquired``, or the failure's kind (``no action``, ``unknown
    skill``, ``empty``, ``wrong food``, ``wrong skill``, ``miss``, ``slip``), which
    decides what the failure does to the plate."""


def right_skill(plate: Plate, item: Item) -> str:
    """The skill that acquires ``item`` as it lies on ``plate`` (the truth that the
    execution model, the simulated participants and the training labels share): its
    food's rule for its form and size (:meth:`~modularhil.feeding.foods.Food.skill_for`)."""
    return FOODS[item.food].skill_for(item.form, item.axes[0])


def correct_parameters(plate: Plate, item: Item, skill: str | None = None) -> Params:
    """The reference parameters for ``item`` with ``skill`` (default: its right skill)."""
    skill = skill or right_skill(plate, item)
    x, y = item.center
    a = item.axes[0]
    if skill == "skewer":
        dx, dy = math.cos(item.angle) * 0.5 * a, math.sin(item.angle) * 0.5 * a
        return (x - dx, y - dy, x + dx, y + dy)
    if skill == "twirl":
        return (x - 0.3 * a, y, x + 0.3 * a, y)
    # scoop: from the side away from the plate's centre towards it
    ox, oy = x - plate.center[0], y - plate.center[1]
    n = math.hypot(ox, oy) or 1.0
    ux, uy = ox / n, oy / n
    return (x + 0.6 * a * ux, y + 0.6 * a * uy, x - 0.6 * a * ux, y - 0.6 * a * uy)


def parameters_ok(plate: Plate, item: Item, skill: str, params: Params) -> bool:
    x1, y1, x2, y2 = params
    mx, my = (x1 + x2) / 2, (y1 + y2) / 2
    cx, cy = item.center
    a, b = item.axes
    if skill in ("skewer", "twirl"):
        if math.hypot(mx - cx, my - cy) > max(6.0, 0.5 * b):
            return False
        if skill == "twirl":
            return True
        if math.hypot(x2 - x1, y2 - y1) < 1e-9:
            return False
        angle = math.atan2(y2 - y1, x2 - x1) % math.pi
        diff = abs(angle - item.angle) % math.pi
        return min(diff, math.pi - diff) <= ANGLE_TOLERANCE
    sx, sy, ex, ey = correct_parameters(plate, item, "scoop")
    tol = max(8.0, 0.5 * a)
    return math.hypot(x1 - sx, y1 - sy) <= tol and math.hypot(x2 - ex, y2 - ey) <= tol


def execute_attempt(
    plate: Plate,
    intended_food: str,
    box: Box,
    skill: str,
    params: Params,
    rng: np.random.Generator,
    residual: float = RESIDUAL_FAILURE,
) -> AttemptResult:
    """Try to pick up ``intended_food`` with this box, skill and parameters."""
    if skill not in SKILLS:
        return AttemptResult(False, f"unknown skill {skill!r}", None, "unknown skill")
    item = plate.item_in_box(box)
    if item is None:
        return AttemptResult(False, "the box holds no food item", None, "empty")
    if item.food != intended_food:
        why = f"the box holds {item.food}, not {intended_food}"
        return AttemptResult(False, why, item.index, "wrong food")
    if skill != right_skill(plate, item):
        what = item.food if item.form == "whole" else f"a {item.form} of {item.food}"
        return AttemptResult(False, f"{skill} does not work for {what}", item.index, "wrong skill")
    if not parameters_ok(plate, item, skill, params):
        return AttemptResult(False, "the skill parameters miss the item", item.index, "miss")
    if rng.random() < residual:
        return AttemptResult(False, "the item slipped off", item.index, "slip")
    return AttemptResult(True, "acquired", item.index, "acquired")


def annotate(plate: Plate, box: Box, params: Params, success: bool | None = None) -> np.ndarray:
    """The plate with the box (yellow), the two points (cyan) and the outcome (frame)."""
    img = plate.image.copy()
    h, w = img.shape[:2]
    x1, y1, x2, y2 = (round(v) for v in box)
    x1, x2 = sorted((max(0, min(w - 1, x1)), max(0, min(w - 1, x2))))
    y1, y2 = sorted((max(0, min(h - 1, y1)), max(0, min(h - 1, y2))))
    yellow = (255, 220, 0)
    img[y1 : y1 + 2, x1 : x2 + 1] = yellow
    img[max(y2 - 1, 0) : y2 + 1, x1 : x2 + 1] = yellow
    img[y1 : y2 + 1, x1 : x1 + 2] = yellow
    img[y1 : y2 + 1, max(x2 - 1, 0) : x2 + 1] = yellow
    px1, py1, px2, py2 = params
    for t in np.linspace(0, 1, 60):
        lx, ly = int(px1 + t * (px2 - px1)), int(py1 + t * (py2 - py1))
        if 0 <= lx < w and 0 <= ly < h:
            img[ly, lx] = (0, 230, 230)
    for px, py in ((px1, py1), (px2, py2)):
        xi, yi = int(px), int(py)
        img[max(0, yi - 3) : yi + 4, max(0, xi - 3) : xi + 4] = (0, 255, 255)
    if success is not None:
        c = (40, 200, 60) if success else (220, 40, 40)
        img[:6], img[-6:], img[:, :6], img[:, -6:] = c, c, c, c
    return img


def write_attempt(
    path: str | Path, plate: Plate, box: Box, params: Params, success: bool | None
) -> Path:
    """Write the annotated image of an attempt as a PNG for a person to look at."""
    return write_png(path, annotate(plate, box, params, success))


def _four(values: Sequence[Any]) -> tuple[float, float, float, float]:
    a, b, c, d = (float(v) for v in values)
    return a, b, c, d


def plate_after_failure(
    plate: Plate,
    result: AttemptResult,
    skill: str,
    params: Params | None,
    rng: np.random.Generator,
) -> tuple[Plate, str]:
    """The next frame after the failed attempt ``result`` (the plate pushed, turned or
    split by :func:`~modularhil.feeding.dynamics.after_failure`, drawn from ``rng``,
    then rendered) and what happened to it; a plate without a scene stays as it is."""
    if plate.scene is None:
        return plate, "nothing"
    scene, outcome = after_failure(plate.scene, result.kind, result.item, skill, params, rng)
    return plate.with_scene(scene), outcome


class PlateExecutor:
    """The :class:`~modularhil.recovery.Executor` of the plate world: runs the action
    module's output (food, box, skill, params) with :func:`execute_attempt`, keeps
    every result, and optionally writes each attempt's annotated image. After a
    failed attempt the plate changes (:func:`~modularhil.feeding.dynamics.after_failure`,
    drawn from ``rng``) and the next frame is rendered: :attr:`plate` is always the
    current one, and ``on_plate`` hears each new one. A success leaves the plate as
    it is (the bite's end takes the item off: ``Plate.without``)."""

    def __init__(
        self,
        plate: Plate,
        rng: np.random.Generator,
        images: str | Path | None = None,
        prefix: str = "attempt",
        residual: float = RESIDUAL_FAILURE,
        on_plate: Callable[[Plate], None] | None = None,
        dynamic: bool = True,
    ) -> None:
        self.plate = plate
        self.rng = rng
        self.images = Path(images) if images is not None else None
        self.prefix = prefix
        self.residual = residual
        self.on_plate = on_plate
        self.dynamic = dynamic
        self.results: list[AttemptResult] = []
        self.outcomes: list[str] = []
        """What each failed attempt did to the plate (``push``, ``turn``, ``split``,
        ``nothing``); ``acquired`` for a success."""
        self.written: list[Path] = []

    def execute(self, action: Mapping[str, Any] | None) -> bool:
        a = action or {}
        box, params, skill, food = a.get("box"), a.get("params"), a.get("skill"), a.get("food")
        p: Params | None = None
        if box is None or params is None or not skill or not food:
            result = AttemptResult(
                False, "the pipeline produced no complete action", None, "no action"
            )
        else:
            b, p = _four(box), _four(params)
            result = execute_attempt(
                self.plate, str(food), b, str(skill), p, self.rng, self.residual
            )
            if self.images is not None:
                self.images.mkdir(parents=True, exist_ok=True)
                path = self.images / f"{self.prefix}-{len(self.results) + 1}.png"
                self.written.append(write_attempt(path, self.plate, b, p, result.success))
        self.results.append(result)
        if result.success:
            self.outcomes.append("acquired")
        elif self.dynamic and self.plate.scene is not None:
            self.plate, outcome = plate_after_failure(
                self.plate, result, str(skill or ""), p, self.rng
            )
            self.outcomes.append(outcome)
            if self.on_plate is not None:
                self.on_plate(self.plate)
        return result.success
