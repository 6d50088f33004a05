"""The rollout planner: its world simulator plays exactly what ``drive`` plays, it never
does worse than its base (policy improvement, checked by exact sums over fault vectors
on tiny graphs), it is seeded, and ``simulate --selector planner`` runs it at large N.
Its shortcuts (the base's closed form, every candidate played at once, branch and
bound) give exactly the reference path's sums and decisions."""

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
    TIE_MARGIN,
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
        # prune=False: every value exact, "execute now"'s too when it is not the base's
        policy = RolloutPolicy(1.0, samples=6000, seed=k, horizon=ep.t + 1, prune=False)
        d = policy.decide(RoundState(0, 2), ep.view())
        assert not any(d.pruned)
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
    assert exact.exit_code == 0, exact.output
    setting = json.loads(exact.output)["setting"]
    assert setting["planner"] == "exact" and setting["attempt_weight"] == 1.0
    paper = runner.invoke(app, ["simulate", "--trials", "2", "--attempt-weight", "1"])
    assert paper.exit_code != 0 and "--selector planner only" in paper.output


def query_times(rng: np.random.Generator, t: int) -> tuple[int, ...]:
    """Some earlier timesteps, in order, as the query times of a start at ``t``."""
    return tuple(int(x) for x in np.flatnonzero(rng.random(t) < 0.5))


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 14),
    structure=st.sampled_from(STRUCTURES),
    asked_bits=st.integers(0, 2**13 - 1),
    t=st.integers(0, 40),
    executions=st.integers(0, 4),
    round_queries=st.integers(0, 3),
    cap=st.sampled_from([None, 1, 2, 3, 6]),
    workload=st.booleans(),
    first=st.integers(-1, 12),
)
def test_the_closed_form_base_is_the_generic_one(
    seed, n, structure, asked_bits, t, executions, round_queries, cap, workload, first
) -> None:
    """TopoQuery + Query-then-Execute in closed form (``BaseActions.topo_qte``) yields
    exactly the actions and costs of the real selector and algorithm, from any start:
    any answered modules, time, executions, queries this round, cap and workload."""
    setting = WorldSetting(n, structure, 0.8, 0.3, min(3, n - 1), 0.32, 0.3, 0.8)
    lt = LogicTrial(sample_trial(setting, seed, 0))
    horizon = horizon_for(setting)
    t %= horizon
    asked = np.array([(asked_bits >> i) & 1 for i in range(lt.n)], dtype=bool)
    qt = query_times(np.random.default_rng(seed), t) if workload else ()
    start = RolloutStart(asked, t, qt, executions, round_queries)
    model = GraphModel.of(lt.graph, lt.prior, lt.expert)
    schedule = HistoryWorkload() if workload else None
    gen = BaseActions(model, base_policy("topo-qte"), lt.cost, horizon, cap, schedule)
    assert gen.closed_form
    assert not BaseActions(model, base_policy("graph-quc-wa"), lt.cost, horizon).closed_form
    action = None if first < 0 else first % lt.n
    fast = list(gen.topo_qte(start, action))
    assert fast == list(gen.actions(start, action))
    assert fast and fast[0][0] == (-1 if action is None else action)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(3, 12),
    structure=st.sampled_from(STRUCTURES),
    expert=st.sampled_from([1.0, 0.8, 0.5]),
    k=st.integers(1, 40),
    t=st.integers(0, 20),
    cap=st.sampled_from([None, 1, 3]),
    workload=st.booleans(),
    firsts=st.lists(st.integers(-1, 11), min_size=1, max_size=6),
    base_at=st.integers(0, 5),
    attempt_weight=st.sampled_from([0.0, 0.5]),
)
def test_every_engine_sums_what_play_sums(
    seed, n, structure, expert, k, t, cap, workload, firsts, base_at, attempt_weight
) -> None:
    """Random worlds, answers in effect (any value per world, as under changed-only) and
    expert errors: playing every candidate at once (``play_many``, and the closed form's
    cohorts ``play_topo_qte``) gives each one exactly the totals ``play`` gives it alone;
    bounded by the base's value, a candidate is either played out or abandoned with a
    partial value between that bound and its full value."""
    setting = WorldSetting(n, structure, 0.8, 0.3, 3, 0.32, 0.3, expert)
    lt = LogicTrial(sample_trial(setting, seed, 0))
    horizon = horizon_for(setting)
    t %= horizon
    rng = np.random.default_rng(seed)
    notz = bool_to_rows(rng.random((lt.n, k)) < lt.prior[:, None])
    asked = rng.random(lt.n) < 0.3
    cache = {int(m): int(rng.integers(1 << k)) for m in np.flatnonzero(asked)}
    flips = noise_flips(lt.expert, rng.random((k, horizon - t)))
    model = GraphModel.of(lt.graph, lt.prior, lt.expert)
    worlds = WorldBits(model, notz, cache, flips, k)
    schedule = HistoryWorkload() if workload else None
    start = RolloutStart(asked, t, query_times(rng, t) if workload else ())
    cands = [None if f < 0 else f % lt.n for f in firsts]
    b, weight = base_at % len(cands), 10.0
    for base in BASES:
        gen = BaseActions(model, base_policy(base), lt.cost, horizon, cap, schedule)
        ref = [worlds.play(gen.actions(start, c)) for c in cands]
        bound = ref[b].value(weight, attempt_weight) - TIE_MARGIN
        for engine in ("many", "cohorts") if gen.closed_form else ("many",):

            def play(gen: BaseActions = gen, engine: str = engine, **kw) -> list:
                if engine == "cohorts":
                    return worlds.play_topo_qte(gen, start, cands, **kw)
                return worlds.play_many([gen.actions(start, c) for c in cands], **kw)

            assert play() == ref
            got = play(base=b, task_weight=weight, attempt_weight=attempt_weight)
            assert got[b] == ref[b]
            for g, r in zip(got, ref, strict=True):
                if g.complete:
                    assert g == r
                else:
                    low, full = g.value(weight, attempt_weight), r.value(weight, attempt_weight)
                    assert bound <= low <= full


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(3, 11),
    structure=st.sampled_from(STRUCTURES),
    expert=st.sampled_from([1.0, 0.8]),
    base=st.sampled_from(BASES),
    prefix=st.integers(0, 8),
    workload=st.booleans(),
    cap=st.sampled_from([None, 2]),
    attempt_weight=st.sampled_from([0.0, 0.5]),
    samples=st.sampled_from([4, 16, 32]),
    candidates=st.sampled_from([0, 2, 16]),
    mode=st.sampled_from([(True, True), (True, False), (False, True)]),
    changed_only=st.booleans(),
)
def test_the_shortcuts_decide_what_the_reference_decides(
    seed,
    n,
    structure,
    expert,
    base,
    prefix,
    workload,
    cap,
    attempt_weight,
    samples,
    candidates,
    mode,
    changed_only,
) -> None:
    """From random mid-episode states, the fast and pruned paths choose exactly what the
    reference (``fast=False, prune=False``: the generic base, one candidate at a time,
    every one played out) chooses; every value is the same, except that an abandoned
    candidate holds a lower bound already at least the chosen value less the margin."""
    setting = WorldSetting(n, structure, 0.8, 0.3, 3, 0.32, 0.3, expert)
    lt = LogicTrial(sample_trial(setting, seed, 0))
    horizon = horizon_for(setting)
    schedule = HistoryWorkload() if workload else None
    obs = "changed-only" if changed_only else None
    ep = EvidenceEpisode(lt, schedule, observations=obs)
    rng = np.random.default_rng(seed)
    executions = round_queries = 0
    for _ in range(prefix):
        if ep.t >= horizon - 1:
            break
        if rng.random() < 0.2:
            if ep.execute(0.0):
                return  # the episode is over: no decision left
            executions += 1
            round_queries = 0
        else:
            m = int(rng.integers(lt.n))
            ep.query(m, float(ep.view().cost[m]), 0.0)
            round_queries += 1
    view, state = ep.view(), RoundState(executions, round_queries)
    kw = {
        "base": base,
        "samples": samples,
        "candidates": candidates,
        "seed": seed,
        "horizon": horizon,
        "max_executions": cap,
        "workload": schedule,
        "attempt_weight": attempt_weight,
    }
    ref = RolloutPolicy(10.0, fast=False, prune=False, **kw).decide(state, view)
    fast, prune = mode
    got = RolloutPolicy(10.0, fast=fast, prune=prune, **kw).decide(state, view)
    assert not any(ref.pruned)
    assert (got.candidates, got.base, got.chosen) == (ref.candidates, ref.base, ref.chosen)
    assert (got.base_value, got.chosen_value) == (ref.base_value, ref.chosen_value)
    for v, r, pruned in zip(got.values, ref.values, got.pruned, strict=True):
        if pruned:
            assert got.chosen_value - TIE_MARGIN <= v <= r
        else:
            assert v == r


@pytest.mark.parametrize("fast", [True, False])
def test_pruning_abandons_candidates_and_keeps_every_decision(fast: bool) -> None:
    """Whole episodes where branch and bound abandons many candidates (a sure expert,
    small graphs): every decision is the reference's."""
    setting = WorldSetting(8, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 1.0)
    horizon = horizon_for(setting)
    seen = {"decisions": 0, "pruned": 0}

    class Both:
        """Decides with ``policy``, checking each decision against ``ref``'s."""

        def __init__(self, policy: RolloutPolicy, ref: RolloutPolicy) -> None:
            self.policy, self.ref = policy, ref

        def next_query(self, state: RoundState, view: SelectionView) -> int | None:
            d, r = self.policy.decide(state, view), self.ref.decide(state, view)
            assert (d.chosen, d.chosen_value) == (r.chosen, r.chosen_value)
            seen["pruned"] += sum(d.pruned)
            seen["decisions"] += 1
            return d.chosen

        def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
            return False

    for k in range(3):
        lt = LogicTrial(sample_trial(setting, 2, k))
        ref = RolloutPolicy(10.0, samples=16, seed=1, fast=False, prune=False)
        both = Both(RolloutPolicy(10.0, samples=16, seed=1, fast=fast), ref)
        o = drive_policy(EvidenceEpisode(lt), both, horizon)
        assert o.timesteps == o.queries + o.executions
    decisions, pruned = seen["decisions"], seen["pruned"]
    assert decisions >= 10 and pruned >= decisions  # more than one abandoned per decision
