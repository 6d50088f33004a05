"""Compare computed results with a tolerance: floats that pass through BLAS or SIMD
kernels differ in their last digits across CPUs, so exact equality of such numbers
holds on one machine and fails on the next."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

REL = 1e-3
ABS = 1e-6


def differences(
    a: Any, b: Any, *, rel: float = REL, abs_: float = ABS, path: str = ""
) -> list[str]:
    """Where two nested structures (dicts, lists, numbers, strings) differ: numbers
    within ``rel``/``abs_`` of each other count as equal, everything else must be."""
    if isinstance(a, bool) or isinstance(b, bool):
        return [] if a == b else [f"{path or '.'}: {a!r} != {b!r}"]
    if isinstance(a, int | float) and isinstance(b, int | float):
        if math.isnan(a) and math.isnan(b):
            return []
        return (
            []
            if math.isclose(a, b, rel_tol=rel, abs_tol=abs_)
            else [f"{path or '.'}: {a!r} != {b!r}"]
        )
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        if set(a) != set(b):
            return [f"{path or '.'}: keys {sorted(map(str, a))} != {sorted(map(str, b))}"]
        out: list[str] = []
        for k in a:
            out += differences(a[k], b[k], rel=rel, abs_=abs_, path=f"{path}.{k}")
        return out
    if (
        isinstance(a, Sequence)
        and isinstance(b, Sequence)
        and not isinstance(a, str)
        and not isinstance(b, str)
    ):
        if len(a) != len(b):
            return [f"{path or '.'}: length {len(a)} != {len(b)}"]
        out = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += differences(x, y, rel=rel, abs_=abs_, path=f"{path}[{i}]")
        return out
    return [] if a == b else [f"{path or '.'}: {a!r} != {b!r}"]


def assert_close(a: Any, b: Any, *, rel: float = REL, abs_: float = ABS) -> None:
    diff = differences(a, b, rel=rel, abs_=abs_)
    assert not diff, "\n".join(diff[:20])
