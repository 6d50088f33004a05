import math

import numpy as np
import pytest

from modularhil.feeding import (
    FOODS,
    PLATES,
    correct_parameters,
    execute_attempt,
    generate_plate,
    write_png,
)
from modularhil.feeding.execution import annotate, right_skill, write_attempt
from modularhil.feeding.foods import SKILLS


def test_generator_is_seeded_and_keeps_ground_truth():
    a, b = generate_plate("thanksgiving", 3), generate_plate("thanksgiving", 3)
    assert np.array_equal(a.image, b.image) and a.items == b.items
    c = generate_plate("thanksgiving", 4)
    assert not np.array_equal(a.image, c.image)
    assert a.image.shape == (480, 640, 3) and a.image.dtype == np.uint8
    assert {i.food for i in a.items} == set(PLATES["thanksgiving"])
    for it in a.visible_items():
        x1, y1, x2, y2 = it.bbox
        ys, xs = np.nonzero(a.labels == it.index)
        assert xs.size == it.visible
        assert xs.min() >= x1 and xs.max() < x2 and ys.min() >= y1 and ys.max() < y2
        # items lie on the plate
        assert math.hypot(it.center[0] - a.center[0], it.center[1] - a.center[1]) < a.radius
    with pytest.raises(ValueError, match="unknown plate"):
        generate_plate("pizza")


def test_every_paper_plate_and_food_is_defined():
    assert PLATES["savory-salad"] == ("chicken", "lettuce", "cherry tomato")
    assert PLATES["thanksgiving"] == ("chicken", "green beans", "mashed potatoes")
    assert PLATES["mixed-salad"] == ("watermelon", "cantaloupe", "honeydew", "green beans")
    for food in ("banana", "broccoli", "grape", "meatball", "rice", "spaghetti", "strawberry"):
        assert food in FOODS
    assert {f.skill for f in FOODS.values()} == {"skewer", "scoop", "twirl"}


def test_execution_model():
    rng = np.random.default_rng(0)
    wins = trials = 0
    for seed in range(6):
        p = generate_plate("savory-salad", seed)
        for it in p.visible_items():
            if it.visible < 200:
                continue
            skill = right_skill(p, it)  # depends on the item's form and size
            good = correct_parameters(p, it)
            r = execute_attempt(p, it.food, it.bbox, skill, good, rng, residual=0.0)
            if p.item_in_box(it.bbox) is it:
                trials += 1
                wins += r.success
                other = next(f for f in p.foods if f != it.food)
                assert not execute_attempt(p, other, it.bbox, skill, good, rng, 0.0).success
                wrong = next(s for s in SKILLS if s != skill)
                assert not execute_attempt(p, it.food, it.bbox, wrong, good, rng, 0.0).success
                far = (good[0] + 80, good[1] + 80, good[2] + 80, good[3] + 80)
                assert not execute_attempt(p, it.food, it.bbox, skill, far, rng, 0.0).success
                if skill == "skewer":  # the fork across the item's long edge misses
                    x, y = it.center
                    d = 0.5 * it.axes[0]
                    across = (
                        x - d * -math.sin(it.angle),
                        y - d * math.cos(it.angle),
                        x + d * -math.sin(it.angle),
                        y + d * math.cos(it.angle),
                    )
                    assert not execute_attempt(p, it.food, it.bbox, skill, across, rng, 0.0).success
    assert trials >= 20 and wins == trials
    # the residual failure rate
    p = generate_plate("savory-salad", 0)
    it = max(p.visible_items(), key=lambda i: i.visible)
    rs = [
        execute_attempt(
            p, it.food, it.bbox, right_skill(p, it), correct_parameters(p, it), rng
        ).success
        for _ in range(2000)
    ]
    assert abs(1 - np.mean(rs) - 0.05) < 0.02
    assert not execute_attempt(p, it.food, (0, 0, 5, 5), "skewer", (0, 0, 1, 1), rng).success


def test_annotated_images_are_pngs(tmp_path):
    p = generate_plate("mixed-salad", 1)
    it = p.visible_items()[0]
    img = annotate(p, it.bbox, correct_parameters(p, it), success=True)
    assert img.shape == p.image.shape and not np.array_equal(img, p.image)
    assert tuple(img[2, 2]) == (40, 200, 60)
    path = write_attempt(
        tmp_path / "a" / "attempt.png", p, it.bbox, correct_parameters(p, it), False
    )
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    import matplotlib.image as mpimg

    back = mpimg.imread(write_png(tmp_path / "plate.png", p.image))
    assert back.shape[:2] == (480, 640)
    assert np.allclose(back[..., :3] * 255, p.image, atol=1)
