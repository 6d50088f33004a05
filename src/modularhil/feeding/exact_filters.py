"""scipy.ndimage's box filters, computed faster and giving exactly the same bits.

The offline models' features are defined by ``ndimage.uniform_filter`` and
``ndimage.binary_opening`` (the reference path still calls them). These versions
do the same arithmetic in a cheaper way, so every result is ``np.array_equal`` to
scipy's:

- :func:`running_mean` is ``uniform_filter1d`` along axis 0. scipy keeps one
  float64 running sum per line: it adds the first ``size`` samples of the reflected
  line to 0.0, one by one, and then at every step adds (new sample - old sample);
  each output is that sum divided by ``size``. Rounding makes the result depend on
  that exact sequence, so it is repeated exactly: one step per row, applied to all
  lines at once (the same IEEE operations in the same order). scipy copies every
  line into a buffer and back, which is most of its time on a frame; here each step
  is three vectorised operations on rows that stay in the cache.
- :func:`box_sums` is the sum over a square window of an integer image, in exact
  integer arithmetic (any order gives the same sum). It is for the places that
  only compare a filtered value with a threshold (see
  :func:`~modularhil.feeding.features.image_foreground`).
- :func:`binary_opening3` is ``binary_opening`` with a 3 x 3 square: an erosion and
  then a dilation, each the AND (OR) of shifted copies, with False beyond the edge
  as scipy's ``border_value=0``. Boolean operations are exact.

tests/test_feeding_fast_numerics.py compares each one with scipy on random inputs
of many shapes and window sizes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
Ints = npt.NDArray[np.signedinteger[Any]]
Mask = npt.NDArray[np.bool_]


def reflected(n: int, size: int) -> list[int]:
    """The sample each position of scipy's extended line reads (mode ``reflect``,
    ``d c b a | a b c d | d c b a``), for a line of ``n >= size`` samples: the
    ``size // 2`` samples before it, the line, and ``size - size // 2 - 1`` after."""
    before = size // 2
    out = []
    for j in range(-before, n + size - before - 1):
        out.append(-j - 1 if j < 0 else (2 * n - j - 1 if j >= n else j))
    return out


def running_mean(a: F64, size: int, lo: int, hi: int, out: F64) -> None:
    """Write ``ndimage.uniform_filter1d(a, size, axis=0)[lo:hi]`` into ``out``.

    ``a`` is float64 with at least ``size`` rows (a view is fine); ``out`` has shape
    ``(hi - lo, *a.shape[1:])`` and any strides. Rows past ``hi + size // 2`` are
    never read, so ``a`` may be a frame cut there (the cut does not change a row
    before it: its running sum has not reached the cut)."""
    n = a.shape[0]
    if n < size:
        raise ValueError(f"running_mean needs at least {size} rows, got {n}")
    if a.ndim == 1:  # one line: rows of one sample (a row is then an array, not a float)
        a, out = a[:, None], out[:, None]
    ext = reflected(n, size)
    total = np.zeros(a.shape[1:])
    for j in range(size):  # 0.0 + b0 + b1 + ..., in order
        np.add(total, a[ext[j]], out=total)
    if lo == 0:
        np.divide(total, size, out=out[0])
    step = np.empty(a.shape[1:])
    for k in range(1, hi):
        np.subtract(a[ext[k + size - 1]], a[ext[k - 1]], out=step)
        np.add(total, step, out=total)
        if k >= lo:
            np.divide(total, size, out=out[k - lo])


def box_sums(a: Ints, r: int) -> Ints:
    """Sums of ``a`` over the (2r + 1) x (2r + 1) window around each pixel of
    ``a[r:-r, r:-r]`` (``a`` carries an r-pixel ring): exact integers."""
    h, w = a.shape[0] - 2 * r, a.shape[1] - 2 * r
    rows = a[0:h].copy()
    for d in range(1, 2 * r + 1):
        rows += a[d : d + h]
    out = rows[:, 0:w].copy()
    for d in range(1, 2 * r + 1):
        out += rows[:, d : d + w]
    return out


def binary_opening3(mask: Mask) -> Mask:
    """``ndimage.binary_opening(mask, structure=np.ones((3, 3), bool))`` exactly."""
    h, w = mask.shape
    if h < 1 or w < 1:
        return mask.copy()
    padded = np.zeros((h + 2, w + 2), dtype=bool)
    padded[1:-1, 1:-1] = mask
    # erosion: every pixel of the 3 x 3 window is True (False beyond the edge)
    down = padded[0:h] & padded[1 : h + 1]
    down &= padded[2 : h + 2]
    eroded = np.zeros((h + 2, w + 2), dtype=bool)
    core = eroded[1:-1, 1:-1]
    np.logical_and(down[:, 0:w], down[:, 1 : w + 1], out=core)
    core &= down[:, 2 : w + 2]
    # dilation: some pixel of the window is eroded (False beyond the edge)
    down = eroded[0:h] | eroded[1 : h + 1]
    down |= eroded[2 : h + 2]
    out: Mask = down[:, 0:w] | down[:, 1 : w + 1]
    out |= down[:, 2 : w + 2]
    return out
