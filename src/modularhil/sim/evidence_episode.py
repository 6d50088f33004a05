"""The evidence-aware option in the synthetic world (beyond the paper).

A :class:`~modularhil.sim.episode.LogicEpisode` wrapped in the one evidence-aware
adapter, :class:`~modularhil.evidence_aware.EvidenceAware`, so its selectors and
querying algorithms see *posterior* confidences: a belief over which modules are faulty
(:mod:`modularhil.belief`) is updated with what a robot observes -- whether each
answer differed from the module's own output, each execution's outcome, and, under
the ``answers-reveal-inputs`` observation model the synthetic generator declares,
each answer's value read through the gates (under ``changed-only`` the value stays a
latent quantity of each world, :class:`~modularhil.belief.filtered.FilteredBelief`;
docs/semantics.md#observation-models) -- never with the hidden fault vector.

Answers whose validity depends on upstream modules now believed faulty are
discounted: an answered module's confidence in the view is the posterior
probability that its answer is right for the task, so an answer given over a faulty
upstream module (reason 2 of the issue) no longer looks trustworthy, and the
selectors turn to the upstream module; once that is answered, the existing
invalidation returns the downstream module to its own output, to be asked again.
With the option off, nothing here runs and the paper's behaviour is unchanged.
"""

from __future__ import annotations

from modularhil.belief import ExactBelief, SampledBelief
from modularhil.belief.filtered import FilteredBelief
from modularhil.driver import Outcome, RecoveryPolicy, drive, drive_policy
from modularhil.evidence_aware import EvidenceAware
from modularhil.method import Method
from modularhil.planning import PlannerPolicy, RolloutPolicy
from modularhil.planning.rollout import ROLLOUT_CANDIDATES, ROLLOUT_SAMPLES
from modularhil.querying import KnownFailureGuard, QueryingAlgorithm
from modularhil.selectors.base import ModuleSelector
from modularhil.sim.episode import HistoryWorkload, LogicEpisode, LogicTrial
from modularhil.sim.generator import WorldSetting

__all__ = [
    "EvidenceEpisode",
    "KnownFailureGuard",
    "gate_belief",
    "planner_for",
    "play_evidence",
    "play_planned",
]

EXACT_UP_TO = 14
"""Enumerate fault vectors while at most this many modules are uncertain."""

PLAN_EXACTLY_UP_TO = {True: 10, False: 5}
"""The exact planner's reach in uncertain modules, by whether the expert is sure
(N = 10 with a sure expert: 2-8 s per graph, the issue's range for exact planning;
N = 6 with c_expert 0.8: 10-13 s); beyond, :func:`planner_for` picks the rollout."""

PRICED_PLAN_EXACTLY_UP_TO = {True: 6, False: 5}
"""The same with a price on failed attempts: every belief is then solved with the time
in its key (a sure expert at N = 7: about 2.6 s per graph against 0.02 s unpriced;
N = 8: 15 s)."""


def gate_belief(
    trial: LogicTrial,
    particles: int = 2048,
    seed: int = 0,
    observations: str | None = None,
    filtered: bool = False,
) -> ExactBelief | SampledBelief | FilteredBelief:
    """The belief for a logic-gate trial under ``observations`` (default: the graph's,
    ``answers-reveal-inputs`` for the synthetic expert).

    Answers that reveal their inputs: exact while few modules are uncertain,
    particles beyond (``seed`` seeds the particles). Changed-only, or ``filtered``
    (what the planner reads): the forward-filtered exact belief, which keeps each
    answer's value as a latent quantity of every world, up to :data:`EXACT_UP_TO`
    uncertain modules (ValueError beyond: no particle form of it exists yet).
    """
    obs = trial.graph.observations if observations is None else observations
    uncertain = int(((trial.prior > 0.0) & (trial.prior < 1.0)).sum())
    if obs == "changed-only" or filtered:
        if uncertain > EXACT_UP_TO:
            raise ValueError(
                f"the {obs} belief is exact only: {uncertain} uncertain modules is above "
                f"{EXACT_UP_TO} (use answers-reveal-inputs, whose belief has particles)"
            )
        return FilteredBelief(trial.graph, trial.prior, trial.expert, obs)
    if uncertain <= EXACT_UP_TO:
        return ExactBelief(trial.graph, trial.prior, trial.expert)
    return SampledBelief(trial.graph, trial.prior, trial.expert, particles, seed)


class EvidenceEpisode(EvidenceAware):
    """A logic-gate episode seen through its belief: the episode tells the belief
    what it observes, the selectors see the posterior
    (:class:`~modularhil.evidence_aware.EvidenceAware`)."""

    belief: ExactBelief | SampledBelief | FilteredBelief

    def __init__(
        self,
        trial: LogicTrial,
        workload: HistoryWorkload | None = None,
        particles: int = 2048,
        seed: int = 0,
        observations: str | None = None,
        filtered: bool = False,
    ) -> None:
        belief = gate_belief(trial, particles, seed, observations, filtered)
        super().__init__(LogicEpisode(trial, workload, observer=belief.observe), belief)


def play_evidence(
    trial: LogicTrial,
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
    workload: HistoryWorkload | None = None,
    observations: str | None = None,
) -> Outcome:
    """One evidence-aware episode: posterior view plus the known-failure guard
    (``workload``: time-varying query costs, as in the paper's engine; ``observations``:
    what the belief may read, default the graph's)."""
    ep = EvidenceEpisode(trial, workload, observations=observations)
    return drive(ep, selector, ep.guard(algorithm), horizon)


def planner_for(
    method: Method,
    world: WorldSetting | None = None,
    workload: HistoryWorkload | None = None,
    samples: int | None = None,
    seed: int = 0,
    candidates: int | None = None,
    attempt_weight: float = 0.0,
) -> PlannerPolicy | RolloutPolicy:
    """The planner a method names (:data:`~modularhil.method.PLANNER`) for ``world``.

    The method's ``planner`` decides: ``exact`` or ``rollout`` are played as named;
    ``auto`` plays exact planning (:class:`~modularhil.planning.PlannerPolicy`) while
    it is tractable -- at most :data:`PLAN_EXACTLY_UP_TO` uncertain modules
    (:data:`PRICED_PLAN_EXACTLY_UP_TO` with an attempt price), or ``world`` None --
    else the rollout over TopoQuery + Query-then-Execute
    (:class:`~modularhil.planning.RolloutPolicy`: ``samples`` worlds and
    ``candidates`` modules per decision, None for its defaults; seeded by ``seed``;
    ``workload``: the costs it must foresee); ``attempt_weight``: either planner's
    price of a failed attempt.
    """
    reach = PRICED_PLAN_EXACTLY_UP_TO if attempt_weight else PLAN_EXACTLY_UP_TO
    exact = method.planner == "exact" or (
        method.planner == "auto"
        and (world is None or world.uncertain <= reach[world.expert >= 1.0])
    )
    if exact:
        return PlannerPolicy(method.task_weight, lookahead=None, attempt_weight=attempt_weight)
    return RolloutPolicy(
        method.task_weight,
        samples=ROLLOUT_SAMPLES if samples is None else samples,
        candidates=ROLLOUT_CANDIDATES if candidates is None else candidates,
        seed=seed,
        workload=workload,
        attempt_weight=attempt_weight,
    )


def play_planned(
    trial: LogicTrial,
    policy: RecoveryPolicy,
    horizon: int,
    workload: HistoryWorkload | None = None,
    observations: str | None = None,
) -> Outcome:
    """One episode decided by a planner: the exact one
    (:class:`~modularhil.planning.PlannerPolicy`) reads the forward-filtered belief;
    the rollout (:class:`~modularhil.planning.RolloutPolicy`) the ordinary one
    (particles beyond :data:`EXACT_UP_TO` uncertain modules)."""
    filtered = not isinstance(policy, RolloutPolicy)
    ep = EvidenceEpisode(trial, workload, observations=observations, filtered=filtered)
    return drive_policy(ep, policy, horizon)
