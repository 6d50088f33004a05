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
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from scipy import ndimage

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
    xn = (np.arange(w, dtype=np.float64) - w / 2) / w
    out = np.empty((w, 3))
    picked = image[ys, xs]  # (n, 3): one gather for the three channels
    for c in range(3):
        values = picked[:, c].astype(np.float64)
        keep = values < 254.5
        count = np.bincount(xs[keep], minlength=w).astype(np.float64)
        cols = count >= 3
        if cols.sum() < 10:
            out[:, c] = 255.0 if values.size >= 50 else PLATE_RGB[c]
            continue
        total = np.bincount(xs[keep], weights=values[keep], minlength=w)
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
        return _plate_map_windowed(image, _well_texture(image))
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
# are simply evaluated on that window. Two things need care to stay bit-identical:
#
# - ``ndimage.uniform_filter`` runs a running sum along each line, starting at the
#   line's first pixel, so the rounding of a value depends on where its line starts:
#   a filter over a window cut out of the frame gives (slightly) different bits. So
#   each 1-D pass keeps its lines' starts: the pass down the columns (axis 0, done
#   first, as uniform_filter does) runs over rows [0, y1 + r) of the columns
#   [0, x1 + r); the pass along the rows (axis 1) only over the rows wanted, from
#   column 0. Ends are cut at the reach r = size // 2 past the window, where a cut
#   line's running sum has not yet used the cut pixels (nor the reflected border).
# - the opening and the hole filling are exact binary operations. The mask is False
#   outside the well's box B, the opening is contained in the mask and the filled
#   holes are enclosed by it, so both stay inside B; padding B with a ring of False
#   (2 pixels: more than the 3 x 3 structure's reach) gives the frame's result on B:
#   the erosion sees False beyond B either way (in the frame the pixels are False,
#   at the frame's edge border_value is False), and the ring, like the frame
#   outside B, is background connected to the border.
#
# Per-channel reductions over the last axis are written as elementwise maxima and
# minima (exact), integer channel sums (exact) or the same ``mean`` on one row of
# the plate map (the map is constant down a column). tests/test_frame_cache.py
# checks every piece against the reference with np.array_equal on rendered frames.

WELL_MARGIN = 2
"""False pixels around the well's box for the windowed opening and hole filling."""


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
    """``local_std(grey)`` on the well's box: what the plate fit and the foreground
    both use (the reference computes it twice)."""
    box = _well((image.shape[0], image.shape[1]))[1]
    ye, xe = _reach(box, 3, image.shape)
    return _local_std_window(_channel_mean(image[:ye, :xe]), 3, box)


def _plate_map_windowed(image: U8, texture: F64) -> F64:
    """:func:`plate_colour_map` from the well's texture: a read-only broadcast row."""
    h, w = image.shape[:2]
    disc, (y0, y1, x0, x1) = _well((h, w))
    smooth = disc[y0:y1, x0:x1] & (texture < SMOOTH_STD)
    ys, xs = np.nonzero(smooth)  # row-major, as over the whole frame: same order
    rows = _colour_rows(image, ys + y0, xs + x0)
    out: F64 = np.broadcast_to(rows[None, :, :], (h, w, 3))
    return out


def _image_foreground_windowed(image: U8) -> tuple[Mask, F64]:
    """:func:`_image_foreground_reference` over the well's box (same bits)."""
    h, w = image.shape[:2]
    texture = _well_texture(image)
    plate = _plate_map_windowed(image, texture)
    disc, (y0, y1, x0, x1) = _well((h, w))
    out = np.zeros((h, w), dtype=bool)
    if y1 <= y0 or x1 <= x0:
        return out, plate
    img = image[y0:y1, x0:x1].astype(np.float64)
    floor = np.maximum(plate[0, x0:x1], 1.0)  # (bw, 3): the map is one row repeated
    rel = img / floor
    r, g, b = rel[..., 0], rel[..., 1], rel[..., 2]
    spread = (np.maximum(np.maximum(r, g), b) - np.minimum(np.minimum(r, g), b)) * floor.mean(
        axis=-1
    )
    mask = ((spread > COLOUR_DISTANCE) | (texture > TEXTURE_STD)) & disc[y0:y1, x0:x1]
    m = WELL_MARGIN
    padded = np.pad(mask, m)
    padded = ndimage.binary_opening(padded, structure=np.ones((3, 3), bool))
    out[y0:y1, x0:x1] = _fill_holes(padded)[m:-m, m:-m]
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
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return np.zeros((0, PIXEL_FEATURES))
    box = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)
    ye, xe = _reach(box, 5, image.shape)
    img = image[:ye, :xe].astype(np.float64)
    rel = _uniform_window(img / _plate_floor(plate, ye, xe), 5, box)
    raw = _uniform_window_integers(img, 5, box)
    tex = _local_std_window(_channel_mean(image[:ye, :xe]), 5, box)
    sel = mask[box[0] : box[1], box[2] : box[3]]
    out: F64 = np.empty((ys.size, PIXEL_FEATURES))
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
    img = image.astype(np.float64)
    picked = img[sel]
    # relative_colour(image, plate)[sel]: the same division, at the selected pixels only
    rel = picked / np.maximum(np.broadcast_to(plate, img.shape)[sel], 1.0)
    grey = img.mean(axis=2)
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
