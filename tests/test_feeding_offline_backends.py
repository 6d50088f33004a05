"""The offline backends: reproducible training, shipped weights, realistic errors.

Accuracy is measured with the shipped weights on held-out plates (seeds below the
training range); the bounds are loose versions of what was measured on 54 plates,
so they catch a broken model, not a slightly different one.
"""

import math

import numpy as np
import pytest

from modularhil.feeding import FOODS, PLATES, SKILLS, generate_plate
from modularhil.feeding import features as ft
from modularhil.feeding.backends import (
    BoxBackend,
    Detection,
    FoodTypeBackend,
    ParamsBackend,
    ParamsPrediction,
    Ranked,
    SkillBackend,
)
from modularhil.feeding.backends.offline import (
    OfflineParamsBackend,
    component_features,
    default_weights_path,
    load_offline_backends,
    read_weights,
)
from modularhil.feeding.execution import parameters_ok, right_skill
from modularhil.feeding.train import TRAIN_SEED_BASE, TrainConfig, train_offline_backends

PLATE_SEEDS = range(3)
"""Held-out seeds per plate kind for M1 and M2 (whole-image models, slower)."""
ITEM_SEEDS = range(9)
"""Held-out seeds per plate kind for M3 and M4 (crops, fast): 54 plates."""
LOOK_ALIKES = {
    "cantaloupe": "mashed potatoes",
    "mashed potatoes": "cantaloupe",
    "honeydew": "lettuce",
    "lettuce": "honeydew",
    "cherry tomato": "strawberry",
    "strawberry": "cherry tomato",
}
TINY = TrainConfig(n_plates=6, pixels_per_plate=60, jitter_boxes=0, label_copies=1, mlp_steps=8)


@pytest.fixture(scope="module")
def backends():
    return load_offline_backends()


@pytest.fixture(scope="module")
def held_out():
    assert max(ITEM_SEEDS) < TRAIN_SEED_BASE
    return {(name, s): generate_plate(name, s) for name in PLATES for s in ITEM_SEEDS}


def _as_arrays(out):
    return {k: np.array(v, dtype=float) for k, v in out.items()}


@pytest.fixture(scope="module")
def plate_outcomes(backends, held_out):
    """M1 and M2 on whole held-out images, and how their errors spread over foods."""
    out = {k: [] for k in ("m1", "m2", "lookalike_p", "unrelated_p")}
    out.update(absent_lookalike=[], absent_unrelated=[])
    foods = list(FOODS)
    plates = [p for (_, s), p in held_out.items() if s in PLATE_SEEDS]
    for plate in plates:
        ranked = backends.food_type.identify(plate.image)
        out["m1"].append(ranked[0].label in plate.foods)
        comps, x = component_features(plate.image, *ft.image_foreground(plate.image))
        for ((x1, y1, x2, y2), m), p in zip(comps, backends.food_type.model.proba(x), strict=True):
            inside = plate.labels[y1:y2, x1:x2][m]
            inside = inside[inside >= 0]
            if inside.size < ft.MIN_PIXELS:
                continue
            food = plate.items[int(np.bincount(inside).argmax())].food
            if food in LOOK_ALIKES:
                out["lookalike_p"].append(p[foods.index(LOOK_ALIKES[food])])
                others = [i for i, f in enumerate(foods) if f not in (food, LOOK_ALIKES[food])]
                out["unrelated_p"].append(p[others].mean())
        for food in FOODS:
            dets = backends.box.detect(plate.image, food)
            if food in plate.foods:
                item = plate.item_in_box(dets[0].box) if dets else None
                out["m2"].append(item is not None and item.food == food)
            else:
                key = (
                    "absent_lookalike"
                    if LOOK_ALIKES.get(food) in plate.foods
                    else "absent_unrelated"
                )
                out[key].append(dets[0].score if dets else 0.0)
    return _as_arrays(out)


@pytest.fixture(scope="module")
def item_outcomes(backends, held_out):
    """M3 and M4 on the crop of every visible item, given the true label and skill."""
    out = {k: [] for k in ("m3", "m4", "var_ok", "var_bad")}
    for plate in held_out.values():
        for item in plate.visible_items():
            if item.visible < ft.MIN_PIXELS:
                continue
            crop, skill = plate.crop(item.bbox), right_skill(plate, item)
            out["m3"].append(backends.skill.choose(item.food, crop)[0].label == skill)
            pred = backends.params.predict(skill, crop, item.bbox, plate.image.shape[:2])
            x1, y1 = item.bbox[:2]
            px1, py1, px2, py2 = pred.params
            ok = parameters_ok(plate, item, skill, (px1 + x1, py1 + y1, px2 + x1, py2 + y1))
            out["m4"].append(ok)
            out["var_ok" if ok else "var_bad"].append(pred.variance)
    return _as_arrays(out)


def test_training_is_reproducible(tmp_path):
    a = train_offline_backends(seed=3, out=tmp_path / "a.npz", config=TINY)
    b = train_offline_backends(seed=3, out=tmp_path / "b.npz", config=TINY)
    c = train_offline_backends(seed=4, out=tmp_path / "c.npz", config=TINY)
    (wa, ma), (wb, mb), (wc, _) = read_weights(a), read_weights(b), read_weights(c)
    assert wa.keys() == wb.keys() and ma == mb
    assert all(np.array_equal(wa[k], wb[k]) for k in wa)
    assert not all(np.array_equal(wa[k], wc[k]) for k in wa)
    assert ma["seed"] == 3 and ma["foods"] == list(FOODS) and ma["skills"] == list(SKILLS)
    tiny = load_offline_backends(a)
    assert tiny.food_type.identify(generate_plate("fruit", 0).image)


def test_shipped_weights_are_small_arrays_with_metadata():
    path = default_weights_path()
    assert path.is_file() and path.stat().st_size < 1_000_000
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
    _, meta = read_weights(path)
    assert meta["foods"] == list(FOODS) and set(meta["plates"]) == set(PLATES)
    assert meta["train_seed_base"] == TRAIN_SEED_BASE
    assert set(meta["feature_sizes"]) == {"m1", "m2", "m3", "m4"}
    assert all(0.5 < acc <= 1.0 for acc in meta["training_accuracy"].values())


def test_backends_satisfy_their_protocols(backends):
    plate = generate_plate("savory-salad", 0)
    h, w = plate.image.shape[:2]
    fb, bb, sb, pb = backends.food_type, backends.box, backends.skill, backends.params
    assert isinstance(fb, FoodTypeBackend) and isinstance(bb, BoxBackend)
    assert isinstance(sb, SkillBackend) and isinstance(pb, ParamsBackend)

    ranked = fb.identify(plate.image)
    assert 1 <= len(ranked) <= 5 and all(isinstance(r, Ranked) for r in ranked)
    assert all(r.label in FOODS and 0 <= r.score <= 100 for r in ranked)
    assert [r.score for r in ranked] == sorted((r.score for r in ranked), reverse=True)

    dets = bb.detect(plate.image, "chicken")
    assert dets and all(isinstance(d, Detection) and 0 <= d.score <= 1 for d in dets)
    assert [d.score for d in dets] == sorted((d.score for d in dets), reverse=True)
    for d in dets:
        x1, y1, x2, y2 = d.box
        assert 0 <= x1 < x2 <= w and 0 <= y1 < y2 <= h
    assert bb.detect(plate.image, "pizza") == [] and bb.detect(plate.image, "plate") == []

    item = plate.visible_items("chicken")[0]
    crop = plate.crop(item.bbox)
    skills = sb.choose("chicken", crop)
    assert 1 <= len(skills) <= 3 and {s.label for s in skills} <= set(SKILLS)
    assert sb.choose("pizza", crop) and sb.choose("rice", np.zeros((0, 0, 3), np.uint8))

    pred = pb.predict("skewer", crop, item.bbox, (h, w))
    assert isinstance(pred, ParamsPrediction) and len(pred.params) == 4
    assert all(math.isfinite(v) for v in pred.params) and pred.variance >= 0
    # reproducible: the same call gives the same answer, whatever came before
    pb.predict("scoop", crop, item.bbox, (h, w))
    assert pb.predict("skewer", crop, item.bbox, (h, w)) == pred
    stream = OfflineParamsBackend(pb.model, np.random.default_rng(0))
    first = stream.predict("skewer", crop, item.bbox, (h, w))
    assert (
        OfflineParamsBackend(pb.model, np.random.default_rng(0)).predict(
            "skewer", crop, item.bbox, (h, w)
        )
        == first
    )


def test_accuracy_on_held_out_plates_is_realistic(plate_outcomes, item_outcomes):
    # measured on held-out plates of the dynamic world's look (18 for M1/M2, 54 for
    # M3/M4, 529 items): M1 0.94, M2 0.87, M3 0.91, M4 0.72 (the flat 2D plates gave
    # M1 0.91, M2 0.97, M3 1.00, M4 0.93; piles, pieces, shadows and sauce cost this)
    assert plate_outcomes["m1"].mean() >= 0.7
    assert plate_outcomes["m2"].mean() >= 0.8
    assert item_outcomes["m3"].mean() >= 0.9
    assert 0.7 <= item_outcomes["m4"].mean() < 1.0


def test_errors_come_from_look_alikes(plate_outcomes):
    # M1 gives a food's documented look-alike more mass than an unrelated food
    assert plate_outcomes["lookalike_p"].mean() > 1.5 * plate_outcomes["unrelated_p"].mean()
    # M2 asked for an absent food finds its look-alike more readily than an unrelated one
    # (measured 1.6x: sauce smears and glare also draw boxes for unrelated foods now)
    lookalike, unrelated = plate_outcomes["absent_lookalike"], plate_outcomes["absent_unrelated"]
    assert lookalike.mean() > 1.4 * unrelated.mean()


def test_mc_dropout_variance_is_higher_on_failures(item_outcomes):
    bad, ok = item_outcomes["var_bad"], item_outcomes["var_ok"]
    assert bad.size >= 10
    assert bad.mean() > 2 * ok.mean() and np.median(bad) > np.median(ok)
