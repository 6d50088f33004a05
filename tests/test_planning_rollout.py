"""The rollout planner: its world simulator plays exactly what ``drive`` plays, it never
does worse than its base (policy improvement, checked by exact sums over fault vectors
on tiny graphs), it is seeded, and ``simulate --selector planner`` runs it at large N."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from modularhil.belief.evidence import bool_to_rows
from modularhil.cli import app
from modularhil.driver import drive_policy
from modularhil.method import Method
from modularhil.planning import PlannerPolicy, RolloutPolicy
from modularhil.planning.rollout import (
    BASES,
    BaseActions,
    GraphModel,
    RolloutStart,
    WorldBits,
    base_policy,
    noise_flips,
)
from modularhil.querying import RoundState
from modularhil.sim.engine import horizon_for
from modularhil.sim.enumerated import expected_metrics
from modularhil.sim.episode import HistoryWorkload, LogicEpisode, LogicTrial
from modularhil.sim.evidence_episode import EvidenceEpisode, planner_for, play_planned
from modularhil.sim.generator import STRUCTURES, WorldSetting, sample_trial
from modularhil.view import SelectionView

runner = CliRunner()


class FirstThen:
    """One given first action (None: execute), then the base policy, as a driver plays it."""

    def __init__(self, first: int | None, base: str) -> None:
        self.first: int | None = first
        self.pending = True
        self.base = base_policy(base)

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        if self.pending:
            self.pending = False
            return self.first
        return self.base.next_query(state, view)

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return self.base.stop_after_query(state, view)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(3, 12),
    structure=st.sampled_from(STRUCTURES),
    expert=st.sampled_from([1.0, 0.8, 0.5]),
    base=st.sampled_from(BASES),
    prefix=st.integers(0, 8),
    workload=st.booleans(),
    cap=st.sampled_from([None, 1, 2, 4]),
    first=st.integers(-1, 11),
)
def test_the_simulator_plays_what_drive_plays(
    seed, n, structure, expert, base, prefix, workload, cap, first
) -> None:
    """From any state an episode reached (random prefix of queries and executions),
    one first action and then the base give the same metrics in the bit simulator as
    in ``drive_policy`` on the same world and expert-noise stream."""
    setting = WorldSetting(n, structure, 0.8, 0.3, 3, 0.32, 0.3, expert)
    lt = LogicTrial(sample_trial(setting, seed, 0))
    horizon = horizon_for(setting)
    schedule = HistoryWorkload() if workload else None
    ep = LogicEpisode(lt, schedule)
    rng = np.random.default_rng(seed)
    for _ in range(prefix):
        if ep.t >= horizon - 1:
            break
        if rng.random() < 0.3:
            if ep.execute(0.0):
                return  # the episode is over: nothing left to continue
        else:
            m = int(rng.integers(lt.n))
            ep.query(m, float(ep.view().cost[m]), 0.0)
    start = RolloutStart(ep.asked.copy(), ep.t, tuple(ep.query_times))
    noise = copy.deepcopy(ep.noise).random(horizon)[None, :]
    model = GraphModel.of(lt.graph, lt.prior, lt.expert)
    gen = BaseActions(model, base_policy(base), lt.cost, horizon, cap, schedule)
    cache = {m: int(v) for m, v in ep.answers().items()}
    worlds = WorldBits(
        model, bool_to_rows(lt.trial.correct[:, None]), cache, noise_flips(lt.expert, noise), 1
    )
    action = None if first < 0 else first % lt.n
    tot = worlds.play(gen.actions(start, action))
    o = drive_policy(ep, FirstThen(action, base), horizon, cap)
    assert tot.query_cost == pytest.approx(o.query_cost, abs=1e-9)
    assert tot.failures == (0 if o.success else 1)
    assert tot.failed_attempts == o.failed_attempts
    assert tot.timesteps == o.queries + o.executions


def test_the_base_choice_is_what_the_base_does() -> None:
    setting = WorldSetting(10, "all-and", 0.8, 0.3)
    lt = LogicTrial(sample_trial(setting, 3, 0))
    model = GraphModel.of(lt.graph, lt.prior, lt.expert)
    for base in BASES:
        gen = BaseActions(model, base_policy(base), lt.cost, 20)
        start = RolloutStart(np.zeros(lt.n, dtype=bool), 0)
        ep = LogicEpisode(lt)
        assert gen.choice(start) == base_policy(base).next_query(RoundState(0, 0), ep.view())


def objective(metrics: dict[str, float], weight: float) -> float:
    return metrics["query_cost"] + weight * metrics["task_cost"]


@pytest.mark.parametrize("base", BASES)
@pytest.mark.parametrize(("n", "expert"), [(3, 1.0), (4, 1.0), (5, 1.0), (4, 0.8)])
def test_rollout_never_worse_than_its_base(base: str, n: int, expert: float) -> None:
    """Exact expectations over every fault vector (tiny graphs, exact belief): the
    rollout's Query Cost + w x Task Cost is at most the base's (within the sampling
    error of K = 512 worlds per decision), and every decision's chosen value is at most
    the base's on the same samples."""
    weight = 10.0
    setting = WorldSetting(n, "all-and", 0.7, 0.4, 3, 0.32, 0.0, expert)
    horizon = horizon_for(setting)
    draws = 1 if expert == 1.0 else 3
    for k in range(3):
        g = sample_trial(setting, 11, k).graph
        policy = RolloutPolicy(weight, base=base, samples=512, seed=k)
        chosen: list[tuple[float, float]] = []

        def play(lt: LogicTrial, policy: RolloutPolicy = policy, seen: list = chosen):
            ep = EvidenceEpisode(lt)

            class Watch:
                def next_query(self, state, view):
                    m = policy.next_query(state, view)
                    assert policy.last is not None
                    seen.append((policy.last.chosen_value, policy.last.base_value))
                    return m

                def stop_after_query(self, state, view):
                    return False

            return drive_policy(ep, Watch(), horizon)

        got = objective(expected_metrics(g, play, noise_draws=draws), weight)
        ref = objective(
            expected_metrics(
                g,
                lambda lt: drive_policy(LogicEpisode(lt), base_policy(base), horizon),
                noise_draws=draws,
            ),
            weight,
        )
        assert chosen and all(c <= b + 1e-12 for c, b in chosen)
        assert got <= ref + 0.05 + 0.02 * ref, (k, got, ref)


def played(seed: int, trials: range, setting: WorldSetting) -> list[tuple[bool, float, int]]:
    policy = RolloutPolicy(10.0, samples=16, seed=seed)
    out = []
    for k in trials:
        o = play_planned(LogicTrial(sample_trial(setting, 5, k)), policy, horizon_for(setting))
        out.append((o.success, o.query_cost, o.failed_attempts))
    return out


def test_same_seed_same_decisions_whatever_ran_before() -> None:
    setting = WorldSetting(16, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 0.8)
    a = played(1, range(4), setting)
    b = played(1, range(4), setting)
    c = played(1, range(3, 4), setting)  # trial 3 alone, not after trials 0-2
    assert a == b
    assert c == a[3:]
    other = played(2, range(4), setting)
    for success, qc, fa in other:  # another seed: still a valid episode
        assert qc >= 0 and 0 <= fa <= horizon_for(setting)
        assert isinstance(success, bool)


def test_the_rollout_foresees_a_workload() -> None:
    setting = WorldSetting(12, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 0.8)
    lt = LogicTrial(sample_trial(setting, 1, 0))
    schedule = HistoryWorkload()
    policy = RolloutPolicy(10.0, samples=16, workload=schedule)
    o = play_planned(lt, policy, horizon_for(setting), workload=schedule)
    assert o.queries > 0 and o.query_cost > 0.32 * o.queries  # costs rose with the history
    with pytest.raises(ValueError, match="workload"):
        play_planned(lt, RolloutPolicy(10.0, samples=4, workload=schedule), 24)


def test_planner_for_keeps_exact_where_tractable() -> None:
    m = Method("planner", evidence=True, task_weight=5.0)
    assert isinstance(planner_for(m), PlannerPolicy)
    assert isinstance(planner_for(m, WorldSetting(10, "all-and", 0.7, 0.4)), PlannerPolicy)
    big = planner_for(m, WorldSetting(12, "all-and", 0.7, 0.4), samples=8)
    assert isinstance(big, RolloutPolicy) and big.samples == 8 and big.task_weight == 5.0
    noisy = WorldSetting(7, "all-and", 0.7, 0.4, 3, 0.32, 0.0, 0.8)
    assert isinstance(planner_for(m, noisy), RolloutPolicy)


def test_cli_runs_the_rollout_at_n25() -> None:
    r = runner.invoke(
        app,
        [
            "simulate",
            "--evidence",
            "--selector",
            "planner",
            "--modules",
            "25",
            "--confidences",
            "0.8,0.3",
            "--expert",
            "0.8",
            "--trials",
            "2",
            "--rollout-samples",
            "8",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["setting"]["planner"] == "rollout"
    assert out["setting"]["rollout"]["samples"] == 8
    assert out["setting"]["rollout"]["base"] == "topo-qte"
    assert 0.0 <= out["metrics"]["task_cost"]["mean"] <= 1.0
    small = runner.invoke(
        app,
        [
            "simulate",
            "--evidence",
            "--selector",
            "planner",
            "--modules",
            "5",
            "--trials",
            "2",
            "--json",
        ],
    )
    assert json.loads(small.output)["setting"]["planner"] == "exact"


def test_changed_only_samples_the_latent_answer_values() -> None:
    """Under changed-only an answer's value is latent; the belief keeps it per world and
    the sampled worlds carry it: with one step left, "execute now" fails in a share of
    the worlds equal to the belief's P(failure), answers in effect included (no refusal)."""
    setting = WorldSetting(6, "all-and", 0.7, 0.4, 3, 0.32, 0.0, 0.8)
    checked = 0
    for k in range(6):
        lt = LogicTrial(sample_trial(setting, 4, k))
        ep = EvidenceEpisode(lt, observations="changed-only")
        for m in (0, lt.n - 1):
            ep.query(m, 0.32, 0.0)
        p_fail = 1.0 - ep.success_now()
        if not 0.05 < p_fail < 0.95:
            continue
        policy = RolloutPolicy(1.0, samples=6000, seed=k, horizon=ep.t + 1)
        d = policy.decide(RoundState(0, 2), ep.view())
        assert d.values[d.candidates.index(None)] == pytest.approx(p_fail, abs=0.03)
        checked += 1
    assert checked >= 2
    lt = LogicTrial(sample_trial(WorldSetting(10, "all-and", 0.7, 0.4), 2, 0))
    o = play_planned(lt, RolloutPolicy(10.0, samples=32), 20, observations="changed-only")
    assert o.queries + o.executions == o.timesteps


def test_a_view_without_a_sampleable_belief_is_refused() -> None:
    view = SelectionView.create([0.5, 0.5], [0.3, 0.3])
    with pytest.raises(ValueError, match="answers-reveal-inputs"):
        RolloutPolicy().next_query(RoundState(0, 0), view)
    with pytest.raises(ValueError, match="rollout base"):
        RolloutPolicy(base="nope")


def test_a_price_on_failed_attempts_enters_the_value_and_the_cli() -> None:
    from modularhil.planning.rollout import RolloutTotals

    tot = RolloutTotals(worlds=4, query_cost=2.0, failures=1, failed_attempts=6, timesteps=20)
    assert tot.value(10.0) == pytest.approx((2.0 + 10.0) / 4)
    assert tot.value(10.0, 0.5) == pytest.approx((2.0 + 10.0 + 3.0) / 4)
    with pytest.raises(ValueError, match="attempt_weight"):
        RolloutPolicy(attempt_weight=-1.0)
    base = ["simulate", "--evidence", "--selector", "planner", "--trials", "2", "--json"]
    big = ["--modules", "25", "--confidences", "0.8,0.3", "--expert", "0.8"]
    r = runner.invoke(app, [*base, *big, "--rollout-samples", "8", "--attempt-weight", "1"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["setting"]["rollout"]["attempt_weight"] == 1.0
    exact = runner.invoke(app, [*base, "--modules", "5", "--attempt-weight", "1"])
    assert exact.exit_code != 0 and "rollout planner only" in exact.output
