"""Wall time of the whole paper grid, and speed-ups over a straightforward loop.

    .venv/bin/python benchmarks/grid.py [--trials 100] [--workers N] [--sample 2]

Measures, in one run:

1. the whole paper grid (every figure's cells, ``--trials`` trials each) with the
   fast engine on all cores, from an empty output folder: wall time, trials/s;
2. the reference's c_expert sweep (nine sizes x four c_expert x six selectors x 100
   trials, QUC-WA), against the reference's recorded 19 min 16 s
   (docs/semantics.md#reference-timings-and-targets);
3. per-trial time of the batched engine (the whole grid in one process), of the
   one-episode-at-a-time engine and of the straightforward loop (the core's
   RecoveryLoop over a LogicWorld, every trial sampled afresh for every method), the
   last two on a sample of every cell (``--sample`` trials per cell); the
   straightforward grid time is projected from its per-trial time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The script's own folder holds selectors.py, which would shadow the standard library's
# ``selectors`` module (used by concurrent.futures): put the sources there instead.
sys.path[0] = str(ROOT / "src")

from modularhil import RecoveryLoop  # noqa: E402
from modularhil.driver import drive  # noqa: E402
from modularhil.experiments.grids import DEFAULT_WORLD, cells_for  # noqa: E402
from modularhil.experiments.runner import run_cells  # noqa: E402
from modularhil.method import Method  # noqa: E402
from modularhil.sim.engine import LogicEpisode, LogicTrial, horizon_for  # noqa: E402
from modularhil.sim.generator import sample_trial  # noqa: E402
from modularhil.sim.logic_world import LogicWorld  # noqa: E402

REFERENCE_SWEEP_S = 19 * 60 + 16
SWEEP_SIZES = (3, 5, 10, 15, 18, 25, 50, 75, 100)
SWEEP_EXPERT = (1.0, 0.8, 0.6, 0.4)
SWEEP_SELECTORS = ("never", "topo", "confidence", "brute-force", "binary-tree", "graph")


def timed_grid(cells: list, trials: int, workers: int | None) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as d:
        tic = time.perf_counter()
        df = run_cells(cells, trials, 0, Path(d), workers=workers)
        return time.perf_counter() - tic, len(df)


def per_trial_engine(cells: list, sample: int) -> float:
    n = 0
    tic = time.perf_counter()
    for w, m in cells:
        sel, alg = m.build()
        for k in range(sample):
            drive(LogicEpisode(LogicTrial(sample_trial(w, 0, k))), sel, alg, horizon_for(w))
            n += 1
    return (time.perf_counter() - tic) / n


def per_trial_straightforward(cells: list, sample: int) -> float:
    n = 0
    tic = time.perf_counter()
    for w, m in cells:
        for k in range(sample):
            sel, alg = m.build()
            t = sample_trial(w, 0, k)
            world = LogicWorld(
                t.graph, dict(zip(t.graph.order, t.correct.tolist(), strict=True)), t.noise()
            )
            RecoveryLoop(t.graph, world.policies(), sel, alg, horizon=horizon_for(w)).run(
                True, world, world
            )
            n += 1
    return (time.perf_counter() - tic) / n


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument(
        "--sample", type=int, default=2, help="trials per cell for the per-trial comparison"
    )
    args = ap.parse_args()
    workers = args.workers or os.cpu_count() or 1

    cells = cells_for()
    grid_s, grid_rows = timed_grid(cells, args.trials, workers)
    sweep = [
        (replace(DEFAULT_WORLD, modules=n, expert=c), Method(s, "quc-wa"))
        for n in SWEEP_SIZES
        for c in SWEEP_EXPERT
        for s in SWEEP_SELECTORS
    ]
    sweep_s, sweep_rows = timed_grid(sweep, 100, workers)
    one_s, _ = timed_grid(cells, args.trials, 1)
    batched = one_s / grid_rows
    fast = per_trial_engine(cells, args.sample)
    slow = per_trial_straightforward(cells, args.sample)

    print("Paper grid benchmark (fast engine vs the straightforward per-trial loop)")
    print(f"machine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}; workers: {workers}")
    print()
    print(f"{'measurement':<52}{'value':>14}")
    print("-" * 66)
    print(f"{'whole paper grid: cells':<52}{len(cells):>14}")
    print(f"{'whole paper grid: trials':<52}{grid_rows:>14,}")
    print(f"{'whole paper grid: wall time (s)':<52}{grid_s:>14.1f}")
    print(f"{'whole paper grid: trials per second':<52}{grid_rows / grid_s:>14,.0f}")
    print(f"{'c_expert sweep (216 cells x 100): wall time (s)':<52}{sweep_s:>14.1f}")
    print(
        f"{'c_expert sweep: reference time (s)':<52}{REFERENCE_SWEEP_S:>14.0f}"
        "  (docs/semantics.md#reference-timings-and-targets)"
    )
    print(
        f"{'c_expert sweep: speed-up over the reference':<52}{REFERENCE_SWEEP_S / sweep_s:>13.0f}x"
    )
    print(f"{'per trial, batched engine, whole grid, 1 process (ms)':<52}{1e3 * batched:>14.3f}")
    print(f"{'per trial, one-episode-at-a-time engine (ms)':<52}{1e3 * fast:>14.3f}")
    print(f"{'per trial, straightforward loop, 1 process (ms)':<52}{1e3 * slow:>14.3f}")
    print(f"{'speed-up per trial (straightforward / batched)':<52}{slow / batched:>13.1f}x")
    projected = slow * grid_rows / workers
    print(f"{'straightforward whole grid, projected (s)':<52}{projected:>14.1f}")
    print(f"{'speed-up on the whole grid (projected / measured)':<52}{projected / grid_s:>13.1f}x")
    print()
    ok_grid = grid_s < 60
    ok_sweep = REFERENCE_SWEEP_S / sweep_s >= 100
    print(
        f"target: whole grid under 60 s on 2 cores: {'PASS' if ok_grid else 'FAIL'} ({grid_s:.1f} s)"
    )
    print(
        f"target: c_expert sweep >= 100x faster than the reference: {'PASS' if ok_sweep else 'FAIL'}"
    )
    print(
        f"(sweep trials: {sweep_rows:,}; sample: {args.sample} trials per cell for the per-trial rows)"
    )


if __name__ == "__main__":
    main()
