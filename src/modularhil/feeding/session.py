"""A feeding session with a real person: crash-safe, and resumable from its log.

One session is one participant eating one plate with one method (the study's unit),
through one :class:`~modularhil.interfaces.base.Interface`. Every event (the start,
each forward pass with its confidences, each question and its answer, each
unanswered question, each execution and its outcome, the end) is committed to the
session log before the robot goes on, and so is each bite's outcome and the
questionnaire.

Resuming (``resume=True``) rebuilds the session exactly: the robot is deterministic
given the session's seeds, so it replays the logged prefix (the same plate, the
same forward passes, the *logged* answers instead of asking, the same executions of
the simulated plate) and checks every replayed event against the log; where the log
ends, it goes on live. A question that was answered is never asked again; a question
that was open when the process died is asked again; an execution that was under way
is run again (its outcome was never recorded). An answer is kept the moment it
arrives (``received_answers``), so one given just before a crash is not asked for
again either. If the replay disagrees with the log
(the code or the models changed) it stops with :class:`ResumeError` instead of
guessing. The feedback store is rebuilt by the same replay, so retrieval sees
exactly the corrections it saw before. The replay itself is the shared
:mod:`modularhil.interfaces.resume`; this module is what is particular to a feeding
session: its spec, its plate, its questions and what the robot says it does.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from modularhil.calibration.intervals import check_rule
from modularhil.events import Event
from modularhil.feedback import FeedbackStore
from modularhil.feeding.block_feedback import BlockFeedback, block_of
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.embedding import CachedEmbedder, FoodEmbedder
from modularhil.feeding.foods import PLATES
from modularhil.feeding.pipeline import Backends, BiteAcquisition
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.questions import PlateQuestions
from modularhil.feeding.study import (
    METHODS,
    PLANNER,
    bite_rng,
    build_method,
    plate_seed,
    play_plate,
)
from modularhil.feeding.world import BiteWorld, FrameHolder
from modularhil.interfaces.base import Interface, InterfaceHuman, TimeoutPolicy
from modularhil.interfaces.questions import Question
from modularhil.interfaces.resume import Replay, ReplayingHuman, ResumeError
from modularhil.interfaces.sessionlog import SessionLog
from modularhil.recovery import Executor, Human
from modularhil.sqlitefiles import remove_database
from modularhil.workload.loading import load_workload_file

__all__ = [
    "ResumeError",
    "SessionResult",
    "SessionSpec",
    "load_spec",
    "run_session",
    "session_state",
]


PLATE_WORLD = 2
"""The simulated plate world's version, with the offline models trained on it: 1 the
static plate of the first releases (a spec recorded without ``plate_world``), 2 the
shaded plate that changes after every attempt, with item-dependent skills."""


@dataclass(frozen=True)
class SessionSpec:
    """Everything that defines a session (stored in the log, read back on resume)."""

    id: str
    participant: str
    plate: str
    method: str
    interface: str = "terminal"
    seed: int = 0
    bites: int = 5
    attempts: int = 3
    heterogeneity: bool = False
    evidence: bool = False
    feedback: bool = True
    study: str | None = None
    questionnaire: bool = True
    timeout_s: float | None = None
    on_timeout: str = "act"
    """``act`` or ``ask-again`` (:data:`~modularhil.interfaces.base.TimeoutAction`)."""
    retry_after_s: float = 30.0
    plate_source: str = "sim"
    """``sim``: the simulated plate; ``ros``: a robot's camera and arm (the ROS node);
    ``photos``: the pictures of :attr:`images`, outcomes reported by the person."""
    images: str | None = None
    """The folder of photos (``photos``)."""
    backends: dict[str, str] | None = None
    """Each module's backend (None: the offline models), as recorded."""
    workload: str | None = None
    """A fitted workload model's file (``workload fit``); None: the default costs."""
    feedback_horizon: int | None = None
    """The study's feedback store as this session found it (its newest entry's id):
    the session sees its block's corrections up to it, and its own. None: a session
    recorded before stores were kept per study (its own store, rebuilt by the replay)."""
    interval_rule: str = "paper"
    """The interval rule's reading the calibration is read by (``paper`` or
    ``one-sided``); a spec recorded without it is the paper's."""
    plate_world: int = PLATE_WORLD
    """The plate world (and offline models) the session was recorded with
    (:data:`PLATE_WORLD`; a spec recorded without it: 1)."""

    def __post_init__(self) -> None:
        if not self.id or len(self.id) > 120:
            raise ValueError("a session id must have 1 to 120 characters")
        if not self.participant:
            raise ValueError("give the participant's id")
        if self.plate not in PLATES:
            raise ValueError(f"unknown plate {self.plate!r} (choose from {', '.join(PLATES)})")
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r} (choose from {', '.join(METHODS)})")
        if self.bites < 1 or self.attempts < 1:
            raise ValueError("bites and attempts must be >= 1")
        TimeoutPolicy.of(self.timeout_s, self.on_timeout, self.retry_after_s)  # its checks
        if self.plate_source not in ("sim", "ros", "photos"):
            raise ValueError(
                f"plate source must be 'sim', 'ros' or 'photos', got {self.plate_source!r}"
            )
        if (self.plate_source == "photos") != (self.images is not None):
            raise ValueError("a session on photos names their folder (images), and only then")
        check_rule(self.interval_rule)
        if isinstance(self.plate_world, bool) or not isinstance(self.plate_world, int):
            raise ValueError(f"plate_world must be an integer, got {self.plate_world!r}")
        if not 1 <= self.plate_world <= PLATE_WORLD:
            raise ValueError(
                f"plate world {self.plate_world} is not one this version knows (1 to {PLATE_WORLD})"
            )

    @property
    def policy(self) -> TimeoutPolicy:
        return TimeoutPolicy.of(self.timeout_s, self.on_timeout, self.retry_after_s)

    @property
    def plate_seed(self) -> int:
        return plate_seed(self.seed, 0, self.plate)

    def rng_for(self, bite: int, stream: int) -> np.random.Generator:
        return bite_rng(self.seed, 0, self.plate, bite, stream)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SessionSpec:
        names = {f.name for f in fields(cls)}
        given = {k: v for k, v in data.items() if k in names}
        given.setdefault("plate_world", 1)  # recorded before the field existed
        return cls(**given)


@dataclass
class SessionResult:
    spec: SessionSpec
    bites: list[dict[str, Any]]
    questionnaire: dict[str, int] | None
    replayed_events: int
    """Events taken from the log instead of being lived again (0 for a new session)."""
    finished_before: bool = False
    """The session's bites had all been played before this run (a resume that had at
    most the questionnaire left); ``bites`` then come from the log."""


def _replays_models(spec: SessionSpec) -> bool:
    """Whether a resume replays the plate world or the offline models (which a new
    plate world changes): the simulated plate, or any source on the offline models."""
    return spec.plate_source == "sim" or not spec.backends


def load_spec(log: SessionLog, session: str) -> SessionSpec:
    """The spec of a logged session (for ``--resume``)."""
    row = log.session(session)
    if row is None:
        known = ", ".join(s["id"] for s in log.sessions()[-5:]) or "none"
        raise ResumeError(f"no session {session!r} in {log.path} (latest: {known})")
    try:
        return SessionSpec.from_dict(json.loads(row["config"])["spec"])
    except (KeyError, TypeError, ValueError) as e:
        raise ResumeError(f"session {session!r} was not started by a live run ({e})") from None


class _Announcing:
    """Tells the person what the robot does before and after each live execution."""

    def __init__(
        self, inner: Executor, interface: Interface, replaying: Callable[[int], bool]
    ) -> None:
        self.inner, self.interface, self.replaying = inner, interface, replaying
        self.done = 0

    def execute(self, action: Any) -> bool:
        live = not self.replaying(self.done)
        self.done += 1
        if live:
            food = action.get("food") if isinstance(action, Mapping) else None
            skill = action.get("skill") if isinstance(action, Mapping) else None
            what = f"the {food}" if food else "a bite"
            how = f" ({skill})" if skill else ""
            self.interface.status("executing", f"Picking up {what}{how}...")
        ok = bool(self.inner.execute(action))
        if live:
            if ok:
                self.interface.status("succeeded", "Got it!")
            else:
                self.interface.status("failed", "That did not work. Let me think again.")
        return ok


class _LiveBites:
    """The :class:`~modularhil.feeding.study.BiteHooks` of a session with a person:
    each bite's questions go to the person through ``human`` (after the logged
    answers, on a resume), every event is checked against the log or written to it,
    and the person is told what the robot does."""

    def __init__(
        self,
        spec: SessionSpec,
        interface: Interface,
        replay: Replay,
        human: InterfaceHuman,
        listener: Callable[[int, Event], None] | None = None,
    ) -> None:
        self.spec, self.interface, self.replay, self.live = spec, interface, replay, human
        self.listener = listener

    @property
    def session(self) -> str:
        return self.spec.id

    def rng(self, bite: int, stream: int) -> np.random.Generator:
        return self.spec.rng_for(bite, stream)

    def human(self, world: BiteWorld, frame: FrameHolder, bite: int) -> Human:
        self.live.new_episode(bite + 1, PlateQuestions(frame, world.foods))
        if not self.replay.has_answers(bite + 1):
            self.interface.status(
                "thinking", f"Bite {bite + 1} of {self.spec.bites}: let me look at the plate."
            )
        return ReplayingHuman(self.replay, bite + 1, self.live)

    def on_event(self, bite: int, event: Event) -> None:
        self.replay.record(bite + 1, event)
        if self.listener is not None:
            self.listener(bite + 1, event)

    def executor(self, bite: int, executor: Executor) -> Executor:
        return _Announcing(
            executor, self.interface, lambda done: self.replay.replaying_execution(bite + 1, done)
        )


def run_session(
    spec: SessionSpec,
    interface: Interface,
    *,
    log: SessionLog,
    backends: Backends,
    confidences: ModuleConfidences,
    resume: bool = False,
    images: str | Path | None = None,
    feedback_dir: str | Path | None = None,
    questionnaire_label: str = "the last method",
    world: Callable[[Replay], BiteWorld] | None = None,
    listener: Callable[[int, Event], None] | None = None,
) -> SessionResult:
    """Run (or resume) ``spec`` with a person at ``interface``; see the module doc.

    ``world`` makes the world the bites happen in from the session's replay (a
    robot's camera and arm read logged frames and outcomes back from it); default:
    the simulated plate. ``listener(bite, event)`` hears every event once it is
    logged (the ROS node publishes them)."""
    existing = log.session(spec.id)
    if resume:
        if existing is None:
            raise ResumeError(f"no session {spec.id!r} in {log.path}")
        logged = log.events_by_bite(spec.id)
        recorded = log.bite_numbers(spec.id)
    else:
        if existing is not None:
            raise ResumeError(
                f"session {spec.id!r} already exists in {log.path}: resume it with "
                f"--resume {spec.id}, or choose another id"
            )
        if spec.feedback:
            with FeedbackStore(_study_store(log, spec, feedback_dir)) as store:
                spec = replace(spec, feedback_horizon=store.max_id())
        log.start_session(
            spec.id,
            participant=spec.participant,
            method=spec.method,
            plate=spec.plate,
            interface=spec.interface,
            plate_seed=spec.plate_seed,
            study=spec.study,
            heterogeneity=spec.heterogeneity,
            config={"spec": spec.to_dict()},
        )
        logged, recorded = {}, set()
    replay = Replay(log, spec.id, logged)
    finished = existing is not None and existing["status"] == "completed"
    if resume and not finished and spec.plate_world != PLATE_WORLD and _replays_models(spec):
        raise ResumeError(
            f"session {spec.id!r} was recorded with plate world {spec.plate_world}; this "
            f"version has plate world {PLATE_WORLD} (a plate that changes after every "
            "attempt, and offline models trained on it), so its replay cannot match the "
            "log: resume it with the modularhil version that started it (the log is "
            "unchanged, and its finished bites count in 'study report')"
        )

    bites: list[dict[str, Any]] = log.session_bites(spec.id) if finished else []
    if not finished:
        bites = _play(
            spec,
            interface,
            replay,
            log,
            backends,
            confidences,
            images,
            feedback_dir,
            world(replay) if world is not None else None,
            listener,
        )
        for b in bites:
            if b["bite"] not in recorded:
                log.bite_outcome(spec.id, b)
        log.end_session(spec.id)

    scores = None
    if spec.questionnaire and not log.has_questionnaire(spec.participant, spec.method, spec.study):
        interface.status("idle", "Please answer four short questions about this session.")
        scores = interface.questionnaire(questionnaire_label, None)
        log.questionnaire(spec.participant, spec.method, scores, study=spec.study)
    interface.status("done", "All done. Thank you!")
    return SessionResult(spec, bites, scores, replay.replayed, finished_before=finished)


def session_state(log: SessionLog, spec: SessionSpec) -> str:
    """What is left of a logged session: ``"bites"`` (bites to play), ``"questionnaire"``
    (only the questionnaire) or ``"nothing"`` (finished)."""
    row = log.session(spec.id)
    if row is None or row["status"] != "completed":
        return "bites"
    if spec.questionnaire and not log.has_questionnaire(spec.participant, spec.method, spec.study):
        return "questionnaire"
    return "nothing"


def _feedback_folder(log: SessionLog, feedback_dir: str | Path | None) -> Path:
    folder = Path(feedback_dir) if feedback_dir is not None else log.path.parent / "feedback"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _study_store(log: SessionLog, spec: SessionSpec, feedback_dir: str | Path | None) -> Path:
    """The study's one store (``feedback/STUDY.sqlite``; ``sessions`` without a study)."""
    name = spec.study or "sessions"
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
    return _feedback_folder(log, feedback_dir) / f"{safe}.sqlite"


def _play(
    spec: SessionSpec,
    interface: Interface,
    replay: Replay,
    log: SessionLog,
    backends: Backends,
    confidences: ModuleConfidences,
    images: str | Path | None,
    feedback_dir: str | Path | None,
    world: BiteWorld | None,
    listener: Callable[[int, Event], None] | None,
) -> list[dict[str, Any]]:
    if confidences.rule != spec.interval_rule:
        confidences = confidences.with_rule(spec.interval_rule)
    store: FeedbackStore | BlockFeedback | None = None
    if spec.feedback and spec.feedback_horizon is not None:
        store = BlockFeedback(
            FeedbackStore(_study_store(log, spec, feedback_dir)),
            block=block_of(spec.participant, spec.method),
            session=spec.id,
            horizon=spec.feedback_horizon,
        )
    elif spec.feedback:  # a session recorded with its own store: rebuilt by the replay
        path = _feedback_folder(log, feedback_dir) / f"{spec.id}.sqlite"
        remove_database(path)
        store = FeedbackStore(path)
    pipeline = BiteAcquisition(
        backends,
        confidences,
        workload=load_workload_file(spec.workload) if spec.workload is not None else None,
        heterogeneity=spec.heterogeneity,
        feedback=store,
        embedder=CachedEmbedder(FoodEmbedder()),
    )

    def keep(q: Question, answer: dict[str, Any]) -> None:
        log.answer_received(spec.id, q.id, q.module, answer)

    human = InterfaceHuman(interface, spec.policy, on_answer=keep)
    plate = world if world is not None else generate_plate(spec.plate, spec.plate_seed)
    selector, algorithm = build_method(spec.method)
    try:
        return play_plate(
            pipeline,
            plate,
            _LiveBites(spec, interface, replay, human, listener),
            selector,
            algorithm,
            bites=spec.bites,
            attempts=spec.attempts,
            images=Path(images) if images is not None else None,
            evidence=spec.evidence and spec.method != "never",
            planner=spec.method == PLANNER,
        )
    finally:
        if store is not None:
            store.close()
