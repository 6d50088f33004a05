"""What an attempt does to the plate: the scene after a success or a failure.

A success takes the item off the plate (what lay on it settles one layer down). A
failure may touch an item, and then pushes it (a shift of a few pixels), turns it,
breaks it (a whole item of a food that breaks becomes two pieces) or leaves it, with
probabilities that depend on how the attempt failed and with which skill
(:data:`EFFECTS`):

- ``miss``: the parameters missed the item, or the box held another food (the tool
  came down on that item where it was not aimed). A fork that misses mostly pushes,
  and its tines landing off-centre split soft items; a spoon drags the item along
  its stroke; twirling beside an item turns it.
- ``wrong skill``: the right item, the wrong tool. A fork through mash or rice
  changes little; a spoon under a whole melon cube shoves it; twirling turns it.
- ``slip``: the item was lifted and fell off (the residual failure): it lands a bit
  away and turned, and a skewered soft item may have torn in two.

Attempts that touched no item (an empty box, no action, an unknown skill) change
nothing. A piece does not break further and a food that does not break stays whole:
their ``split`` share goes to "nothing". Every draw comes from the generator given
(the execution stream), so the same seeds give the same plate, frame by frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from modularhil.feeding.foods import FOODS, PIECE_SCALE, SKILLS
from modularhil.feeding.scene import ItemState, Scene

Params = tuple[float, float, float, float]


@dataclass(frozen=True)
class Effects:
    """Probabilities of what a failed attempt does to the item it touched."""

    push: float
    turn: float
    split: float

    def __post_init__(self) -> None:
        if min(self.push, self.turn, self.split) < 0 or self.push + self.turn + self.split > 1:
            raise ValueError(f"not probabilities: {self}")

    @property
    def nothing(self) -> float:
        return 1.0 - self.push - self.turn - self.split


MISS = {
    "skewer": Effects(push=0.40, turn=0.15, split=0.20),
    "scoop": Effects(push=0.50, turn=0.10, split=0.05),
    "twirl": Effects(push=0.20, turn=0.30, split=0.00),
}
WRONG_SKILL = {
    "skewer": Effects(push=0.15, turn=0.10, split=0.25),
    "scoop": Effects(push=0.55, turn=0.20, split=0.00),
    "twirl": Effects(push=0.25, turn=0.40, split=0.00),
}
SLIP = {
    "skewer": Effects(push=0.35, turn=0.30, split=0.20),
    "scoop": Effects(push=0.40, turn=0.20, split=0.00),
    "twirl": Effects(push=0.20, turn=0.35, split=0.00),
}
EFFECTS: dict[str, dict[str, Effects]] = {
    "miss": MISS,
    "wrong food": MISS,
    "wrong skill": WRONG_SKILL,
    "slip": SLIP,
}
"""Failure kind (:attr:`~modularhil.feeding.execution.AttemptResult.kind`) -> skill ->
effects. Kinds not listed (``empty``, ``no action``, ``unknown skill``) touch nothing."""
PUSH_PX = (4.0, 14.0)
"""A push moves the item by a distance uniform in this range (pixels)."""
TURN_RAD = (0.35, 1.2)
"""A turn rotates the item by an angle uniform in this range, either way (radians)."""
SPLIT_GAP = 0.45
"""The two pieces' centres lie this fraction of the major semi-axis either side."""
OUTCOMES = ("push", "turn", "split", "nothing")


def effects_for(kind: str, skill: str, item: ItemState) -> Effects | None:
    """The effects of a failure of ``kind`` with ``skill`` on ``item`` (None: the
    attempt touched nothing). An item that cannot break gets no ``split``."""
    table = EFFECTS.get(kind)
    if table is None or skill not in table:
        return None
    eff = table[skill]
    if item.form != "whole" or not FOODS[item.food].breaks:
        eff = Effects(eff.push, eff.turn, 0.0)
    return eff


def draw_outcome(eff: Effects, rng: np.random.Generator) -> str:
    u = float(rng.random())
    if u < eff.push:
        return "push"
    if u < eff.push + eff.turn:
        return "turn"
    if u < eff.push + eff.turn + eff.split:
        return "split"
    return "nothing"


def _kept_inside(scene: Scene, st: ItemState, x: float, y: float) -> tuple[float, float]:
    cx, cy = scene.center
    r = max(scene.well - st.axes[0] - 2, 0.0)
    d = math.hypot(x - cx, y - cy)
    if d <= r:
        return x, y
    return cx + (x - cx) * r / d, cy + (y - cy) * r / d


def push(
    scene: Scene, st: ItemState, skill: str, params: Params | None, rng: np.random.Generator
) -> ItemState:
    """Shift ``st``: along a spoon's stroke, else in a random direction."""
    dist = float(rng.uniform(*PUSH_PX))
    if (
        skill == "scoop"
        and params is not None
        and math.hypot(params[2] - params[0], params[3] - params[1]) > 1e-6
    ):
        t = math.atan2(params[3] - params[1], params[2] - params[0])
    else:
        t = float(rng.uniform(0, 2 * math.pi))
    x, y = st.center[0] + dist * math.cos(t), st.center[1] + dist * math.sin(t)
    return replace(st, center=_kept_inside(scene, st, x, y))


def turn(st: ItemState, rng: np.random.Generator) -> ItemState:
    by = float(rng.uniform(*TURN_RAD)) * (1 if rng.random() < 0.5 else -1)
    return replace(st, angle=(st.angle + by) % math.pi)


def split(scene: Scene, st: ItemState, rng: np.random.Generator) -> tuple[ItemState, ItemState]:
    """Two pieces of ``st``, either side of its centre along the major axis."""
    a, b = st.axes
    out = []
    for side in (-1.0, 1.0):
        k = PIECE_SCALE * float(rng.uniform(0.9, 1.1))
        d = side * SPLIT_GAP * a
        x = st.center[0] + d * math.cos(st.angle)
        y = st.center[1] + d * math.sin(st.angle)
        piece = replace(
            st,
            axes=(a * k, b * k),
            angle=(st.angle + float(rng.normal(0, 0.3))) % math.pi,
            form="piece",
            seed=int(rng.integers(2**31)),
        )
        out.append(replace(piece, center=_kept_inside(scene, piece, x, y)))
    return out[0], out[1]


def after_failure(
    scene: Scene,
    kind: str,
    index: int | None,
    skill: str,
    params: Params | None,
    rng: np.random.Generator,
) -> tuple[Scene, str]:
    """The next frame's scene after a failed attempt of ``kind`` that touched item
    ``index`` (None: no item), and what happened (one of :data:`OUTCOMES`)."""
    items = list(scene.items)
    if index is None or not 0 <= index < len(items) or not items[index].present:
        return scene.changed(tuple(items)), "nothing"
    st = items[index]
    eff = effects_for(kind, skill, st)
    if eff is None:
        return scene.changed(tuple(items)), "nothing"
    outcome = draw_outcome(eff, rng)
    if outcome == "push":
        items[index] = push(scene, st, skill, params, rng)
    elif outcome == "turn":
        items[index] = turn(st, rng)
    elif outcome == "split":
        first, second = split(scene, st, rng)
        items[index] = first
        items.append(second)
    return scene.changed(tuple(items)), outcome


def remove_item(scene: Scene, index: int) -> Scene:
    """The next frame's scene after item ``index`` was eaten: it is gone, and items
    piled on it (a higher layer, overlapping it) settle one layer down."""
    items = list(scene.items)
    gone = items[index]
    items[index] = replace(gone, present=False)
    for i, st in enumerate(items):
        if not st.present or st.layer <= gone.layer:
            continue
        d = math.hypot(st.center[0] - gone.center[0], st.center[1] - gone.center[1])
        if d < gone.axes[0] + 0.5 * st.axes[0]:
            items[i] = replace(st, layer=st.layer - 1)
    return scene.changed(tuple(items))


def mid_meal(
    scene: Scene,
    rng: np.random.Generator,
    failures: tuple[int, int] = (1, 3),
    eaten: tuple[int, int] = (0, 2),
) -> Scene:
    """``scene`` as it may look mid-meal: after a number of failed attempts in
    ``failures`` (each a ``miss`` with a random skill on a random item, so pushes,
    turns and splits all occur) and a number of eaten items in ``eaten`` (at least
    two items stay). For training and calibration data that look like the study's."""
    for _ in range(int(rng.integers(failures[0], failures[1] + 1))):
        present = [i for i, st in enumerate(scene.items) if st.present]
        if not present:
            break
        i = present[int(rng.integers(len(present)))]
        skill = SKILLS[int(rng.integers(len(SKILLS)))]
        scene, _ = after_failure(scene, "miss", i, skill, None, rng)
    for _ in range(int(rng.integers(eaten[0], eaten[1] + 1))):
        present = [i for i, st in enumerate(scene.items) if st.present]
        if len(present) <= 2:
            break
        scene = remove_item(scene, present[int(rng.integers(len(present)))])
    return scene
