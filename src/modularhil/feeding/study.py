"""The user study, simulated: participants x methods x plates, as the paper ran it.

Protocol (paper, "User Studies"): per method, the robot acquires 5 items from each
plate with at most 3 attempts per item; method and plate order are counterbalanced
across participants (rotations of the listed orders). Every participant sees the
same arrangement of a plate under every method (a paired design, as a Wilcoxon
signed-rank test between methods assumes), and the execution and answer noise of
bite b on plate p of participant k come from the same seed under every method
(common random numbers). The feedback store persists across the plates of one
participant's method block (corrections carry over to the next plate); a fresh
store starts each block, so one method's corrections never help another.

Each bite is one recovery episode; the acquired item leaves the plate. The metrics
are the paper's (appendix "User Study Metrics"): mean queries, executions and
successful bites per plate, (1/B) sum over its B bites.
"""

from __future__ import annotations

import tempfile
import zlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from modularhil.events import Event
from modularhil.feedback import FeedbackStore
from modularhil.feeding.belief import ChainEvidence
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.embedding import CachedEmbedder, FoodEmbedder
from modularhil.feeding.execution import PlateExecutor
from modularhil.feeding.foods import PLATES
from modularhil.feeding.participant import ParticipantProfile, SimulatedParticipant, sample_profiles
from modularhil.feeding.pipeline import Backends, BiteAcquisition, CachedBackends
from modularhil.feeding.plate import Plate, generate_plate
from modularhil.interfaces.sessionlog import SessionLog
from modularhil.querying import KnownFailureGuard, QueryingAlgorithm, make_algorithm
from modularhil.recovery import Executor, Human, Query, RecoveryLoop
from modularhil.selectors import GraphQuery, ModuleSelector, make_selector
from modularhil.sqlitefiles import remove_database

METHODS: dict[str, tuple[str, str]] = {
    "ours": ("graph", "quc-wa"),
    "never": ("never", "query-then-execute"),
    "always": ("topo", "query-for-all"),
    "confidence": ("confidence", "quc-wa"),
}
"""The paper's study methods: (selector, querying algorithm)."""
METHOD_LABELS = {
    "ours": "Ours (GraphQuery + QUC-WA)",
    "never": "Never Query",
    "always": "Always Query",
    "confidence": "Confidence Query",
}
METRICS = ("queries_per_plate", "executions_per_plate", "successful_bites_per_plate")
STUDY_PLATE_SEEDS = 100_000
"""Plate seeds of the study start here (training and calibration use other ranges)."""


def build_method(name: str) -> tuple[ModuleSelector, QueryingAlgorithm]:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r} (choose from {', '.join(METHODS)})")
    sel, alg = METHODS[name]
    return (GraphQuery() if sel == "graph" else make_selector(sel)), make_algorithm(alg)


@dataclass(frozen=True)
class StudyConfig:
    plates: tuple[str, ...] = ("savory-salad", "thanksgiving")
    methods: tuple[str, ...] = ("ours", "never", "always")
    participants: int = 10
    seed: int = 0
    heterogeneity: bool = False
    bites_per_plate: int = 5
    attempts_per_bite: int = 3
    feedback: bool = True
    items_per_food: tuple[int, int] = (2, 4)
    evidence: bool = False
    """The evidence-aware option (beyond the paper) for every method that queries."""

    def __post_init__(self) -> None:
        if not self.plates:
            raise ValueError("give at least one plate")
        for p in self.plates:
            if p not in PLATES:
                raise ValueError(f"unknown plate {p!r} (choose from {', '.join(PLATES)})")
        if len(set(self.plates)) != len(self.plates):
            raise ValueError("a plate is listed twice")
        if not self.methods:
            raise ValueError("give at least one method")
        for m in self.methods:
            if m not in METHODS:
                raise ValueError(f"unknown method {m!r} (choose from {', '.join(METHODS)})")
        if len(set(self.methods)) != len(self.methods):
            raise ValueError("a method is listed twice")
        if self.participants < 1:
            raise ValueError("need at least one participant")
        if self.bites_per_plate < 1 or self.attempts_per_bite < 1:
            raise ValueError("bites_per_plate and attempts_per_bite must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class BiteRow:
    participant: str
    method: str
    plate: str
    block: int
    bite: int
    success: bool
    queries: int
    executions: int
    query_cost: float
    reason: str
    food: str | None


@dataclass
class StudyResult:
    config: StudyConfig
    profiles: list[ParticipantProfile]
    rows: list[BiteRow] = field(default_factory=list)


def counterbalanced(items: Sequence[str], k: int) -> list[str]:
    """Participant k's order: the k-th rotation of ``items`` (a Latin square)."""
    n = len(items)
    return [items[(i + k) % n] for i in range(n)]


def plate_seed(seed: int, participant: int, plate: str) -> int:
    return (
        STUDY_PLATE_SEEDS
        + (int(seed) * 7919 + participant * 131 + zlib.crc32(plate.encode())) % 10**8
    )


def bite_rng(
    seed: int, participant: int, plate: str, bite: int, stream: int
) -> np.random.Generator:
    ss = np.random.SeedSequence([int(seed), participant, zlib.crc32(plate.encode()), bite, stream])
    return np.random.default_rng(ss)


class _LearningHuman:
    """Passes each query to the participant and stores their correction."""

    def __init__(self, human: Human, pipeline: BiteAcquisition, image: Any, session: str):
        self.human, self.pipeline, self.image, self.session = human, pipeline, image, session

    def answer(self, query: Query) -> Any:
        ans = self.human.answer(query)
        if isinstance(ans, dict):
            self.pipeline.remember(self.image, query, ans, session=self.session)
        return ans


def _notify(listeners: Sequence[Callable[[Event], None]], event: Event) -> None:
    for listen in listeners:
        listen(event)


def play_plate(
    pipeline: BiteAcquisition,
    plate: Plate,
    human_for: Callable[[Plate, int], Human],
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    *,
    bites: int = 5,
    attempts: int = 3,
    cost_scale: float = 1.0,
    rng_for: Callable[[int, int], np.random.Generator],
    session: str = "",
    on_event: Callable[[int, Event], None] | None = None,
    images: Path | None = None,
    evidence: bool = False,
    wrap_executor: Callable[[int, Executor], Executor] | None = None,
) -> list[dict[str, Any]]:
    """Acquire ``bites`` items from ``plate``, one recovery episode each (an acquired
    item leaves the plate). ``rng_for(bite, stream)`` seeds the world's noise.
    ``evidence``: the evidence-aware option (:mod:`modularhil.feeding.belief`).
    ``wrap_executor(bite, executor)`` may wrap the robot's executions (e.g. to tell
    the person what it is doing)."""
    graph = pipeline.graph(cost_scale)
    out = []
    for b in range(bites):
        if not plate.visible_items():
            break
        executor = PlateExecutor(
            plate, rng_for(b, 1), images=images, prefix=f"{session or 'bite'}-bite{b + 1}"
        )
        human = _LearningHuman(human_for(plate, b), pipeline, plate.image, session)
        listeners: list[Callable[[Event], None]] = []
        if on_event is not None:
            listeners.append(partial(on_event, b))
        alg, transform = algorithm, None
        if evidence:
            belief = ChainEvidence()
            listeners.append(belief)
            alg, transform = KnownFailureGuard(algorithm, belief.success_now), belief.view
        loop = RecoveryLoop(
            graph,
            pipeline.policies(plate.image, rng_for(b, 3)),
            selector,
            alg,
            max_executions=attempts,
            on_event=partial(_notify, listeners) if listeners else None,
            view_transform=transform,
        )
        acting: Executor = executor if wrap_executor is None else wrap_executor(b, executor)
        record = loop.run(plate.image, human, acting, bite=b + 1, plate=plate.name)
        last = executor.results[-1] if executor.results else None
        food = None
        if record.executions:
            action = record.executions[-1].action
            food = action.get("food") if isinstance(action, dict) else None
        out.append(
            {
                "bite": b + 1,
                "success": record.success,
                "queries": len(record.queries),
                "executions": len(record.executions),
                "query_cost": record.query_cost,
                "reason": last.reason if last else "no attempt",
                "food": food,
                "record": record,
            }
        )
        if record.success and last is not None and last.item is not None:
            plate = plate.without(last.item)
    return out


def run_study(
    config: StudyConfig,
    backends: Backends,
    confidences: ModuleConfidences,
    *,
    log: SessionLog | None = None,
    workdir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> StudyResult:
    """Run the simulated study; every event goes to ``log`` as it happens. Feedback
    stores live under ``workdir`` (a temporary directory if None)."""
    profiles = sample_profiles(config.participants, config.seed)
    result = StudyResult(config, profiles)
    total = config.participants * len(config.methods) * len(config.plates)
    study_id = f"sim-seed{config.seed}{'-hetero' if config.heterogeneity else ''}"
    # one memo for the whole study: every method sees the same plates
    cached = CachedBackends(backends)
    shared = Backends(cached, cached, cached, cached)
    done = 0
    embedder = CachedEmbedder(FoodEmbedder())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(workdir) if workdir is not None else Path(tmp)
        for k, profile in enumerate(profiles):
            for block, method in enumerate(counterbalanced(config.methods, k)):
                store = None
                if config.feedback:
                    path = root / "feedback" / f"{profile.id}-{method}.sqlite"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    remove_database(path)
                    store = FeedbackStore(path)
                pipeline = BiteAcquisition(
                    shared,
                    confidences,
                    heterogeneity=config.heterogeneity,
                    feedback=store,
                    embedder=embedder,
                    cache=False,
                )
                try:
                    for plate_name in counterbalanced(config.plates, k):
                        session = _Session(config, study_id, k, profile, block, method, plate_name)
                        result.rows += session.run(pipeline, log)
                        done += 1
                        if progress is not None:
                            progress(done, total)
                finally:
                    if store is not None:
                        store.close()
                if log is not None:
                    log.questionnaire(profile.id, method, {}, study=study_id)
    return result


@dataclass(frozen=True)
class _Session:
    """One participant eating one plate with one method."""

    config: StudyConfig
    study: str
    k: int
    profile: ParticipantProfile
    block: int
    method: str
    plate: str

    @property
    def id(self) -> str:
        return f"{self.study}-{self.profile.id}-{self.method}-{self.plate}"

    def rng_for(self, bite: int, stream: int) -> np.random.Generator:
        return bite_rng(self.config.seed, self.k, self.plate, bite, stream)

    def human_for(self, plate: Plate, bite: int) -> Human:
        return SimulatedParticipant(self.profile, plate, self.rng_for(bite, 2))

    def run(self, pipeline: BiteAcquisition, log: SessionLog | None) -> list[BiteRow]:
        cfg = self.config
        pseed = plate_seed(cfg.seed, self.k, self.plate)
        plate = generate_plate(self.plate, pseed, items_per_food=cfg.items_per_food)
        on_event = None
        if log is not None:
            log.start_session(
                self.id,
                participant=self.profile.id,
                method=self.method,
                plate=self.plate,
                interface="simulated",
                plate_seed=pseed,
                study=self.study,
                heterogeneity=cfg.heterogeneity,
                block=self.block,
                config={"profile": self.profile.to_dict(), **cfg.to_dict()},
            )

            def on_event(b: int, e: Event) -> None:
                log.event(self.id, b + 1, e)

        selector, algorithm = build_method(self.method)
        bites = play_plate(
            pipeline,
            plate,
            self.human_for,
            selector,
            algorithm,
            bites=cfg.bites_per_plate,
            attempts=cfg.attempts_per_bite,
            cost_scale=self.profile.workload_scale,
            rng_for=self.rng_for,
            session=self.id,
            on_event=on_event,
            evidence=cfg.evidence and self.method != "never",
        )
        rows = []
        for b in bites:
            rows.append(
                BiteRow(
                    self.profile.id,
                    self.method,
                    self.plate,
                    self.block,
                    b["bite"],
                    b["success"],
                    b["queries"],
                    b["executions"],
                    b["query_cost"],
                    b["reason"],
                    b["food"],
                )
            )
            if log is not None:
                log.bite_outcome(self.id, b)
        if log is not None:
            log.end_session(self.id)
        return rows
