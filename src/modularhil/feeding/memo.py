"""A bounded memo keyed by input content, for model calls and embeddings.

The study replays the same plate for every method (a paired design), so each model
and embedder should run once per distinct input; the oldest entry goes first when
the memo is full.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import numpy as np
import numpy.typing as npt

T = TypeVar("T")

DIGEST_MIN_BYTES = 1 << 16
"""Arrays at least this big have their SHA-256 state remembered (frames, not crops)."""
DIGEST_ENTRIES = 16
"""Large arrays remembered (a bite's frames; the oldest goes first)."""


class _DigestCache:
    """The SHA-256 state of the bytes of recently keyed large arrays.

    One frame is keyed several times (M1, M2 per label, the embedder, the frame
    cache), and hashing 0.9 MB costs about 0.5 ms each time. An entry is used only
    for the very same array object (a weak reference) whose bytes still equal a
    private copy of the bytes that were hashed (a byte comparison, not a value one:
    -0.0 and 0.0 differ; ~0.1 ms): an array written to in between is hashed again.
    So a key is exactly what hashing the bytes afresh gives (the same keys, the
    same collision safety)."""

    def __init__(self, entries: int) -> None:
        self.entries = entries
        self._items: OrderedDict[int, tuple[weakref.ref[Any], bytes, Any]] = OrderedDict()
        self._lock = threading.Lock()

    def state(self, array: npt.NDArray[np.generic]) -> Any:
        """A ``hashlib.sha256`` object over ``array``'s bytes (the caller copies it)."""
        with self._lock:
            entry = self._items.get(id(array))
        raw = array.tobytes()  # C order: the bytes content_key hashes
        if entry is not None:
            ref, seen, h = entry
            if ref() is array and seen == raw:
                return h
        h = hashlib.sha256(raw)
        try:
            ref = weakref.ref(array)
        except TypeError:  # not weak-referenceable: just hash
            return h
        with self._lock:
            self._items.pop(id(array), None)
            self._items[id(array)] = (ref, raw, h)
            while len(self._items) > self.entries:
                self._items.popitem(last=False)
        return h

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


_DIGESTS = _DigestCache(DIGEST_ENTRIES)


def content_key(array: npt.NDArray[np.generic], *extra: object) -> str:
    """A digest of an array's bytes, shape, dtype and ``extra`` (memo keys for model
    calls and frames). SHA-256 over the array's buffer (no copy when contiguous): on
    a 640 x 480 frame about twice as fast as BLAKE2b here (CPU SHA extensions), and
    for a large array the hash of its bytes is remembered (:class:`_DigestCache`)."""
    if array.nbytes >= DIGEST_MIN_BYTES:
        h = _DIGESTS.state(array).copy()
    else:
        h = hashlib.sha256(np.ascontiguousarray(array).reshape(-1).view(np.uint8).data)
    h.update(repr((array.shape, str(array.dtype), extra)).encode())
    key: str = h.hexdigest()
    return key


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
