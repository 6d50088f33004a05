"""A seeded plate generator: an RGB image with several items per food, and its truth.

Each item is drawn with its food's shape, colours and texture at a random position
on the plate, rotation and scale; later items overlap earlier ones, and a lighting
gradient and brightness vary per plate. The ground truth keeps every item's food,
centre, semi-axes and angle, and a label map of which item each pixel shows, so the
execution model knows what lies under any box. The same (plate name, seed) gives
the same image and items on every machine.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from modularhil.feeding.foods import FOODS, PLATES

U8 = npt.NDArray[np.uint8]
Box = tuple[float, float, float, float]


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
    """Number of visible pixels (0: hidden under other items)."""


@dataclass(eq=False)
class Plate:
    name: str
    seed: int
    image: U8
    labels: npt.NDArray[np.int16]
    """Item index shown at each pixel, -1 for plate or table."""
    items: list[Item]
    center: tuple[float, float]
    radius: float
    plate_colour: tuple[int, int, int] = (238, 236, 230)
    """The bare plate's colour under this plate's lighting (fills picked-up items)."""

    @property
    def foods(self) -> tuple[str, ...]:
        return PLATES.get(self.name, tuple(dict.fromkeys(i.food for i in self.items)))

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

    def without(self, index: int) -> Plate:
        """The plate after item ``index`` was picked up: its pixels show the plate
        again (items it covered stay as they were drawn), and it is no longer visible."""
        if not 0 <= index < len(self.items):
            raise IndexError(f"plate has no item {index}")
        gone = self.labels == index
        image = self.image.copy()
        image[gone] = self.plate_colour
        labels = self.labels.copy()
        labels[gone] = -1
        items = list(self.items)
        items[index] = replace(items[index], visible=0)
        return Plate(
            self.name,
            self.seed,
            image,
            labels,
            items,
            self.center,
            self.radius,
            self.plate_colour,
        )

    def crop(self, box: Box) -> U8:
        h, w = self.labels.shape
        x1, y1, x2, y2 = (round(v) for v in box)
        x1, x2 = max(0, min(x1, x2)), min(w, max(x1, x2, x1 + 1))
        y1, y2 = max(0, min(y1, y2)), min(h, max(y1, y2, y1 + 1))
        out: U8 = self.image[y1:y2, x1:x2].copy()
        return out


def _rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]))


def _shape_mask(
    food: str,
    xx: npt.NDArray[np.float64],
    yy: npt.NDArray[np.float64],
    a: float,
    b: float,
    angle: float,
    rng: np.random.Generator,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    c, s = math.cos(angle), math.sin(angle)
    u = (xx * c + yy * s) / a
    v = (-xx * s + yy * c) / b
    r2 = u * u + v * v
    shape = FOODS[food].shape
    if shape == "blob":
        theta = np.arctan2(v, u)
        p1, p2 = rng.uniform(0, 2 * math.pi, 2)
        edge = 1 + 0.14 * np.sin(3 * theta + p1) + 0.08 * np.sin(5 * theta + p2)
        mask = r2 <= edge**2
    elif shape == "strands":
        k = rng.uniform(9, 12)
        wav = np.sin(k * v * math.pi / 2 + 2.5 * np.sin(3 * u + rng.uniform(0, 6)))
        mask = (r2 <= 1) & (np.abs(wav) < 0.55)
    else:
        mask = r2 <= 1
    return mask, u, v


def generate_plate(
    name: str,
    seed: int = 0,
    items_per_food: tuple[int, int] = (2, 4),
    size: tuple[int, int] = (480, 640),
) -> Plate:
    """Render plate ``name`` (see :data:`PLATES`) with a seeded arrangement."""
    if name not in PLATES:
        raise ValueError(f"unknown plate {name!r} (choose from {', '.join(PLATES)})")
    lo, hi = items_per_food
    if not 1 <= lo <= hi:
        raise ValueError("items_per_food must be (min, max) with 1 <= min <= max")
    rng = _rng(name, seed)
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.empty((h, w, 3))
    img[:] = (150, 110, 75)  # table
    img += rng.normal(0, 6, size=(h, w, 1))
    cx, cy, radius = w / 2, h / 2, 0.46 * min(h, w)
    plate_mask = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius**2
    img[plate_mask] = (238, 236, 230)
    labels = np.full((h, w), -1, dtype=np.int16)
    placed: list[tuple[str, float, float, float, float, float]] = []
    for food in PLATES[name]:
        for _ in range(int(rng.integers(lo, hi + 1))):
            f = FOODS[food]
            scale = rng.uniform(0.8, 1.2)
            a, b = f.size[0] * scale, f.size[1] * scale
            r = math.sqrt(rng.uniform(0, 1)) * (radius - a - 4)
            t = rng.uniform(0, 2 * math.pi)
            placed.append(
                (food, cx + r * math.cos(t), cy + r * math.sin(t), a, b, rng.uniform(0, math.pi))
            )
    order = rng.permutation(len(placed))
    drawn = [placed[i] for i in order]
    for idx, (food, x, y, a, b, ang) in enumerate(drawn):
        f = FOODS[food]
        x0, x1 = max(0, int(x - a - 2)), min(w, int(x + a + 3))
        y0, y1 = max(0, int(y - a - 2)), min(h, int(y + a + 3))
        sx, sy = xx[y0:y1, x0:x1] - x, yy[y0:y1, x0:x1] - y
        mask, u, v = _shape_mask(food, sx, sy, a, b, ang, rng)
        weights = rng.dirichlet(np.ones(len(f.colours)))
        mix = np.clip(0.5 + 0.5 * np.sin(2.2 * u + rng.uniform(0, 6)) * np.cos(1.7 * v), 0, 1)
        base = (
            np.array(f.colours[0], float) * (1 - mix[..., None])
            + np.array(f.colours[-1], float) * mix[..., None]
        )
        base = base * weights.max() + np.array(f.colours[0], float) * (1 - weights.max())
        noise = rng.normal(0, 255 * f.texture, size=(*mask.shape, 1))
        tex = base + noise
        if f.pattern == "speckled":
            dots = rng.random(mask.shape) < 0.06
            tex[dots] *= 0.75
        elif f.pattern == "striped":
            tex *= (0.9 + 0.1 * np.sign(np.sin(6 * v)))[..., None]
        shade = 1 - 0.18 * np.clip(u * u + v * v, 0, 1)  # rounded look
        tex *= shade[..., None]
        region = img[y0:y1, x0:x1]
        region[mask] = tex[mask]
        labels[y0:y1, x0:x1][mask] = idx
    grad = rng.uniform(-0.15, 0.15)
    light = rng.uniform(0.9, 1.1) * (1 + grad * (xx - cx) / w)
    img = np.clip(img * light[..., None], 0, 255).astype(np.uint8)
    items = []
    for idx, (food, x, y, a, b, ang) in enumerate(drawn):
        ys, xs = np.nonzero(labels == idx)
        if xs.size:
            bbox = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
        else:
            bbox = (int(x), int(y), int(x) + 1, int(y) + 1)
        items.append(Item(idx, food, (x, y), (a, b), ang, bbox, int(xs.size)))
    bare = np.clip(np.array((238.0, 236.0, 230.0)) * light[int(cy), int(cx)], 0, 255)
    colour = (int(bare[0]), int(bare[1]), int(bare[2]))
    return Plate(name, seed, img, labels, items, (cx, cy), radius, colour)
