"""The fast trial engine of the synthetic study.

:class:`LogicEpisode` is the logic-gate world of :mod:`modularhil.sim.logic_world`
kept in flat arrays and lists instead of callables and events, driven by the same
:func:`~modularhil.driver.drive` as the real-robot loop, so its metrics equal those
of :class:`~modularhil.recovery.RecoveryLoop` on the same trial (the tests check
this) at a fraction of the cost. :func:`run_trials` plays many trials of one cell.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from modularhil.driver import Outcome, drive
from modularhil.querying import QueryingAlgorithm
from modularhil.selectors.base import ModuleSelector
from modularhil.sim.generator import Trial, WorldSetting, sample_trial
from modularhil.view import SelectionView

METRICS = ("task_cost", "query_cost", "failed_attempts", "computation_time_s", "total_timesteps")
"""The paper's five per-trial metrics, by their JSON/column names."""


class LogicTrial:
    """The static part of a trial in flat lists and arrays (built once, played often)."""

    def __init__(self, trial: Trial) -> None:
        g = trial.graph
        n = len(g.order)
        self.trial = trial
        self.n = n
        self.names = g.order
        self.parents = [g.parent_indices(i) for i in range(n)]
        self.state_fed = [g.takes_state(i) for i in range(n)]
        self.is_and_list = g.is_and.tolist()
        self.is_and = g.is_and
        self.correct = trial.correct.tolist()
        self.prior = g.prior_confidence
        self.expert = g.expert_confidences
        self.expert_list = self.expert.tolist()
        self.cost = g.costs()
        self.graph = g
        # Every module's output before any answer (the same for every method).
        self.initial = list(g.evaluate_gates(trial.correct).values())


class LogicEpisode:
    """One play of a trial in the logic-gate world (an :class:`~modularhil.driver.EpisodeWorld`)."""

    def __init__(self, trial: Trial | LogicTrial, workload: HistoryWorkload | None = None) -> None:
        lt = trial if isinstance(trial, LogicTrial) else LogicTrial(trial)
        self.workload = workload
        self.query_times: list[int] = []
        self.names = lt.names
        self.parents = lt.parents
        self.state_fed = lt.state_fed
        self.is_and_list = lt.is_and_list
        self.is_and = lt.is_and
        self.correct = lt.correct
        self.prior = lt.prior
        self.expert = lt.expert
        self.expert_list = lt.expert_list
        self.cost = lt.cost
        self.desc = lt.graph.descendant_indices
        self.noise = lt.trial.noise()
        n = lt.n
        self.conf = self.prior.copy()
        self.asked = np.zeros(n, dtype=bool)
        self.answer: list[bool | None] = [None] * n
        self.out = list(lt.initial)
        self.t = 0
        # One view for the whole episode: its arrays are this episode's own, updated in
        # place by query(); only t changes between other steps.
        self._view = SelectionView(
            self.names, self.conf, self.cost, self.is_and, self.asked, self.expert, 0
        )

    def _gate(self, i: int) -> bool:
        out = self.out
        if self.is_and_list[i]:
            return all(out[p] for p in self.parents[i])  # the state input is True
        return self.state_fed[i] or any(out[p] for p in self.parents[i])

    def _recompute(self, indices: Sequence[int] | range) -> None:
        for i in indices:
            a = self.answer[i]
            self.out[i] = a if a is not None else (self.correct[i] and self._gate(i))

    def view(self) -> SelectionView:
        self._view.t = self.t
        if self.workload is not None:
            self._view.cost = self.cost * self.workload.multiplier(self.t, self.query_times)
        return self._view

    def query(self, module: int, cost: float, compute_s: float) -> None:
        self.query_times.append(self.t)
        truth = self._gate(module)
        if self.noise.random() >= self.expert_list[module]:
            truth = not truth
        self.answer[module] = truth
        self.asked[module] = True
        self.conf[module] = self.expert[module]
        below = self.desc(module)
        for d in below:
            if self.asked[d]:
                self.asked[d] = False
                self.answer[d] = None
                self.conf[d] = self.prior[d]
        self._recompute([module, *below])
        self.t += 1

    def execute(self, compute_s: float) -> bool:
        self.t += 1
        return self.out[-1] is True  # the action module is last in topological order


class HistoryWorkload:
    """Time-varying query costs for the synthetic world: q_i(t) = q_i * m(t, history).

    m is a :class:`~modularhil.workload.HistoryAwareWorkload` with intercept 1 and
    weight ``scale`` on the recency sum sum_k exp(-(t - t_k) / tau) over earlier
    queries: every query raises the cost of the next ones, and the effect fades.
    """

    def __init__(self, scale: float = 0.5, tau: float = 3.0) -> None:
        from modularhil.workload import HistoryAwareWorkload, QueryType

        self.scale, self.tau = float(scale), float(tau)
        self._model = HistoryAwareWorkload({"intercept": 1.0, "recent": self.scale}, self.tau)
        self._type = QueryType()

    def multiplier(self, t: int, query_times: Sequence[int]) -> float:
        from modularhil.workload import TimedQuery

        return self._model.predict(self._type, t, [TimedQuery(self._type, k) for k in query_times])


@dataclass(frozen=True, slots=True)
class TrialResult:
    """One trial's metrics (the paper's five) and how it ended."""

    trial: int
    outcome: Outcome

    def metrics(self) -> dict[str, float]:
        o = self.outcome
        return {
            "task_cost": 0.0 if o.success else 1.0,
            "query_cost": o.query_cost,
            "failed_attempts": float(o.failed_attempts),
            "computation_time_s": o.computation_time_s,
            "total_timesteps": float(o.queries + o.executions),
        }


def horizon_for(setting: WorldSetting) -> int:
    """T = 2N (N counts the state)."""
    return 2 * setting.modules


def play_trials(
    trials: Sequence[LogicTrial],
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
    workload: HistoryWorkload | None = None,
    evidence: bool = False,
) -> list[Outcome]:
    """Outcomes of playing each trial with one method: with the evidence-aware option
    (:func:`modularhil.sim.evidence_episode.play_evidence`) when ``evidence``; else
    batched when the pair has a batched form (:mod:`modularhil.sim.batched`) and costs
    are static; else one episode at a time."""
    from modularhil.sim.batched import run_batch, supports

    if evidence:
        from modularhil.sim.evidence_episode import play_evidence

        return [play_evidence(lt, selector, algorithm, horizon, workload) for lt in trials]
    if workload is None and supports(selector, algorithm):
        return run_batch(trials, selector, algorithm, horizon)
    return [drive(LogicEpisode(lt, workload), selector, algorithm, horizon) for lt in trials]


def run_trials(
    setting: WorldSetting,
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    trials: int | Sequence[int],
    seed: int = 0,
    workload: HistoryWorkload | None = None,
    evidence: bool = False,
) -> dict[str, npt.NDArray[np.float64]]:
    """Play trials (a count, or explicit indices) of one cell; one array per metric
    (``evidence``: with the evidence-aware option, as in :func:`play_trials`)."""
    indices = range(trials) if isinstance(trials, int) else trials
    horizon = horizon_for(setting)
    cols: dict[str, list[float]] = {m: [] for m in METRICS}
    lts = [LogicTrial(sample_trial(setting, seed, k)) for k in indices]
    outcomes = play_trials(lts, selector, algorithm, horizon, workload, evidence)
    for k, outcome in zip(indices, outcomes, strict=True):
        for m, v in TrialResult(k, outcome).metrics().items():
            cols[m].append(v)
    return {m: np.asarray(v, dtype=np.float64) for m, v in cols.items()}
