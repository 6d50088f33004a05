"""Per-frame results computed once: a small LRU keyed by the frame's content.

Every module looks at the same camera frame: M1 needs its foreground and plate
colour, M2 the same foreground, its pixel features and the per-pixel posterior,
the retrieval embedding the foreground again; M3 and M4 both take the same crop's
features. The plate world renders a new frame after every failed attempt, so these
per-frame results are what a study spends its time on. :class:`FrameCache` keeps,
for the last few frames (keyed by a digest of the pixels, shape and dtype, so two
different frames never share a result and a frame repeated across methods or
participants is found again), a dict of named results, each computed on first use.

Results are shared by every caller, so the arrays stored are made read-only: a
caller that wanted to write into one must copy it first (an accidental write
raises instead of corrupting the next caller's input).

Thread safety: lookups and insertions hold a lock, so concurrent threads never see
a half-updated LRU; a result is computed outside the lock, so two threads asking
for the same missing result may both compute it (same value; the first stored
wins). Processes (dask workers) each have their own cache.

:data:`PATH` switches the fast path off (``MODULARHIL_FRAME_CACHE=0`` in the
environment, or :func:`reference_path`): no memo, and the full-frame reference
computations instead of the windowed ones. Both paths give the same bits; the
reference is kept for the benchmark and the equivalence tests.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from modularhil.feeding.memo import content_key

T = TypeVar("T")

FRAME_ENTRIES = 8
"""Frames remembered: a bite's retries see a handful of frames, and a new frame is
never asked for again once the world has moved on."""
CROP_ENTRIES = 64
"""Crops remembered (M3 and M4 look at the same crop; crops are small)."""
ENV_SWITCH = "MODULARHIL_FRAME_CACHE"


@dataclass
class FramePath:
    """Which per-frame speed-ups are on (both: the default)."""

    memo: bool = True
    """Remember per-frame results (:class:`FrameCache`)."""
    windows: bool = True
    """Compute full-frame filters only over the plate's well (same bits)."""


def _from_environment() -> FramePath:
    on = os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "off", "no")
    return FramePath(memo=on, windows=on)


PATH = _from_environment()
"""The process-wide switch read by :mod:`~modularhil.feeding.features`, the offline
backends and the embedder."""


@contextmanager
def reference_path(memo: bool = False, windows: bool = False) -> Iterator[FramePath]:
    """Run a block with the given speed-ups (default: none, the reference path)."""
    saved = (PATH.memo, PATH.windows)
    PATH.memo, PATH.windows = memo, windows
    try:
        yield PATH
    finally:
        PATH.memo, PATH.windows = saved


def frame_key(array: npt.NDArray[np.generic]) -> str:
    """A digest of an array's bytes, shape and dtype (the frame's identity)."""
    return content_key(array, "frame")


def _frozen(value: Any) -> Any:
    """``value`` with its arrays (also inside tuples) made read-only."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, tuple):
        for v in value:
            _frozen(v)
    return value


class FrameCache:
    """Named results for the last ``max_frames`` frames (least recently used goes).

    ``max_frames`` 0 remembers nothing (every call computes)."""

    def __init__(self, max_frames: int = FRAME_ENTRIES) -> None:
        if max_frames < 0:
            raise ValueError(f"max_frames must be >= 0, got {max_frames}")
        self.max_frames = max_frames
        self._frames: OrderedDict[str, dict[Any, Any]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._frames)

    def clear(self) -> None:
        with self._lock:
            self._frames.clear()
            self.hits = self.misses = 0

    def get(self, frame: npt.NDArray[np.generic], name: Any, compute: Callable[[], T]) -> T:
        """The result ``name`` for ``frame`` (computed by ``compute`` on first use)."""
        if self.max_frames == 0 or not PATH.memo:
            return compute()
        return self.get_keyed(frame_key(frame), name, compute)

    def get_keyed(self, key: str, name: Any, compute: Callable[[], T]) -> T:
        """As :meth:`get` for a frame whose :func:`frame_key` is ``key``."""
        if self.max_frames == 0 or not PATH.memo:
            return compute()
        with self._lock:
            entry = self._frames.get(key)
            if entry is not None:
                self._frames.move_to_end(key)
                if name in entry:
                    self.hits += 1
                    result: T = entry[name]
                    return result
            self.misses += 1
        value = _frozen(compute())
        with self._lock:
            entry = self._frames.get(key)
            if entry is None:
                entry = self._frames[key] = {}
                while len(self._frames) > self.max_frames:
                    self._frames.popitem(last=False)
            else:
                self._frames.move_to_end(key)
            stored: T = entry.setdefault(name, value)
            return stored


FRAMES = FrameCache(FRAME_ENTRIES)
"""Whole camera frames (foreground, plate colour, pixel posterior, embedding)."""
CROPS = FrameCache(CROP_ENTRIES)
"""Crops of a frame (M3's and M4's crop features)."""


def clear() -> None:
    """Forget every remembered frame and crop (tests, benchmarks)."""
    FRAMES.clear()
    CROPS.clear()
