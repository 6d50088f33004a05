"""A bounded memo keyed by input content, for model calls and embeddings.

The study replays the same plate for every method (a paired design), so each model
and embedder should run once per distinct input; the oldest entry goes first when
the memo is full.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

T = TypeVar("T")


def content_key(array: npt.NDArray[np.generic], *extra: object) -> str:
    """A digest of an array's bytes, shape, dtype and ``extra`` (memo keys for model
    calls and frames). SHA-256 over the array's buffer (no copy when contiguous): on
    a 640 x 480 frame about twice as fast as BLAKE2b here (CPU SHA extensions)."""
    h = hashlib.sha256(np.ascontiguousarray(array).reshape(-1).view(np.uint8).data)
    h.update(repr((array.shape, str(array.dtype), extra)).encode())
    return h.hexdigest()


class Memo(Generic[T]):
    """At most ``max_entries`` results by key (0: remember nothing)."""

    def __init__(self, max_entries: int) -> None:
        if max_entries < 0:
            raise ValueError(f"max_entries must be >= 0, got {max_entries}")
        self.max_entries = max_entries
        self._items: dict[str, T] = {}

    def get(self, key: str, compute: Callable[[], T]) -> T:
        if self.max_entries == 0:
            return compute()
        if key not in self._items:
            if len(self._items) >= self.max_entries:
                self._items.pop(next(iter(self._items)))
            self._items[key] = compute()
        return self._items[key]
