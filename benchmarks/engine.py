"""Per-trial time of the synthetic engine's two paths on the paper grid, one process.

    .venv/bin/python benchmarks/engine.py [--trials 100] [--sample 5] [--repeats 3]

Plays every cell of the paper grid (every figure's cells, as ``reproduce`` does)
in this process, without writing results: ``--trials`` trials per cell through the
batched engine alone (:func:`modularhil.sim.batched.run_batch`, which does not time),
through ``play_trials`` (what ``reproduce`` runs: the batched engine for the metrics
plus each trial played alone for its own Computation Time), and ``--sample`` trials
per cell one episode at a time (:func:`~modularhil.sim.decision_time.timed_episode`).
Trials are sampled once, outside the timed part. The last column is each path's CPU
per trial relative to the batched engine alone, measured in the same run.
Each path is timed ``--repeats`` times and the fastest pass is shown, in wall and
in CPU time (``time.process_time``: steadier when the machine is shared). Unlike ``benchmarks/grid.py``, nothing here uses more than one core
or the experiment runner, so it isolates the engine itself.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# This folder holds selectors.py, which would shadow the standard library's module.
sys.path[0] = str(ROOT / "src")

from modularhil.experiments.grids import cells_for  # noqa: E402
from modularhil.sim.batched import run_batch  # noqa: E402
from modularhil.sim.decision_time import timed_episode  # noqa: E402
from modularhil.sim.engine import LogicTrial, horizon_for, play_trials  # noqa: E402
from modularhil.sim.generator import sample_trial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--sample", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    cells = cells_for()
    worlds = list(dict.fromkeys(w for w, _ in cells))
    trials = {w: [LogicTrial(sample_trial(w, 0, k)) for k in range(args.trials)] for w in worlds}
    built = [(w, m.build()) for w, m in cells]

    def batched() -> int:
        n = 0
        for w, (sel, alg) in built:
            n += len(run_batch(trials[w], sel, alg, horizon_for(w)))
        return n

    def reproduce_path() -> int:
        n = 0
        for w, (sel, alg) in built:
            n += len(play_trials(trials[w], sel, alg, horizon_for(w)))
        return n

    def one_at_a_time() -> int:
        n = 0
        for w, (sel, alg) in built:
            for lt in trials[w][: args.sample]:
                timed_episode(lt, sel, alg, horizon_for(w))
                n += 1
        return n

    print(f"sim engine benchmark: {len(cells)} cells, python {sys.version.split()[0]}, ")
    print(f"{os.cpu_count()} CPUs (one used); fastest of {args.repeats} passes")
    print(
        f"{'path':<40}{'trials':>10}{'wall (s)':>10}{'CPU (s)':>10}"
        f"{'CPU per trial (µs)':>20}{'x batched':>11}"
    )
    paths = (
        ("batched engine alone (run_batch)", batched),
        ("reproduce's path (play_trials)", reproduce_path),
        ("one episode at a time (timed_episode)", one_at_a_time),
    )
    base = 0.0
    for name, fn in paths:
        wall = cpu = float("inf")
        n = 0
        for _ in range(args.repeats):
            tic, cpu_tic = time.perf_counter(), time.process_time()
            n = fn()
            wall = min(wall, time.perf_counter() - tic)
            cpu = min(cpu, time.process_time() - cpu_tic)
        per = 1e6 * cpu / n
        base = base or per
        print(f"{name:<40}{n:>10,}{wall:>10.3f}{cpu:>10.3f}{per:>20.1f}{per / base:>11.2f}")


if __name__ == "__main__":
    main()
