"""Time per frame of the plate renderer (issue 16: at most 20 ms per 640 x 480 frame).

    .venv/bin/python benchmarks/render.py [--seeds 5] [--repeat 3]

For every plate kind and ``--seeds`` seeds this times, in ms per frame:

- ``new plate``: a plate never seen before (its static background drawn and cached);
- ``re-render``: the same scene's next frame (what an attempt costs the renderer);
- ``attempt``: a failed attempt through the :class:`PlateExecutor` (the outcome model,
  the dynamics and the new frame);
- ``eaten``: ``Plate.without`` (an item taken off, the next frame);
- ``reference``: the straightforward renderer measured in the same run: the same
  drawing code evaluated over the full frame for every item and sauce smear, with
  no caches (background, geometry, noise field and texture tiles recomputed each
  frame). It must give the same pixels; the last column is reference / re-render.

Medians over all plates and repeats; the target is checked on the ``new plate``
and ``re-render`` medians.
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT / "src")  # keep this folder (selectors.py) off the path

import numpy as np  # noqa: E402

from modularhil.feeding import render as rendering  # noqa: E402
from modularhil.feeding.execution import PlateExecutor  # noqa: E402
from modularhil.feeding.foods import PLATES  # noqa: E402
from modularhil.feeding.plate import Scene, layout, plate_from_scene  # noqa: E402

TARGET_MS = 20.0
SEED_BASE = 70_000


def _clear_caches() -> None:
    for f in (
        rendering._background,
        rendering._geometry,
        rendering._noise_field,
        rendering._tiles,
    ):
        f.cache_clear()


@contextlib.contextmanager
def full_frame() -> Iterator[None]:
    """The reference: every window is the whole frame, and nothing is cached."""
    window = rendering._window

    def whole(
        cx: float, cy: float, ext: float, h: int, w: int, ext_y: float | None = None
    ) -> tuple[int, int, int, int] | None:
        return (0, 0, w, h) if window(cx, cy, ext, h, w, ext_y) is not None else None

    rendering._window = whole
    try:
        yield
    finally:
        rendering._window = window


def reference_render(scene: Scene) -> rendering.Frame:
    with full_frame():
        _clear_caches()
        frame = rendering.render(scene)
    _clear_caches()
    return frame


def ms(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"640 x 480 frames, {args.seeds} seeds per plate kind, times in ms per frame (median)"
    )
    head = (
        f"{'plate':>13} {'items':>5} | {'new plate':>9} {'re-render':>9} {'attempt':>8} "
        f"{'eaten':>6} | {'reference':>9} {'same px':>7} {'ratio':>6}"
    )
    print(head)
    print("-" * len(head))
    all_new: list[float] = []
    all_re: list[float] = []
    all_ratio: list[float] = []
    for name in PLATES:
        cols: dict[str, list[float]] = {k: [] for k in ("new", "re", "att", "eat", "ref")}
        same = True
        n_items = 0
        for s in range(args.seeds):
            scene = layout(name, SEED_BASE + s)
            n_items += len(scene.items)
            for _ in range(args.repeat):
                rendering._background.cache_clear()
                cols["new"].append(ms(partial(plate_from_scene, scene)))
                cols["re"].append(ms(partial(plate_from_scene, scene.changed(scene.items))))
            plate = plate_from_scene(scene)
            it = max(plate.visible_items(), key=lambda i: i.visible)
            ex = PlateExecutor(plate, np.random.default_rng(s), residual=1.0)
            action = {"food": it.food, "box": it.bbox, "skill": "skewer", "params": (0, 0, 1, 1)}
            cols["att"].append(ms(partial(ex.execute, action)))
            cols["eat"].append(ms(partial(plate.without, it.index)))
            fast = rendering.render(scene)
            t0 = time.perf_counter()
            ref = reference_render(scene)
            cols["ref"].append((time.perf_counter() - t0) * 1e3)
            same &= bool(
                np.array_equal(ref.image, fast.image) and np.array_equal(ref.labels, fast.labels)
            )
        med = {k: statistics.median(v) for k, v in cols.items()}
        ratio = med["ref"] / med["re"]
        all_new += cols["new"]
        all_re += cols["re"]
        all_ratio.append(ratio)
        print(
            f"{name:>13} {n_items / args.seeds:>5.1f} | {med['new']:>9.1f} {med['re']:>9.1f} "
            f"{med['att']:>8.1f} {med['eat']:>6.1f} | {med['ref']:>9.1f} "
            f"{'yes' if same else 'NO':>7} {ratio:>5.1f}x"
        )
    new, re = statistics.median(all_new), statistics.median(all_re)
    print("-" * len(head))
    print(
        f"all plates: new plate {new:.1f} ms, re-render {re:.1f} ms (target {TARGET_MS:.0f} ms: "
        f"{'met' if max(new, re) <= TARGET_MS else 'NOT met'}); reference / re-render "
        f"{statistics.median(all_ratio):.1f}x"
    )


if __name__ == "__main__":
    main()
