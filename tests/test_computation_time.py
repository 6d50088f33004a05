"""Computation Time is each trial's own selector and algorithm time (the paper's metric).

The batched engine gives every other metric; each trial's Computation Time comes from
playing it alone (:mod:`modularhil.sim.decision_time`). Nothing here asserts how many
seconds anything takes: only that the times are each trial's own (they differ between
trials, are positive and finite, come from the one-episode timing on both engine
paths), that a trial is charged exactly its own selector and algorithm calls
(counted, not timed), and that the other metrics are those of the batched engine alone.
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import numpy as np
import pandas as pd
import pytest

from modularhil.driver import EndReason, Outcome
from modularhil.experiments.cells import COLUMNS, play_world
from modularhil.experiments.store import summarise
from modularhil.method import Method
from modularhil.sim import engine
from modularhil.sim.batched import run_batch, supports
from modularhil.sim.decision_time import TimedEpisode, timed_episode, with_own_time
from modularhil.sim.engine import METRICS, LogicTrial, TrialResult, horizon_for, play_trials
from modularhil.sim.generator import WorldSetting, sample_trial

PAPER = WorldSetting()
"""The paper's defaults: there every Graph + QUC-WA trial used to get the same time."""
VARIED = WorldSetting(modules=10, structure="and-then-or", c_high=0.8, c_low=0.3, expert=0.8)
"""Confidences that overlap and a noisy expert: trials differ in how many steps they take."""
TRIALS = 40


def lts(world: WorldSetting, n: int = TRIALS, seed: int = 1) -> list[LogicTrial]:
    return [LogicTrial(sample_trial(world, seed, k)) for k in range(n)]


def test_trials_of_one_cell_get_their_own_times() -> None:
    methods = [
        Method("graph", "quc-wa"),
        Method("confidence", "quc"),
        Method("topo", "query-for-all"),
    ]
    cols = play_world(asdict(PAPER), [m.to_dict() for m in methods], TRIALS, 0)
    frame = pd.concat([pd.DataFrame(c) for c in cols], ignore_index=True)
    t = frame["computation_time_s"].to_numpy()
    assert np.isfinite(t).all() and (t > 0).all()
    for col in cols:
        times = col["computation_time_s"]
        assert len(set(times)) > 1, "every trial of the cell got the same time"
    summary = summarise(frame)
    assert (summary["computation_time_s_q1"] < summary["computation_time_s_q3"]).all()


@pytest.mark.parametrize("algorithm", ["quc-wa", "query-then-execute", "execute-first"])
def test_a_trial_is_charged_exactly_its_own_selector_calls(algorithm: str) -> None:
    # These algorithms have no stop rule, so every query follows one accepting decision
    # and every execution one declining one: selector calls = queries + executions.
    sel, alg = Method("graph", algorithm).build()
    calls = {"select": 0}
    select = sel.select

    def counting(view):  # type: ignore[no-untyped-def]
        calls["select"] += 1
        return select(view)

    sel.select = counting  # type: ignore[method-assign]
    trials = lts(VARIED)
    timed = [timed_episode(lt, sel, alg, horizon_for(VARIED)) for lt in trials]
    steps = [t.outcome.queries + t.outcome.executions for t in timed]
    assert len(set(steps)) > 1, "the cell should have trials of different lengths"
    for t, n in zip(timed, steps, strict=True):
        assert t.selector_calls == n
        # one ask per module the selector named, plus one stop check after each answer
        asks = t.algorithm_calls - t.outcome.queries
        assert t.outcome.queries <= asks <= t.selector_calls
    assert calls["select"] == sum(t.selector_calls for t in timed)
    longest = max(range(len(timed)), key=steps.__getitem__)
    shortest = min(range(len(timed)), key=steps.__getitem__)
    assert timed[longest].selector_calls > timed[shortest].selector_calls


def test_a_stop_rule_is_charged_its_own_calls() -> None:
    # QUC asks the algorithm after every answer (one stop call per query).
    sel, alg = Method("confidence", "quc").build()
    for lt in lts(VARIED, 20):
        t = timed_episode(lt, sel, alg, horizon_for(VARIED))
        o = t.outcome
        assert o.queries <= t.selector_calls <= o.queries + o.executions
        assert t.algorithm_calls >= o.queries


@pytest.mark.parametrize(
    ("selector", "algorithm"),
    [("graph", "quc-wa"), ("brute-force", "quc"), ("never", "execute-first")],
)
def test_both_engine_paths_take_time_from_the_one_episode_timing(
    monkeypatch: pytest.MonkeyPatch, selector: str, algorithm: str
) -> None:
    sel, alg = Method(selector, algorithm).build()
    assert supports(sel, alg)
    trials = lts(VARIED, 12)
    real = engine.timed_episode
    stamped: list[float] = []

    def stamp(lt, s, a, horizon, workload=None):  # type: ignore[no-untyped-def]
        t = real(lt, s, a, horizon, workload)
        stamped.append(1.0 + len(stamped))  # a marker no clock would give
        return TimedEpisode(
            replace(t.outcome, computation_time_s=stamped[-1]),
            t.selector_calls,
            t.algorithm_calls,
        )

    monkeypatch.setattr(engine, "timed_episode", stamp)
    batched = play_trials(trials, sel, alg, horizon_for(VARIED))
    assert [o.computation_time_s for o in batched] == stamped
    stamped.clear()
    from modularhil.sim.episode import HistoryWorkload

    one_at_a_time = play_trials(trials, sel, alg, horizon_for(VARIED), HistoryWorkload())
    assert [o.computation_time_s for o in one_at_a_time] == stamped


def test_other_metrics_are_the_batched_engines() -> None:
    """play_world's rows equal those built from the batched engine alone (the engine
    that gave every metric before), Computation Time aside."""
    methods = [Method(s, a) for s in ("graph", "binary-tree") for a in ("quc-wa", "quc")]
    cols = play_world(asdict(VARIED), [m.to_dict() for m in methods], TRIALS, 5)
    trials = lts(VARIED, TRIALS, seed=5)
    for m, col in zip(methods, cols, strict=True):
        assert set(col) == set(COLUMNS)
        sel, alg = m.build()
        alone = run_batch(trials, sel, alg, horizon_for(VARIED))
        assert all(math.isnan(o.computation_time_s) for o in alone)  # it does not time
        for k, o in enumerate(alone):
            for name, v in TrialResult(k, o).metrics().items():
                if name != "computation_time_s":
                    assert col[name][k] == pytest.approx(v, rel=1e-12, abs=1e-12), (m, k, name)
            assert (col["queries"][k], col["executions"][k]) == (o.queries, o.executions)
    assert set(METRICS) <= set(COLUMNS)


def test_engines_that_disagree_are_refused() -> None:
    base = Outcome(True, EndReason.SUCCESS, 3, 1, 0, 0.96, math.nan, 4)
    timed = TimedEpisode(replace(base, computation_time_s=2e-5), 4, 3)
    assert with_own_time(base, timed).computation_time_s == 2e-5
    other = TimedEpisode(replace(base, queries=4, timesteps=5, computation_time_s=2e-5), 5, 4)
    with pytest.raises(RuntimeError, match="disagree"):
        with_own_time(base, other)
    costly = TimedEpisode(replace(base, query_cost=1.2, computation_time_s=2e-5), 4, 3)
    with pytest.raises(RuntimeError, match="disagree"):
        with_own_time(base, costly)
