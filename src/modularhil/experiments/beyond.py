"""Beyond the paper: the evidence-aware option against the paper's best combination.

Over :class:`~modularhil.experiments.grids.BeyondGrid` (the confidence-overlap pairs
(1, 0.1) ... (0.6, 0.5), the four structures and c_expert in {1, 0.8, 0.6}; N = 10,
3 low modules, Q = 0.32), every trial is played by

- ``paper``: GraphQuery + QUC-WA on the paper's confidences (prior until answered);
- ``evidence``: GraphQuery + QUC-WA on posterior confidences, with the guard that
  never repeats an execution the evidence says must fail, the belief reading what the
  synthetic expert reveals (``answers-reveal-inputs``);
- ``evidence-changed``: the same with a robot's observations only (``changed-only``:
  whether each answer changed the module's output, and the execution outcomes);
- ``evidence-voi``: the value-of-information selector + QUC-WA, evidence-aware;
- ``hybrid``: HybridQuery (each module's proxy by its gate) + QUC-WA, paper's rules.

All four see the same trials (graphs, faults, expert noise): each world is one unit
of :func:`~modularhil.experiments.cells.play_world`, run by
:func:`~modularhil.pool.run_jobs` like the figures' grids. Results are one row per
(world, method, trial): the cells' columns and ``method``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from typing import Any

from modularhil.experiments.cells import play_world
from modularhil.experiments.grids import BeyondGrid
from modularhil.method import Method
from modularhil.pool import run_jobs

METHODS: dict[str, Method] = {
    "paper": Method("graph", "quc-wa"),
    "evidence": Method("graph", "quc-wa", evidence=True),
    "evidence-changed": Method("graph", "quc-wa", evidence=True, observations="changed-only"),
    "evidence-voi": Method("voi", "quc-wa", evidence=True),
    "hybrid": Method("hybrid", "quc-wa"),
}
"""The compared methods by their short name (the rows' ``method`` column)."""
LABELS = {
    "paper": "GraphQuery + QUC-WA (paper)",
    "evidence": "GraphQuery + QUC-WA, evidence-aware",
    "evidence-changed": "GraphQuery + QUC-WA, evidence-aware, changed-only",
    "evidence-voi": "ValueOfInformation + QUC-WA, evidence-aware",
    "hybrid": "HybridQuery + QUC-WA (paper's rules)",
}


def _rows(cols: list[dict[str, list[Any]]], names: list[str]) -> list[dict[str, Any]]:
    """One world's columns (one block per method, named ``names``, as :func:`play_world`
    returns them) as rows, trial by trial with every method of a trial together."""
    trials = len(cols[0]["trial"])
    return [
        {**{c: v[k] for c, v in col.items()}, "method": names[j]}
        for k in range(trials)
        for j, col in enumerate(cols)
    ]


def run_beyond(
    grid: BeyondGrid,
    trials: int = 100,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    methods: Mapping[str, Method] | None = None,
) -> list[dict[str, Any]]:
    """Rows (the cells' columns plus ``method``) of every method on every world of
    ``grid``; all methods of a world play the same trials. ``methods``: the compared
    methods by short name, default :data:`METHODS` (a subset plays the same trials:
    each method's rows do not depend on the others)."""
    worlds = grid.worlds()
    chosen = dict(METHODS if methods is None else methods)
    if not chosen:
        raise ValueError("run_beyond needs at least one method")
    names = list(chosen)
    encoded = [m.to_dict() for m in chosen.values()]
    results: dict[int, list[dict[str, Any]]] = {}

    def done(i: int, cols: list[dict[str, list[Any]]]) -> None:
        results[i] = _rows(cols, names)
        if progress is not None:
            progress(len(results), len(worlds))

    run_jobs(play_world, [(asdict(w), encoded, trials, seed) for w in worlds], workers, done)
    return [r for i in range(len(worlds)) for r in results[i]]


def compare(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per world: each method's mean Task Cost and Query Cost, and whether the
    evidence-aware loop's Task Cost exceeds the paper's by more than sampling error
    (two standard errors of the paired difference)."""
    by: dict[tuple[Any, ...], dict[str, list[dict[str, Any]]]] = {}
    for r in rows:
        key = (r["structure"], r["expert"], r["c_high"], r["c_low"])
        by.setdefault(key, {}).setdefault(r["method"], []).append(r)
    out = []
    for key, ms in by.items():
        entry: dict[str, Any] = dict(
            zip(("structure", "expert", "c_high", "c_low"), key, strict=True)
        )
        for m, rs in ms.items():
            entry[f"{m}_task_cost"] = sum(r["task_cost"] for r in rs) / len(rs)
            entry[f"{m}_query_cost"] = sum(r["query_cost"] for r in rs) / len(rs)
        paper = sorted(ms["paper"], key=lambda r: r["trial"])
        for m in ("evidence", "evidence-changed", "evidence-voi", "hybrid"):
            if m not in ms:
                continue
            ev = sorted(ms[m], key=lambda r: r["trial"])
            d = [a["task_cost"] - b["task_cost"] for a, b in zip(ev, paper, strict=True)]
            n = len(d)
            mean = sum(d) / n
            var = sum((x - mean) ** 2 for x in d) / (n - 1) if n > 1 else 0.0
            se = math.sqrt(var / n)
            entry[f"{m}_worse"] = mean > 2 * se and mean > 0
        out.append(entry)
    return out
