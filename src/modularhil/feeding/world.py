"""Where the bites happen: the simulated plate, or a real robot's camera and arm.

:func:`~modularhil.feeding.study.play_plate` plays bite after bite on a
:class:`BiteWorld`: it observes the plate (:meth:`BiteWorld.observe`, one frame per
observation), executes attempts through the world's executor, and tells the world
how each bite ended. :class:`PlateWorld` is the simulated plate; like a robot's world
(a ROS camera, :mod:`modularhil.ros.feeding_node`) it gives a fresh frame after
every attempt (``renews``): a failed attempt may have pushed, turned or broken an
item (:mod:`modularhil.feeding.dynamics`), and even an untouched plate is a new
camera frame. The recovery loop then drops the answers about the old frame and
runs every module again (:class:`~modularhil.recovery.RecoveryLoop`'s ``new_state``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from modularhil.feeding.execution import AttemptResult, PlateExecutor
from modularhil.feeding.plate import U8, Plate


class FrameHolder:
    """The picture the modules and the questions see now (replaced by a new frame)."""

    def __init__(self, image: U8, source: Any = None) -> None:
        self.image, self.source = image, source

    def __call__(self) -> U8:
        return self.image


class AttemptExecutor(Protocol):
    """An executor that keeps each attempt's result (why it failed, which item)."""

    results: list[AttemptResult]

    def execute(self, action: Any) -> bool: ...


class BiteWorld(Protocol):
    """What :func:`~modularhil.feeding.study.play_plate` needs of the world."""

    name: str
    """The plate's name (its menu: :attr:`foods`)."""
    foods: tuple[str, ...]
    renews: bool
    """True: a fresh frame after every attempt (a camera); False: one per bite."""

    def has_items(self) -> bool:
        """Anything left to eat (a camera's world: always True; the bites count)."""
        ...

    def observe(self, bite: int, attempt: int) -> FrameHolder:
        """The frame bite ``bite`` (from 0) sees before attempt ``attempt`` (from 0)."""
        ...

    def executor(
        self, bite: int, rng: np.random.Generator, images: Path | None, prefix: str
    ) -> AttemptExecutor:
        """The robot's executor for bite ``bite``."""
        ...

    def bite_done(self, success: bool, last: AttemptResult | None) -> None:
        """Bite over: a successful one removed its item."""
        ...


class PlateWorld:
    """The simulated plate as a :class:`BiteWorld` (ground truth for the simulated
    participants: :attr:`plate`, always the plate as it is now). ``dynamic`` False:
    the paper's static plate (one frame per bite; failures change nothing)."""

    def __init__(self, plate: Plate, dynamic: bool = True) -> None:
        self.plate = plate
        self.name = plate.name
        self.foods = plate.foods
        self.dynamic = dynamic
        self.renews = dynamic

    def has_items(self) -> bool:
        return bool(self.plate.visible_items())

    def observe(self, bite: int, attempt: int) -> FrameHolder:
        """The current frame: the plate after the attempts made so far."""
        return FrameHolder(self.plate.image, {"frame": self.plate.frame})

    def _changed(self, plate: Plate) -> None:
        self.plate = plate

    def executor(
        self, bite: int, rng: np.random.Generator, images: Path | None, prefix: str
    ) -> PlateExecutor:
        return PlateExecutor(
            self.plate,
            rng,
            images=images,
            prefix=prefix,
            on_plate=self._changed,
            dynamic=self.dynamic,
        )

    def bite_done(self, success: bool, last: AttemptResult | None) -> None:
        if success and last is not None and last.item is not None:
            self.plate = self.plate.without(last.item)
