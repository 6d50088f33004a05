"""``modularhil reproduce``: every grid of the paper's figures, then figures and report.

Writes under ``out``: ``cells/`` (one Parquet file per cell, the resume points),
``trials.parquet`` (every trial), ``summary.csv`` (mean, median, quartiles per cell
and metric), each figure as PNG and PDF, and ``report.md``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from modularhil.experiments.beyond import run_beyond
from modularhil.experiments.beyond_figure import beyond_section, draw_beyond, planning_section
from modularhil.experiments.checks import build_report
from modularhil.experiments.claims import TIMING_CELLS
from modularhil.experiments.figures import Summary, draw_all
from modularhil.experiments.grids import FIGURE_NAMES, BeyondGrid, cells_for
from modularhil.experiments.planning_study import METHODS as PLANNING_METHODS
from modularhil.experiments.planning_study import run_planning
from modularhil.experiments.planning_study import summarise as summarise_planning
from modularhil.experiments.runner import Progress, check_workers, run_cells
from modularhil.experiments.store import summarise, write_atomic_csv, write_atomic_parquet
from modularhil.experiments.timing import repeated_timing
from modularhil.pool import run_jobs


@dataclass(frozen=True)
class Reproduction:
    out: Path
    cells: int
    trials: int
    grid_wall_s: float
    figures: list[Path]
    report: Path


PLANNING_TRIALS = 25
"""Trials per world of the planner study (each trial solves the exact optimum once);
fewer when ``reproduce`` is given fewer trials per setting."""


def figure_names(only: list[str] | None) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(only)) if only else FIGURE_NAMES
    for n in names:
        if n not in FIGURE_NAMES:
            raise ValueError(f"unknown figure {n!r} (choose from {', '.join(FIGURE_NAMES)})")
    return names


def _beyond_rows(out: Path, trials: int, seed: int, workers: int | None) -> list[dict[str, Any]]:
    """The evidence-aware study's rows (kept in beyond.parquet; reused when the
    trials and seed match)."""
    path = out / "beyond.parquet"
    meta = out / "beyond.json"
    same = meta.exists() and json.loads(meta.read_text()) == {"trials": trials, "seed": seed}
    if path.exists() and same:
        return list(pd.read_parquet(path).to_dict("records"))
    rows = run_beyond(BeyondGrid(), trials, seed, workers or os.cpu_count() or 1)
    write_atomic_parquet(pd.DataFrame(rows), path)
    (out / "beyond.json").write_text(json.dumps({"trials": trials, "seed": seed}))
    return rows


def _planning_rows(out: Path, trials: int, seed: int, workers: int | None) -> list[dict[str, Any]]:
    """The planner study's rows (kept in planning.parquet; reused when the trials and
    seed match)."""
    path = out / "planning.parquet"
    meta = out / "planning.json"
    want = {"trials": trials, "seed": seed, "methods": list(PLANNING_METHODS)}
    if path.exists() and meta.exists() and json.loads(meta.read_text()) == want:
        return list(pd.read_parquet(path).to_dict("records"))
    rows = run_planning(trials, seed, workers or os.cpu_count() or 1)
    write_atomic_parquet(pd.DataFrame(rows), path)
    meta.write_text(json.dumps(want))
    return rows


def _draw_one(summary: pd.DataFrame, out: Path, name: str, trials: int) -> list[Path]:
    return draw_all(summary, out, (name,), trials)


def reproduce(
    out: Path,
    trials: int = 100,
    seed: int = 0,
    only: list[str] | None = None,
    executor: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    total: Callable[[int], None] | None = None,
    beyond: bool | None = None,
) -> Reproduction:
    """Run (or resume) the grids of the named figures (default: all) and write everything.

    ``total`` is told the number of cells first; ``progress`` is told as cells finish.
    ``beyond`` (default: when every figure is drawn) adds the evidence-aware study,
    its figure and its report section (:mod:`modularhil.experiments.beyond`).
    """
    names = figure_names(only)
    check_workers(workers)  # before anything is written
    cells = cells_for(names)
    if total is not None:
        total(len(cells))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    trials_df = run_cells(cells, trials, seed, out, executor, workers, scheduler, progress)
    wall = time.perf_counter() - tic
    write_atomic_parquet(trials_df, out / "trials.parquet")
    summary = summarise(trials_df)
    write_atomic_csv(summary, out / "summary.csv")
    n = workers or os.cpu_count() or 1
    drawn: dict[int, list[Path]] = {}
    run_jobs(_draw_one, [(summary, out, nm, trials) for nm in names], n, drawn.__setitem__)
    figures: list[Path] = [p for i in sorted(drawn) for p in drawn[i]]
    report = out / "report.md"
    summ = Summary(summary)
    timed = [c for c in TIMING_CELLS if summ.get(*c) is not None]
    timing = repeated_timing(timed, trials, seed) if timed else None
    text = build_report(summ, trials, seed, wall, list(names), timing)
    if beyond if beyond is not None else only is None:
        rows = _beyond_rows(out, trials, seed, workers)
        planning_trials = min(PLANNING_TRIALS, trials)
        planning = summarise_planning(_planning_rows(out, planning_trials, seed, workers))
        figures += draw_beyond(rows, out, planning)
        text = text.rstrip("\n") + "\n\n" + beyond_section(rows, trials)
        text = text.rstrip("\n") + "\n\n" + planning_section(planning, planning_trials)
    tmp = report.with_name("report.md.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(report)
    return Reproduction(out, len(cells), trials, wall, figures, report)
