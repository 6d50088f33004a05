"""Run cells locally (worker processes) or on a Dask cluster, resumably.

Cells are grouped by world so each trial is sampled once for all its methods; the
groups run in parallel, biggest first, and each finished cell is written to its
own file at once. Results depend only on (seed, world, method, trial), never on the
executor, the number of workers or the order of completion.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd

from modularhil.experiments.cells import cell_key, play_world
from modularhil.experiments.store import read_cells, write_cell
from modularhil.method import Method
from modularhil.pool import run_jobs
from modularhil.sim.generator import WorldSetting

Cell = tuple[WorldSetting, Method]
Progress = Callable[[int], None]
"""Called with the number of cells just finished."""

EXECUTORS = ("local", "dask")

WORKERS_PER_CPU = 4
"""Local worker processes allowed per core: beyond a few per core, more processes only
add memory and start-up time (each cell is CPU-bound)."""


def max_workers() -> int:
    """The most local worker processes a run may ask for (:data:`WORKERS_PER_CPU` per core)."""
    return WORKERS_PER_CPU * (os.cpu_count() or 1)


def check_workers(workers: int | None) -> None:
    """Refuse a worker count below 1 or above :func:`max_workers` (None: all cores)."""
    if workers is None:
        return
    if workers < 1 or workers > max_workers():
        raise ValueError(
            f"workers must be 1 to {max_workers()} ({WORKERS_PER_CPU} per core on "
            f"{os.cpu_count() or 1} cores), got {workers}"
        )


def cell_path(out_dir: Path, cell: Cell, trials: int, seed: int) -> Path:
    return out_dir / "cells" / f"{cell_key(cell[0], cell[1], trials, seed)}.parquet"


def _units(cells: Sequence[Cell]) -> list[tuple[WorldSetting, list[Method]]]:
    groups: dict[WorldSetting, list[Method]] = {}
    for w, m in cells:
        groups.setdefault(w, []).append(m)
    # Biggest first: cost grows with N and with the number of methods.
    return sorted(groups.items(), key=lambda u: -(u[0].modules * len(u[1])))


def run_cells(
    cells: Sequence[Cell],
    trials: int,
    seed: int,
    out_dir: Path,
    executor: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> pd.DataFrame:
    """Compute every cell not already on disk under ``out_dir``; return all their rows."""
    if trials < 1:
        raise ValueError("trials must be >= 1")
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r} (choose from {', '.join(EXECUTORS)})")
    check_workers(workers)
    out_dir = Path(out_dir)
    for stale in (out_dir / "cells").glob("*.tmp*"):  # torn writes of a killed run
        stale.unlink(missing_ok=True)
    cells = list(dict.fromkeys(cells))
    todo = [c for c in cells if not cell_path(out_dir, c, trials, seed).exists()]
    if progress is not None and len(todo) < len(cells):
        progress(len(cells) - len(todo))
    units = _units(todo)

    def finished(
        world: WorldSetting, methods: list[Method], cols: list[dict[str, list[Any]]]
    ) -> None:
        for m, col in zip(methods, cols, strict=True):
            write_cell(cell_path(out_dir, (world, m), trials, seed), col)
        if progress is not None:
            progress(len(methods))

    if units:
        if executor == "dask":
            _run_dask(units, trials, seed, scheduler, finished)
        else:
            _run_local(units, trials, seed, workers, finished)
    return read_cells([cell_path(out_dir, c, trials, seed) for c in cells])


Finished = Callable[[WorldSetting, list[Method], list[dict[str, list[Any]]]], None]


def _args(world: WorldSetting, methods: list[Method], trials: int, seed: int) -> tuple[Any, ...]:
    return asdict(world), [m.to_dict() for m in methods], trials, seed


def _run_local(
    units: list[tuple[WorldSetting, list[Method]]],
    trials: int,
    seed: int,
    workers: int | None,
    finished: Finished,
) -> None:
    def done(i: int, cols: list[dict[str, list[Any]]]) -> None:
        finished(*units[i], cols)

    jobs = [_args(w, ms, trials, seed) for w, ms in units]
    run_jobs(play_world, jobs, workers or os.cpu_count() or 1, done)


def _run_dask(
    units: list[tuple[WorldSetting, list[Method]]],
    trials: int,
    seed: int,
    scheduler: str | None,
    finished: Finished,
) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise ImportError(
            "the dask executor needs dask.distributed: pip install 'modularhil[dask]'"
        ) from e
    if not scheduler:
        raise ValueError("--executor dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
    with Client(scheduler) as client:
        futures = {
            client.submit(play_world, *_args(w, ms, trials, seed), pure=False): (w, ms)
            for w, ms in units
        }
        for f in as_completed(list(futures)):
            w, ms = futures[f]
            finished(w, ms, f.result())
