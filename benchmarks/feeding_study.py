"""Wall time of the simulated feeding study, and where each frame's time goes.

    .venv/bin/python benchmarks/feeding_study.py [--full] [--out] [--participants 2]

Runs the small study (plates savory-salad and thanksgiving, methods ours, never and
always; ``--full``: the paper's design, plates savory-salad, thanksgiving and
mixed-salad, methods ours, never, always and confidence, 10 participants) twice in
this process:

- ``reference``: the per-frame memo off and every filter over the full frame
  (:func:`modularhil.feeding.frame_cache.reference_path`), i.e. the pipeline as it
  was before the frame cache;
- ``fast``: the default (each frame's foreground, plate colour, pixel posterior
  and crop features computed once, over the plate's well only).

Both must give the same study summary (``same``). Per stage it prints the calls and
the time per frame (stage total / frames the modules looked at): rendering a frame,
M1, M2 (foreground, pixel features, posterior, boxes), M3, M4 with its MC-dropout
passes, the retrieval embedding, the feedback store (SQLite) and, with ``--out``,
the session log's SQLite writes. Model times are the backends' own work (the
study's content memo answers repeats for free). Without ``--full`` the paper
design's time is extrapolated from the fast run's time per plate session.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT / "src")  # keep this folder (selectors.py) off the path

import numpy as np  # noqa: E402

from modularhil.feedback import FeedbackStore  # noqa: E402
from modularhil.feeding import frame_cache  # noqa: E402
from modularhil.feeding import plate as plate_module  # noqa: E402
from modularhil.feeding.backends.offline import load_offline_backends  # noqa: E402
from modularhil.feeding.confidence import ModuleConfidences  # noqa: E402
from modularhil.feeding.embedding import FoodEmbedder  # noqa: E402
from modularhil.feeding.pipeline import Backends  # noqa: E402
from modularhil.feeding.study import StudyConfig, run_study, study_summary  # noqa: E402
from modularhil.interfaces.sessionlog import SessionLog  # noqa: E402

SMALL = StudyConfig(
    plates=("savory-salad", "thanksgiving"), methods=("ours", "never", "always"), participants=2
)
PAPER = StudyConfig(
    plates=("savory-salad", "thanksgiving", "mixed-salad"),
    methods=("ours", "never", "always", "confidence"),
    participants=10,
)
STAGES = ("render", "M1", "M2", "M3", "M4", "embedding", "feedback", "log")


class Timer:
    """Seconds and calls per stage."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[stage] += time.perf_counter() - t0
                self.calls[stage] += 1

        return timed


class TimedBackends:
    """The four backends, each call timed (inside the study's content memo)."""

    def __init__(self, backends: Backends, timer: Timer) -> None:
        self.identify = timer.wrap("M1", backends.food_type.identify)
        self.detect = timer.wrap("M2", backends.boxes.detect)
        self.choose = timer.wrap("M3", backends.skills.choose)
        self.predict = timer.wrap("M4", backends.params.predict)


class TimedLog:
    """A :class:`SessionLog` whose every method call counts as a SQLite write."""

    def __init__(self, log: SessionLog, timer: Timer) -> None:
        self._log, self._timer = log, timer

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._log, name)
        return self._timer.wrap("log", attr) if callable(attr) else attr


@contextlib.contextmanager
def patched(timer: Timer) -> Iterator[None]:
    """Time rendering, the embedder and the feedback store where the study calls them."""
    saved = [
        (plate_module, "plate_from_scene"),
        (FoodEmbedder, "embed_image"),
        (FoodEmbedder, "embed_image_text"),
        (FeedbackStore, "add"),
        (FeedbackStore, "distribution"),
    ]
    originals = [getattr(owner, name) for owner, name in saved]
    stages = ["render", "embedding", "embedding", "feedback", "feedback"]
    try:
        for (owner, name), fn, stage in zip(saved, originals, stages, strict=True):
            setattr(owner, name, timer.wrap(stage, fn))
        yield
    finally:
        for (owner, name), fn in zip(saved, originals, strict=True):
            setattr(owner, name, fn)


def run(config: StudyConfig, fast: bool, out: bool) -> tuple[float, Timer, dict[str, Any]]:
    """One study: wall seconds, stage times and the summary."""
    b = load_offline_backends(None)
    raw = Backends(b.food_type, b.box, b.skill, b.params)
    confidences = ModuleConfidences.load()
    timer = Timer()
    timed: Any = TimedBackends(raw, timer)
    backends = Backends(timed, timed, timed, timed)
    frame_cache.clear()
    with contextlib.ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory()))
        stack.enter_context(frame_cache.reference_path(memo=fast, windows=fast))
        stack.enter_context(patched(timer))
        log: Any = None
        if out:
            inner = SessionLog(tmp / "sessions.sqlite")
            stack.callback(inner.close)
            log = TimedLog(inner, timer)
        t0 = time.perf_counter()
        result = run_study(config, backends, confidences, log=log, workdir=tmp)
        wall = time.perf_counter() - t0
    summary = study_summary(result)
    return wall, timer, json.loads(json.dumps(summary, sort_keys=True, default=str))


def sessions(config: StudyConfig) -> int:
    return config.participants * len(config.methods) * len(config.plates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the paper's design (slow)")
    ap.add_argument("--out", action="store_true", help="also write the session log (SQLite)")
    ap.add_argument("--participants", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    base = PAPER if args.full else SMALL
    config = StudyConfig(
        plates=base.plates,
        methods=base.methods,
        participants=args.participants or base.participants,
        seed=args.seed,
    )
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"{config.participants} participants x {len(config.methods)} methods x "
        f"{len(config.plates)} plates = {sessions(config)} plate sessions"
    )
    ref_wall, ref_t, ref_sum = run(config, fast=False, out=args.out)
    fast_wall, fast_t, fast_sum = run(config, fast=True, out=args.out)
    frames = {"reference": ref_t.calls["M1"], "fast": fast_t.calls["M1"]}
    head = f"{'stage':>10} | {'calls':>6} {'ms/frame':>9} | {'calls':>6} {'ms/frame':>9} | {'ratio':>6}"
    print(f"{'':>10} | {'reference':^16} | {'fast':^16} |")
    print(head)
    print("-" * len(head))
    for stage in STAGES:
        if stage == "log" and not args.out:
            continue
        r = 1e3 * ref_t.seconds[stage] / max(frames["reference"], 1)
        f = 1e3 * fast_t.seconds[stage] / max(frames["fast"], 1)
        ratio = f"{r / f:>5.1f}x" if f > 0 else "    -"
        print(
            f"{stage:>10} | {ref_t.calls[stage]:>6} {r:>9.1f} | "
            f"{fast_t.calls[stage]:>6} {f:>9.1f} | {ratio:>6}"
        )
    print("-" * len(head))
    same = ref_sum == fast_sum
    print(
        f"frames the modules looked at: {frames['fast']}; study wall time: reference "
        f"{ref_wall:.1f} s, fast {fast_wall:.1f} s ({ref_wall / fast_wall:.1f}x); "
        f"same summary: {'yes' if same else 'NO'}"
    )
    if not args.full:
        scale = sessions(PAPER) / sessions(config)
        print(
            f"paper design ({sessions(PAPER)} plate sessions), extrapolated per plate "
            f"session: reference {ref_wall * scale:.0f} s, fast {fast_wall * scale:.0f} s"
        )
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
