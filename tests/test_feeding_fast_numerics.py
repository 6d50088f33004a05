"""The fast numerics of the feeding pipeline give exactly the bits of what they replace.

Each fast piece is compared with np.array_equal against the computation it stands
in for (scipy's filters, numpy's reductions, the reference path, a fresh render),
on random inputs of many shapes and on rendered frames.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from modularhil.feeding import features as ft
from modularhil.feeding import frame_cache
from modularhil.feeding import render as rendering
from modularhil.feeding.backends.offline import _crop_features, load_offline_backends
from modularhil.feeding.dynamics import after_failure
from modularhil.feeding.exact_filters import binary_opening3, box_sums, reflected, running_mean
from modularhil.feeding.frame_cache import reference_path
from modularhil.feeding.plate import generate_plate, layout, plate_from_scene

BACKENDS = load_offline_backends(None)


@pytest.fixture(autouse=True)
def _fresh_cache() -> None:
    frame_cache.clear()


def _frames() -> list[np.ndarray]:
    """Rendered frames: three plates, each after two failed attempts, and a small one."""
    out = []
    for name, seed in (("savory-salad", 4), ("thanksgiving", 8), ("mixed-salad", 2)):
        plate = generate_plate(name, seed)
        assert plate.scene is not None
        rng = np.random.default_rng(seed)
        scene = plate.scene
        out.append(plate.image)
        for k in range(2):
            present = [i for i, st in enumerate(scene.items) if st.present]
            scene, _ = after_failure(scene, "miss", present[k], "scoop", None, rng)
            out.append(plate_from_scene(scene).image)
    out.append(generate_plate("fruit", 3, size=(120, 160)).image)
    return out


FRAMES = _frames()


# --- exact_filters ---------------------------------------------------------------------


def test_the_reflected_line_is_scipys_reflect_mode() -> None:
    for n in range(1, 9):
        for size in range(1, n + 1):
            line = np.arange(n, dtype=np.float64) * 7.0 + 1.0
            ext = line[reflected(n, size)]
            before = size // 2
            padded = np.pad(line, (before, size - before - 1), mode="symmetric")
            assert np.array_equal(ext, padded)


@pytest.mark.parametrize("size", [1, 2, 3, 4, 5, 7])
def test_running_mean_is_scipys_uniform_filter1d(size: int) -> None:
    rng = np.random.default_rng(size)
    for trial in range(60):
        n = int(rng.integers(size, 70))
        rest = [(), (int(rng.integers(1, 30)),), (int(rng.integers(1, 12)), 3)][trial % 3]
        kind = trial % 4
        if kind == 0:  # grey levels: channel sums over 3
            a = rng.integers(0, 766, (n, *rest)) / 3.0
        elif kind == 1:  # integers
            a = rng.integers(0, 256, (n, *rest)).astype(np.float64)
        elif kind == 2:  # squares of grey levels
            a = (rng.integers(0, 766, (n, *rest)) / 3.0) ** 2
        else:  # signed, of mixed magnitude
            a = rng.standard_normal((n, *rest)) * 10.0 ** rng.uniform(-3, 3)
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo + 1, n + 1))
        out = np.empty((hi - lo, *rest))
        running_mean(a, size, lo, hi, out)
        assert np.array_equal(out, ndimage.uniform_filter1d(a, size, axis=0)[lo:hi])


def test_running_mean_along_either_axis_of_views_into_strided_output() -> None:
    rng = np.random.default_rng(11)
    a = rng.random((40, 50, 4)) * 255.0
    ref0 = ndimage.uniform_filter1d(a, 5, axis=0)
    ref1 = ndimage.uniform_filter1d(a, 5, axis=1)
    out = np.empty((50, 30, 4))  # written through a transposed view
    running_mean(a, 5, 5, 35, out.transpose(1, 0, 2))
    assert np.array_equal(out.transpose(1, 0, 2), ref0[5:35])
    across = np.empty((20, 40, 4))
    running_mean(a.transpose(1, 0, 2), 5, 10, 30, across)
    assert np.array_equal(across.transpose(1, 0, 2), ref1[:, 10:30])


def test_a_cut_line_gives_the_same_values_before_the_cut() -> None:
    """Rows past hi + size // 2 are never read."""
    rng = np.random.default_rng(2)
    a = rng.integers(0, 766, (80, 20)) / 3.0
    full = ndimage.uniform_filter1d(a, 5, axis=0)
    out = np.empty((30, 20))
    running_mean(a[:52], 5, 20, 50, out)
    assert np.array_equal(out, full[20:50])
    with pytest.raises(ValueError):
        running_mean(a[:3], 5, 0, 3, np.empty((3, 20)))


@pytest.mark.parametrize("r", [1, 2])
def test_box_sums_are_the_window_sums(r: int) -> None:
    rng = np.random.default_rng(r)
    for _ in range(20):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        a = rng.integers(-1000, 1000, (h + 2 * r, w + 2 * r))
        sums = box_sums(a, r)
        brute = np.zeros((h, w), dtype=np.int64)
        for dy in range(2 * r + 1):
            for dx in range(2 * r + 1):
                brute += a[dy : dy + h, dx : dx + w]
        assert np.array_equal(sums, brute)


def test_binary_opening3_is_scipys_opening() -> None:
    rng = np.random.default_rng(5)
    structure = np.ones((3, 3), bool)
    for p in (0.0, 0.2, 0.5, 0.7, 0.9, 1.0):
        for _ in range(15):
            h, w = (int(v) for v in rng.integers(1, 45, 2))
            m = rng.random((h, w)) < p
            assert np.array_equal(binary_opening3(m), ndimage.binary_opening(m, structure))
    empty = np.zeros((0, 4), bool)
    assert binary_opening3(empty).shape == (0, 4)


# --- the texture classes ---------------------------------------------------------------


def _scipy_classes(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    texture = ft.local_std(image.astype(np.float64).mean(axis=2))
    return texture < ft.SMOOTH_STD, texture > ft.TEXTURE_STD


def test_texture_classes_are_scipys_on_random_and_smooth_images() -> None:
    rng = np.random.default_rng(7)
    for trial in range(40):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        base = rng.integers(0, 256, 3)
        spread = [0, 1, 2, 3, 6, 40][trial % 6]  # from flat plate to texture
        noise = rng.integers(-spread, spread + 1, (h, w, 3))
        image = np.clip(base + noise, 0, 255).astype(np.uint8)
        smooth, textured = ft.texture_classes(image)
        ref_smooth, ref_textured = _scipy_classes(image)
        assert np.array_equal(smooth, ref_smooth)
        assert np.array_equal(textured, ref_textured)


def test_the_well_texture_classes_are_scipys_on_rendered_frames() -> None:
    for image in FRAMES:
        smooth, textured = ft._well_texture_classes(image)
        texture = ft._well_texture(image)
        assert np.array_equal(smooth, texture < ft.SMOOTH_STD)
        assert np.array_equal(textured, texture > ft.TEXTURE_STD)
        assert smooth.any() and textured.any()


def test_the_window_variance_is_an_even_integer_over_729() -> None:
    """Why no pixel sits on a threshold: N = 9 sum(T**2) - sum(T)**2 is even."""
    rng = np.random.default_rng(9)
    t = rng.integers(0, 766, (200, 9))
    n = 9 * (t * t).sum(axis=1) - t.sum(axis=1) ** 2
    assert np.all(n % 2 == 0)
    pairs = sum((t[:, i] - t[:, j]) ** 2 for i in range(9) for j in range(i + 1, 9))
    assert np.array_equal(n, pairs)
    assert (729 * ft.TEXTURE_STD**2) % 2 == 1 and (729 * ft.SMOOTH_STD**2) % 1 != 0


def test_a_pixel_on_a_threshold_falls_back_to_scipys_texture(monkeypatch) -> None:
    """With a threshold that some window's variance hits exactly, the exact classes
    give up and scipy's float texture decides (what the reference does)."""
    rng = np.random.default_rng(3)
    image = np.clip(200 + rng.integers(-3, 4, (30, 40, 3)), 0, 255).astype(np.uint8)
    ringed = np.pad(image, ((1, 1), (1, 1), (0, 0)), mode="symmetric")
    t = ringed.astype(np.int64).sum(axis=2)
    n = 9 * box_sums(t * t, 1) - box_sums(t, 1) ** 2
    hit = int(n[10, 10])
    monkeypatch.setattr(ft, "TEXTURE_STD", math.sqrt(hit / 729))
    assert ft._exact_texture_classes(ringed, None) is None
    assert ft._exact_texture_classes(ringed, np.zeros(n.shape, bool)) is not None
    smooth, textured = ft.texture_classes(image)
    ref_smooth, ref_textured = _scipy_classes(image)
    assert np.array_equal(smooth, ref_smooth) and np.array_equal(textured, ref_textured)


# --- the windowed pipeline against the reference --------------------------------------


@pytest.mark.parametrize("n", range(len(FRAMES)))
def test_foreground_and_pixel_features_are_the_reference(n: int) -> None:
    image = FRAMES[n]
    with reference_path():
        ref_fg, ref_plate = ft.image_foreground(image)
        ref_features = ft.pixel_features(image, ref_plate)[ref_fg]
    fg, plate = ft._image_foreground_windowed(image)
    assert np.array_equal(fg, ref_fg) and np.array_equal(plate, ref_plate)
    features = ft.pixel_features_at(image, plate, fg)
    assert features.shape == ref_features.shape and np.array_equal(features, ref_features)


def test_pixel_features_at_masks_touching_the_edges_and_tiny_frames() -> None:
    image = FRAMES[1]
    _, plate = ft.image_foreground(image)
    full = ft.pixel_features(image, plate)
    rng = np.random.default_rng(1)
    h, w = image.shape[:2]
    masks = [np.zeros((h, w), bool) for _ in range(4)]
    masks[0][0:6, 0:9] = True  # the top-left corner
    masks[1][h - 3 :, w - 40 :] = True  # the bottom-right corner
    masks[2][rng.random((h, w)) < 0.01] = True  # scattered over the whole frame
    masks[3][200, 300] = True  # one pixel
    for mask in masks:
        assert np.array_equal(ft.pixel_features_at(image, plate, mask), full[mask])
    tiny = FRAMES[-1][40:44, 50:53].copy()  # smaller than the 5 x 5 filter
    tiny_plate = np.broadcast_to(plate[0, :3][None], (4, 3, 3))
    mask = np.ones((4, 3), bool)
    ref = ft.pixel_features(tiny, tiny_plate)[mask]
    assert np.array_equal(ft.pixel_features_at(tiny, tiny_plate, mask), ref)


def test_pixel_features_at_reuses_its_work_arrays_without_leaking() -> None:
    """Bigger, smaller and bigger boxes in turn: the reused buffers hold garbage from
    the last call, and nothing of it shows."""
    image = FRAMES[3]
    _, plate = ft.image_foreground(image)
    full = ft.pixel_features(image, plate)
    boxes = [(60, 420, 80, 560), (200, 230, 300, 320), (100, 400, 150, 500), (300, 301, 10, 11)]
    for y0, y1, x0, x1 in boxes:
        mask = np.zeros(image.shape[:2], bool)
        mask[y0:y1, x0:x1] = True
        assert np.array_equal(ft.pixel_features_at(image, plate, mask), full[mask])


def test_crop_plate_and_foreground_are_the_reference() -> None:
    rng = np.random.default_rng(4)
    crops = []
    for image in FRAMES[:6]:
        for _ in range(12):
            y, x = (
                int(rng.integers(0, image.shape[0] - 2)),
                int(rng.integers(0, image.shape[1] - 2)),
            )
            crops.append(image[y : y + int(rng.integers(1, 90)), x : x + int(rng.integers(1, 90))])
    for crop in crops:
        plate, fg = ft.crop_plate_and_foreground(crop)
        ref_plate = ft.crop_plate_colour(crop)
        assert np.array_equal(plate, ref_plate)
        assert np.array_equal(fg, ft.foreground(crop, ref_plate))
        features, mask = _crop_features(crop)
        with reference_path():
            ref_features, ref_mask = _crop_features(crop)
        assert np.array_equal(features, ref_features) and np.array_equal(mask, ref_mask)


def test_the_channel_mean_is_numpys_mean() -> None:
    rng = np.random.default_rng(6)
    image = rng.integers(0, 256, (37, 41, 3)).astype(np.uint8)
    assert np.array_equal(ft._channel_mean(image), image.astype(np.float64).mean(axis=2))


# --- M2's posterior ----------------------------------------------------------------------


def test_the_blocked_product_gives_the_posterior_bits() -> None:
    """M2's softmax over many rows, its product in blocks: the same bits as in one
    product, at row counts on both sides of every block edge."""
    model = BACKENDS.box.model
    assert model.weights.shape[0] == ft.PIXEL_FEATURES
    rng = np.random.default_rng(8)
    counts = [1, 7, 2047, 2048, 2049, 4095, 4096, 4097, 6145, 10000, 10417, 20000, 33333]
    counts += [int(v) for v in rng.integers(2049, 60000, 12)]
    for n in counts:
        x = rng.standard_normal((n, model.weights.shape[0])) * rng.uniform(0.1, 5) + 1.0
        assert np.array_equal(model.proba_rows(x), model.proba(x)), n


# --- rendering -----------------------------------------------------------------------------


def test_a_scene_drawn_again_gives_an_equal_frame_of_its_own() -> None:
    scene = layout("thanksgiving", 21)
    first = rendering.render(scene)
    again = rendering.render(scene)
    assert np.array_equal(first.image, again.image) and np.array_equal(first.labels, again.labels)
    assert first.bboxes == again.bboxes and first.visible == again.visible
    assert first.image is not again.image and first.labels is not again.labels
    first.image[:] = 0  # a caller's writes do not reach the remembered frame
    first.labels[:] = 7
    third = rendering.render(scene)
    assert np.array_equal(third.image, again.image) and np.array_equal(third.labels, again.labels)
    rendering.clear()
    drawn = rendering.render(scene)  # drawn afresh: the same pixels
    assert np.array_equal(drawn.image, again.image)


def test_scenes_that_differ_in_anything_are_drawn_apart() -> None:
    scene = layout("mixed-salad", 5)
    base = rendering.render(scene)
    later = rendering.render(scene.changed(scene.items))  # another frame: other noise
    assert not np.array_equal(later.image, base.image)
    assert np.array_equal(later.labels, base.labels)
    moved = replace(
        scene.items[0], center=(scene.items[0].center[0] + 1.0, scene.items[0].center[1])
    )
    shifted = rendering.render(replace(scene, items=(moved, *scene.items[1:])))
    assert not np.array_equal(shifted.labels, base.labels)
    flipped = replace(scene.items[0], angle=-0.0)
    zero = replace(scene.items[0], angle=0.0)
    a = replace(scene, items=(flipped, *scene.items[1:]))
    b = replace(scene, items=(zero, *scene.items[1:]))
    assert a == b and repr(a) != repr(b)  # equal scenes, different keys: -0.0 is kept
    assert len(rendering._FRAMES) <= rendering.FRAME_ENTRIES


def test_the_remembered_frames_are_bounded() -> None:
    rendering.clear()
    scene = layout("savory-salad", 2, size=(120, 160))
    for _ in range(rendering.FRAME_ENTRIES + 5):
        rendering.render(scene)
        scene = scene.changed(scene.items)
    assert len(rendering._FRAMES) == rendering.FRAME_ENTRIES


def test_an_items_draws_are_its_generators() -> None:
    """The remembered draws are what a fresh generator seeded by the item gives."""
    for seed in (0, 17, 2**31 - 5):
        rng = np.random.default_rng([seed, 0x17E])
        shape, ou, ov = rendering._item_draws(seed, False, True, False)
        assert shape == (
            *rng.uniform(-0.07, 0.07, 6),
            rng.uniform(0, 2 * math.pi),
            rng.uniform(0.3, 0.55),
        )
        assert (ou, ov) == tuple(rng.uniform(0, rendering.TILE, 2))
        rng = np.random.default_rng([seed, 0x17E])
        shape, ou, _ = rendering._item_draws(seed, True, False, False)
        assert shape == (rng.uniform(9, 12), rng.uniform(0, 1)) and ou == rng.uniform(0, 64, 2)[0]
        rng = np.random.default_rng([seed, 0x17E])
        assert rendering._item_draws(seed, False, False, True)[0] == tuple(rng.uniform(-1, 1, 4))
        rng = np.random.default_rng([seed, 0x17E])
        assert rendering._item_draws(seed, False, False, False)[1:] == tuple(rng.uniform(0, 64, 2))
