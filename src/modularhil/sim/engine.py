"""The fast trial engine of the synthetic study.

One trial is played by a :class:`~modularhil.sim.episode.LogicEpisode` (the
logic-gate world in flat arrays, driven by the same :func:`~modularhil.driver.drive`
as the real-robot loop); :func:`play_trials` plays many trials of one cell with one
method, batched (:mod:`modularhil.sim.batched`) when it can, and :func:`run_trials`
samples and plays a cell. Computation Time is always each trial's own, measured one
episode at a time (:mod:`modularhil.sim.decision_time`), whichever path gives the
other metrics. :class:`LogicTrial`, :class:`LogicEpisode` and
:class:`HistoryWorkload` live in :mod:`modularhil.sim.episode` and are re-exported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from modularhil.driver import METRICS, Outcome, RecoveryPolicy
from modularhil.querying import QueryingAlgorithm
from modularhil.selectors.base import ModuleSelector
from modularhil.sim.batched import run_batch, supports
from modularhil.sim.decision_time import timed_episode, with_own_time
from modularhil.sim.episode import HistoryWorkload, LogicEpisode, LogicTrial
from modularhil.sim.evidence_episode import play_evidence, play_planned
from modularhil.sim.generator import WorldSetting, sample_trial

__all__ = [
    "METRICS",
    "HistoryWorkload",
    "LogicEpisode",
    "LogicTrial",
    "TrialResult",
    "horizon_for",
    "play_trials",
    "run_trials",
]


@dataclass(frozen=True, slots=True)
class TrialResult:
    """One trial's metrics (the paper's five) and how it ended."""

    trial: int
    outcome: Outcome

    def metrics(self) -> dict[str, float]:
        """The paper's five metrics (:meth:`~modularhil.driver.Outcome.metrics`)."""
        return self.outcome.metrics()


def horizon_for(setting: WorldSetting) -> int:
    """T = 2N (N counts the state)."""
    return 2 * setting.modules


def play_trials(
    trials: Sequence[LogicTrial],
    selector: ModuleSelector | None,
    algorithm: QueryingAlgorithm | None,
    horizon: int,
    workload: HistoryWorkload | None = None,
    evidence: bool = False,
    observations: str | None = None,
    policy: RecoveryPolicy | None = None,
) -> list[Outcome]:
    """Outcomes of playing each trial with one method: with the evidence-aware option
    (:func:`modularhil.sim.evidence_episode.play_evidence`) when ``evidence``; else
    batched when the pair has a batched form (:mod:`modularhil.sim.batched`) and costs
    are static; else one episode at a time. Either way each trial's Computation Time is
    its own selector and algorithm time, from playing it alone
    (:func:`~modularhil.sim.decision_time.timed_episode`); the batched path checks that
    this replay played the same episode. ``policy`` (a planner): every decision is
    its own, on the belief :func:`~modularhil.sim.evidence_episode.play_planned`
    gives it (``selector`` and ``algorithm`` unused);
    ``observations``: what an evidence-aware belief reads (default: the graph's)."""
    if policy is not None:
        return [play_planned(lt, policy, horizon, workload, observations) for lt in trials]
    if selector is None or algorithm is None:
        raise ValueError("play_trials needs a selector and an algorithm, or a policy")
    if evidence:
        return [
            play_evidence(lt, selector, algorithm, horizon, workload, observations) for lt in trials
        ]
    if workload is None and supports(selector, algorithm):
        batched = run_batch(trials, selector, algorithm, horizon)
        return [
            with_own_time(b, timed_episode(lt, selector, algorithm, horizon))
            for b, lt in zip(batched, trials, strict=True)
        ]
    return [timed_episode(lt, selector, algorithm, horizon, workload).outcome for lt in trials]


def run_trials(
    setting: WorldSetting,
    selector: ModuleSelector | None,
    algorithm: QueryingAlgorithm | None,
    trials: int | Sequence[int],
    seed: int = 0,
    workload: HistoryWorkload | None = None,
    evidence: bool = False,
    observations: str | None = None,
    policy: RecoveryPolicy | None = None,
) -> dict[str, npt.NDArray[np.float64]]:
    """Play trials (a count, or explicit indices) of one cell; one array per metric
    (``evidence``, ``observations``, ``policy``: as in :func:`play_trials`)."""
    indices = range(trials) if isinstance(trials, int) else trials
    horizon = horizon_for(setting)
    cols: dict[str, list[float]] = {m: [] for m in METRICS}
    lts = [LogicTrial(sample_trial(setting, seed, k)) for k in indices]
    outcomes = play_trials(
        lts, selector, algorithm, horizon, workload, evidence, observations, policy
    )
    for k, outcome in zip(indices, outcomes, strict=True):
        for m, v in TrialResult(k, outcome).metrics().items():
            cols[m].append(v)
    return {m: np.asarray(v, dtype=np.float64) for m, v in cols.items()}
