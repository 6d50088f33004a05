"""Beyond the paper: the planner and the exact optimum beside the paper's method.

On small worlds (N = 8, all-AND, (0.8, 0.3) and (0.7, 0.4), 3 low modules, Q = 0.32,
a sure expert) every trial is played by

- ``paper``: GraphQuery + QUC-WA on the paper's confidences;
- ``evidence``: GraphQuery + QUC-WA, evidence-aware, under the observation model;
- ``rollout``: the rollout planner (task weight 10, its defaults: TopoQuery +
  Query-then-Execute base, 32 sampled worlds, 16 candidates; seeded by ``seed``), the
  planner ``simulate`` plays beyond exact reach, here where the optimum shows its gap;
- ``planner``: the exact planner (task weight 10) on the forward-filtered belief;

and ``optimum`` is the planner's own expected value on each trial's graph (an exact
sum over the graph's fault vectors, so it carries no sampling error of the faults).
Each world is read under both observation models (``answers-reveal-inputs``, what
the synthetic expert reveals; ``changed-only``, what a real robot sees). Rows are
one per (world, observations, method, trial); all methods see the same trials.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

from modularhil.graph import OBSERVATION_MODELS
from modularhil.method import Method
from modularhil.planning import PlannerPolicy, RolloutPolicy
from modularhil.pool import run_jobs
from modularhil.sim.engine import horizon_for, play_trials
from modularhil.sim.episode import LogicTrial
from modularhil.sim.evidence_episode import planner_for
from modularhil.sim.generator import WorldSetting, sample_trial

WORLDS = (
    WorldSetting(8, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 1.0),
    WorldSetting(8, "all-and", 0.7, 0.4, 3, 0.32, 0.0, 1.0),
)
TASK_WEIGHT = 10.0
METHODS = ("paper", "evidence", "rollout", "planner", "optimum")
LABELS = {
    "paper": "GraphQuery + QUC-WA (paper)",
    "evidence": "GraphQuery + QUC-WA, evidence-aware",
    "rollout": "Rollout planner (task weight 10)",
    "planner": f"Planner (task weight {TASK_WEIGHT:g})",
    "optimum": "Exact optimum (expected)",
}
METRICS = ("task_cost", "query_cost", "failed_attempts")


def play_planning_world(
    world: dict[str, Any], observations: str, trials: int, seed: int
) -> list[dict[str, Any]]:
    """Rows of every method on ``trials`` trials of one world under ``observations``."""
    w = WorldSetting(**world)
    horizon = horizon_for(w)
    lts = [LogicTrial(sample_trial(w, seed, k)) for k in range(trials)]
    base = {
        "c_high": w.c_high,
        "c_low": w.c_low,
        "modules": w.modules,
        "observations": observations,
    }
    rows: list[dict[str, Any]] = []

    def add(method: str, k: int, metrics: dict[str, float]) -> None:
        rows.append({**base, "method": method, "trial": k, **{m: metrics[m] for m in METRICS}})

    sel, alg = Method("graph", "quc-wa").build()
    for k, o in enumerate(play_trials(lts, sel, alg, horizon)):
        add("paper", k, o.metrics())
    sel, alg = Method("graph", "quc-wa", evidence=True).build()
    played = play_trials(lts, sel, alg, horizon, evidence=True, observations=observations)
    for k, o in enumerate(played):
        add("evidence", k, o.metrics())
    rollout = RolloutPolicy(TASK_WEIGHT, seed=seed)
    played = play_trials(lts, None, None, horizon, observations=observations, policy=rollout)
    for k, o in enumerate(played):
        add("rollout", k, o.metrics())
    planner = Method("planner", evidence=True, task_weight=TASK_WEIGHT, planner="exact")
    for k, lt in enumerate(lts):
        policy = planner_for(planner)
        assert isinstance(policy, PlannerPolicy)
        (o,) = play_trials([lt], None, None, horizon, observations=observations, policy=policy)
        add("planner", k, o.metrics())
        assert policy.planner is not None
        v = policy.planner.solve()
        add(
            "optimum",
            k,
            {
                "task_cost": v.task_cost,
                "query_cost": v.query_cost,
                "failed_attempts": v.failed_attempts,
            },
        )
    return rows


def run_planning(
    trials: int = 25,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Rows of every method on every small world under both observation models."""
    jobs = [(asdict(w), obs, trials, seed) for w in WORLDS for obs in OBSERVATION_MODELS]
    results: dict[int, list[dict[str, Any]]] = {}

    def done(i: int, rows: list[dict[str, Any]]) -> None:
        results[i] = rows
        if progress is not None:
            progress(len(results), len(jobs))

    run_jobs(play_planning_world, jobs, workers, done)
    return [r for i in range(len(jobs)) for r in results[i]]


def summarise(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (world, observations, method): mean of each metric and the standard error of
    its paired difference to the planner on the same trials."""
    groups: dict[tuple[Any, ...], dict[str, dict[int, dict[str, Any]]]] = {}
    for r in rows:
        key = (r["c_high"], r["c_low"], r["observations"])
        groups.setdefault(key, {}).setdefault(r["method"], {})[int(r["trial"])] = r
    out = []
    for (hi, lo, obs), by in groups.items():
        ref = by["planner"]
        for m in METHODS:
            if m not in by:
                continue
            entry: dict[str, Any] = {"c_high": hi, "c_low": lo, "observations": obs, "method": m}
            for metric in METRICS:
                xs = [by[m][k][metric] for k in sorted(by[m])]
                d = [by[m][k][metric] - ref[k][metric] for k in sorted(by[m])]
                n = len(xs)
                mean_d = sum(d) / n
                var = sum((x - mean_d) ** 2 for x in d) / (n - 1) if n > 1 else 0.0
                entry[metric] = sum(xs) / n
                entry[f"{metric}_diff"] = mean_d
                entry[f"{metric}_se"] = math.sqrt(var / n)
            out.append(entry)
    return out
