"""The plate world's state and truth: a scene of items, and the frame rendered from it.

A :class:`Scene` is what is on the tray: the plate, its lighting, sauce smears,
utensils, and every item (food, centre, semi-axes, angle, form, pile layer, whether
it is still there). It changes only through :mod:`modularhil.feeding.dynamics`
(an attempt pushes, turns, breaks or takes an item) and every change renders a new
frame (:mod:`modularhil.feeding.render`). A :class:`Plate` is one frame: the RGB
image, the label map (which item each pixel shows: the top one of a pile; -1 for
plate, sauce, tray, table and utensils) and each item's visible box, so the
execution model knows what lies under any box. The same (plate name, seed) gives
the same scene and image on every machine.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from modularhil.feeding.foods import FOODS, PIECE_SCALE, PLATES
from modularhil.feeding.render import render
from modularhil.feeding.scene import WELL, ItemState, Scene, Setting, Smear, Utensil

U8 = npt.NDArray[np.uint8]
Box = tuple[float, float, float, float]

START_IN_PIECES = 0.18
"""P(an item of a food that breaks is served already broken, as a piece)."""
PILE = 0.22
"""P(an item is laid on top of an earlier one on the plate (a pile of two) rather than
on the bare plate)."""
SMEARS = (1, 2)
"""Sauce or dressing smears per plate (min, max)."""

SAUCES: dict[str, tuple[int, int, int]] = {
    "savory-salad": (214, 204, 168),  # vinaigrette
    "thanksgiving": (168, 132, 100),  # gravy
    "mixed-salad": (226, 196, 180),  # fruit juice
    "pasta": (206, 150, 124),  # tomato sauce, thinned
    "fruit": (222, 200, 182),
    "rice-bowl": (170, 140, 104),  # soy glaze
}
"""Each plate's sauce colour: low saturation, so it is never mistaken for a food."""
TRAYS = ((92, 104, 120), (64, 108, 112), (118, 72, 60), (70, 74, 82))
UTENSILS = ("fork", "knife", "spoon")


@dataclass(frozen=True)
class Item:
    index: int
    food: str
    center: tuple[float, float]
    axes: tuple[float, float]
    """(major, minor) semi-axes in pixels."""
    angle: float
    """Direction of the major axis, radians in [0, pi)."""
    bbox: tuple[int, int, int, int]
    """Box (x1, y1, x2, y2) of the item's visible pixels."""
    visible: int
    """Number of visible pixels (0: hidden under other items, or eaten)."""
    form: str = "whole"
    layer: int = 0


@dataclass(eq=False)
class Plate:
    name: str
    seed: int
    image: U8
    labels: npt.NDArray[np.int16]
    """Item index shown at each pixel, -1 for plate, sauce, tray or table."""
    items: list[Item]
    center: tuple[float, float]
    radius: float
    plate_colour: tuple[int, int, int] = (238, 236, 230)
    """The bare plate's colour under this plate's lighting."""
    scene: Scene | None = None
    """The state this frame was rendered from (None: a hand-made plate)."""

    @property
    def foods(self) -> tuple[str, ...]:
        return PLATES.get(self.name, tuple(dict.fromkeys(i.food for i in self.items)))

    @property
    def frame(self) -> int:
        return self.scene.frame if self.scene is not None else 0

    def visible_items(self, food: str | None = None) -> list[Item]:
        return [i for i in self.items if i.visible > 0 and (food is None or i.food == food)]

    def item_in_box(self, box: Box, min_fraction: float = 0.25) -> Item | None:
        """The item with the most visible pixels inside ``box``, if at least
        ``min_fraction`` of that item's visible pixels are inside."""
        h, w = self.labels.shape
        x1, y1, x2, y2 = (round(v) for v in box)
        x1, x2 = max(0, min(x1, x2)), min(w, max(x1, x2))
        y1, y2 = max(0, min(y1, y2)), min(h, max(y1, y2))
        if x2 <= x1 or y2 <= y1:
            return None
        inside = self.labels[y1:y2, x1:x2].ravel()
        inside = inside[inside >= 0]
        if inside.size == 0:
            return None
        counts = np.bincount(inside, minlength=len(self.items))
        best = int(counts.argmax())
        item = self.items[best]
        if item.visible == 0 or counts[best] < min_fraction * item.visible:
            return None
        return item

    def with_scene(self, scene: Scene) -> Plate:
        """The frame rendered from ``scene`` (this plate's next state)."""
        return plate_from_scene(scene)

    def without(self, index: int) -> Plate:
        """The next frame after item ``index`` was picked up: what it covered shows
        again, and what lay on it settles one layer down
        (:func:`~modularhil.feeding.dynamics.remove_item`)."""
        if not 0 <= index < len(self.items):
            raise IndexError(f"plate has no item {index}")
        if self.scene is None:
            return self._painted_over(index)
        from modularhil.feeding.dynamics import remove_item

        return plate_from_scene(remove_item(self.scene, index))

    def _painted_over(self, index: int) -> Plate:
        """A hand-made plate (no scene): the item's pixels take the plate colour."""
        gone = self.labels == index
        image = self.image.copy()
        image[gone] = self.plate_colour
        labels = self.labels.copy()
        labels[gone] = -1
        items = list(self.items)
        items[index] = replace(items[index], visible=0)
        return Plate(
            self.name, self.seed, image, labels, items, self.center, self.radius, self.plate_colour
        )

    def crop(self, box: Box) -> U8:
        h, w = self.labels.shape
        x1, y1, x2, y2 = (round(v) for v in box)
        x1, x2 = max(0, min(x1, x2)), min(w, max(x1, x2, x1 + 1))
        y1, y2 = max(0, min(y1, y2)), min(h, max(y1, y2, y1 + 1))
        out: U8 = self.image[y1:y2, x1:x2].copy()
        return out


def scene_rng(name: str, seed: int, *stream: int) -> np.random.Generator:
    """The generator of one seeded process of plate (name, seed)."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(name.encode()), *stream])
    return np.random.default_rng(ss)


def _setting(
    name: str,
    rng: np.random.Generator,
    size: tuple[int, int],
    center: tuple[float, float],
    r: float,
) -> Setting:
    h, w = size
    cx, cy = center
    az = float(rng.uniform(0, 2 * math.pi))
    el = float(rng.uniform(math.radians(40), math.radians(65)))
    light = (math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el))
    smears = []
    sauce = SAUCES.get(name, (210, 196, 170))
    for _ in range(int(rng.integers(SMEARS[0], SMEARS[1] + 1))):
        d = math.sqrt(float(rng.uniform(0.1, 1.0))) * 0.55 * r
        t = float(rng.uniform(0, 2 * math.pi))
        smears.append(
            Smear(
                (cx + d * math.cos(t), cy + d * math.sin(t)),
                (float(rng.uniform(0.16, 0.26)) * r, float(rng.uniform(0.05, 0.09)) * r),
                float(rng.uniform(0, math.pi)),
                sauce,
                float(rng.uniform(0.45, 0.7)),
                int(rng.integers(2**31)),
            )
        )
    # the lamp's reflection: on the lit side of the plate, towards the camera
    gd = float(rng.uniform(0.35, 0.6)) * r
    glare = (
        cx + gd * light[0] / max(math.hypot(light[0], light[1]), 1e-6),
        cy + gd * light[1] / max(math.hypot(light[0], light[1]), 1e-6),
        float(rng.uniform(0.09, 0.14)) * r,
        float(rng.uniform(0.04, 0.07)) * r,
        az + math.pi / 2,
    )
    # utensils lie on the tray left and right of the plate, along its height
    side = float(rng.choice([-1.0, 1.0]))
    kinds = [str(k) for k in rng.permutation(UTENSILS)[: int(rng.integers(1, 3))]]
    utensils = []
    margin = (cx - r - 0.06 * w) / 2
    for k, kind in enumerate(kinds):
        ux = cx + side * (-1) ** k * (r + 0.03 * w + margin * 0.85)
        length = 0.78 * h * float(rng.uniform(0.9, 1.0))
        tilt = float(rng.uniform(-0.07, 0.07))
        utensils.append(
            Utensil(kind, (ux, cy + float(rng.uniform(-8, 8))), -math.pi / 2 + tilt, length)
        )
    return Setting(
        light,
        float(rng.uniform(0.93, 1.04)),
        float(rng.uniform(-0.12, 0.12)),
        TRAYS[int(rng.integers(len(TRAYS)))],
        tuple(smears),
        glare,
        tuple(utensils),
    )


def layout(
    name: str,
    seed: int = 0,
    items_per_food: tuple[int, int] = (2, 4),
    size: tuple[int, int] = (480, 640),
) -> Scene:
    """The seeded scene of plate ``name``: setting, items (some in pieces, some piled)."""
    if name not in PLATES:
        raise ValueError(f"unknown plate {name!r} (choose from {', '.join(PLATES)})")
    lo, hi = items_per_food
    if not 1 <= lo <= hi:
        raise ValueError("items_per_food must be (min, max) with 1 <= min <= max")
    rng = scene_rng(name, seed)
    h, w = size
    cx, cy, radius = w / 2, h / 2, 0.46 * min(h, w)
    well = WELL * radius
    setting = _setting(name, rng, size, (cx, cy), radius)
    placed: list[ItemState] = []
    for food in PLATES[name]:
        f = FOODS[food]
        for _ in range(int(rng.integers(lo, hi + 1))):
            scale = float(rng.uniform(0.8, 1.2))
            form = "piece" if f.breaks and rng.random() < START_IN_PIECES else "whole"
            k = scale * (PIECE_SCALE if form == "piece" else 1.0)
            a, b = f.size[0] * k, f.size[1] * k
            ground = [st for st in placed if st.layer == 0]
            if ground and rng.random() < PILE:
                under = ground[int(rng.integers(len(ground)))]
                d = float(rng.uniform(0.15, 0.55)) * under.axes[0]
                t = float(rng.uniform(0, 2 * math.pi))
                x, y = under.center[0] + d * math.cos(t), under.center[1] + d * math.sin(t)
                layer = under.layer + 1
            else:
                d = math.sqrt(float(rng.uniform(0, 1))) * (well - a - 4)
                t = float(rng.uniform(0, 2 * math.pi))
                x, y, layer = cx + d * math.cos(t), cy + d * math.sin(t), 0
            x, y = _inside(x, y, cx, cy, well - a - 4)
            placed.append(
                ItemState(
                    food,
                    (x, y),
                    (a, b),
                    float(rng.uniform(0, math.pi)),
                    form,
                    layer,
                    int(rng.integers(2**31)),
                )
            )
    # drawing order = index order within a layer: a seeded shuffle, piles on top
    order = rng.permutation(len(placed))
    items = sorted((placed[i] for i in order), key=lambda s: s.layer)
    return Scene(name, int(seed), (h, w), (cx, cy), radius, setting, tuple(items))


def _inside(x: float, y: float, cx: float, cy: float, r: float) -> tuple[float, float]:
    """(x, y) pulled back inside the circle of radius ``r`` around the centre."""
    d = math.hypot(x - cx, y - cy)
    r = max(r, 0.0)
    if d <= r:
        return x, y
    return cx + (x - cx) * r / d, cy + (y - cy) * r / d


def plate_from_scene(scene: Scene) -> Plate:
    """Render ``scene`` and keep its truth: the label map and each item's visible box."""
    frame = render(scene)
    items = []
    for idx, st in enumerate(scene.items):
        items.append(
            Item(
                idx,
                st.food,
                st.center,
                st.axes,
                st.angle,
                frame.bboxes[idx],
                frame.visible[idx],
                st.form,
                st.layer,
            )
        )
    return Plate(
        scene.name,
        scene.seed,
        frame.image,
        frame.labels,
        items,
        scene.center,
        scene.radius,
        frame.plate_colour,
        scene,
    )


def generate_plate(
    name: str,
    seed: int = 0,
    items_per_food: tuple[int, int] = (2, 4),
    size: tuple[int, int] = (480, 640),
) -> Plate:
    """Render plate ``name`` (see :data:`PLATES`) with a seeded arrangement."""
    return plate_from_scene(layout(name, seed, items_per_food, size))
