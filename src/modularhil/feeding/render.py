"""Drawing a plate scene as a camera would see it: tray, plate, sauce, glare, food.

What is drawn, back to front:

- the table (wood grain) and a tray (a rounded rectangle of its own colour and fine
  texture, with a lighter lip), the utensils lying on it (fork, knife, spoon: metal
  with a specular streak and a shadow) and the plate's soft shadow on it;
- the plate: a flat white well and a raised rim, shaded by the lamp (Lambert), a
  brightness gradient across the image (the lamp is off-centre), sauce smears
  (translucent, low saturation) and the lamp's glare (a bright specular spot);
- each item in pile order (a lower layer first, so the label map shows the top one):
  first its soft drop shadow (away from the lamp; longer for a taller or piled
  item), then the item with a procedural texture fixed to the item (it moves and
  turns with it), Lambert shading of a dome of the food's ``bulge`` and a
  Blinn-Phong highlight of the food's ``shine``. A piece has a jagged edge and one
  straight cut side showing lighter flesh, so it looks unlike a whole item;
- sensor noise, different in every frame: a window of one cached noise field at an
  offset seeded by (plate seed, frame number).

Deterministic on every machine: only elementwise float32 arithmetic and square
roots decide pixels (angles and waves come from polynomial identities and triangle
waves, not from vectorised sin/cos, whose SIMD versions may differ in the last bit),
plus seeded numpy generators. Fast: everything static is drawn once per plate and
cached, each item is drawn only over its own window, and a scene drawn before is
not drawn again (:func:`render` remembers the last frames by their scene).
"""

from __future__ import annotations

import functools
import math
import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from modularhil.feeding.foods import FOODS

if TYPE_CHECKING:
    from modularhil.feeding.scene import ItemState, Scene, Setting, Smear, Utensil

F32 = npt.NDArray[np.floating[Any]]
"""Float arrays (float32 in practice: every array the renderer makes is float32)."""
U8 = npt.NDArray[np.uint8]
Mask = npt.NDArray[np.bool_]

PLATE_RGB = (238.0, 236.0, 230.0)
TABLE_RGB = (150.0, 110.0, 75.0)
METAL_RGB = (186.0, 189.0, 195.0)
NOISE_SD = 0.6
"""Sensor noise (grey levels): small, so bare plate stays smooth (local std < 1.5)."""
NOISE_MARGIN = 32
"""The sensor-noise field is this much larger than the frame: the per-frame offsets."""
AMBIENT = 0.5
"""Share of an item's light that does not depend on its surface's direction."""
SHADOW = 0.25
"""Darkest fraction of light a drop shadow takes away."""
SHADOW_SOFT = 0.5
"""Half-width of a shadow's soft edge, in item radii (soft: the lamp is diffuse, and
a gentle ramp does not look like texture to the perception models)."""
LAYER_HEIGHT = 9.0
"""Pixels of height one pile layer adds (a longer shadow)."""
GLARE = 70.0
"""Grey levels the plate's glare adds at its centre (it saturates the camera)."""
TILE = 64
"""Side of the cached texture tiles (a power of two: indices wrap with a mask)."""


@dataclass(frozen=True)
class Frame:
    image: U8
    labels: npt.NDArray[np.int16]
    bboxes: list[tuple[int, int, int, int]]
    visible: list[int]
    plate_colour: tuple[int, int, int]


def tri(x: F32) -> F32:
    """A triangle wave of period 1 in [-1, 1] (-1 at integers): a cheap exact sine."""
    f = x - np.floor(x)
    out: F32 = (1.0 - 4.0 * np.abs(f - 0.5)).astype(np.float32, copy=False)
    return out


@functools.lru_cache(maxsize=8)
def _noise_field(h: int, w: int, stream: int) -> F32:
    """A fixed standard-normal field a little larger than the frame."""
    rng = np.random.default_rng([0x5E45, h, w, stream])
    out = rng.standard_normal((h + NOISE_MARGIN, w + NOISE_MARGIN), dtype=np.float32)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _scaled_noise(h: int, w: int) -> F32:
    """``NOISE_SD * _noise_field(h, w, 0)`` once (elementwise float32, so a window of
    it is the same bits as scaling that window of the field), repeated for the three
    channels, (h + NOISE_MARGIN, w + NOISE_MARGIN, 3): added to the interleaved
    frame without a broadcast over its short last axis."""
    scaled = NOISE_SD * _noise_field(h, w, 0)
    out: F32 = np.repeat(scaled[:, :, None], 3, axis=2)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=64)
def _tiles(food: str) -> tuple[F32, F32, Mask]:
    """A food's texture tiles: fine noise, a smooth colour mix (0..1) and speckles."""
    rng = np.random.default_rng([0x7E47, zlib.crc32(food.encode())])
    fine = rng.standard_normal((TILE, TILE), dtype=np.float32)
    coarse = rng.random((8, 8), dtype=np.float32)
    # periodic bilinear upsampling of the 8 x 8 lattice
    t = (np.arange(TILE, dtype=np.float32) * 8 / TILE).astype(np.float32)
    i0 = np.floor(t).astype(np.int64)
    fr = (t - i0).astype(np.float32)
    i1 = (i0 + 1) % 8
    rows = coarse[i0] * (1 - fr)[:, None] + coarse[i1] * fr[:, None]
    mix = rows[:, i0] * (1 - fr)[None, :] + rows[:, i1] * fr[None, :]
    speck = rng.random((TILE, TILE)) < 0.06
    for a in (fine, mix, speck):
        a.flags.writeable = False
    return fine, mix.astype(np.float32), speck


def _unit(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z) or 1.0
    return x / n, y / n, z / n


def _harmonics(cs: F32, sn: F32, coef: tuple[float, ...]) -> F32:
    """1 + sum of cos/sin(k theta) terms for k = 3, 5, 7, from cos and sin of theta
    by their polynomial identities (coef: c3, s3, c5, s5, c7, s7)."""
    c2, s2 = cs * cs, sn * sn
    cos3, sin3 = cs * (4 * c2 - 3), sn * (3 - 4 * s2)
    out = 1.0 + coef[0] * cos3 + coef[1] * sin3
    if len(coef) > 2:
        cos5 = cs * (16 * c2 * c2 - 20 * c2 + 5)
        sin5 = sn * (16 * s2 * s2 - 20 * s2 + 5)
        out = out + coef[2] * cos5 + coef[3] * sin5
    if len(coef) > 4:
        cos7 = cs * (64 * c2 * c2 * c2 - 112 * c2 * c2 + 56 * c2 - 7)
        sin7 = sn * (-64 * s2 * s2 * s2 + 112 * s2 * s2 - 56 * s2 + 7)
        out = out + coef[4] * cos7 + coef[5] * sin7
    r: F32 = out.astype(np.float32, copy=False)
    return r


def _pow2(x: F32, exponent: int) -> F32:
    """x ** exponent for a power of two, by repeated squaring (exact and cheap)."""
    while exponent > 1:
        x = x * x
        exponent //= 2
    return x


def _window(
    cx: float, cy: float, ext: float, h: int, w: int, ext_y: float | None = None
) -> tuple[int, int, int, int] | None:
    ey = ext if ext_y is None else ext_y
    x0, x1 = max(0, int(cx - ext)), min(w, int(cx + ext) + 2)
    y0, y1 = max(0, int(cy - ey)), min(h, int(cy + ey) + 2)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def _coords(win: tuple[int, int, int, int], cx: float, cy: float, angle: float) -> tuple[F32, F32]:
    """Window pixel offsets from (cx, cy) along and across ``angle`` (pixels)."""
    x0, y0, x1, y1 = win
    sx = (np.arange(x0, x1, dtype=np.float32) - np.float32(cx))[None, :]
    sy = (np.arange(y0, y1, dtype=np.float32) - np.float32(cy))[:, None]
    c, s = np.float32(math.cos(angle)), np.float32(math.sin(angle))
    return sx * c + sy * s, sy * c - sx * s


# --- the static background -------------------------------------------------------------


@dataclass(frozen=True)
class _Geometry:
    """Everything about the background that depends only on the frame's size and the
    plate's radius (cached): table grain, the tray and its lip, the rim's normals,
    as the terms the lamp's direction weighs (so a new plate costs a few sums)."""

    table: F32
    """(3, h, w) the wood where the tray does not cover it."""
    tray: tuple[F32, F32, F32]
    """The tray's brightness = tray[0] + lx * tray[1] + ly * tray[2] (0 off the tray)."""
    rim: tuple[F32, F32, F32]
    """n.L / |n| = lx * rim[0] + ly * rim[1] + lz * rim[2] over the plate's box."""
    well_edge: F32
    plate_alpha: F32
    """Over the plate's box: 1 on the plate, 0 off it."""
    distance: F32
    """Distance from the centre over a field SHADOW_REACH larger on every side."""
    box: tuple[int, int, int, int]
    """The plate's bounding box (x0, y0, x1, y1), shadow margin included."""


SHADOW_REACH = 24
"""Largest offset (pixels) of the plate's shadow on the tray."""


@functools.lru_cache(maxsize=8)
def _geometry(h: int, w: int, radius: float, well: float) -> _Geometry:
    cx, cy = w / 2, h / 2
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.arange(h, dtype=np.float32)[:, None]
    tex = _noise_field(h, w, 1)[:h, :w]
    grain = tri(ys / 11.0 + 0.9 * tri(xs / 230.0 + ys / 520.0) + 0.15 * tri(xs / 37.0))
    shade = 0.92 + 0.07 * grain + 0.025 * tex
    # the tray: a rounded rectangle around the plate, with a raised lip
    hw, hh = min(radius + 0.14 * w, w / 2 - 12), min(radius + 0.07 * h, h / 2 - 3)
    rc = 22.0
    dx = np.maximum(np.abs(xs - cx) - (hw - rc), 0.0)
    dy = np.maximum(np.abs(ys - cy) - (hh - rc), 0.0)
    dist = np.sqrt(dx * dx + dy * dy)  # distance outside the inner rectangle
    lip = np.clip((dist - (rc - 7.0)) / 7.0, 0.0, 1.0)
    inv = 1.0 / np.maximum(dist, 1e-3)
    alpha = np.clip(rc + 0.5 - dist, 0.0, 1.0)
    tex_a = (0.97 + 0.05 * tex) * alpha
    tray = (
        tex_a * (1.0 + 0.08 * lip),
        tex_a * 0.25 * lip * np.sign(xs - cx) * dx * inv,
        tex_a * 0.25 * lip * np.sign(ys - cy) * dy * inv,
    )
    table = (shade * (1.0 - alpha))[None] * np.array(TABLE_RGB, np.float32)[:, None, None]
    # the plate: a flat well, a rim that rises then falls (its normal tilts radially)
    m = int(radius) + SHADOW_REACH
    x0, y0 = max(0, int(cx) - m), max(0, int(cy) - m)
    x1, y1 = min(w, int(cx) + m), min(h, int(cy) + m)
    px = np.arange(x0, x1, dtype=np.float32)[None, :] - np.float32(cx)
    py = np.arange(y0, y1, dtype=np.float32)[:, None] - np.float32(cy)
    r = np.sqrt(px * px + py * py)
    t = np.clip((r - well) / (radius - well), 0.0, 1.0)
    slope = np.where(t < 0.55, 1.1 * (0.55 - t) / 0.55, -1.3 * (t - 0.55) / 0.45)
    slope = np.where(r < well, 0.0, slope)
    inv_r = 1.0 / np.maximum(r, 1.0)
    rim_x, rim_y = -slope * px * inv_r, -slope * py * inv_r
    rim_inv = 1.0 / np.sqrt(rim_x * rim_x + rim_y * rim_y + 1.0)
    fx = np.arange(-SHADOW_REACH, w + SHADOW_REACH, dtype=np.float32)[None, :] - np.float32(cx)
    fy = np.arange(-SHADOW_REACH, h + SHADOW_REACH, dtype=np.float32)[:, None] - np.float32(cy)
    f32 = np.float32
    out = _Geometry(
        table.astype(f32),
        (tray[0].astype(f32), tray[1].astype(f32), tray[2].astype(f32)),
        ((rim_x * rim_inv).astype(f32), (rim_y * rim_inv).astype(f32), rim_inv.astype(f32)),
        (0.05 * np.clip(1.0 - np.abs(r - well) / 1.5, 0.0, 1.0)).astype(f32),
        np.clip(radius + 0.5 - r, 0.0, 1.0).astype(f32),
        np.sqrt(fx * fx + fy * fy).astype(f32),
        (x0, y0, x1, y1),
    )
    return out


def _table_and_tray(g: _Geometry, setting: Setting) -> F32:
    lx, ly, _ = setting.light
    lit = g.tray[0] + lx * g.tray[1] + ly * g.tray[2]
    img: F32 = g.table + lit[None] * np.array(setting.tray, np.float32)[:, None, None]
    return img


def _plate(img: F32, g: _Geometry, setting: Setting, radius: float) -> None:
    """The plate's shadow on the tray, then the plate: well and rim, lit by the lamp."""
    lx, ly, lz = setting.light
    x0, y0, x1, y1 = g.box
    # the shadow: the distance field read at an offset away from the lamp
    ox = min(max(round(10 * lx / lz), -SHADOW_REACH), SHADOW_REACH)
    oy = min(max(round(10 * ly / lz), -SHADOW_REACH), SHADOW_REACH)
    rs = g.distance[
        y0 + SHADOW_REACH + oy : y1 + SHADOW_REACH + oy,
        x0 + SHADOW_REACH + ox : x1 + SHADOW_REACH + ox,
    ]
    region = img[:, y0:y1, x0:x1]
    keep = (1.0 - np.clip((radius + 12 - rs) * (0.3 / 16.0), 0.0, 0.3)) * (1.0 - g.plate_alpha)
    region *= keep[None]
    ndl = lx * g.rim[0] + ly * g.rim[1] + lz * g.rim[2]
    shade = np.clip(0.45 + (0.55 / lz) * ndl - g.well_edge, 0.5, 1.12) * g.plate_alpha
    region += shade[None] * np.array(PLATE_RGB, np.float32)[:, None, None]


def _smear(img: F32, smear: Smear, h: int, w: int) -> None:
    """A translucent, mottled sauce streak with a ragged edge."""
    a, b = smear.axes
    win = _window(smear.center[0], smear.center[1], 1.3 * a + 2, h, w)
    if win is None:
        return
    pu, pv = _coords(win, smear.center[0], smear.center[1], smear.angle)
    u, v = pu / a, pv / b
    rng = np.random.default_rng(smear.seed)
    coef = tuple(float(x) for x in rng.uniform(-0.12, 0.12, 6))
    r2 = u * u + v * v
    inv = 1.0 / np.sqrt(r2 + 1e-6)
    q = np.sqrt(r2) / _harmonics(u * inv, v * inv, coef)
    _, mix, _ = _tiles("sauce")
    iu = (pu + 1024.0).astype(np.int64) & (TILE - 1)
    iv = (pv + 1024.0).astype(np.int64) & (TILE - 1)
    alpha = smear.alpha * np.clip((1.0 - q) / 0.3, 0.0, 1.0) * (0.8 + 0.25 * mix[iu, iv])
    x0, y0, x1, y1 = win
    region = img[:, y0:y1, x0:x1]
    region *= (1.0 - alpha)[None]
    region += alpha[None] * np.array(smear.colour, np.float32)[:, None, None]


def _glare(img: F32, glare: tuple[float, float, float, float, float], h: int, w: int) -> None:
    """The lamp's reflection on the glazed plate: a bright spot that saturates."""
    gx, gy, a, b, ang = glare
    win = _window(gx, gy, a + 2, h, w)
    if win is None:
        return
    pu, pv = _coords(win, gx, gy, ang)
    q = np.clip(1.0 - (pu / a) ** 2 - (pv / b) ** 2, 0.0, 1.0)
    x0, y0, x1, y1 = win
    img[:, y0:y1, x0:x1] += (GLARE * q * q)[None]


def _utensil_shape(kind: str, s: F32, t: F32, length: float) -> tuple[Mask, F32]:
    """Mask and half-width of a fork, knife or spoon at (s along from its middle,
    t across), pixels."""
    f = (s + length / 2) / length  # 0 handle end .. 1 head end
    inside = (f >= 0) & (f <= 1)
    if kind == "fork":
        width = np.where(f < 0.6, 8.0 - 3.0 * f, np.where(f < 0.7, 6.2 + 100 * (f - 0.6), 16.2))
        tines = (f > 0.8) & (tri((t + 16.2) / 8.1) > 0.25)  # three gaps: four tines
        return inside & (np.abs(t) <= width) & ~tines, width
    if kind == "knife":
        blade = f >= 0.5
        width = np.where(blade, 10.0 - 7.0 * np.maximum(f - 0.8, 0.0) / 0.2, np.float32(8.0))
        centre = np.where(blade, 2.0, 0.0)
        return inside & (np.abs(t - centre) <= width), width
    bowl_c, bowl_a, bowl_b = 0.8, 0.2, 19.0
    du, dv = (f - bowl_c) / bowl_a, t / bowl_b
    bowl = du * du + dv * dv <= 1.0
    handle = inside & (np.abs(t) <= 7.5 - 2.5 * f) & (f < bowl_c)
    width = np.where(bowl, bowl_b * np.sqrt(np.maximum(1.0 - du * du, 0.05)), 7.5 - 2.5 * f)
    return bowl | handle, width


def _utensil(img: F32, ut: Utensil, setting: Setting, h: int, w: int) -> None:
    """A utensil on the tray: its shadow, then metal shading across it with a
    specular streak."""
    ca, sa = abs(math.cos(ut.angle)), abs(math.sin(ut.angle))
    half = ut.length / 2
    win = _window(
        ut.center[0], ut.center[1], ca * half + sa * 22 + 12, h, w, sa * half + ca * 22 + 12
    )
    if win is None:
        return
    lx, ly, lz = setting.light
    x0, y0, x1, y1 = win
    region = img[:, y0:y1, x0:x1]
    s, t = _coords(win, ut.center[0] - 9 * lx / lz, ut.center[1] - 9 * ly / lz, ut.angle)
    cast, _ = _utensil_shape(ut.kind, s, t, ut.length)
    region *= np.where(cast, 0.68, 1.0).astype(np.float32)[None]
    s, t = _coords(win, ut.center[0], ut.center[1], ut.angle)
    mask, width = _utensil_shape(ut.kind, s, t, ut.length)
    across = np.clip(t / np.maximum(width, 1.0), -1.0, 1.0)
    streak = np.clip(1.0 - np.abs(across + 0.35) / 0.2, 0.0, 1.0)
    shade = 0.62 + 0.35 * (1.0 - across * across) + 0.5 * streak
    region[:, mask] = shade[mask][None, :] * np.array(METAL_RGB, np.float32)[:, None]


@functools.lru_cache(maxsize=16)
def _background(
    size: tuple[int, int], radius: float, well: float, setting: Setting
) -> tuple[F32, F32, tuple[int, int, int]]:
    """The frame without food (read-only, interleaved: (h, w, 3)), the lighting
    across it, the bare plate's colour at the centre. Drawn planar ((3, h, w): each
    colour plane contiguous) and stored interleaved, as the camera frame is laid
    out, so a frame's last step is a contiguous conversion (the same elementwise
    float32 arithmetic either way)."""
    h, w = size
    g = _geometry(h, w, radius, well)
    img = _table_and_tray(g, setting)
    for ut in setting.utensils:
        _utensil(img, ut, setting, h, w)
    _plate(img, g, setting, radius)
    for smear in setting.smears:
        _smear(img, smear, h, w)
    light = _light_row(w, setting)
    img *= light[None, None, :]
    _glare(img, setting.glare, h, w)
    out: F32 = np.ascontiguousarray(img.transpose(1, 2, 0))
    out.flags.writeable = False
    bare = np.clip(np.array(PLATE_RGB) * float(light[w // 2]), 0, 255)
    return out, light, (int(bare[0]), int(bare[1]), int(bare[2]))


def _light_row(w: int, setting: Setting) -> F32:
    xs = np.arange(w, dtype=np.float32)
    out: F32 = (setting.brightness * (1.0 + setting.gradient * (xs - w / 2) / w)).astype(np.float32)
    return out


# --- items ---------------------------------------------------------------------------------


@functools.lru_cache(maxsize=4096)
def _item_draws(
    seed: int, strands: bool, piece: bool, blob: bool
) -> tuple[tuple[float, ...], float, float]:
    """An item's random draws, in the order the drawing makes them: its shape's
    (strands: wave count and phase; a piece: 6 edge harmonics, the cut's direction
    and depth; a blob: 4 edge harmonics), then the texture's offsets. Remembered:
    an item keeps its seed (its look) from frame to frame, and seeding a generator
    costs more than most of an item's drawing."""
    rng = np.random.default_rng([seed, 0x17E])
    if strands:
        shape: tuple[float, ...] = (float(rng.uniform(9, 12)), float(rng.uniform(0, 1)))
    elif piece:
        coef = tuple(float(x) for x in rng.uniform(-0.07, 0.07, 6))
        cut_dir = float(rng.uniform(0, 2 * math.pi))
        shape = (*coef, cut_dir, float(rng.uniform(0.3, 0.55)))
    elif blob:
        shape = tuple(float(x) for x in rng.uniform(-1, 1, 4))
    else:
        shape = ()
    ou, ov = rng.uniform(0, TILE, 2)
    return shape, float(ou), float(ov)


def _item_shape(
    st: ItemState, u: F32, v: F32, draws: tuple[float, ...]
) -> tuple[Mask, F32, F32 | None, F32 | None]:
    """The item's mask, its normalised radius (0 centre .. 1 edge), for a piece the
    distance inside its cut side, for strands the wave across them (else None)."""
    shape = FOODS[st.food].shape
    r2 = u * u + v * v
    if shape == "strands":
        k = draws[0]
        ph = np.float32(draws[1])
        wav = tri(k * v / 4.0 + 0.4 * tri(0.48 * u + ph))
        mask = (r2 <= 1.0) & (np.abs(wav) < 0.55)
        return mask, np.sqrt(r2), None, wav
    if st.form == "piece":
        coef = draws[0:6]
        cut_dir, cut = draws[6], draws[7]
        # the disc minus the cap beyond the cut, shifted so that what is left is
        # centred on the item's centre (the execution model aims at the centre)
        cap = math.acos(cut) - cut * math.sqrt(1 - cut * cut)
        shift = (2 / 3) * (1 - cut * cut) ** 1.5 / (math.pi - cap)
        cc, sc = math.cos(cut_dir), math.sin(cut_dir)
        u, v = u - np.float32(shift * cc), v - np.float32(shift * sc)
        r2 = u * u + v * v
        inv = 1.0 / np.sqrt(r2 + 1e-6)
        edge = _harmonics(u * inv, v * inv, coef)
        inside_cut = cut - (u * np.float32(cc) + v * np.float32(sc))
        q = np.sqrt(r2) / edge
        return (q <= 1.0) & (inside_cut >= 0), q, inside_cut, None
    if shape == "blob":
        inv = 1.0 / np.sqrt(r2 + 1e-6)
        c = np.array(draws) * np.array([0.14, 0.14, 0.08, 0.08])
        edge = _harmonics(u * inv, v * inv, tuple(float(x) for x in c))
        q = np.sqrt(r2) / edge
        return q <= 1.0, q, None, None
    q = np.sqrt(r2)
    return q <= 1.0, q, None, None


def _draw_item(
    img: F32,
    labels: npt.NDArray[np.int16],
    idx: int,
    st: ItemState,
    setting: Setting,
    light_row: F32,
) -> tuple[int, int, int, int] | None:
    """Shadow, then the item, over the item's window; returns the window. The item's
    shading is computed only at its own pixels. ``img`` is the frame (h, w, 3),
    contiguous (its reshapes below must be views: they are written through)."""
    if not (img.flags.c_contiguous and labels.flags.c_contiguous):
        raise ValueError("_draw_item draws into C-contiguous frame and label arrays")
    h, w = labels.shape
    f = FOODS[st.food]
    a, b = st.axes
    lx, ly, lz = setting.light
    bulge = f.bulge * (0.6 if st.form == "piece" else 1.0)
    height = bulge * b * 0.7 + st.layer * LAYER_HEIGHT
    dx, dy = -lx / lz * height * 0.5, -ly / lz * height * 0.5
    ext = (1.0 + SHADOW_SOFT) * 1.02 * a + 3 + max(abs(dx), abs(dy)) / 2  # edge and shadow
    win = _window(st.center[0] + dx / 2, st.center[1] + dy / 2, ext, h, w)
    if win is None:
        return None
    x0, y0, x1, y1 = win
    # the drop shadow: a soft ellipse shifted away from the lamp
    su, sv = _coords(win, st.center[0] + dx, st.center[1] + dy, st.angle)
    su, sv = su / np.float32(a * 1.02), sv / np.float32(b * 1.02)
    rs = np.sqrt(su * su + sv * sv)
    dark = np.clip((1.0 + SHADOW_SOFT - rs) * (SHADOW / (2 * SHADOW_SOFT)), 0.0, SHADOW)
    # each row of the window is one contiguous run of (column, channel) values
    rows = img.reshape(h, w * 3)[y0:y1, 3 * x0 : 3 * x1]
    rows *= np.repeat(1.0 - dark, 3, axis=1)
    # the item's pixels
    shape = f.shape
    draws, ou, ov = _item_draws(
        st.seed, shape == "strands", shape != "strands" and st.form == "piece", shape == "blob"
    )
    pu, pv = _coords(win, st.center[0], st.center[1], st.angle)
    u, v = pu / np.float32(a), pv / np.float32(b)
    mask, q, cut, wav = _item_shape(st, u, v, draws)
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return win
    at = ys * (x1 - x0) + xs  # the item's pixels in the window, raster order
    u, v, q, pu, pv = u.take(at), v.take(at), q.take(at), pu.take(at), pv.take(at)
    # surface normal of a dome (in the item's frame), the light in that frame
    c, s = math.cos(st.angle), math.sin(st.angle)
    lu, lv = lx * c + ly * s, -lx * s + ly * c
    hu, hv, hz = _unit(lu, lv, lz + 1.0)
    qq = np.minimum(q * q, 1.0)
    nz = np.sqrt(1.0 - qq * 0.96)
    nu, nv = bulge * u, bulge * v
    if wav is not None:  # each strand is a small cylinder across v
        nu, nv = 0.2 * u, 0.9 * np.clip(wav.take(at) / 0.55, -1, 1)
        nz = np.sqrt(np.maximum(1.0 - nv * nv, 0.05))
    flat = None
    if cut is not None:  # the cut face is flat and shows lighter flesh
        flat = np.clip(1.0 - cut.take(at) / 0.25, 0.0, 1.0)
        nu, nv, nz = nu * (1 - flat), nv * (1 - flat), nz * (1 - flat) + flat
    inv = 1.0 / np.sqrt(nu * nu + nv * nv + nz * nz)
    ndl = np.maximum((nu * lu + nv * lv + nz * lz) * inv, 0.0)
    tone = np.clip(AMBIENT + (1.0 - AMBIENT) / lz * ndl, 0.35, 1.3) * (1.0 - 0.12 * qq * qq)
    # texture fixed to the item: tiles indexed by item-frame pixels
    fine, mix, speck = _tiles(st.food)
    iu = (pu + np.float32(1024.0 + ou)).astype(np.int64) & (TILE - 1)
    iv = (pv + np.float32(1024.0 + ov)).astype(np.int64) & (TILE - 1)
    tone *= 1.0 + np.float32(f.texture * 1.4) * fine[iu, iv]
    if f.pattern == "speckled":
        tone[speck[iu, iv]] *= 0.75
    elif f.pattern == "striped":
        tone *= 0.9 + 0.1 * np.sign(tri(v * 0.955))
    if flat is not None:
        tone *= 1.0 + 0.1 * flat
    lrow = light_row[xs + x0]
    c0 = np.array(f.colours[0], np.float32)[:, None]
    c1 = np.array(f.colours[-1], np.float32)[:, None]
    col = (c0 + (c1 - c0) * mix[iu, iv][None, :]) * (tone * lrow)[None, :]  # (3, n)
    if f.shine:
        ndh = np.maximum((nu * hu + nv * hv + nz * hz) * inv, 0.0)
        gain = 130.0 * f.shine / (f.shine + 24.0)
        col += (gain * _pow2(ndh, f.shine) * lrow)[None, :]
    pixel = (ys + y0) * w + (xs + x0)
    img.reshape(h * w, 3)[pixel] = col.T
    labels.reshape(h * w)[pixel] = idx
    return win


_SCRATCH = threading.local()


def _scratch_frame(h: int, w: int) -> F32:
    """This thread's float32 work frame (h, w, 3), reused from frame to frame (the
    whole of it is written before it is read). A fresh 3.7 MB array is new memory
    for the process, and the kernel takes a page fault for every 4 kB written:
    about 2 ms a frame, as much as drawing three items."""
    frame: F32 | None = getattr(_SCRATCH, "frame", None)
    if frame is None or frame.shape != (h, w, 3):
        frame = _SCRATCH.frame = np.empty((h, w, 3), dtype=np.float32)
    return frame


FRAME_ENTRIES = 64
"""Frames remembered by their scene (1.5 MB each at 640 x 480). The study plays the
same plate under each of a participant's methods, and a method that acts as
another did reaches the same scene: a third of a study's frames are repeats, the
nearest one about 60 frames earlier."""

_FRAMES: OrderedDict[tuple[int, str], tuple[F32, Frame]] = OrderedDict()
_FRAMES_LOCK = threading.Lock()


def clear() -> None:
    """Forget the remembered frames (benchmarks that time the drawing itself)."""
    with _FRAMES_LOCK:
        _FRAMES.clear()


def render(scene: Scene) -> Frame:
    """The camera frame of ``scene`` and its truth (label map, visible boxes).

    A frame is a function of its scene alone (every random draw is seeded from it),
    so a scene drawn before gives a copy of the frame remembered for it. The key is
    the scene's ``repr`` (exact: it tells every float, even -0.0 from 0.0, apart)
    and the background it was drawn on (clearing :func:`_background`'s cache starts
    afresh)."""
    bg, light_row, bare = _background(scene.size, scene.radius, scene.well, scene.setting)
    key = (id(bg), repr(scene))
    with _FRAMES_LOCK:
        hit = _FRAMES.get(key)
        if hit is not None:
            _FRAMES.move_to_end(key)
    if hit is None:
        frame = _draw(scene, bg, light_row, bare)
        with _FRAMES_LOCK:
            _FRAMES[key] = (bg, frame)  # bg kept alive: its id is not reused meanwhile
            while len(_FRAMES) > FRAME_ENTRIES:
                _FRAMES.popitem(last=False)
    else:
        frame = hit[1]
    # the caller owns its arrays: the remembered ones are never handed out
    return Frame(
        frame.image.copy(),
        frame.labels.copy(),
        list(frame.bboxes),
        list(frame.visible),
        frame.plate_colour,
    )


def _draw(scene: Scene, bg: F32, light_row: F32, bare: tuple[int, int, int]) -> Frame:
    """:func:`render` without the memory: draw the frame."""
    h, w = scene.size
    rng = np.random.default_rng([scene.seed, zlib.crc32(scene.name.encode()), scene.frame, 0x5E])
    oy, ox = (int(v) for v in rng.integers(0, NOISE_MARGIN, 2))
    noise = _scaled_noise(h, w)[oy : oy + h, ox : ox + w]
    img = _scratch_frame(h, w)
    np.add(bg, noise, out=img)  # sensor noise on the bare scene (h, w, 3)
    labels = np.full((h, w), -1, dtype=np.int16)
    windows: dict[int, tuple[int, int, int, int]] = {}
    order = sorted(
        (i for i, st in enumerate(scene.items) if st.present),
        key=lambda i: (scene.items[i].layer, i),
    )
    for i in order:
        win = _draw_item(img, labels, i, scene.items[i], scene.setting, light_row)
        if win is not None:
            windows[i] = win
    np.clip(img, 0.0, 255.0, out=img)
    image = img.astype(np.uint8)
    bboxes, visible = [], []
    for i, st in enumerate(scene.items):
        win = windows.get(i)
        count = 0
        if win is not None:
            x0, y0, x1, y1 = win
            shown = labels[y0:y1, x0:x1] == i
            count = int(np.count_nonzero(shown))
        if count and win is not None:
            rows = np.flatnonzero(shown.any(axis=1))
            cols = np.flatnonzero(shown.any(axis=0))
            bboxes.append(
                (
                    int(cols[0]) + x0,
                    int(rows[0]) + y0,
                    int(cols[-1]) + x0 + 1,
                    int(rows[-1]) + y0 + 1,
                )
            )
        else:
            x, y = int(st.center[0]), int(st.center[1])
            bboxes.append((x, y, x + 1, y + 1))
        visible.append(count)
    return Frame(image, labels, bboxes, visible, bare)
