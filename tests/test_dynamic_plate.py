"""The dynamic plate world: rendering, what attempts do to the plate, item skills."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences

from modularhil.feeding import render as rendering
from modularhil.feeding.dynamics import (
    EFFECTS,
    PUSH_PX,
    TURN_RAD,
    after_failure,
    effects_for,
    mid_meal,
    remove_item,
)
from modularhil.feeding.execution import (
    PlateExecutor,
    correct_parameters,
    execute_attempt,
    right_skill,
)
from modularhil.feeding.foods import FOODS
from modularhil.feeding.plate import ItemState, generate_plate, layout, plate_from_scene
from modularhil.feeding.world import PlateWorld


def test_render_is_deterministic_and_each_frame_has_its_own_noise():
    a, b = generate_plate("mixed-salad", 7), generate_plate("mixed-salad", 7)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.labels, b.labels)
    assert a.items == b.items and a.scene == b.scene
    rendering._background.cache_clear()  # a cold cache draws the same pixels
    assert np.array_equal(plate_from_scene(a.scene).image, a.image)
    nxt = plate_from_scene(a.scene.changed(a.scene.items))
    assert nxt.frame == 1 and np.array_equal(nxt.labels, a.labels)
    diff = np.abs(nxt.image.astype(int) - a.image.astype(int))
    assert 0 < diff.max() <= 6  # only sensor noise differs
    again = plate_from_scene(a.scene.changed(a.scene.items))
    assert np.array_equal(again.image, nxt.image)


def test_the_scene_has_tray_utensils_sauce_glare_piles_and_pieces():
    plates = [generate_plate(name, s) for name in ("savory-salad", "mixed-salad") for s in range(8)]
    assert any(it.layer > 0 for p in plates for it in p.items)  # piles
    assert any(it.form == "piece" for p in plates for it in p.items)  # served in pieces
    p = plates[0]
    h, w = p.labels.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - p.center[0], yy - p.center[1])
    well = p.scene.well
    bare = (r < well - 4) & (p.labels < 0)
    plate_px = p.image[bare].astype(float)
    # the tray's colour is unlike the plate's and the table's
    tray = np.array(p.scene.setting.tray, float)
    on_tray = p.image[(r > p.radius + 30) & (np.abs(xx - w / 2) < p.radius)].astype(float)
    assert np.abs(np.median(on_tray, axis=0) - tray).max() < 40
    assert np.abs(np.median(plate_px, axis=0) - tray).min() > 60
    # sauce: bare-plate pixels (label -1) much darker than the plate, low saturation
    dark = plate_px.mean(axis=1) < np.median(plate_px.mean(axis=1)) - 25
    assert dark.sum() > 200
    sat = plate_px[dark].max(axis=1) - plate_px[dark].min(axis=1)
    assert np.median(sat) < 80
    # glare: the brightest bare-plate pixels are far above the plate's median
    assert plate_px.mean(axis=1).max() > np.median(plate_px.mean(axis=1)) + 20
    # utensils lie on the tray outside the plate: metal-grey pixels there
    metal = (np.abs(p.image.astype(float) - rendering.METAL_RGB).max(axis=2) < 25) & (r > p.radius)
    assert metal.sum() > 300
    # a piled item shows on top of the item under it
    top = next(it for q in plates for it in q.items if it.layer > 0 and it.visible > 0)
    assert top.visible > 0


def _item_scene(food: str, form: str = "whole"):
    scene = layout("mixed-salad", 3)
    f = FOODS[food]
    k = 1.0 if form == "whole" else 0.62
    st = ItemState(food, scene.center, (f.size[0] * k, f.size[1] * k), 0.5, form, 0, 11)
    return replace(scene, items=(st,))


def test_a_success_removes_exactly_that_item_and_piles_settle():
    p = generate_plate("thanksgiving", 5)
    it = max(p.visible_items(), key=lambda i: i.visible)
    q = p.without(it.index)
    assert q.items[it.index].visible == 0 and not (q.labels == it.index).any()
    assert q.frame == p.frame + 1 and len(q.items) == len(p.items)
    for a, b in zip(p.scene.items, q.scene.items, strict=True):
        if a is p.scene.items[it.index]:
            assert not b.present
        else:
            assert (b.food, b.center, b.axes, b.angle, b.form, b.present) == (
                a.food,
                a.center,
                a.axes,
                a.angle,
                a.form,
                a.present,
            )
    # an item on a pile drops a layer when what it lay on is eaten
    scene = layout("savory-salad", 0)
    below = ItemState("chicken", scene.center, (30.0, 18.0), 0.0)
    above = ItemState(
        "cherry tomato", (scene.center[0] + 8, scene.center[1]), (16.0, 15.0), 0, layer=1
    )
    scene = replace(scene, items=(below, above))
    plate = plate_from_scene(scene)
    assert (plate.labels[int(above.center[1]), int(above.center[0])]) == 1  # on top
    after = remove_item(scene, 0)
    assert after.items[1].layer == 0 and not after.items[0].present


@pytest.mark.parametrize(
    ("food", "kind", "skill"),
    [
        ("watermelon", "miss", "skewer"),
        ("cherry tomato", "slip", "skewer"),
        ("rice", "wrong skill", "scoop"),
    ],
)
def test_failures_change_the_plate_as_often_as_the_model_says(food, kind, skill):
    scene = _item_scene(food)
    st = scene.items[0]
    eff = effects_for(kind, skill, st)
    assert eff is not None
    if not FOODS[food].breaks:
        assert eff.split == 0.0 and EFFECTS[kind][skill].split >= 0.0
    n = 500
    counts = dict.fromkeys(("push", "turn", "split", "nothing"), 0)
    params = correct_parameters(plate_from_scene(scene), plate_from_scene(scene).items[0], skill)
    for k in range(n):
        rng = np.random.default_rng([42, k])
        new, outcome = after_failure(scene, kind, 0, skill, params, rng)
        counts[outcome] += 1
        assert new.frame == scene.frame + 1
        got = new.items
        if outcome == "push":
            d = math.dist(got[0].center, st.center)
            assert PUSH_PX[0] - 1e-9 <= d <= PUSH_PX[1] + 1e-9 and got[0].angle == st.angle
        elif outcome == "turn":
            turned = abs(got[0].angle - st.angle) % math.pi
            turned = min(turned, math.pi - turned)
            assert (
                got[0].center == st.center
                and turned >= min(TURN_RAD[0], math.pi - TURN_RAD[1]) - 1e-9
            )
        elif outcome == "split":
            assert len(got) == 2 and all(g.form == "piece" for g in got)
            assert all(g.axes[0] < st.axes[0] for g in got)
        else:
            assert got == scene.items
    for name, prob in (
        ("push", eff.push),
        ("turn", eff.turn),
        ("split", eff.split),
        ("nothing", eff.nothing),
    ):
        assert abs(counts[name] / n - prob) < 3.5 * math.sqrt(prob * (1 - prob) / n) + 1e-9, (
            name,
            counts,
        )
    # the same seed gives the same plate
    a, _ = after_failure(scene, kind, 0, skill, params, np.random.default_rng(9))
    b, _ = after_failure(scene, kind, 0, skill, params, np.random.default_rng(9))
    assert a == b


def test_attempts_that_touch_nothing_change_nothing():
    scene = _item_scene("watermelon")
    for kind in ("empty", "no action", "unknown skill"):
        new, outcome = after_failure(scene, kind, 0, "skewer", None, np.random.default_rng(0))
        assert outcome == "nothing" and new.items == scene.items and new.frame == 1
    new, outcome = after_failure(scene, "miss", None, "skewer", None, np.random.default_rng(0))
    assert outcome == "nothing" and new.items == scene.items


def test_the_right_skill_depends_on_form_and_size():
    whole = plate_from_scene(_item_scene("watermelon")).items[0]
    piece = plate_from_scene(_item_scene("watermelon", "piece")).items[0]
    assert right_skill(None, whole) == "skewer" and right_skill(None, piece) == "scoop"  # type: ignore[arg-type]
    chicken = plate_from_scene(_item_scene("chicken", "piece")).items[0]
    small = replace(chicken, axes=(FOODS["chicken"].small_below - 1, 8.0))
    big = replace(chicken, axes=(FOODS["chicken"].small_below + 1, 10.0))
    assert right_skill(None, small) == "scoop" and right_skill(None, big) == "skewer"  # type: ignore[arg-type]
    mash = plate_from_scene(_item_scene("mashed potatoes")).items[0]
    assert right_skill(None, mash) == "scoop" == right_skill(None, replace(mash, form="piece"))  # type: ignore[arg-type]
    # a fork that skewers a whole melon fails on its piece, a spoon succeeds
    p = plate_from_scene(_item_scene("watermelon", "piece"))
    it = p.items[0]
    rng = np.random.default_rng(0)
    fork = correct_parameters(p, it, "skewer")
    assert execute_attempt(p, it.food, it.bbox, "skewer", fork, rng, 0.0).kind == "wrong skill"
    spoon = correct_parameters(p, it, "scoop")
    assert execute_attempt(p, it.food, it.bbox, "scoop", spoon, rng, 0.0).success


def test_the_plate_world_gives_a_new_frame_after_a_failed_attempt():
    world = PlateWorld(generate_plate("savory-salad", 2))
    assert world.renews
    first = world.observe(0, 0)
    ex = world.executor(0, np.random.default_rng(1), None, "t")
    it = max(world.plate.visible_items(), key=lambda i: i.visible)
    other = next(f for f in world.foods if f != it.food)
    ok = ex.execute({"food": other, "box": it.bbox, "skill": "skewer", "params": (0, 0, 1, 1)})
    assert not ok and ex.results[-1].kind == "wrong food"
    assert world.plate is ex.plate and world.plate.frame == 1
    second = world.observe(0, 1)
    assert not np.array_equal(first.image, second.image) and second.source == {"frame": 1}
    # a success leaves the plate to the bite's end, which takes the item
    ex.execute(
        {
            "food": it.food,
            "box": it.bbox,
            "skill": right_skill(world.plate, world.plate.items[it.index]),
            "params": correct_parameters(world.plate, world.plate.items[it.index]),
        }
    )
    if ex.results[-1].success:
        world.bite_done(True, ex.results[-1])
        assert world.plate.items[it.index].visible == 0
    # the paper's static plate: no new frames
    static = PlateWorld(generate_plate("savory-salad", 2), dynamic=False)
    sx = static.executor(0, np.random.default_rng(1), None, "t")
    sx.execute({"food": other, "box": it.bbox, "skill": "skewer", "params": (0, 0, 1, 1)})
    assert not static.renews and static.plate.frame == 0


class _Slippery(PlateWorld):
    """Every attempt slips (the residual failure is certain)."""

    def executor(self, bite, rng, images, prefix) -> PlateExecutor:
        ex = super().executor(bite, rng, images, prefix)
        ex.residual = 1.0
        return ex


def test_a_failed_attempt_asks_all_four_questions_again_on_the_new_frame():
    from modularhil.feeding.participant import sample_profiles
    from modularhil.feeding.pipeline import BiteAcquisition
    from modularhil.feeding.study import SimulatedBites, bite_rng, build_method, play_plate

    events = []
    hooks = SimulatedBites(
        sample_profiles(1, 0)[0],
        lambda b, s: bite_rng(0, 0, "savory-salad", b, s),
        "D",
        lambda b, e: events.append(e),
    )
    world = _Slippery(generate_plate("savory-salad", 3))
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    rows = play_plate(pipeline, world, hooks, *build_method("always"), bites=1, attempts=2)
    assert rows[0]["executions"] == 2 and not rows[0]["success"]
    kinds = [e.kind for e in events]
    first_exec = kinds.index("execution")
    assert kinds[:first_exec].count("query") == 4
    new = kinds.index("new_state")
    assert first_exec < new
    after = kinds[new:]
    assert after[: after.index("execution")].count("query") == 4  # all four, again
    modules = [e.module for e in events[new:] if e.kind == "query"][:4]
    assert len(set(modules)) == 4
    assert world.plate.frame == 2  # one new frame per attempt


def test_mid_meal_plates_are_seeded_and_changed():
    scene = layout("fruit", 4)
    a = mid_meal(scene, np.random.default_rng(3))
    b = mid_meal(scene, np.random.default_rng(3))
    assert a == b and a.frame > scene.frame and a.items != scene.items
