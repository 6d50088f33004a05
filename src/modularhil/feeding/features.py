"""Image features shared by the offline perception models.

The plate is smooth and white under a lighting gradient; every food is textured
(noise, speckles, stripes). Only the plate's flat well is searched for food (the
raised rim is shaded by the lamp and the tray, utensils and table lie outside);
sauce smears, drop shadows and the lamp's glare lie on the well and differ from
the plate, so they reach the foreground too and the models learn to tell them
apart from food. So the plate's colour is estimated from the image
itself (a linear-in-x fit to the smooth pixels inside the plate disc, clipped as
the camera clips) and the foreground is whatever differs from it in colour or is
locally textured. Colours are then taken relative to that plate colour, which
cancels most of the lighting: a model sees reflectance, not brightness. Rice and
mashed potatoes are near plate-white, so texture is what finds them; where a bright
plate saturates at 255 they vanish, as they would for a real camera.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from modularhil.feeding.exact_filters import binary_opening3, box_sums, running_mean
from modularhil.feeding.frame_cache import FRAMES, PATH

U8 = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

PLATE_RGB = (238.0, 236.0, 230.0)
"""The plate's nominal colour: the fallback when the image shows too little plate."""
PLATE_RADIUS = 0.46
"""Plate radius as a fraction of min(h, w); the plate is centred in the image."""
PLATE_WELL = 0.86
"""The flat well (where food lies) as a fraction of the plate's radius."""
SMOOTH_STD = 1.5
"""Local grey-level std below which a pixel counts as bare plate."""
COLOUR_DISTANCE = 18.0
"""Largest spread (grey levels) between the channels' ratios to the plate colour
still counted as plate: a drop shadow or the glare scales all channels alike."""
TEXTURE_STD = 3.0
"""Local grey-level std above which a pixel counts as food."""
MIN_PIXELS = 30
"""Components smaller than this are noise, not food."""

APPEARANCE_FEATURES = 9


def local_std(grey: F64, size: int = 3) -> F64:
    """Grey-level standard deviation in a ``size`` x ``size`` window (texture energy)."""
    mean = ndimage.uniform_filter(grey, size)
    sq = ndimage.uniform_filter(grey * grey, size)
    out: F64 = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return out


def plate_disc(shape: tuple[int, int], shrink: float = 3.0) -> Mask:
    """Pixels inside the plate's well (a little shrunk so the rim is excluded)."""
    h, w = shape
    yy, xx = np.ogrid[0:h, 0:w]
    r = PLATE_WELL * PLATE_RADIUS * min(h, w) - shrink
    out: Mask = (xx - w / 2) ** 2 + (yy - h / 2) ** 2 <= r * r
    return out


def _colour_rows(image: U8, ys: npt.NDArray[np.intp], xs: npt.NDArray[np.intp]) -> F64:
    """The plate colour of every column (w, 3) from the smooth plate pixels (ys, xs)."""
    w = image.shape[1]
    picked = image[ys, xs]  # (n, 3): one gather for the three channels
    counts: list[F64] = []
    totals: list[F64] = []
    for c in range(3):
        values = picked[:, c].astype(np.float64)
        keep = values < 254.5
        counts.append(np.bincount(xs[keep], minlength=w).astype(np.float64))
        weighted = np.bincount(xs[keep], weights=values[keep], minlength=w)
        totals.append(np.asarray(weighted, dtype=np.float64))  # float64 already: no copy
    return _fit_colour_rows(counts, totals, int(ys.size), w)


def _fit_colour_rows(counts: list[F64], totals: list[F64], smooth: int, w: int) -> F64:
    """The line fits of :func:`_colour_rows` from each channel's per-column count
    and sum of the unsaturated smooth pixels (``smooth``: how many smooth pixels)."""
    xn = (np.arange(w, dtype=np.float64) - w / 2) / w
    out = np.empty((w, 3))
    for c in range(3):
        count, total = counts[c], totals[c]
        cols = count >= 3
        if cols.sum() < 10:
            out[:, c] = 255.0 if smooth >= 50 else PLATE_RGB[c]
            continue
        x, v, wt = xn[cols], total[cols] / count[cols], np.sqrt(count[cols])
        coef = np.polyfit(x, v, 1, w=wt)
        good = np.abs(np.polyval(coef, x) - v) < 4.0
        if good.sum() >= 10:
            coef = np.polyfit(x[good], v[good], 1, w=wt[good])
        out[:, c] = np.clip(np.polyval(coef, xn), 0.0, 255.0)
    return out


def plate_colour_map(image: U8) -> F64:
    """The plate's colour under this image's lighting at every pixel, (h, w, 3).

    Lighting varies linearly in x, so each channel is a line fit to the column means
    of the smooth, unsaturated plate pixels (refitted without outlying columns),
    then clipped at 255 as the camera clips. The colour is the same down a column,
    so the windowed path returns a read-only broadcast of one row (same values).
    """
    if PATH.windows:
        return _plate_map_windowed(image, _well_texture_classes(image)[0])
    h, w = image.shape[:2]
    img = image.astype(np.float64)
    smooth = plate_disc((h, w)) & (local_std(img.mean(axis=2)) < SMOOTH_STD)
    ys, xs = np.nonzero(smooth)
    out = np.empty((h, w, 3))
    out[:] = _colour_rows(image, ys, xs)[None, :, :]
    return out


def crop_plate_colour(crop: U8) -> F64:
    """The plate's colour as seen in a crop: the median of its smooth pixels."""
    img = crop.astype(np.float64)
    if min(img.shape[:2]) >= 3:
        smooth = local_std(img.mean(axis=2)) < SMOOTH_STD
        if smooth.sum() >= 10:
            out: F64 = np.median(img[smooth], axis=0)
            return out
    return np.array(PLATE_RGB)


def crop_plate_and_foreground(crop: U8) -> tuple[F64, Mask]:
    """``(crop_plate_colour(crop), foreground(crop, that colour))``, the same arrays,
    with the texture's two comparisons taken once from exact integer sums
    (:func:`texture_classes`) and the opening and the hole filling done by exact
    boolean steps (:func:`~modularhil.feeding.exact_filters.binary_opening3`,
    :func:`_fill_holes`)."""
    h, w = crop.shape[:2]
    smooth, textured = texture_classes(crop)
    plate: F64 = np.array(PLATE_RGB)
    if min(h, w) >= 3 and int(np.count_nonzero(smooth)) >= 10:
        plate = np.median(crop[smooth].astype(np.float64), axis=0)
    floor = np.maximum(plate, 1.0)
    r, g, b = (np.divide(crop[..., c], floor[c]) for c in range(3))  # img / floor, exact
    spread = np.maximum(np.maximum(r, g), b)
    spread -= np.minimum(np.minimum(r, g), b)
    spread *= floor.mean(axis=-1)
    mask = spread > COLOUR_DISTANCE
    mask |= textured
    return plate, _fill_holes(binary_opening3(mask))


def foreground(image: U8, plate: F64, region: Mask | None = None) -> Mask:
    """Food pixels: unlike the plate in chromaticity or locally textured, cleaned up
    (a shadow on the plate is darker plate, not food).

    ``plate`` is the plate colour per pixel (h, w, 3) or one colour (3,); ``region``
    restricts the mask (the plate disc for a whole image).
    """
    img = image.astype(np.float64)
    rel = img / np.maximum(plate, 1.0)
    # a colour unlike the plate's: the channels' ratios to the plate disagree (a
    # shadow or the glare only scales all three, so it does not count)
    spread = (rel.max(axis=2) - rel.min(axis=2)) * np.maximum(plate, 1.0).mean(axis=-1)
    differs = spread > COLOUR_DISTANCE
    textured = local_std(img.mean(axis=2)) > TEXTURE_STD
    mask = differs | textured
    if region is not None:
        mask &= region
    mask = ndimage.binary_opening(mask, structure=np.ones((3, 3), bool))
    filled: Mask = ndimage.binary_fill_holes(mask)
    return filled


def image_foreground(image: U8) -> tuple[Mask, F64]:
    """The foreground of a whole plate image and the plate colour map it used.

    Computed once per frame (:data:`~modularhil.feeding.frame_cache.FRAMES`; the
    arrays are shared and read-only) and, on the windowed path, only over the well."""
    if not PATH.windows:
        return FRAMES.get(image, "image_foreground", lambda: _image_foreground_reference(image))
    return FRAMES.get(image, "image_foreground", lambda: _image_foreground_windowed(image))


def _image_foreground_reference(image: U8) -> tuple[Mask, F64]:
    """:func:`image_foreground` over the full frame (the reference computation)."""
    plate = plate_colour_map(image)
    return foreground(image, plate, plate_disc(image.shape[:2])), plate


# --- the windowed path: the same bits, computed over the plate's well only ----------
#
# Everything :func:`image_foreground` and :func:`pixel_features_at` return depends
# only on pixels inside the well's bounding box (the region mask is False outside it)
# or inside the foreground's bounding box, plus a filter's reach. Elementwise steps
# are simply evaluated on that window. Three things need care to stay bit-identical:
#
# - ``ndimage.uniform_filter`` runs a running sum along each line, starting at the
#   line's first pixel, so the rounding of a value depends on where its line starts:
#   a filter over a window cut out of the frame gives (slightly) different bits. So
#   each 1-D pass keeps its lines' starts: the pass down the columns (axis 0, done
#   first, as uniform_filter does) runs over rows [0, y1 + r) of the columns
#   [0, x1 + r); the pass along the rows (axis 1) only over the rows wanted, from
#   column 0. Ends are cut at the reach r = size // 2 past the window, where a cut
#   line's running sum has not yet used the cut pixels (nor the reflected border).
#   The pixel features repeat scipy's running sums step for step
#   (:func:`~modularhil.feeding.exact_filters.running_mean`), all four filtered
#   images at once.
# - the foreground uses the 3 x 3 texture only through two thresholds, and its
#   variance is an integer over 729: :func:`_well_texture_classes` compares that
#   integer instead (the same answers, see there).
# - the opening and the hole filling are exact binary operations. The mask is False
#   outside the well's box B, the opening is contained in the mask and the filled
#   holes are enclosed by it, so both stay inside B; computing them on B alone with
#   False beyond its edge gives the frame's result on B: the erosion sees False
#   beyond B either way (in the frame the pixels are False, at the frame's edge
#   border_value is False), and the background touching B's edge is, like the frame
#   outside B, connected to the border.
#
# Per-channel reductions over the last axis are written as elementwise maxima and
# minima (exact), integer channel sums (exact) or the same ``mean`` on one row of
# the plate map (the map is constant down a column). tests/test_frame_cache.py
# checks every piece against the reference with np.array_equal on rendered frames.


@lru_cache(maxsize=8)
def _well(shape: tuple[int, int]) -> tuple[Mask, tuple[int, int, int, int]]:
    """The well mask of a frame shape (read-only) and its box (y0, y1, x0, x1)."""
    disc = plate_disc(shape)
    disc.setflags(write=False)
    rows, cols = np.nonzero(disc.any(axis=1))[0], np.nonzero(disc.any(axis=0))[0]
    if rows.size == 0:
        return disc, (0, 0, 0, 0)
    return disc, (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


def _channel_mean(image: U8) -> F64:
    """``image.astype(float64).mean(axis=2)``: the channel sum is an integer (exact in
    uint16 as in float64), so one division by 3 gives the same bits."""
    total = image[..., 0].astype(np.uint16)
    total += image[..., 1]
    total += image[..., 2]
    out: F64 = total / 3.0
    return out


def _plate_floor(plate: F64, ye: int, xe: int) -> F64:
    """``np.maximum(plate[:ye, :xe], 1.0)``, as one row when the map is one row
    broadcast down the columns (the windowed map): the same values, divided
    elementwise, without filling the whole window."""
    if plate.ndim == 3 and plate.strides[0] == 0:
        row: F64 = np.maximum(plate[0, :xe], 1.0)
        return row
    full: F64 = np.maximum(plate[:ye, :xe], 1.0)
    return full


def _reach(box: tuple[int, int, int, int], size: int, shape: tuple[int, ...]) -> tuple[int, int]:
    """The rows and columns [0, ye) x [0, xe) a ``size`` filter needs for ``box``."""
    _, y1, _, x1 = box
    r = size // 2
    return min(shape[0], y1 + r), min(shape[1], x1 + r)


def _uniform_window(top_left: F64, size: int, box: tuple[int, int, int, int]) -> F64:
    """``uniform_filter(a, (size, size, 1...))[y0:y1, x0:x1]`` bit for bit, from
    ``top_left`` = ``a[:ye, :xe]`` (see :func:`_reach`)."""
    y0, y1, x0, x1 = box
    down = ndimage.uniform_filter1d(top_left, size, axis=0)
    across: F64 = ndimage.uniform_filter1d(down[y0:y1], size, axis=1)
    return across[:, x0:x1]


def _uniform_window_integers(top_left: F64, size: int, box: tuple[int, int, int, int]) -> F64:
    """:func:`_uniform_window` for integer-valued ``top_left`` (colours).

    The pass down the columns then sums integers: every running sum is exact (far
    below 2**53), so its value at a row is the window's exact sum wherever the
    column was started, and the pass only needs the rows the window reaches,
    [y0 - r, ye). The pass along the rows is unchanged (from column 0)."""
    y0, y1, x0, x1 = box
    ya = max(0, y0 - size // 2)
    down = ndimage.uniform_filter1d(top_left[ya:], size, axis=0)
    across: F64 = ndimage.uniform_filter1d(down[y0 - ya : y1 - ya], size, axis=1)
    return across[:, x0:x1]


def _local_std_window(grey_top_left: F64, size: int, box: tuple[int, int, int, int]) -> F64:
    """``local_std(grey, size)[y0:y1, x0:x1]`` bit for bit (see :func:`_uniform_window`)."""
    mean = _uniform_window(grey_top_left, size, box)
    sq = _uniform_window(grey_top_left * grey_top_left, size, box)
    out: F64 = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return out


def _well_texture(image: U8) -> F64:
    """``local_std(grey)`` on the well's box, by scipy's filters (the rare frame
    :func:`_well_texture_classes` cannot decide exactly)."""
    box = _well((image.shape[0], image.shape[1]))[1]
    ye, xe = _reach(box, 3, image.shape)
    return _local_std_window(_channel_mean(image[:ye, :xe]), 3, box)


EXACT_TEXTURE_MAX_SIDE = 4000
"""Largest frame side for which :func:`_well_texture_classes` uses its error bound."""
TIE = 0.1
"""How close (in units of the integer N) to a threshold a pixel counts as undecided."""


def _well_texture_classes(image: U8) -> tuple[Mask, Mask]:
    """``local_std(grey) < SMOOTH_STD`` and ``> TEXTURE_STD`` on the well's box, as
    scipy's float texture gives them (see :func:`_exact_texture_classes`)."""
    h, w = image.shape[:2]
    disc, box = _well((h, w))
    y0, y1, x0, x1 = box
    if max(h, w) <= EXACT_TEXTURE_MAX_SIDE and y1 > y0 and x1 > x0:
        exact = _exact_texture_classes(_ring(image, box, 1), disc[y0:y1, x0:x1])
        if exact is not None:
            return exact
    texture = _well_texture(image)
    return texture < SMOOTH_STD, texture > TEXTURE_STD


def texture_classes(image: U8) -> tuple[Mask, Mask]:
    """``local_std(grey) < SMOOTH_STD`` and ``> TEXTURE_STD`` over a whole image (a
    crop), as scipy's float texture gives them (see :func:`_exact_texture_classes`)."""
    h, w = image.shape[:2]
    if min(h, w) >= 3 and max(h, w) <= EXACT_TEXTURE_MAX_SIDE:
        ringed = np.pad(image, ((1, 1), (1, 1), (0, 0)), mode="symmetric")
        exact = _exact_texture_classes(ringed, None)
        if exact is not None:
            return exact
    texture = local_std(image.astype(np.float64).mean(axis=2))
    return texture < SMOOTH_STD, texture > TEXTURE_STD


def _exact_texture_classes(ringed: U8, care: Mask | None) -> tuple[Mask, Mask] | None:
    """The two texture comparisons inside a 1-pixel ring of ``ringed`` (reflected at
    a frame's edge), from exact integer sums; None if a pixel where ``care`` is True
    (None: every pixel) lies on a threshold.

    Only these two comparisons of the 3 x 3 texture are used (the plate fit and the
    foreground), not its value. The grey level is the channel sum T over 3, so over
    a window the mean is sum(T) / 27, the mean square sum(T**2) / 81 and the
    variance exactly N / 729 with the integer N = 9 sum(T**2) - sum(T)**2. scipy's
    variance differs from N / 729 by less than 1e-6 on an image up to 4000 pixels a
    side (each step of a running sum below 2**18 rounds by less than 4e-11), while a
    threshold t sits at N = 729 t**2: a pixel further than :data:`TIE` from it (in N)
    compares as scipy's does. N is even (it is the sum of (T_i - T_j)**2 over the
    window's 36 pairs, and k odd values give k (9 - k) odd differences, an even
    count), and the thresholds sit at N = 1640.25 and 6561, so no pixel is ever
    that close; for other thresholds scipy's texture would decide."""
    t = ringed[..., 0].astype(np.int32)
    t += ringed[..., 1]
    t += ringed[..., 2]
    total = box_sums(t, 1)
    t *= t
    n = box_sums(t, 1)
    n *= 9
    total *= total
    n -= total
    smooth_edge, texture_edge = 729 * SMOOTH_STD**2, 729 * TEXTURE_STD**2
    tie = (np.abs(n - smooth_edge) < TIE) | (np.abs(n - texture_edge) < TIE)
    if care is not None:
        tie &= care
    if tie.any():
        return None
    smooth: Mask = n < smooth_edge
    textured: Mask = n > texture_edge
    return smooth, textured


def _ring(image: U8, box: tuple[int, int, int, int], r: int, axes: int = 2) -> U8:
    """``image`` over ``box`` and a ring of ``r`` pixels (``axes`` 1: above and below
    only), reflected at the frame's edge as scipy's filters reflect
    (``d c b a | a b c d``: numpy's symmetric)."""
    y0, y1, x0, x1 = box
    h, w = image.shape[:2]
    rx = r if axes == 2 else 0
    if y0 >= r and x0 >= rx and y1 + r <= h and x1 + rx <= w:
        return image[y0 - r : y1 + r, x0 - rx : x1 + rx]
    padded = np.pad(image, ((r, r), (rx, rx), (0, 0)), mode="symmetric")
    return padded[y0 : y1 + 2 * r, x0 : x1 + 2 * rx]


def _plate_map_windowed(image: U8, smooth_box: Mask) -> F64:
    """:func:`plate_colour_map` from the well's smooth pixels (on its box): a
    read-only broadcast row. The per-column counts and sums of the unsaturated
    smooth pixels are integer sums down the box's columns (the same numbers the
    reference's bincounts add up: integers, exact in float64)."""
    h, w = image.shape[:2]
    disc, (y0, y1, x0, x1) = _well((h, w))
    smooth = disc[y0:y1, x0:x1] & smooth_box
    counts, totals = [], []
    for c in range(3):
        values = image[y0:y1, x0:x1, c]
        keep = smooth & (values < 255)  # < 254.5 for integer values
        count = np.zeros(w)
        count[x0:x1] = np.count_nonzero(keep, axis=0)
        kept = values.astype(np.int32)
        kept *= keep
        total = np.zeros(w)
        total[x0:x1] = kept.sum(axis=0)  # at most rows x 255: exact in int32
        counts.append(count)
        totals.append(total)
    rows = _fit_colour_rows(counts, totals, int(np.count_nonzero(smooth)), w)
    out: F64 = np.broadcast_to(rows[None, :, :], (h, w, 3))
    return out


def _image_foreground_windowed(image: U8) -> tuple[Mask, F64]:
    """:func:`_image_foreground_reference` over the well's box (same bits)."""
    h, w = image.shape[:2]
    smooth, textured = _well_texture_classes(image)
    plate = _plate_map_windowed(image, smooth)
    disc, (y0, y1, x0, x1) = _well((h, w))
    out = np.zeros((h, w), dtype=bool)
    if y1 <= y0 or x1 <= x0:
        return out, plate
    window = image[y0:y1, x0:x1]
    floor = np.maximum(plate[0, x0:x1], 1.0)  # (bw, 3): the map is one row repeated
    # rel = img / floor, a channel at a time (uint8 -> float64 is exact)
    r, g, b = (np.divide(window[..., c], floor[:, c]) for c in range(3))
    top = np.maximum(np.maximum(r, g), b)
    top -= np.minimum(np.minimum(r, g), b)
    top *= floor.mean(axis=-1)
    mask = top > COLOUR_DISTANCE
    mask |= textured
    mask &= disc[y0:y1, x0:x1]
    # the opening and the hole filling over the box alone: False beyond it, as in
    # the frame (see above)
    out[y0:y1, x0:x1] = _fill_holes(binary_opening3(mask))
    return out, plate


def _fill_holes(mask: Mask) -> Mask:
    """``ndimage.binary_fill_holes(mask)`` (exactly): the background's 4-connected
    components that touch no edge are holes. Labelling is one pass; the scipy
    function grows the background from the border by repeated dilation."""
    lab, n = ndimage.label(~mask)
    if n == 0:
        return mask.copy()
    edge = np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])
    outside = np.zeros(n + 1, dtype=bool)
    outside[edge] = True
    outside[0] = True  # label 0: the mask itself
    out: Mask = mask | ~outside[lab]
    return out


def relative_colour(image: U8, plate: F64) -> F64:
    """Colour divided by the plate's colour: reflectance, mostly free of lighting."""
    out: F64 = image.astype(np.float64) / np.maximum(plate, 1.0)
    return out


def chroma(rgb: F64) -> F64:
    """(r, g) chromaticity: colour without brightness, (..., 2)."""
    total = np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)
    out: F64 = (rgb / total)[..., :2]
    return out


def pixel_features(image: U8, plate: F64) -> F64:
    """Per-pixel features (h, w, 6): smoothed relative colour, chromaticity, texture."""
    rel = ndimage.uniform_filter(relative_colour(image, plate), size=(5, 5, 1))
    raw = ndimage.uniform_filter(image.astype(np.float64), size=(5, 5, 1))
    tex = local_std(image.astype(np.float64).mean(axis=2), 5) / 32.0
    out: F64 = np.concatenate([rel, 3.0 * chroma(raw), tex[..., None]], axis=2)
    return out


PIXEL_FEATURES = 6


def pixel_features_at(image: U8, plate: F64, mask: Mask) -> F64:
    """``pixel_features(image, plate)[mask]`` (n, 6): the windowed path filters only
    the mask's box (and what the filters' running sums need, see above)."""
    if not PATH.windows:
        return pixel_features(image, plate)[mask]
    box = mask_box(mask)
    if box is None:
        return np.zeros((0, PIXEL_FEATURES))
    ye, xe = _reach(box, 5, image.shape)
    if ye < 5 or xe < 5:
        return _pixel_features_scipy(image, plate, mask, box)
    y0, y1, x0, x1 = box
    planes = np.ascontiguousarray(image[:ye, :xe].transpose(2, 0, 1))  # (3, ye, xe) uint8
    down = _scratch("down", (y1 - y0, xe, 8))  # the pass down the columns, 8 channels
    # the relative colour, the grey level and its square: scipy's running sums
    # down the columns from row 0, step for step (exact_filters.running_mean)
    floor = _plate_floor(plate, ye, xe)
    stack = _scratch("stack", (ye, 5, xe))
    for c in range(3):
        np.divide(planes[c], floor[..., c], out=stack[:, c])  # uint8 -> float64, exact
    total = planes[0].astype(np.uint16)
    total += planes[1]
    total += planes[2]
    np.divide(total, 3.0, out=stack[:, 3])  # _channel_mean
    np.multiply(stack[:, 3], stack[:, 3], out=stack[:, 4])
    running_mean(stack, 5, y0, y1, down[:, :, 0:5].transpose(0, 2, 1))
    # the raw colour is integer: scipy's running sum is then exactly the window's
    # sum, so the integer sum of the 5 rows divided by 5 is its value
    for c in range(3):
        rows = _ring(planes[c][:, :, None], (y0, y1, 0, xe), 2, axes=1)[:, :, 0]
        raw = rows[0 : y1 - y0].astype(np.uint16)
        for d in range(1, 5):
            raw += rows[d : d + y1 - y0]
        np.divide(raw, 5, out=down[:, :, 5 + c])
    # the pass along the rows, from column 0, for all 8 channels
    across = _scratch("across", (x1 - x0, y1 - y0, 8))
    running_mean(down.transpose(1, 0, 2), 5, x0, x1, across)
    ys, xs = np.nonzero(mask[y0:y1, x0:x1])
    picked = across.reshape(-1, 8)[xs * (y1 - y0) + ys]  # (n, 8), the mask's raster order
    out: F64 = np.empty((ys.size, PIXEL_FEATURES))
    out[:, 0:3] = picked[:, 0:3]
    # 3 * chroma(raw): numpy sums a row of 3 as (0.0 + r) + g + b, and the raw
    # colour is >= 0, so r + g + b is the same sum
    r, g, b = picked[:, 5], picked[:, 6], picked[:, 7]
    denominator = np.maximum(r + g + b, 1e-6)
    out[:, 3] = 3.0 * (r / denominator)
    out[:, 4] = 3.0 * (g / denominator)
    mean, sq = picked[:, 3], picked[:, 4]
    out[:, 5] = np.sqrt(np.maximum(sq - mean * mean, 0.0)) / 32.0  # local_std / 32
    return out


_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, ...]) -> F64:
    """A float64 work array of ``shape`` for this thread, reused from call to call
    (its old contents are garbage: every element is written before it is read).
    A fresh array of a few MB is new memory for the process, and the kernel then
    takes a page fault for each 4 kB written: about 7 ms a frame, more than the
    arithmetic."""
    arrays: dict[str, F64] | None = getattr(_SCRATCH, "arrays", None)
    if arrays is None:
        arrays = _SCRATCH.arrays = {}
    size = math.prod(shape)
    buf = arrays.get(name)
    if buf is None or buf.size < size:
        buf = arrays[name] = np.empty(size)
    out: F64 = buf[:size].reshape(shape)
    return out


def _pixel_features_scipy(image: U8, plate: F64, mask: Mask, box: tuple[int, int, int, int]) -> F64:
    """:func:`pixel_features_at` by scipy's filters over the window (tiny frames)."""
    ye, xe = _reach(box, 5, image.shape)
    img = image[:ye, :xe].astype(np.float64)
    rel = _uniform_window(img / _plate_floor(plate, ye, xe), 5, box)
    raw = _uniform_window_integers(img, 5, box)
    tex = _local_std_window(_channel_mean(image[:ye, :xe]), 5, box)
    sel = mask[box[0] : box[1], box[2] : box[3]]
    out: F64 = np.empty((int(sel.sum()), PIXEL_FEATURES))
    out[:, 0:3] = rel[sel]
    out[:, 3:5] = 3.0 * chroma(raw[sel])
    out[:, 5] = tex[sel] / 32.0
    return out


def mask_shape(mask: Mask) -> tuple[float, float, float]:
    """(log area, elongation, fill ratio) of a mask from its second moments.

    Elongation is 1 - minor/major axis ratio (0 round, towards 1 thin); fill ratio is
    the area over the moment ellipse's area (low for strands and ragged merges).
    """
    ys, xs = np.nonzero(mask)
    n = xs.size
    if n < 3:
        return (math.log1p(n), 0.0, 1.0)
    x, y = xs - xs.mean(), ys - ys.mean()
    cxx, cyy, cxy = float((x * x).mean()), float((y * y).mean()), float((x * y).mean())
    half_tr, det = (cxx + cyy) / 2, cxx * cyy - cxy * cxy
    disc = math.sqrt(max(half_tr * half_tr - det, 0.0))
    l1, l2 = half_tr + disc, max(half_tr - disc, 0.0)
    elong = 1.0 - math.sqrt(l2 / l1) if l1 > 1e-9 else 0.0
    ellipse = 4.0 * math.pi * math.sqrt(max(l1 * l2, 1e-9))
    return (math.log1p(n), elong, min(n / ellipse, 2.0))


def appearance_features(image: U8, mask: Mask, plate: F64) -> F64:
    """Colour and texture of a region (a component or a crop's foreground), (9,):
    mean relative colour and its spread, chromaticity, texture energy (median and
    mean local std), and the fraction of dark speckles."""
    sel = mask if mask.any() else np.ones(mask.shape, bool)
    if PATH.windows:  # the same values, gathered before they are converted
        picked, floor = image[sel].astype(np.float64), _floor_at(plate, sel, image.shape)
        grey = _channel_mean(image)  # the same bits as the mean over the channels
    else:
        img = image.astype(np.float64)
        picked = img[sel]
        floor = np.maximum(np.broadcast_to(plate, img.shape)[sel], 1.0)
        grey = img.mean(axis=2)
    # relative_colour(image, plate)[sel]: the same division, at the selected pixels only
    rel = picked / floor
    tex = local_std(grey, 3)[sel]
    g = grey[sel]
    dark = float((g < 0.85 * np.median(g)).mean())
    return np.array(
        [
            *rel.mean(axis=0),
            float(rel.std(axis=0).mean()),
            *(3.0 * chroma(picked.mean(axis=0))),
            float(np.median(tex)) / 16.0,
            float(tex.mean()) / 16.0,
            dark,
        ]
    )


def _floor_at(plate: F64, sel: Mask, shape: tuple[int, ...]) -> F64:
    """``np.maximum(np.broadcast_to(plate, shape)[sel], 1.0)`` (n, 3): from one row
    when the plate map is a row repeated down the columns (or one colour)."""
    if plate.ndim == 1:
        one: F64 = np.broadcast_to(np.maximum(plate, 1.0), (int(np.count_nonzero(sel)), 3))
        return one
    if plate.ndim == 3 and plate.strides[0] == 0:
        row: F64 = np.maximum(plate[0], 1.0)[np.nonzero(sel)[1]]
        return row
    full: F64 = np.maximum(np.broadcast_to(plate, shape)[sel], 1.0)
    return full


def region_features(image: U8, mask: Mask, plate: F64) -> F64:
    """Appearance plus shape (log area, elongation, fill ratio) of a region, (12,)."""
    sel = mask if mask.any() else np.ones(mask.shape, bool)
    area, elong, fill = mask_shape(sel)
    return np.concatenate([appearance_features(image, mask, plate), [area / 8.0, elong, fill]])


def downsample_mask(mask: Mask, size: int = 12) -> F64:
    """The fraction of foreground in each cell of a ``size`` x ``size`` grid."""
    h, w = mask.shape
    if h == 0 or w == 0:
        return np.zeros((size, size))
    ys = np.minimum((np.arange(h) * size) // h, size - 1)
    xs = np.minimum((np.arange(w) * size) // w, size - 1)
    total = np.zeros((size, size))
    count = np.zeros((size, size))
    m = mask.astype(np.float64)
    np.add.at(total, (ys[:, None], xs[None, :]), m)
    np.add.at(count, (ys[:, None], xs[None, :]), 1.0)
    out: F64 = np.where(count > 0, total / np.maximum(count, 1.0), 0.0)
    return out


def components(
    mask: Mask, min_pixels: int = MIN_PIXELS
) -> list[tuple[tuple[int, int, int, int], Mask]]:
    """Connected components of ``mask`` (8-connected) with at least ``min_pixels``:
    each as its box (x1, y1, x2, y2), end-exclusive, and its mask inside that box.

    Labelled over the mask's bounding box only: no component reaches outside it, and
    the box keeps the frame's raster order, so the components, their order and
    their masks are the frame's."""
    box = mask_box(mask)
    if box is None:
        return []
    y0, y1, x0, x1 = box
    lab, n = ndimage.label(mask[y0:y1, x0:x1], structure=np.ones((3, 3), bool))
    if n == 0:
        return []
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    out = []
    for i, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None or sizes[i] < min_pixels:
            continue
        ys, xs = sl
        out.append(((xs.start + x0, ys.start + y0, xs.stop + x0, ys.stop + y0), lab[sl] == i))
    return out


def mask_box(mask: Mask) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1), end-exclusive, of ``mask``'s True pixels (None: none)."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
