"""Offline backends: small trained models over the plate world, one per module.

They see only pixels (the plate image, or a crop of it), never the plate's ground
truth, so their mistakes come from appearance: look-alike foods, overlapping items
that merge into one component, fragments, saturated white foods. The weights are
trained by :mod:`modularhil.feeding.train` and shipped in
``modularhil/data/feeding_offline.npz``; inference is numpy (+ scipy.ndimage).

- M1 :class:`OfflineFoodTypeBackend`: foreground components, each classified by a
  softmax regression over all foods; the most confident sizeable one is next.
- M2 :class:`OfflineBoxBackend`: a per-pixel linear softmax (foods + plate) ->
  mask of the label -> components -> boxes scored by their mean posterior.
- M3 :class:`OfflineSkillBackend`: a softmax regression over skills from the crop's
  features and the label (trained with the label dropped or wrong at times).
- M4 :class:`OfflineParamsBackend`: an MLP with dropout from the crop's downsampled
  mask, skill and position; 16 MC-dropout passes give the mean and the variance.
"""

from __future__ import annotations

import itertools
import json
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.calibration.mc_dropout import mc_dropout
from modularhil.feeding import features as ft
from modularhil.feeding.backends.base import (
    Box,
    Detection,
    ParamsPrediction,
    Ranked,
    percentages,
)
from modularhil.feeding.foods import SKILLS
from modularhil.feeding.frame_cache import CROPS, FRAMES, PATH

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

WEIGHTS_FILE = "feeding_offline.npz"
WEIGHTS_VERSION = 1
PLATE_CLASS = "plate"
"""M2's extra class: foreground-looking pixels that are bare plate (rims, gaps)."""
MIN_PICK_PIXELS = 150
PICK_FRACTION = 0.5
"""M1 picks among components at least this big and at least this fraction of the
largest: the next bite is a substantial portion, not a fragment or a lone grape."""
MIN_BOX_PIXELS = 40
"""M2 reports components of the label at least this big."""
MAX_BOXES = 10
MASK_SIZE = 12
"""M4's input: the crop's foreground mask on a MASK_SIZE x MASK_SIZE grid."""
MC_PASSES = 16

_instances = itertools.count()
"""Numbers the box backends (each its own posterior in the frame cache)."""


def default_weights_path() -> Path:
    """The shipped weights file inside the package."""
    return Path(str(resources.files("modularhil") / "data" / WEIGHTS_FILE))


@dataclass(frozen=True)
class Softmax:
    """Multinomial logistic regression on standardised features."""

    mean: F64
    scale: F64
    weights: F64
    """(features, classes)."""
    bias: F64

    def logits(self, x: F64) -> F64:
        # the same operations in the same order, in place on the fresh arrays
        std = x - self.mean
        std /= self.scale
        z: F64 = std @ self.weights
        z += self.bias
        return z

    def proba(self, x: F64) -> F64:
        return softmax(self.logits(x))

    def proba_rows(self, x: F64) -> F64:
        """:meth:`proba` for many rows (M2's pixels): the product in blocks of at
        most :data:`BLOCK_ROWS` rows (and at least half that), each on the calling
        thread. Same bits for M2's shape: every entry is the same dot product of 6
        terms whatever the block (tests/test_feeding_fast_numerics.py checks it at
        many row counts). Not for other shapes unchecked: with more terms OpenBLAS
        may sum a large product in another order than a block."""
        n = x.shape[0]
        if n <= BLOCK_ROWS:
            return self.proba(x)
        std = x - self.mean
        std /= self.scale
        z: F64 = np.empty((n, self.weights.shape[1]))
        blocks = -(-n // BLOCK_ROWS)
        edges = [n * b // blocks for b in range(blocks + 1)]
        for i, j in itertools.pairwise(edges):
            np.matmul(std[i:j], self.weights, out=z[i:j])
        z += self.bias
        return softmax(z)


BLOCK_ROWS = 2048
"""Rows per matrix product in :meth:`Softmax.proba_rows`. M2's product (rows x 6 by
6 x 16) of up to 2048 rows stays below OpenBLAS's threading threshold (m n k <=
262144), so it runs on the calling thread. A frame's ~20000 rows would wake
OpenBLAS's threads, and with another process on the cores (the study's second
worker, another job) their hand-offs cost 10 to 30 times the product itself."""


@dataclass(frozen=True)
class MLP:
    """A ReLU network with (inverted) dropout after every hidden layer."""

    mean: F64
    scale: F64
    layers: tuple[tuple[F64, F64], ...]
    dropout: float

    def forward(self, x: F64, rng: np.random.Generator | None = None) -> F64:
        """Outputs for inputs ``x``; dropout is on when ``rng`` is given."""
        h = (x - self.mean) / self.scale
        for w, b in self.layers[:-1]:
            h = np.maximum(h @ w + b, 0.0)
            if rng is not None and self.dropout > 0:
                keep = rng.random(h.shape) >= self.dropout
                h = h * keep / (1.0 - self.dropout)
        w, b = self.layers[-1]
        out: F64 = h @ w + b
        return out


def softmax(z: F64) -> F64:
    """Row-wise softmax, shifted by the row maximum so exp cannot overflow."""
    out: F64 = z - z.max(axis=-1, keepdims=True)  # a new array: the rest is in place
    np.exp(out, out=out)
    out /= out.sum(axis=-1, keepdims=True)
    return out


def standardiser(x: F64) -> tuple[F64, F64]:
    """Per-feature mean and scale (constant features keep scale 1e-6, not 0)."""
    return x.mean(axis=0), np.maximum(x.std(axis=0), 1e-6)


def one_hot(index: int | None, n: int) -> F64:
    """A one-hot vector; all zeros for ``None`` (label unknown or dropped)."""
    out = np.zeros(n)
    if index is not None:
        out[index] = 1.0
    return out


# --- feature vectors (shared with training) -------------------------------------


def component_features(
    image: U8, fg: ft.Mask, plate: F64
) -> tuple[list[tuple[tuple[int, int, int, int], ft.Mask]], F64]:
    """M1's input: the foreground's components (see :func:`ft.image_foreground`)
    and their colour and texture (shape is left out: merged and occluded items
    would make it misleading, and a small model should stay small)."""
    comps = ft.components(fg)
    rows = [
        ft.appearance_features(image[y1:y2, x1:x2], m, plate[y1:y2, x1:x2])
        for (x1, y1, x2, y2), m in comps
    ]
    return comps, np.array(rows).reshape(len(rows), ft.APPEARANCE_FEATURES)


def crop_features(crop: U8) -> tuple[F64, ft.Mask]:
    """A crop's appearance features (M3) and its foreground mask (M4).

    Remembered per crop (:data:`~modularhil.feeding.frame_cache.CROPS`): M3 and M4
    look at the same crop. The arrays are shared and read-only."""
    return CROPS.get(crop, "crop_features", lambda: _crop_features(crop))


def _crop_features(crop: U8) -> tuple[F64, ft.Mask]:
    if crop.size == 0:  # an empty box: one pixel of plate, so nothing is food
        crop = np.full((1, 1, 3), ft.PLATE_RGB, dtype=np.uint8)
    if PATH.windows:  # the same arrays, faster
        plate, fg = ft.crop_plate_and_foreground(crop)
    else:
        plate = ft.crop_plate_colour(crop)
        fg = ft.foreground(crop, plate)
    return ft.region_features(crop, fg, plate), fg


def skill_input(crop_feats: F64, label_index: int | None, n_labels: int) -> F64:
    """M3's input: crop features then the label as a one-hot (zeros: unknown)."""
    return np.concatenate([crop_feats, one_hot(label_index, n_labels)])


def params_input(fg: ft.Mask, skill: str, box: Box, image_size: tuple[int, int]) -> F64:
    """M4's input: the mask grid, the skill one-hot, the box's offset from the image
    centre (in plate radii) and its direction (the scoop heads for the centre), and
    the box's log aspect ratio (the grid is square, the crop need not be)."""
    h, w = image_size
    x1, y1, x2, y2 = box
    half = ft.PLATE_RADIUS * min(h, w)
    ox, oy = ((x1 + x2) / 2 - w / 2) / half, ((y1 + y2) / 2 - h / 2) / half
    r = float(np.hypot(ox, oy))
    ux, uy = (ox / r, oy / r) if r > 1e-9 else (0.0, 0.0)
    bw, bh = max(x2 - x1, 1.0), max(y2 - y1, 1.0)
    return np.concatenate(
        [
            ft.downsample_mask(fg, MASK_SIZE).ravel(),
            one_hot(SKILLS.index(skill) if skill in SKILLS else None, len(SKILLS)),
            [ox, oy, ux, uy, float(np.log(bw / bh))],
        ]
    )


# --- the four backends -------------------------------------------------------------


class OfflineFoodTypeBackend:
    """M1: the food to pick up next, from the most confident sizeable component."""

    def __init__(self, model: Softmax, labels: tuple[str, ...]) -> None:
        self.model, self.labels = model, labels

    @classmethod
    def load(cls, path: str | Path | None = None) -> OfflineFoodTypeBackend:
        return load_offline_backends(path).food_type

    def identify(self, image: U8) -> list[Ranked]:
        comps, x = component_features(image, *ft.image_foreground(image))
        if not comps:
            return []
        probs = self.model.proba(x)
        sizes = np.array([m.sum() for _, m in comps])
        eligible = sizes >= max(MIN_PICK_PIXELS, PICK_FRACTION * sizes.max())
        if not eligible.any():
            eligible = np.ones_like(eligible)
        top = np.where(eligible, probs.max(axis=1), -1.0)
        p = probs[int(top.argmax())]
        return percentages(dict(zip(self.labels, p.tolist(), strict=True)), 5)


class OfflineBoxBackend:
    """M2: boxes of the pixels a per-pixel colour/texture model assigns to the label."""

    def __init__(self, model: Softmax, labels: tuple[str, ...]) -> None:
        self.model, self.labels = model, labels
        self._last: tuple[tuple[int, ...], int, ft.Mask, F64] | None = None
        self._token = ("m2-posterior", next(_instances))
        """This backend's name in the frame cache (another model, another posterior)."""

    @classmethod
    def load(cls, path: str | Path | None = None) -> OfflineBoxBackend:
        return load_offline_backends(path).box

    def posterior(self, image: U8) -> tuple[ft.Mask, F64]:
        """The foreground and the class posterior at each of its pixels (n, classes).

        Computed once per frame (:data:`~modularhil.feeding.frame_cache.FRAMES`):
        the pipeline asks for several labels of one image, and the posterior does
        not depend on the label. On the reference path only the last image's result
        is kept, as before the frame cache."""
        if PATH.memo:
            return FRAMES.get(image, self._token, lambda: self._posterior(image))
        key = (image.shape, zlib.crc32(np.ascontiguousarray(image).tobytes()))
        if self._last is not None and self._last[:2] == key:
            return self._last[2], self._last[3]
        fg, post = self._posterior(image)
        self._last = (*key, fg, post)
        return fg, post

    def _posterior(self, image: U8) -> tuple[ft.Mask, F64]:
        fg, plate = ft.image_foreground(image)
        post = self.model.proba_rows(ft.pixel_features_at(image, plate, fg))
        return fg, post

    def _winners(
        self, image: U8
    ) -> tuple[ft.Mask, F64, tuple[int, int, int, int] | None, npt.NDArray[np.intp]]:
        """The posterior, the foreground's box and each of its pixels' most probable
        class: the same for every label asked of a frame, so remembered with it (one
        look-up of the frame per :meth:`detect`)."""

        def compute() -> tuple[ft.Mask, F64, tuple[int, int, int, int] | None, Any]:
            fg, post = self.posterior(image)
            return fg, post, ft.mask_box(fg), post.argmax(axis=1)

        if not PATH.memo:
            return compute()
        return FRAMES.get(image, (*self._token, "winners"), compute)

    def detect(self, image: U8, label: str) -> list[Detection]:
        if label not in self.labels or label == PLATE_CLASS:
            return []
        k = self.labels.index(label)
        fg, post, box, best = self._winners(image)
        # over the foreground's box only: every chosen pixel lies in it, and
        # ft.components gives the same components wherever the mask is cut out
        if box is None:
            return []
        y0, y1, x0, x1 = box
        inside = fg[y0:y1, x0:x1]
        chosen = np.zeros(inside.shape, bool)
        chosen[inside] = best == k  # fg's pixels in the same raster order
        pk = np.zeros(inside.shape)
        pk[inside] = post[:, k]
        out = []
        for (bx1, by1, bx2, by2), m in ft.components(chosen, MIN_BOX_PIXELS):
            score = float(pk[by1:by2, bx1:bx2][m].mean())
            x1, y1, x2, y2 = bx1 + x0, by1 + y0, bx2 + x0, by2 + y0
            out.append(Detection((float(x1), float(y1), float(x2), float(y2)), score))
        out.sort(key=lambda d: (-d.score, d.box))
        return out[:MAX_BOXES]


class OfflineSkillBackend:
    """M3: the skill for this label and crop, from both (a look-alike crop can win)."""

    def __init__(self, model: Softmax, labels: tuple[str, ...]) -> None:
        self.model, self.labels = model, labels

    @classmethod
    def load(cls, path: str | Path | None = None) -> OfflineSkillBackend:
        return load_offline_backends(path).skill

    def choose(self, label: str, crop: U8) -> list[Ranked]:
        feats, _ = crop_features(crop)
        index = self.labels.index(label) if label in self.labels else None
        p = self.model.proba(skill_input(feats, index, len(self.labels))[None, :])[0]
        return percentages(dict(zip(SKILLS, p.tolist(), strict=True)), 3)


class OfflineParamsBackend:
    """M4: skill parameters from the crop's shape, with MC-dropout variance.

    With an integer seed each call draws its dropout masks from (seed, input), so a
    prediction does not depend on what was predicted before; pass a Generator to
    draw from one stream instead.
    """

    def __init__(
        self, model: MLP, rng: np.random.Generator | int = 0, passes: int = MC_PASSES
    ) -> None:
        self.model, self.rng, self.passes = model, rng, passes

    @classmethod
    def load(
        cls, path: str | Path | None = None, rng: np.random.Generator | int = 0
    ) -> OfflineParamsBackend:
        return load_offline_backends(path, rng).params

    def _generator(self, x: F64) -> np.random.Generator:
        if isinstance(self.rng, np.random.Generator):
            return self.rng
        return np.random.default_rng([int(self.rng), zlib.crc32(x.tobytes())])

    def predict(
        self,
        skill: str,
        crop: U8,
        box: Box,
        image_size: tuple[int, int],
        *,
        food_type: str | None = None,
    ) -> ParamsPrediction:
        _, fg = crop_features(crop)  # trained on geometry alone: the food is not used
        x = params_input(fg, skill, box, image_size)
        rng = self._generator(x)
        res = mc_dropout(lambda b: self.model.forward(b, rng), x[None, :], self.passes)
        h, w = crop.shape[:2]
        m = res.mean[0] * np.array([w, h, w, h], dtype=np.float64)
        params = (float(m[0]), float(m[1]), float(m[2]), float(m[3]))
        return ParamsPrediction(params, float(res.variance[0]))


# --- weights file ---------------------------------------------------------------------


def softmax_arrays(prefix: str, model: Softmax) -> dict[str, F64]:
    return {
        f"{prefix}_mean": model.mean,
        f"{prefix}_scale": model.scale,
        f"{prefix}_weights": model.weights,
        f"{prefix}_bias": model.bias,
    }


def mlp_arrays(prefix: str, model: MLP) -> dict[str, F64]:
    out = {f"{prefix}_mean": model.mean, f"{prefix}_scale": model.scale}
    out[f"{prefix}_dropout"] = np.array(model.dropout)
    for i, (w, b) in enumerate(model.layers):
        out[f"{prefix}_w{i}"], out[f"{prefix}_b{i}"] = w, b
    return out


def _softmax_from(arrays: Mapping[str, F64], prefix: str) -> Softmax:
    return Softmax(*(arrays[f"{prefix}_{k}"] for k in ("mean", "scale", "weights", "bias")))


def _mlp_from(arrays: Mapping[str, F64], prefix: str) -> MLP:
    layers = []
    i = 0
    while f"{prefix}_w{i}" in arrays:
        layers.append((arrays[f"{prefix}_w{i}"], arrays[f"{prefix}_b{i}"]))
        i += 1
    return MLP(
        arrays[f"{prefix}_mean"],
        arrays[f"{prefix}_scale"],
        tuple(layers),
        float(arrays[f"{prefix}_dropout"]),
    )


@dataclass(frozen=True)
class OfflineBackends:
    food_type: OfflineFoodTypeBackend
    box: OfflineBoxBackend
    skill: OfflineSkillBackend
    params: OfflineParamsBackend
    metadata: dict[str, Any]


def read_weights(path: str | Path | None = None) -> tuple[dict[str, F64], dict[str, Any]]:
    """The arrays and the metadata of a weights file (no pickles)."""
    with np.load(path or default_weights_path(), allow_pickle=False) as data:
        arrays = {k: np.asarray(data[k]) for k in data.files if k != "metadata"}
        meta: dict[str, Any] = json.loads(str(data["metadata"][0]))
    if meta.get("version") != WEIGHTS_VERSION:
        raise ValueError(f"weights version {meta.get('version')!r}, expected {WEIGHTS_VERSION}")
    return arrays, meta


def load_offline_backends(
    path: str | Path | None = None, rng: np.random.Generator | int = 0
) -> OfflineBackends:
    """The four offline backends from a weights file (default: the shipped one)."""
    arrays, meta = read_weights(path)
    foods = tuple(meta["foods"])
    return OfflineBackends(
        OfflineFoodTypeBackend(_softmax_from(arrays, "m1"), foods),
        OfflineBoxBackend(_softmax_from(arrays, "m2"), (*foods, PLATE_CLASS)),
        OfflineSkillBackend(_softmax_from(arrays, "m3"), foods),
        OfflineParamsBackend(_mlp_from(arrays, "m4"), rng),
        meta,
    )
