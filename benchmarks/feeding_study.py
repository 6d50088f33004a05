"""Wall time of the simulated feeding study, and where each frame's time goes.

    .venv/bin/python benchmarks/feeding_study.py [--full] [--out] [--participants 2]
        [--workers] [--skip-reference]

Runs the small study (plates savory-salad and thanksgiving, methods ours, never and
always; ``--full``: the paper's design, plates savory-salad, thanksgiving and
mixed-salad, methods ours, never, always and confidence, 10 participants) twice in
this process:

- ``reference``: the per-frame memo off and every filter over the full frame
  (:func:`modularhil.feeding.frame_cache.reference_path`), i.e. the pipeline as it
  was before the frame cache;
- ``fast``: the default (each frame's foreground, plate colour, pixel posterior
  and crop features computed once, over the plate's well only).

Each run starts with nothing remembered (no frame-cache results, no drawn frames).
Both must give the same study summary (``same``). Per stage it prints the calls and
the time per frame (stage total / frames the modules looked at): rendering a frame,
M1, M2 (foreground, pixel features, posterior, boxes), M3, M4 with its MC-dropout
passes, the retrieval embedding, the feedback store (SQLite) and, with ``--out``,
the session log's SQLite writes. Model times are the backends' own work (the
study's content memo answers repeats for free). Without ``--full`` the paper
design's time is extrapolated from the fast run's time per plate session.

``--workers``: also the whole ``modularhil feeding study`` command on the paper's
design (start-up, the study, the summary, the claims and their sensitivity, and
writing ``--out``), once with ``--workers 1`` and once with the default (all cores),
each in its own process: the wall times, their ratio, whether the two give the same
summary JSON and bites.csv, and where the serial command's time goes (the same
stages timed in this process). The machine's load average is printed with each
number (another job on the cores slows both runs).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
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
from modularhil.feeding import render as rendering  # noqa: E402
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
    rendering.clear()  # each run draws its own frames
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


def load() -> str:
    """The 1-minute load average and the cores, for every timed number."""
    return f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def command_wall(config: StudyConfig, workers: int | None, out: Path) -> float:
    """Wall seconds of the whole ``feeding study --out --json`` command (a new process)."""
    import subprocess  # here: it imports selectors, which this folder's selectors.py shadows

    argv = [
        sys.executable,
        "-m",
        "modularhil",
        "feeding",
        "study",
        "--plates",
        ",".join(config.plates),
        "--methods",
        ",".join(config.methods),
        "--participants",
        str(config.participants),
        "--seed",
        str(config.seed),
        "--out",
        str(out),
        "--json",
    ]
    if workers is not None:
        argv += ["--workers", str(workers)]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    t0 = time.perf_counter()
    with (out.parent / f"{out.name}.json").open("w") as f:
        subprocess.run(argv, check=True, stdout=f, env=env, cwd=out.parent)
    return time.perf_counter() - t0


def command_stages(config: StudyConfig) -> dict[str, float]:
    """Seconds of each stage of the serial command, timed in this process."""
    from modularhil.cli.feeding import _claims_and_power, _study_report, _write_outputs
    from modularhil.feeding.analysis.statistics import METRICS
    from modularhil.feeding.study import METHOD_LABELS

    b = load_offline_backends(None)
    backends = Backends(b.food_type, b.box, b.skill, b.params)
    confidences = ModuleConfidences.load()
    frame_cache.clear()
    rendering.clear()
    seconds: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        with SessionLog(root / "sessions.sqlite") as log:
            result = run_study(config, backends, confidences, log=log, workdir=root, workers=1)
        seconds["study (incl. session log)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        summary = study_summary(result)
        seconds["summary"] = time.perf_counter() - t0
        rows = [r.__dict__ for r in result.rows]
        t0 = time.perf_counter()
        claims, sens, powers = _claims_and_power(result, summary, rows, None)
        seconds["claims + sensitivity"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _write_outputs(root, summary, rows, config.methods, METRICS, METHOD_LABELS)
        (root / "report.md").write_text(_study_report(config, claims, sens, powers))
        seconds["summary.json, bites.csv, charts, report"] = time.perf_counter() - t0
    return seconds


def startup() -> float:
    """Wall seconds of a new process importing what the command imports."""
    import subprocess  # see command_wall

    code = (
        "import modularhil.cli, modularhil.cli.feeding, modularhil.feeding.study, "
        "modularhil.feeding.analysis.charts, modularhil.feeding.analysis.sensitivity, "
        "matplotlib.pyplot, scipy.stats"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tempfile.gettempdir())
    return time.perf_counter() - t0


def compare_workers(config: StudyConfig) -> bool:
    """The command serial vs parallel (wall, ratio, same outputs) and the serial stages."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        print(f"\nthe whole command, {sessions(config)} plate sessions:")
        start = load()
        serial = command_wall(config, 1, root / "serial")
        print(f"  --workers 1: {serial:.1f} s ({start})")
        start = load()
        parallel = command_wall(config, None, root / "parallel")
        print(f"  default --workers ({os.cpu_count()} cores): {parallel:.1f} s ({start})")
        same_json = (root / "serial.json").read_bytes() == (root / "parallel.json").read_bytes()
        same_csv = (root / "serial" / "bites.csv").read_bytes() == (
            root / "parallel" / "bites.csv"
        ).read_bytes()
    print(
        f"  serial / parallel: {serial / parallel:.2f}x; same summary JSON: "
        f"{'yes' if same_json else 'NO'}; same bites.csv: {'yes' if same_csv else 'NO'}"
    )
    start = load()
    stages = command_stages(config)
    total = sum(stages.values())
    print(f"\nwhere the serial command's time goes (in this process, {start}):")
    for name, sec in stages.items():
        print(f"  {name:>40}: {sec:7.1f} s ({100 * sec / total:4.1f}%)")
    print(f"  {'start-up (imports, a new process)':>40}: {startup():7.1f} s")
    return same_json and same_csv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the paper's design (slow)")
    ap.add_argument("--out", action="store_true", help="also write the session log (SQLite)")
    ap.add_argument("--participants", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--workers",
        action="store_true",
        help="also time the whole command serial vs parallel (with --full: the paper's design)",
    )
    ap.add_argument(
        "--skip-reference",
        action="store_true",
        help="skip the reference vs fast comparison (only with --workers)",
    )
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
    if args.skip_reference:
        if not args.workers:
            ap.error("--skip-reference needs --workers")
        sys.exit(0 if compare_workers(config) else 1)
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
    if args.workers:
        same = compare_workers(config) and same
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
