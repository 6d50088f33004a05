"""The scene on the tray, as data: what the plate world's dynamics changes and the
renderer draws (:mod:`modularhil.feeding.plate` makes scenes and their frames,
:mod:`modularhil.feeding.render` draws them, :mod:`modularhil.feeding.dynamics`
changes them)."""

from __future__ import annotations

from dataclasses import dataclass, replace

WELL = 0.86
"""The plate's flat well as a fraction of its radius (the rim lies outside it)."""


@dataclass(frozen=True)
class ItemState:
    """One item as it lies (what the dynamics changes; the frame is drawn from it)."""

    food: str
    center: tuple[float, float]
    axes: tuple[float, float]
    """(major, minor) semi-axes in pixels."""
    angle: float
    """Direction of the major axis, radians in [0, pi)."""
    form: str = "whole"
    layer: int = 0
    """Pile order: an item of layer k lies on one of layer k - 1 (0: on the plate)."""
    seed: int = 0
    """Its look: edge, texture offsets, the cut side of a piece."""
    present: bool = True


@dataclass(frozen=True)
class Smear:
    center: tuple[float, float]
    axes: tuple[float, float]
    angle: float
    colour: tuple[int, int, int]
    alpha: float
    seed: int


@dataclass(frozen=True)
class Utensil:
    kind: str
    """``fork``, ``knife`` or ``spoon``."""
    center: tuple[float, float]
    angle: float
    """Direction of the handle-to-head axis, radians."""
    length: float


@dataclass(frozen=True)
class Setting:
    """What never changes on a plate: light, tray, sauce, glare, utensils."""

    light: tuple[float, float, float]
    """Unit vector towards the light (x right, y down, z towards the camera)."""
    brightness: float
    gradient: float
    """Relative brightness change across the image's width (the lamp is off-centre)."""
    tray: tuple[int, int, int]
    smears: tuple[Smear, ...]
    glare: tuple[float, float, float, float, float]
    """The plate's specular spot: centre x, y, semi-axes, angle."""
    utensils: tuple[Utensil, ...]


@dataclass(frozen=True)
class Scene:
    name: str
    seed: int
    size: tuple[int, int]
    """(height, width) of the frame."""
    center: tuple[float, float]
    radius: float
    setting: Setting
    items: tuple[ItemState, ...]
    frame: int = 0
    """How many frames were rendered before this one (seeds the sensor noise)."""

    @property
    def well(self) -> float:
        return WELL * self.radius

    def changed(self, items: tuple[ItemState, ...]) -> Scene:
        """The next frame's scene with these items."""
        return replace(self, items=items, frame=self.frame + 1)
