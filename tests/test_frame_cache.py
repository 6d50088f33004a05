"""The per-frame memo and the windowed filters: the same bits as the reference path."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from modularhil.feeding import features as ft
from modularhil.feeding import frame_cache
from modularhil.feeding.backends.offline import crop_features, load_offline_backends
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.dynamics import after_failure
from modularhil.feeding.embedding import FoodEmbedder
from modularhil.feeding.frame_cache import FrameCache, reference_path
from modularhil.feeding.pipeline import Backends
from modularhil.feeding.plate import Plate, generate_plate, plate_from_scene
from modularhil.feeding.study import StudyConfig, run_study, study_summary


@pytest.fixture(autouse=True)
def _fresh_cache() -> None:
    frame_cache.clear()


def _after_failures(plate: Plate, seed: int, n: int = 2) -> list[Plate]:
    """``plate`` then the frames after ``n`` failed attempts (pushes, turns, splits)."""
    assert plate.scene is not None
    rng = np.random.default_rng(seed)
    out, scene = [plate], plate.scene
    for k in range(n):
        present = [i for i, st in enumerate(scene.items) if st.present]
        skill = ("skewer", "scoop", "twirl")[k % 3]
        scene, _ = after_failure(scene, "miss", present[k % len(present)], skill, None, rng)
        out.append(plate_from_scene(scene))
    return out


def _at_the_edge(plate: Plate) -> Plate:
    """Every item moved out to the well's edge (half of it past the searched disc)."""
    scene = plate.scene
    assert scene is not None
    cx, cy = scene.center
    moved = []
    for k, st in enumerate(scene.items):
        a = 2 * math.pi * k / max(len(scene.items), 1)
        r = scene.well - 0.3 * st.axes[1]
        moved.append(replace(st, center=(cx + r * math.cos(a), cy + r * math.sin(a))))
    return plate_from_scene(scene.changed(tuple(moved)))


def _frames() -> list[np.ndarray]:
    plates = [
        generate_plate("savory-salad", 3),
        generate_plate("thanksgiving", 11),
        generate_plate("mixed-salad", 5),
    ]
    out = [p.image for plate in plates for p in _after_failures(plate, 7)]
    out += [_at_the_edge(p).image for p in plates]
    out.append(generate_plate("savory-salad", 2, size=(240, 320)).image)
    return out


FRAMES = _frames()
BACKENDS = load_offline_backends(None)


def _reference(image: np.ndarray) -> dict[str, np.ndarray]:
    """Everything the modules take from a frame, on the reference path."""
    with reference_path():
        fg, plate = ft.image_foreground(image)
        box = BACKENDS.box
        box._last = None
        return {
            "fg": fg,
            "plate": plate,
            "features": ft.pixel_features(image, plate)[fg],
            "posterior": box.posterior(image)[1],
            "embedding": FoodEmbedder().embed_image(image),
        }


def _fast(image: np.ndarray) -> dict[str, np.ndarray]:
    fg, plate = ft.image_foreground(image)
    return {
        "fg": fg,
        "plate": plate,
        "features": ft.pixel_features_at(image, plate, fg),
        "posterior": BACKENDS.box.posterior(image)[1],
        "embedding": FoodEmbedder().embed_image(image),
    }


@pytest.mark.parametrize("n", range(len(FRAMES)))
def test_the_fast_path_gives_the_reference_bits(n: int) -> None:
    image = FRAMES[n]
    ref = _reference(image)
    assert ref["fg"].any()
    first = _fast(image)
    again = _fast(image)  # from the memo
    for key, value in ref.items():
        assert np.array_equal(first[key], value), key
        assert np.array_equal(again[key], value), key
        assert first[key].shape == value.shape and first[key].dtype == value.dtype
    assert frame_cache.FRAMES.hits > 0


@pytest.mark.parametrize("n", [0, 4, 9])
def test_module_outputs_match_the_reference(n: int) -> None:
    image = FRAMES[n]
    b = BACKENDS
    with reference_path():
        ref_m1 = b.food_type.identify(image)
        b.box._last = None
        ref_m2 = {label: b.box.detect(image, label) for label in b.box.labels}
    assert b.food_type.identify(image) == ref_m1
    assert {label: b.box.detect(image, label) for label in b.box.labels} == ref_m2
    for label, dets in ref_m2.items():
        if not dets:
            continue
        x1, y1, x2, y2 = (round(v) for v in dets[0].box)
        crop = image[y1:y2, x1:x2].copy()
        with reference_path():
            ref_m3 = b.skill.choose(label, crop)
            ref_m4 = b.params.predict(ref_m3[0].label, crop, dets[0].box, image.shape[:2])
        assert b.skill.choose(label, crop) == ref_m3
        assert b.params.predict(ref_m3[0].label, crop, dets[0].box, image.shape[:2]) == ref_m4


def test_a_changed_pixel_is_another_frame() -> None:
    image = FRAMES[1]
    fg, _ = ft.image_foreground(image)
    other = image.copy()
    ys, xs = np.nonzero(fg)
    y, x = int(ys[len(ys) // 2]), int(xs[len(xs) // 2])
    other[y, x] = 255 - other[y, x]
    assert frame_cache.frame_key(other) != frame_cache.frame_key(image)
    calls: list[int] = []
    cache = FrameCache(4)
    cache.get(image, "n", lambda: calls.append(1) or 1)
    assert cache.get(other, "n", lambda: calls.append(2) or 2) == 2
    assert cache.get(image, "n", lambda: calls.append(3) or 3) == 1
    assert calls == [1, 2]
    # the pipeline's results follow the pixel, not the stale frame
    with reference_path():
        ref_post = BACKENDS.box.posterior(other)[1]
    post = BACKENDS.box.posterior(other)[1]
    assert np.array_equal(post, ref_post)
    assert not np.array_equal(BACKENDS.box.posterior(image)[1], post)


def test_the_memo_is_bounded_and_forgets_the_least_recently_used() -> None:
    cache = FrameCache(3)
    frames = [np.full((4, 4, 3), k, dtype=np.uint8) for k in range(5)]
    computed: list[int] = []
    for k, f in enumerate(frames):
        cache.get(f, "x", lambda k=k: computed.append(k) or k)
        cache.get(frames[0], "x", lambda: computed.append(-1) or -1)  # keep frame 0 fresh
        assert len(cache) <= 3
    assert computed == [0, 1, 2, 3, 4]
    assert cache.get(frames[1], "x", lambda: 99) == 99  # evicted
    assert cache.get(frames[0], "x", lambda: 99) == 0  # used recently: kept
    assert len(frame_cache.FRAMES) <= frame_cache.FRAME_ENTRIES
    for image in FRAMES:
        ft.image_foreground(image)
    assert len(frame_cache.FRAMES) == frame_cache.FRAME_ENTRIES


def test_nothing_is_remembered_with_the_memo_off() -> None:
    calls: list[int] = []
    cache = FrameCache(4)
    with reference_path(memo=False, windows=True):
        for _ in range(3):
            cache.get(FRAMES[0], "x", lambda: calls.append(1) or 1)
    assert calls == [1, 1, 1] and len(cache) == 0
    with pytest.raises(ValueError):
        FrameCache(-1)


def test_shared_results_are_read_only() -> None:
    fg, plate = ft.image_foreground(FRAMES[2])
    with pytest.raises(ValueError):
        fg[0, 0] = True
    with pytest.raises(ValueError):
        plate[0, 0, 0] = 1.0
    _, mask = crop_features(FRAMES[2][100:160, 200:260].copy())
    with pytest.raises(ValueError):
        mask[0, 0] = True


@pytest.mark.parametrize("size", [3, 5])
def test_windowed_uniform_filter_equals_the_full_frame(size: int) -> None:
    rng = np.random.default_rng(size)
    grey = rng.integers(0, 766, (120, 150)).astype(np.float64) / 3.0
    colour = rng.random((120, 150, 3)) * 255.0
    full = ndimage.uniform_filter(grey, size)
    full3 = ndimage.uniform_filter(colour, size=(size, size, 1))
    std = ft.local_std(grey, size)
    boxes = [(0, 120, 0, 150), (0, 1, 0, 1), (119, 120, 149, 150), (10, 60, 30, 149)]
    for _ in range(30):
        y0, x0 = int(rng.integers(0, 119)), int(rng.integers(0, 149))
        boxes.append((y0, int(rng.integers(y0 + 1, 121)), x0, int(rng.integers(x0 + 1, 151))))
    for box in boxes:
        y0, y1, x0, x1 = box
        ye, xe = ft._reach(box, size, grey.shape)
        assert np.array_equal(ft._uniform_window(grey[:ye, :xe], size, box), full[y0:y1, x0:x1])
        assert np.array_equal(ft._uniform_window(colour[:ye, :xe], size, box), full3[y0:y1, x0:x1])
        assert np.array_equal(ft._local_std_window(grey[:ye, :xe], size, box), std[y0:y1, x0:x1])


def test_a_plain_crop_of_the_filter_would_not_be_the_same() -> None:
    """Why the windows keep their lines' starts: the running sum's rounding depends
    on where a line starts (if this ever passes, a plain crop would do)."""
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 766, (200, 200)).astype(np.float64) / 3.0
    full = ndimage.uniform_filter(grey, 3)
    cropped = ndimage.uniform_filter(grey[49:151, 49:151], 3)[1:-1, 1:-1]
    assert np.allclose(cropped, full[50:150, 50:150], rtol=0, atol=1e-9)
    assert not np.array_equal(cropped, full[50:150, 50:150])


def test_hole_filling_by_labels_equals_scipy() -> None:
    rng = np.random.default_rng(4)
    for p in (0.0, 0.3, 0.5, 0.6, 0.8, 1.0):
        for _ in range(10):
            m = ndimage.binary_opening(rng.random((50, 70)) < p)
            assert np.array_equal(ft._fill_holes(m), ndimage.binary_fill_holes(m))
    ring = np.zeros((9, 9), bool)
    ring[2:7, 2:7] = True
    ring[4, 4] = False
    assert ft._fill_holes(ring)[4, 4]


def test_the_plate_map_is_the_reference_map_on_every_frame() -> None:
    for image in FRAMES:
        with reference_path():
            ref = ft.plate_colour_map(image)
        fast = ft.plate_colour_map(image)
        assert np.array_equal(fast, ref)


def _tiny_study() -> tuple[dict, list]:
    b = load_offline_backends(None)
    config = StudyConfig(plates=("savory-salad",), methods=("ours", "always"), participants=1)
    result = run_study(
        config, Backends(b.food_type, b.box, b.skill, b.params), ModuleConfidences.load()
    )
    return study_summary(result), [r.__dict__ for r in result.rows]


def test_the_study_is_the_same_with_the_cache_on_and_off() -> None:
    with reference_path():
        ref_summary, ref_rows = _tiny_study()
    frame_cache.clear()
    summary, rows = _tiny_study()
    assert rows == ref_rows
    assert summary == ref_summary
    assert len(rows) > 0


def test_a_large_array_written_in_place_gets_a_new_key():
    """The remembered digest of a large array is used only while its bytes are those
    hashed: write one pixel and the key is the fresh hash of the new bytes."""
    import numpy as np

    from modularhil.feeding.memo import DIGEST_MIN_BYTES, content_key

    frame = np.zeros((480, 640, 3), dtype=np.uint8)
    assert frame.nbytes >= DIGEST_MIN_BYTES
    before = content_key(frame, "m1")
    assert content_key(frame, "m1") == before  # remembered, same key
    frame[10, 20, 1] = 7
    after = content_key(frame, "m1")
    assert after != before
    fresh = content_key(frame.copy(), "m1")  # another object: hashed afresh
    assert after == fresh
