"""Playing the trials of one world under several methods (the unit of work).

:func:`play_world` samples each trial once and plays it with every method, so all
methods of a world see the same graphs, faults and expert-noise streams. It takes
and returns plain data, so it runs unchanged in a local process or on a Dask worker.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from typing import Any

from modularhil.method import PLANNER, Method
from modularhil.sim.engine import METRICS, LogicTrial, TrialResult, horizon_for, play_trials
from modularhil.sim.evidence_episode import planner_for
from modularhil.sim.generator import WorldSetting, sample_trial

WORLD_FIELDS = ("modules", "structure", "c_high", "c_low", "low", "query_cost", "beta", "expert")
WORLD_COLUMNS = tuple("nominal_query_cost" if f == "query_cost" else f for f in WORLD_FIELDS)
"""World parameters as columns (Q is ``nominal_query_cost``: ``query_cost`` is the metric)."""
METHOD_COLUMNS = ("selector", "algorithm", "tau", "lam", "eps")
COLUMNS = (*WORLD_COLUMNS, *METHOD_COLUMNS, "seed", "trial", *METRICS, "queries", "executions")


def cell_key(world: WorldSetting, method: Method, trials: int, seed: int) -> str:
    """A stable file name for one cell's results."""
    canon = json.dumps(
        {"world": asdict(world), "method": method.to_dict(), "trials": trials, "seed": seed},
        sort_keys=True,
    )
    return hashlib.sha256(canon.encode()).hexdigest()[:20]


def play_world(
    world: dict[str, Any], methods: list[dict[str, Any]], trials: int, seed: int
) -> list[dict[str, list[Any]]]:
    """Columns (see :data:`COLUMNS`) of every method's trials, in ``methods`` order."""
    w = WorldSetting(**world)
    ms = [Method(**m) for m in methods]
    horizon = horizon_for(w)
    cols: list[dict[str, list[Any]]] = [{c: [] for c in COLUMNS} for _ in ms]
    lts = [LogicTrial(sample_trial(w, seed, k)) for k in range(trials)]
    for m, col in zip(ms, cols, strict=True):
        if m.selector == PLANNER:
            policy = planner_for(m, w, seed=seed)
            outcomes = play_trials(
                lts, None, None, horizon, observations=m.observations, policy=policy
            )
        else:
            sel, alg = m.build()
            outcomes = play_trials(
                lts, sel, alg, horizon, evidence=m.evidence, observations=m.observations
            )
        for k, outcome in enumerate(outcomes):
            for f, c in zip(WORLD_FIELDS, WORLD_COLUMNS, strict=True):
                col[c].append(getattr(w, f))
            for c in METHOD_COLUMNS:
                col[c].append(getattr(m, c))
            col["seed"].append(seed)
            col["trial"].append(k)
            for name, v in TrialResult(k, outcome).metrics().items():
                col[name].append(v)
            col["queries"].append(outcome.queries)
            col["executions"].append(outcome.executions)
    return cols
