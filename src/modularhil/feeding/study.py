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

The simulated participants slip, take (virtual) time, tire over a method block and
sometimes time out (:mod:`modularhil.feeding.participant_model`); what each one
experienced in a block (:class:`~modularhil.feeding.likert.BlockExperience`) gives
their questionnaire through the Likert response model
(:mod:`modularhil.feeding.likert`): MODELLED scores, not data, logged with
``modelled=True`` and marked so in :func:`study_summary`.
"""

from __future__ import annotations

import os
import tempfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from modularhil.calibration.intervals import check_rule
from modularhil.events import EpisodeRecord, Event, ExecutionEvent, QueryEvent, UnansweredQuery
from modularhil.feedback import FeedbackStore
from modularhil.feeding.belief import ChainEvidence
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.embedding import CachedEmbedder, FoodEmbedder
from modularhil.feeding.foods import PLATES
from modularhil.feeding.likert import (
    BlockExperience,
    LikertModel,
    modelled_questionnaires,
    response_time_summary,
    scores_of,
)
from modularhil.feeding.modules import MODULE_NAMES
from modularhil.feeding.participant import (
    ParticipantProfile,
    QuestionCount,
    SimulatedParticipant,
    sample_profiles,
)
from modularhil.feeding.participant_model import DEFAULT_MODEL, ParticipantModel
from modularhil.feeding.pipeline import Backends, BiteAcquisition, CachedBackends
from modularhil.feeding.planner import ChainPlanner
from modularhil.feeding.plate import Plate, generate_plate
from modularhil.feeding.world import AttemptExecutor, BiteWorld, FrameHolder, PlateWorld
from modularhil.interfaces.sessionlog import LIKERT, SessionLog
from modularhil.method import Method
from modularhil.pool import run_jobs
from modularhil.querying import QueryingAlgorithm
from modularhil.recovery import Executor, Human, Query, RecoveryLoop, TimedAnswer
from modularhil.selectors import ModuleSelector
from modularhil.sqlitefiles import remove_database

METHODS: dict[str, Method] = {
    "ours": Method("graph", "quc-wa"),
    "never": Method("never", "query-then-execute"),
    "always": Method("topo", "query-for-all"),
    "confidence": Method("confidence", "quc-wa"),
    "planner": Method("planner", evidence=True),
}
"""The study methods by their short name: the paper's four, and beyond the paper the
planner (:data:`PLANNER`)."""
PLANNER = "planner"
"""The method that plans each bite exactly over the chain belief
(:class:`~modularhil.feeding.planner.ChainPlanner`, task weight
:data:`PLANNER_TASK_WEIGHT`): it decides which module to ask and whether at once."""
PLANNER_TASK_WEIGHT = 10.0
"""The planner's price of a bite not acquired, in query-cost units."""
METHOD_LABELS = {
    "ours": "Ours (GraphQuery + QUC-WA)",
    "never": "Never Query",
    "always": "Always Query",
    "confidence": "Confidence Query",
    "planner": "Planner (beyond the paper)",
}
METRICS = ("queries_per_plate", "executions_per_plate", "successful_bites_per_plate")
STUDY_PLATE_SEEDS = 100_000
"""Plate seeds of the study start here (training and calibration use other ranges)."""


def build_method(name: str) -> tuple[ModuleSelector | None, QueryingAlgorithm | None]:
    """A fresh selector and querying algorithm for the study method ``name`` (None,
    None for the :data:`PLANNER`: :func:`play_plate` builds it, ``planner=True``)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r} (choose from {', '.join(METHODS)})")
    if name == PLANNER:
        return None, None
    return METHODS[name].build()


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
    interval_rule: str = "paper"
    """The interval rule's reading (``paper`` or ``one-sided``,
    :data:`~modularhil.calibration.intervals.RULES`): :func:`run_study` reads the
    given calibration by it."""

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
        check_rule(self.interval_rule)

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
    blocks: list[BlockExperience] = field(default_factory=list)
    """One per participant x method block, in the order played."""
    likert: LikertModel = field(default_factory=LikertModel)
    """The Likert model whose (modelled) questionnaires were logged."""
    population: ParticipantModel = DEFAULT_MODEL
    """The population the participants were drawn from."""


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
    """Passes each query to the participant and stores their correction (about the
    frame the question showed)."""

    def __init__(self, human: Human, pipeline: BiteAcquisition, frame: FrameHolder, session: str):
        self.human, self.pipeline, self.frame, self.session = human, pipeline, frame, session

    def answer(self, query: Query) -> Any:
        ans = self.human.answer(query)
        value = ans.value if isinstance(ans, TimedAnswer) else ans
        if isinstance(value, dict):
            self.pipeline.remember(self.frame(), query, value, session=self.session)
        return ans


class BiteHooks(Protocol):
    """What the session playing a plate gives :func:`play_plate`, bite by bite
    (``bite`` counts from 0): the simulated study's participants
    (:class:`SimulatedBites`) and a live session with a person
    (:mod:`modularhil.feeding.session`) alike."""

    @property
    def session(self) -> str:
        """The session's id: names its attempt images and tags its corrections."""
        ...

    def rng(self, bite: int, stream: int) -> np.random.Generator:
        """The world's noise: stream 1 the execution, 2 the person, 3 the modules."""
        ...

    def human(self, world: BiteWorld, frame: FrameHolder, bite: int) -> Human:
        """Who answers this bite's questions (about ``frame``, the picture as it is
        now; the simulated participants read the ground truth of ``world``)."""
        ...

    def on_event(self, bite: int, event: Event) -> None:
        """Each event of the bite's recovery episode, as it happens."""
        ...

    def executor(self, bite: int, executor: Executor) -> Executor:
        """The robot's executions for this bite (``executor``, or a wrapper of it that,
        say, tells the person what the robot is doing)."""
        ...


@dataclass(frozen=True)
class SimulatedBites:
    """:class:`BiteHooks` of a simulated participant: bite ``b``'s answers come from a
    :class:`~modularhil.feeding.participant.SimulatedParticipant` seeded by
    ``rng_for(b, 2)``, reading the plate as it is at each answer and timing answers
    in virtual seconds; ``listener`` (if any) hears every event. ``fatigue`` counts
    the questions of the method block: share one across the block's plates."""

    profile: ParticipantProfile
    rng_for: Callable[[int, int], np.random.Generator]
    session: str = ""
    listener: Callable[[int, Event], None] | None = None
    model: ParticipantModel = DEFAULT_MODEL
    fatigue: QuestionCount = field(default_factory=QuestionCount)

    def rng(self, bite: int, stream: int) -> np.random.Generator:
        return self.rng_for(bite, stream)

    def human(self, world: BiteWorld, frame: FrameHolder, bite: int) -> Human:
        if not isinstance(world, PlateWorld):
            raise TypeError("simulated participants need the simulated plate (its ground truth)")
        return SimulatedParticipant(
            self.profile,
            lambda: world.plate,
            self.rng(bite, 2),
            model=self.model,
            fatigue=self.fatigue,
            timed=True,
        )

    def on_event(self, bite: int, event: Event) -> None:
        if self.listener is not None:
            self.listener(bite, event)

    def executor(self, bite: int, executor: Executor) -> Executor:
        return executor


def play_plate(
    pipeline: BiteAcquisition,
    plate: Plate | BiteWorld,
    hooks: BiteHooks,
    selector: ModuleSelector | None,
    algorithm: QueryingAlgorithm | None,
    *,
    bites: int = 5,
    attempts: int = 3,
    cost_scale: float = 1.0,
    images: Path | None = None,
    evidence: bool = False,
    planner: bool = False,
) -> list[dict[str, Any]]:
    """Acquire ``bites`` items from ``plate`` (the simulated plate, or any
    :class:`~modularhil.feeding.world.BiteWorld`: a robot's camera and arm), one
    recovery episode each (an acquired item leaves the plate); ``hooks``
    (:class:`BiteHooks`) seed the world's noise, give each bite's human, hear its
    events and may wrap its executions. A world that ``renews`` its frame after every
    attempt gives the loop a new state before the next round (answers about the old
    frame are dropped). ``evidence``: the evidence-aware option
    (:mod:`modularhil.feeding.belief`); ``planner``: every decision by the
    :class:`~modularhil.feeding.planner.ChainPlanner` over that belief (``selector``
    and ``algorithm`` unused). Returns one row per bite (``bite`` from 1,
    ``success``, ``queries``, ``executions``, ``query_cost``, ``reason``, ``food``,
    and the episode's ``record``)."""
    world: BiteWorld = PlateWorld(plate) if isinstance(plate, Plate) else plate
    if not planner and (selector is None or algorithm is None):
        raise ValueError("give a selector and a querying algorithm, or planner=True")
    graph = pipeline.graph(cost_scale)
    session = hooks.session
    out = []
    for b in range(bites):
        if not world.has_items():
            break
        frame = world.observe(b, 0)
        executor = world.executor(
            b, hooks.rng(b, 1), images, prefix=f"{session or 'bite'}-bite{b + 1}"
        )
        human = _LearningHuman(hooks.human(world, frame, b), pipeline, frame, session)

        def on_event(event: Event, b: int = b) -> None:
            hooks.on_event(b, event)

        def renew(
            b: int = b, frame: FrameHolder = frame, executor: AttemptExecutor = executor
        ) -> tuple[Any, Any]:
            new = world.observe(b, len(executor.results))
            frame.image, frame.source = new.image, new.source
            return frame.image, new.source

        loop = RecoveryLoop(
            graph,
            pipeline.policies(frame, hooks.rng(b, 3)),
            selector,
            algorithm,
            max_executions=attempts,
            on_event=on_event,
            belief=ChainEvidence() if evidence or planner else None,
            new_state=renew if world.renews else None,
            policy=(
                ChainPlanner(
                    PLANNER_TASK_WEIGHT,
                    max_executions=attempts,
                    horizon=2 * (len(graph) + 1),  # the loop's default T
                    renews=world.renews,
                )
                if planner
                else None
            ),
        )
        acting = hooks.executor(b, executor)
        record = loop.run(frame.image, human, acting, bite=b + 1, plate=world.name)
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
        world.bite_done(record.success, last)
    return out


def study_summary(result: StudyResult, likert: LikertModel | None = None) -> dict[str, Any]:
    """The study's summary (``feeding study --json``, ``summary.json``): per-method
    metrics, the Wilcoxon tests, the config and the participants, and the four
    questionnaire items per method from the Likert response model (``likert``, else
    the one the study logged): MODELLED, marked ``"modelled": true`` in each item's
    stats, each of their tests and ``summary["questionnaire"]``."""
    from modularhil.feeding.analysis.statistics import MODELLED_LABEL, subjective, summarise

    methods = list(result.config.methods)
    rows = [asdict(r) for r in result.rows]
    summary = summarise(rows, methods=methods)
    model = likert if likert is not None else result.likert
    answers = modelled_questionnaires(result.blocks, model, seed=result.config.seed)
    subj = subjective(answers, methods=methods)
    for m in methods:
        for x in LIKERT:
            summary["methods"][m][x] = {**subj["methods"][m][x], "modelled": True}
    summary["tests"] += [{**t, "modelled": True} for t in subj["tests"]]
    summary["questionnaire"] = {
        "modelled": True,
        "label": MODELLED_LABEL,
        "items": list(LIKERT),
        "seed": result.config.seed,
        "model": model.to_dict(),
        "answers": answers,
    }
    summary["blocks"] = [b.to_dict() for b in result.blocks]
    summary["config"] = result.config.to_dict()
    summary["participant_model"] = result.population.to_dict()
    summary["participants"] = [p.to_dict() for p in result.profiles]
    return summary


def block_experience(
    participant: str,
    method: str,
    block: int,
    plates: Sequence[str],
    records: Sequence[EpisodeRecord],
) -> BlockExperience:
    """What a participant experienced over a block's episodes (from their events)."""
    questions = dict.fromkeys(MODULE_NAMES, 0)
    cost, answered, unanswered, executions, failed, successes = 0.0, 0, 0, 0, 0, 0
    times: list[float] = []
    for record in records:
        for e in record.events:
            if isinstance(e, QueryEvent | UnansweredQuery):  # a question put to them
                questions[e.module] = questions.get(e.module, 0) + 1
                cost += e.cost
                if isinstance(e, QueryEvent):
                    answered += 1
                    times.append(e.response_time_s)
                else:
                    unanswered += 1
            elif isinstance(e, ExecutionEvent):
                executions += 1
                failed += not e.success
        successes += record.success
    return BlockExperience(
        participant=participant,
        method=method,
        block=block,
        plates=tuple(plates),
        questions=questions,
        query_cost=cost,
        answered=answered,
        unanswered=unanswered,
        executions=executions,
        failed_attempts=failed,
        bites=len(records),
        successes=successes,
        response_times=response_time_summary(times),
    )


class _Recorder:
    """A worker's stand-in for the session log: keeps every write, in order, so the
    parent can make them on the real log in the serial run's order."""

    def __init__(self) -> None:
        self.writes: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []

    def start_session(self, session: str, **fields: Any) -> None:
        """Kept as given: :meth:`SessionLog.start_session` checks and defaults the
        fields when the parent replays it."""
        self.writes.append(("start_session", (session,), fields))

    def event(self, session: str, bite: int, event: Event) -> None:
        self.writes.append(("event", (session, bite, event), {}))

    def bite_outcome(self, session: str, outcome: Mapping[str, Any]) -> None:
        kept = {k: v for k, v in outcome.items() if k != "record"}  # the log never reads it
        self.writes.append(("bite_outcome", (session, kept), {}))

    def end_session(self, session: str, status: str = "completed") -> None:
        self.writes.append(("end_session", (session, status), {}))

    def questionnaire(
        self,
        participant: str,
        method: str,
        scores: Mapping[str, int | None],
        study: str | None = None,
        modelled: bool = False,
    ) -> None:
        args = (participant, method, dict(scores), study, modelled)
        self.writes.append(("questionnaire", args, {}))

    def replay(self, log: SessionLog) -> None:
        """Make the kept writes on ``log``, one transaction per plate session."""
        i = 0
        while i < len(self.writes):
            j = i + 1
            if self.writes[i][0] == "start_session":
                while j < len(self.writes) and self.writes[j - 1][0] != "end_session":
                    j += 1
            with log.batch():
                for name, args, kwargs in self.writes[i:j]:
                    getattr(log, name)(*args, **kwargs)
            i = j


StudyLog = SessionLog | _Recorder
"""Where a simulated study writes its session log: the log itself, or in a worker
process a :class:`_Recorder` the parent replays."""


@dataclass
class _Participant:
    """What one participant's method blocks gave: their rows and blocks in the order
    played, and (from a worker) the session-log writes they made."""

    rows: list[BiteRow]
    blocks: list[BlockExperience]
    writes: _Recorder | None = None


@dataclass(frozen=True)
class _ParticipantJob:
    """Everything a worker process needs to play one participant (picklable)."""

    config: StudyConfig
    study_id: str
    k: int
    profile: ParticipantProfile
    backends: Backends
    confidences: ModuleConfidences
    population: ParticipantModel
    likert: LikertModel
    root: Path
    logged: bool


def default_workers(participants: int) -> int:
    """All cores (:func:`os.cpu_count`), but no more workers than participants."""
    return max(1, min(os.cpu_count() or 1, participants))


def check_workers(workers: int) -> int:
    """``workers`` when it is a usable count (>= 1), else a one-line ValueError."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


def run_study(
    config: StudyConfig,
    backends: Backends,
    confidences: ModuleConfidences,
    *,
    log: SessionLog | None = None,
    workdir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    population: ParticipantModel = DEFAULT_MODEL,
    likert: LikertModel | None = None,
    workers: int = 1,
) -> StudyResult:
    """Run the simulated study; every event goes to ``log``, and after each method
    block the participant's modelled questionnaire (``likert``, default
    :class:`~modularhil.feeding.likert.LikertModel`; ``modelled=True``). Participants
    are drawn from ``population``. Feedback stores live under ``workdir`` (a
    temporary directory if None). ``progress(done, total)`` counts plate sessions.

    ``workers`` > 1 plays whole participants in that many worker processes
    (:func:`modularhil.pool.run_jobs`; at most one per participant): participants are
    independent (each block has its own feedback store, each plate its own seeds),
    so the rows, blocks and session log equal the serial run's; the parent writes
    each participant's log in the serial order (one transaction per plate session),
    as soon as every participant before it is written. With one worker the study
    runs in this process and each plate session is committed when it ends."""
    check_workers(workers)
    if confidences.rule != config.interval_rule:
        confidences = confidences.with_rule(config.interval_rule)
    profiles = sample_profiles(config.participants, config.seed, population)
    model = likert if likert is not None else LikertModel()
    result = StudyResult(config, profiles, likert=model, population=population)
    per_participant = len(config.methods) * len(config.plates)
    total = config.participants * per_participant
    study_id = f"sim-seed{config.seed}{'-hetero' if config.heterogeneity else ''}"
    if config.interval_rule != "paper":
        study_id += f"-{config.interval_rule}"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(workdir) if workdir is not None else Path(tmp)
        jobs = [
            _ParticipantJob(
                config,
                study_id,
                k,
                profile,
                backends,
                confidences,
                population,
                model,
                root,
                log is not None,
            )
            for k, profile in enumerate(profiles)
        ]
        if min(workers, len(jobs)) <= 1:
            # one memo for the whole study: every method sees the same plates
            memo = _Memos(backends)
            done = 0

            def plate_done() -> None:
                nonlocal done
                done += 1
                if progress is not None:
                    progress(done, total)

            for job in jobs:
                played = _play_participant(job, memo, log, plate_done)
                result.rows += played.rows
                result.blocks += played.blocks
            return result
        results: dict[int, _Participant] = {}
        written = 0
        finished = 0

        def arrived(k: int, played: _Participant) -> None:
            nonlocal written, finished
            results[k] = played
            finished += 1
            if progress is not None:
                progress(finished * per_participant, total)
            while written in results:  # the serial order: participant 0, 1, ...
                writes = results[written].writes
                if log is not None and writes is not None:
                    writes.replay(log)
                    results[written].writes = None
                written += 1

        run_jobs(_participant_job, [(job,) for job in jobs], workers, arrived)
        for k in range(len(jobs)):
            result.rows += results[k].rows
            result.blocks += results[k].blocks
    return result


class _Memos:
    """The content memos of the models and the embedder, shared by every
    participant one process plays."""

    def __init__(self, backends: Backends) -> None:
        cached = CachedBackends(backends)
        self.backends = Backends(cached, cached, cached, cached)
        self.embedder = CachedEmbedder(FoodEmbedder())


_WORKER_MEMOS: list[_Memos] = []
"""A worker process's memos (made by its first job)."""


def _participant_job(job: _ParticipantJob) -> _Participant:
    """One participant in a worker process; the session-log writes are recorded."""
    if not _WORKER_MEMOS:
        _WORKER_MEMOS.append(_Memos(job.backends))
    recorder = _Recorder() if job.logged else None
    played = _play_participant(job, _WORKER_MEMOS[0], recorder, lambda: None)
    played.writes = recorder
    return played


def _play_participant(
    job: _ParticipantJob,
    memos: _Memos,
    log: StudyLog | None,
    plate_done: Callable[[], None],
) -> _Participant:
    """Participant ``job.k``'s method blocks in their counterbalanced order."""
    config, k, profile = job.config, job.k, job.profile
    out = _Participant([], [])
    for block, method in enumerate(counterbalanced(config.methods, k)):
        store = None
        if config.feedback:
            path = job.root / "feedback" / f"{profile.id}-{method}.sqlite"
            path.parent.mkdir(parents=True, exist_ok=True)
            remove_database(path)
            store = FeedbackStore(path)
        pipeline = BiteAcquisition(
            memos.backends,
            job.confidences,
            heterogeneity=config.heterogeneity,
            feedback=store,
            embedder=memos.embedder,
            cache=False,
        )
        fatigue = QuestionCount()  # one per participant x method block
        plates = counterbalanced(config.plates, k)
        records: list[EpisodeRecord] = []
        try:
            for plate_name in plates:
                session = _Session(
                    config, job.study_id, k, profile, block, method, plate_name, job.population
                )
                rows, played = session.run(pipeline, log, fatigue)
                out.rows += rows
                records += played
                plate_done()
        finally:
            if store is not None:
                store.close()
        experience = block_experience(profile.id, method, block, plates, records)
        out.blocks.append(experience)
        if log is not None:
            (row,) = modelled_questionnaires([experience], job.likert, seed=config.seed)
            log.questionnaire(profile.id, method, scores_of(row), study=job.study_id, modelled=True)
    return out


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
    population: ParticipantModel = DEFAULT_MODEL

    @property
    def id(self) -> str:
        return f"{self.study}-{self.profile.id}-{self.method}-{self.plate}"

    def rng_for(self, bite: int, stream: int) -> np.random.Generator:
        return bite_rng(self.config.seed, self.k, self.plate, bite, stream)

    def run(
        self, pipeline: BiteAcquisition, log: StudyLog | None, fatigue: QuestionCount
    ) -> tuple[list[BiteRow], list[EpisodeRecord]]:
        """The plate's bite rows and episode records; ``fatigue`` carries on across
        the block. On a real session log the plate's writes are one transaction
        (committed when the session ends)."""
        batch = getattr(log, "batch", None)
        if batch is None:
            return self._run(pipeline, log, fatigue)
        with batch():
            return self._run(pipeline, log, fatigue)

    def _run(
        self, pipeline: BiteAcquisition, log: StudyLog | None, fatigue: QuestionCount
    ) -> tuple[list[BiteRow], list[EpisodeRecord]]:
        cfg = self.config
        pseed = plate_seed(cfg.seed, self.k, self.plate)
        plate = generate_plate(self.plate, pseed, items_per_food=cfg.items_per_food)
        listener = None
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

            def listener(b: int, e: Event) -> None:
                log.event(self.id, b + 1, e)

        selector, algorithm = build_method(self.method)
        bites = play_plate(
            pipeline,
            plate,
            SimulatedBites(self.profile, self.rng_for, self.id, listener, self.population, fatigue),
            selector,
            algorithm,
            bites=cfg.bites_per_plate,
            attempts=cfg.attempts_per_bite,
            cost_scale=self.profile.workload_scale,
            evidence=cfg.evidence and self.method != "never",
            planner=self.method == PLANNER,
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
        return rows, [b["record"] for b in bites]
