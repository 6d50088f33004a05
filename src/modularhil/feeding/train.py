"""Train the four offline backends on generated plates and write one weights file.

Reproducible by construction: plate seeds and every random choice (pixel samples,
box jitter, label corruption, disturbed plates, initial weights, mini-batches,
dropout masks) come
from one :class:`numpy.random.SeedSequence`, and training is single-process float64
numpy (full-batch L-BFGS for the softmax regressions, seeded mini-batch Adam for
the MLP), with no torch and no thread-order nondeterminism. Training plates use
seeds from :data:`TRAIN_SEED_BASE` up, so calibration and tests can hold out seeds
below it. The default run takes about 3.5 CPU minutes and writes ~120 kB.

    python -m modularhil.feeding.train --seed 0 --out src/modularhil/data/feeding_offline.npz
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize

from modularhil.feeding import features as ft
from modularhil.feeding.backends.offline import (
    MLP,
    PLATE_CLASS,
    WEIGHTS_VERSION,
    Softmax,
    component_features,
    crop_features,
    default_weights_path,
    mlp_arrays,
    params_input,
    skill_input,
    softmax_arrays,
    standardiser,
)
from modularhil.feeding.dynamics import mid_meal
from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.foods import FOODS, PLATES, SKILLS
from modularhil.feeding.plate import Plate, generate_plate

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

TRAIN_SEED_BASE = 10_000
"""Training plates have seeds >= this; held-out plates use seeds below it."""


@dataclass(frozen=True)
class TrainConfig:
    """Sizes of the training run (defaults: the shipped weights)."""

    n_plates: int = 240
    """Plates in all, cycling over the plate kinds."""
    pixels_per_plate: int = 400
    """M2's training pixels sampled from each plate's foreground."""
    jitter_boxes: int = 1
    """Extra jittered boxes per item for M3 and M4 (detector boxes are not exact)."""
    label_copies: int = 2
    """M3 sees each crop this many times with a freshly corrupted label."""
    label_keep: float = 0.4
    label_drop: float = 0.3
    """M3's label is true with ``label_keep``, absent with ``label_drop``, else wrong."""
    m1_l2: float = 3e-2
    m2_l2: float = 1e-3
    m3_l2: float = 1e-1
    """L2 penalties of the softmax regressions (on standardised features)."""
    hidden: tuple[int, ...] = (64, 64)
    dropout: float = 0.05
    """M4's dropout rate, in training and in the MC-dropout passes."""
    mlp_steps: int = 6000
    mlp_batch: int = 256
    """Adam mini-batch size (0: full batch)."""
    mlp_lr: float = 3e-3
    mlp_l2: float = 0.0
    """M4 is fitted closely on purpose (no weight decay, many steps): measured on
    held-out plates, its MC-dropout variance then separates failures from successes
    far better (AUROC ~0.77 against ~0.57 with weight decay and fewer steps)."""


# --- optimisers ---------------------------------------------------------------------


def fit_softmax(
    x: F64, y: I64, n_classes: int, l2: float, balanced: bool = True, max_iter: int = 500
) -> Softmax:
    """Multinomial logistic regression by L-BFGS (class-balanced cross-entropy + L2)."""
    mean, scale = standardiser(x)
    z = (x - mean) / scale
    n, d = z.shape
    counts = np.bincount(y, minlength=n_classes).astype(np.float64)
    sw = (n / (n_classes * np.maximum(counts, 1.0)))[y] if balanced else np.ones(n)
    sw = sw / sw.sum()
    onehot = np.zeros((n, n_classes))
    onehot[np.arange(n), y] = 1.0

    def loss(theta: F64) -> tuple[float, F64]:
        w = theta[: d * n_classes].reshape(d, n_classes)
        b = theta[d * n_classes :]
        logits = z @ w + b
        logits = logits - logits.max(axis=1, keepdims=True)
        logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
        value = -float((sw * (onehot * logp).sum(axis=1)).sum()) + 0.5 * l2 * float((w * w).sum())
        g = (np.exp(logp) - onehot) * sw[:, None]
        grad = np.concatenate([(z.T @ g + l2 * w).ravel(), g.sum(axis=0)])
        return value, grad

    theta0 = np.zeros(d * n_classes + n_classes)
    res = minimize(loss, theta0, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    w = res.x[: d * n_classes].reshape(d, n_classes)
    return Softmax(mean, scale, w, res.x[d * n_classes :])


def fit_mlp(x: F64, y: F64, config: TrainConfig, rng: np.random.Generator) -> MLP:
    """A dropout MLP by Adam on squared error (numpy float64; seeded mini-batches
    drawn epoch by epoch, so the run is as reproducible as full-batch training)."""
    mean, scale = standardiser(x)
    z = (x - mean) / scale
    sizes = [z.shape[1], *config.hidden, y.shape[1]]
    params: list[F64] = []
    for a, b in itertools.pairwise(sizes):
        params += [rng.normal(0.0, np.sqrt(2.0 / a), (a, b)), np.zeros(b)]
    m1 = [np.zeros_like(p) for p in params]
    m2 = [np.zeros_like(p) for p in params]
    p_drop, n = config.dropout, z.shape[0]
    batch = min(config.mlp_batch, n) if config.mlp_batch > 0 else n
    order, pos = rng.permutation(n), 0
    for step in range(1, config.mlp_steps + 1):
        if pos + batch > n:
            order, pos = rng.permutation(n), 0
        idx = order[pos : pos + batch]
        pos += batch
        h = z[idx]
        acts, masks = [h], []
        for i in range(0, len(params) - 2, 2):
            keep = (rng.random((h.shape[0], params[i].shape[1])) >= p_drop) / (1.0 - p_drop)
            h = np.maximum(h @ params[i] + params[i + 1], 0.0) * keep
            masks.append(keep)
            acts.append(h)
        g = 2.0 * (h @ params[-2] + params[-1] - y[idx]) / batch
        grads: list[F64] = [np.zeros(0)] * len(params)
        for layer in range(len(params) // 2 - 1, -1, -1):
            w = params[2 * layer]
            grads[2 * layer] = acts[layer].T @ g + config.mlp_l2 * w
            grads[2 * layer + 1] = g.sum(axis=0)
            if layer > 0:  # through the dropout mask and the ReLU
                g = (g @ w.T) * masks[layer - 1] * (acts[layer] > 0)
        lr = config.mlp_lr * (0.1 + 0.45 * (1 + np.cos(np.pi * step / config.mlp_steps)))
        for i, gr in enumerate(grads):
            m1[i] = 0.9 * m1[i] + 0.1 * gr
            m2[i] = 0.999 * m2[i] + 0.001 * gr * gr
            mh, vh = m1[i] / (1 - 0.9**step), m2[i] / (1 - 0.999**step)
            params[i] = params[i] - lr * mh / (np.sqrt(vh) + 1e-8)
    layers = tuple((params[i], params[i + 1]) for i in range(0, len(params), 2))
    return MLP(mean, scale, layers, p_drop)


# --- training data --------------------------------------------------------------------


TRAIN_DISTURBED = 0.5
"""Share of training plates shown after a few failed attempts and bites (pushed,
turned and broken items, uncovered piles), as the study's plates look mid-meal."""


def training_plates(seed: int, plates: Sequence[str], n_plates: int) -> list[Plate]:
    """``n_plates`` plates cycling over ``plates``, seeds >= TRAIN_SEED_BASE; a
    seeded :data:`TRAIN_DISTURBED` share of them mid-meal
    (:func:`~modularhil.feeding.dynamics.mid_meal`)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0]))
    seeds = TRAIN_SEED_BASE + rng.integers(0, 2**31 - TRAIN_SEED_BASE, size=n_plates)
    out = []
    for i, s in enumerate(seeds):
        plate = generate_plate(plates[i % len(plates)], int(s))
        if rng.random() < TRAIN_DISTURBED:
            plate = plate.with_scene(mid_meal(plate.scene, rng)) if plate.scene else plate
        out.append(plate)
    return out


def _majority_food(plate: Plate, box: tuple[int, int, int, int], mask: ft.Mask) -> str | None:
    x1, y1, x2, y2 = box
    inside = plate.labels[y1:y2, x1:x2][mask]
    inside = inside[inside >= 0]
    if inside.size < ft.MIN_PIXELS:
        return None
    counts = np.bincount(inside, minlength=len(plate.items))
    return plate.items[int(counts.argmax())].food


IntBox = tuple[int, int, int, int]


def _jitter(box: IntBox, rng: np.random.Generator, size: tuple[int, int]) -> IntBox:
    """``box`` with each side moved by up to 3 pixels, as a detector's box would be."""
    h, w = size
    x1, y1, x2, y2 = (int(v) for v in np.array(box) + rng.integers(-3, 4, size=4))
    x1, y1 = max(0, x1), max(0, y1)
    return (x1, y1, min(w, max(x2, x1 + 4)), min(h, max(y2, y1 + 4)))


@dataclass
class Data:
    """Training examples of the four models, appended plate by plate."""

    m1_x: list[F64] = field(default_factory=list)
    m1_y: list[int] = field(default_factory=list)
    m2_x: list[F64] = field(default_factory=list)
    m2_y: list[I64] = field(default_factory=list)
    m3_x: list[F64] = field(default_factory=list)
    m3_y: list[int] = field(default_factory=list)
    m4_x: list[F64] = field(default_factory=list)
    m4_y: list[F64] = field(default_factory=list)


def _corrupted_label(food: int, config: TrainConfig, rng: np.random.Generator) -> int | None:
    """M3's training label: true, absent or a random food (so crops matter too)."""
    u = rng.random()
    if u < config.label_keep:
        return food
    if u < config.label_keep + config.label_drop:
        return None
    return int(rng.integers(len(FOODS)))


def collect(plate: Plate, data: Data, config: TrainConfig, rng: np.random.Generator) -> None:
    """Add one plate's examples for all four models to ``data``."""
    foods = list(FOODS)
    fg, colour = ft.image_foreground(plate.image)
    # M1: each component, labelled by the food most of its pixels show
    comps, x = component_features(plate.image, fg, colour)
    for (box, m), row in zip(comps, x, strict=True):
        food = _majority_food(plate, box, m)
        if food is not None:
            data.m1_x.append(row)
            data.m1_y.append(foods.index(food))
    # M2: a sample of foreground pixels, labelled by food (or bare plate)
    ys, xs = np.nonzero(fg)
    take = rng.permutation(ys.size)[: config.pixels_per_plate]
    ys, xs = ys[take], xs[take]
    data.m2_x.append(ft.pixel_features(plate.image, colour)[ys, xs])
    item_food = np.array([foods.index(i.food) for i in plate.items] + [len(foods)])
    data.m2_y.append(item_food[plate.labels[ys, xs]])  # label -1 (plate) -> the last class
    # M3 and M4: crops of each visible item, its exact box and jittered ones
    size = (plate.image.shape[0], plate.image.shape[1])
    for item in plate.visible_items():
        if item.visible < ft.MIN_PIXELS:
            continue
        skill = right_skill(plate, item)
        px1, py1, px2, py2 = correct_parameters(plate, item, skill)
        boxes = [item.bbox] + [_jitter(item.bbox, rng, size) for _ in range(config.jitter_boxes)]
        for x1, y1, x2, y2 in boxes:
            crop = plate.crop((x1, y1, x2, y2))
            feats, crop_fg = crop_features(crop)
            for _ in range(config.label_copies):
                label = _corrupted_label(foods.index(item.food), config, rng)
                data.m3_x.append(skill_input(feats, label, len(foods)))
                data.m3_y.append(SKILLS.index(skill))
            fbox = (float(x1), float(y1), float(x2), float(y2))
            data.m4_x.append(params_input(crop_fg, skill, fbox, size))
            ch, cw = crop.shape[:2]
            data.m4_y.append(
                np.array([(px1 - x1) / cw, (py1 - y1) / ch, (px2 - x1) / cw, (py2 - y1) / ch])
            )


def _accuracy(model: Softmax, x: F64, y: I64) -> float:
    return float((model.proba(x).argmax(axis=1) == y).mean())


def fit_models(
    data: Data, config: TrainConfig, rng: np.random.Generator, say: Callable[[str], None]
) -> tuple[dict[str, F64], dict[str, Any]]:
    """Fit M1-M4 on collected examples: their arrays and training statistics."""
    foods = tuple(FOODS)
    m1_x, m1_y = np.array(data.m1_x), np.array(data.m1_y, dtype=np.int64)
    m1 = fit_softmax(m1_x, m1_y, len(foods), config.m1_l2)
    say("M1 trained")
    m2_x = np.concatenate(data.m2_x)
    m2_y = np.concatenate(data.m2_y).astype(np.int64)
    m2 = fit_softmax(m2_x, m2_y, len(foods) + 1, config.m2_l2)
    say("M2 trained")
    m3_x, m3_y = np.array(data.m3_x), np.array(data.m3_y, dtype=np.int64)
    m3 = fit_softmax(m3_x, m3_y, len(SKILLS), config.m3_l2, balanced=False)
    say("M3 trained")
    m4_x, m4_y = np.array(data.m4_x), np.array(data.m4_y)
    m4 = fit_mlp(m4_x, m4_y, config, rng)
    say("M4 trained")
    arrays = {
        **softmax_arrays("m1", m1),
        **softmax_arrays("m2", m2),
        **softmax_arrays("m3", m3),
        **mlp_arrays("m4", m4),
    }
    stats = {
        "feature_sizes": {
            "m1": int(m1_x.shape[1]),
            "m2": int(m2_x.shape[1]),
            "m3": int(m3_x.shape[1]),
            "m4": int(m4_x.shape[1]),
        },
        "examples": {"m1": len(m1_y), "m2": len(m2_y), "m3": len(m3_y), "m4": len(m4_y)},
        "training_accuracy": {
            "m1": _accuracy(m1, m1_x, m1_y),
            "m2": _accuracy(m2, m2_x, m2_y),
            "m3": _accuracy(m3, m3_x, m3_y),
        },
        "m4_training_mse": float(((m4.forward(m4_x) - m4_y) ** 2).sum(axis=1).mean()),
    }
    return arrays, stats


def train_offline_backends(
    seed: int = 0,
    plates: Sequence[str] | None = None,
    n_plates: int | None = None,
    out: str | Path | None = None,
    config: TrainConfig | None = None,
    verbose: bool = False,
) -> Path:
    """Train M1-M4 on generated plates and write them to ``out`` (one ``.npz``)."""
    config = config or TrainConfig()
    if n_plates is not None:
        config = replace(config, n_plates=n_plates)
    kinds = tuple(plates or PLATES)
    out_path = Path(out) if out is not None else default_weights_path()
    data_rng, m4_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if verbose:
            print(f"[{time.perf_counter() - t0:6.1f}s] {msg}", flush=True)

    data = Data()
    for plate in training_plates(seed, kinds, config.n_plates):
        collect(plate, data, config, data_rng)
    say(f"collected {config.n_plates} plates")
    arrays, stats = fit_models(data, config, m4_rng, say)
    meta = {
        "version": WEIGHTS_VERSION,
        "seed": seed,
        "plates": list(kinds),
        "train_seed_base": TRAIN_SEED_BASE,
        "foods": list(FOODS),
        "box_classes": [*FOODS, PLATE_CLASS],
        "skills": list(SKILLS),
        **stats,
        "config": asdict(config),
    }
    out_path.parent.mkdir(parents=True, exist_ok=True)
    payload: dict[str, Any] = {"metadata": np.array([json.dumps(meta)]), **arrays}
    np.savez_compressed(out_path, **payload)
    say(f"wrote {out_path}")
    return out_path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m modularhil.feeding.train",
        description="Train the offline bite-acquisition backends (M1-M4) on generated "
        "plates and write their weights to one .npz file.",
    )
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    parser.add_argument(
        "--out", type=Path, default=None, help="output .npz (default: the shipped weights)"
    )
    parser.add_argument(
        "--n-plates",
        type=int,
        default=TrainConfig.n_plates,
        help="training plates in all, cycling over the kinds (default %(default)s)",
    )
    parser.add_argument(
        "--plates",
        nargs="+",
        choices=list(PLATES),
        default=None,
        metavar="PLATE",
        help=f"plate kinds (default all: {', '.join(PLATES)})",
    )
    parser.add_argument(
        "--mlp-steps",
        type=int,
        default=TrainConfig.mlp_steps,
        help="full-batch Adam steps for M4 (default %(default)s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    args = parser.parse_args(argv)
    config = TrainConfig(n_plates=args.n_plates, mlp_steps=args.mlp_steps)
    path = train_offline_backends(
        args.seed, args.plates, None, args.out, config, verbose=not args.quiet
    )
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
