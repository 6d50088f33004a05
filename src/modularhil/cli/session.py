"""``modularhil feeding run`` and ``modularhil serve``: a feeding session with a real
person at the tablet, by voice or at the terminal; logged, and resumable."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from modularhil.cli.common import app, fail, out, output_file
from modularhil.cli.feeding_common import (
    check_interval_rule,
    feeding_app,
    load_backends,
    load_confidences,
    need_feeding_extra,
)
from modularhil.cli.options import (
    CalibrationOpt,
    SeedOpt,
    SessionIntervalRuleOpt,
    WeightsOpt,
)

INTERFACES = ("web", "voice", "terminal")

PlateOpt = Annotated[
    str | None, typer.Option(help="The plate (savory-salad, thanksgiving, mixed-salad, ...).")
]
MethodOpt = Annotated[
    str | None, typer.Option(help="The method: ours, never, always or confidence.")
]
ParticipantOpt = Annotated[str, typer.Option(help="The participant's id (as in your records).")]
DbOpt = Annotated[Path, typer.Option("--db", help="The session log (SQLite); created if missing.")]
ResumeOpt = Annotated[
    str | None,
    typer.Option(
        help="Resume this session where it stopped (answered questions are not asked again)."
    ),
]
SessionOpt = Annotated[
    str | None, typer.Option("--session", help="Id of a new session (default: made up).")
]
HostOpt = Annotated[
    str,
    typer.Option(
        help="Interface the tablet server listens on. Anything but 127.0.0.1 needs the "
        "pairing token, printed with the URL and as a QR code."
    ),
]
PortOpt = Annotated[
    int, typer.Option(min=0, max=65535, help="Port of the tablet server (0: any free port).")
]
TokenOpt = Annotated[
    str | None, typer.Option(help="Pairing token (default: a random one when not on loopback).")
]
TimeoutOpt = Annotated[
    float | None,
    typer.Option("--timeout", help="Seconds to wait for an answer (default: no limit)."),
]
OnTimeoutOpt = Annotated[
    str,
    typer.Option(
        help="What an unanswered question leads to: 'act' (the robot tries on its own) or "
        "'ask-again' (it asks again after --retry-after seconds)."
    ),
]
RetryOpt = Annotated[float, typer.Option(help="Seconds before asking again (ask-again).")]
BitesOpt = Annotated[int, typer.Option(help="Items to acquire from the plate.")]
AttemptsOpt = Annotated[int, typer.Option(help="Attempts per item at most.")]
QuestionnaireOpt = Annotated[
    bool, typer.Option(help="Ask the four Likert questions at the end of the session.")
]
FeedbackOpt = Annotated[
    bool, typer.Option(help="M1 and M3 reuse the person's corrections (feedback store).")
]
HeteroOpt = Annotated[
    bool, typer.Option("--heterogeneity", help="The faulty food detector of the second study.")
]
EvidenceOpt = Annotated[
    bool, typer.Option("--evidence", help="Beyond the paper: evidence-aware confidences.")
]
PicturesOpt = Annotated[
    Path | None,
    typer.Option(
        help="Folder the session writes pictures to (terminal questions, annotated "
        "attempts; default: images/SESSION beside --db)."
    ),
]
ImagesOpt = Annotated[
    Path | None,
    typer.Option(
        "--images",
        help="A folder of photos of the plate instead of the simulated plate: used in sorted "
        "order, one per bite and the next after each attempt; the person reports whether each "
        "attempt worked.",
    ),
]
BackendsOpt = Annotated[
    str,
    typer.Option(
        help="offline: the models trained on the plate world; real: the models "
        "--backends-config names (VLM, GroundingDINO, the skill-parameter server)."
    ),
]
BackendsConfigOpt = Annotated[
    Path | None,
    typer.Option(
        help="YAML/JSON file naming each module's backend and its settings "
        "(examples/real_backends.yaml)."
    ),
]
WorkloadOpt = Annotated[
    Path | None,
    typer.Option(
        help="A fitted workload model (JSON, from 'workload fit --from-sessions'): the query "
        "costs; default: the paper's."
    ),
]
BACKENDS = ("offline", "real")


def _interface(kind: str, host: str, port: int, token: str | None, images: Path) -> Any:
    if kind == "terminal":
        from modularhil.interfaces.terminal import TerminalInterface

        return TerminalInterface(images=images)
    web = _web(host, port, token)
    if kind == "web":
        return web
    try:
        from modularhil.feeding.questions import VOCABULARY
        from modularhil.interfaces.voice import VoiceInterface

        return VoiceInterface(fallback=web, vocabulary=VOCABULARY)
    except (ImportError, RuntimeError, OSError) as e:
        web.close()
        raise fail(str(e)) from None


def _unavailable() -> tuple[type[Exception], ...]:
    """Errors of a missing device (microphone, speaker): stop cleanly, resumable."""
    try:
        from modularhil.interfaces.voice import VoiceUnavailable
    except ImportError:  # pragma: no cover - voice.py needs only the stdlib and numpy
        return ()
    return (VoiceUnavailable,)


def _web(host: str, port: int, token: str | None) -> Any:
    try:
        from modularhil.interfaces.web import WebInterface, pairing_banner
    except ImportError:
        raise fail("the tablet app needs the web extra: pip install 'modularhil[web]'") from None
    try:
        web = WebInterface(host=host, port=port, token=token)
    except (OSError, ValueError, RuntimeError) as e:
        raise fail(f"cannot start the tablet server on {host}:{port}: {e}") from None
    out.print(pairing_banner(web.url), highlight=False, markup=False)
    return web


def _backends_config(kind: str, path: Path | None) -> Any:
    """The checked backends configuration (None: the offline models), or one line."""
    if kind not in BACKENDS:
        raise fail(f"unknown backends {kind!r} (choose from offline, real)")
    if kind == "offline":
        if path is not None:
            raise fail("--backends-config is for --backends real")
        return None
    if path is None:
        raise fail("--backends real needs --backends-config FILE (examples/real_backends.yaml)")
    from modularhil.feeding.backends.config import BackendConfigError, load_backends_config

    try:
        return load_backends_config(path)
    except BackendConfigError as e:
        raise fail(str(e)) from None


def _models(config: Any, weights: Path | None) -> Any:
    """The four modules' backends: offline, or what the configuration names."""
    if config is None:
        return load_backends(weights)
    from modularhil.feeding.backends.config import BackendConfigError, build_backends
    from modularhil.feeding.backends.errors import BackendError

    try:
        return build_backends(config, lambda: load_backends(weights))
    except (BackendConfigError, BackendError) as e:
        raise fail(str(e)) from None


def _session_faults() -> tuple[type[Exception], ...]:
    """What stops a live session on the way (a server gone, the photos used up)."""
    from modularhil.feeding.backends.errors import BackendError
    from modularhil.feeding.photos import NoMoreImages

    return (BackendError, NoMoreImages)


def _world(spec: Any, log: Any, ui: Any, node: Any) -> Any:
    """Where the bites happen: the robot's (ROS), a folder of photos, or the simulated plate."""
    if node is not None:
        return node.world(spec, log)
    if spec.plate_source == "photos":
        from modularhil.feeding.photos import PhotoWorld

        def photos(replay: Any) -> Any:
            return PhotoWorld(
                spec.images,
                plate=spec.plate,
                session=spec.id,
                log=log,
                replay=replay,
                interface=ui,
            )

        return photos
    return None


def _open_log(log_type: Any, db: Path) -> Any:
    try:
        return log_type(db)
    except sqlite3.DatabaseError as e:
        raise fail(f"--db {db}: not a session database ({e})") from None
    except ValueError as e:  # SchemaVersionError: written by a newer version
        raise fail(f"--db {e}") from None
    except OSError as e:
        raise fail(f"--db {db}: cannot open ({e.strerror or e})") from None


def _tally(bites: list[dict[str, Any]]) -> str:
    got = sum(bool(b["success"]) for b in bites)
    asked = sum(int(b["queries"]) for b in bites)
    return f"{got} of {len(bites)} bites acquired, {asked} questions"


def run_command(
    interface: str | None,
    plate: str | None,
    method: str | None,
    participant: str,
    db: Path,
    resume: str | None,
    session: str | None,
    seed: int,
    bites: int,
    attempts: int,
    heterogeneity: bool,
    evidence: bool,
    feedback: bool,
    questionnaire: bool,
    timeout: float | None,
    on_timeout: str,
    retry_after: float,
    host: str,
    port: int,
    token: str | None,
    images: Path | None,
    weights: Path | None,
    calibration: Path | None,
    plate_source: str = "sim",
    deployment: Any = None,
    pictures: Path | None = None,
    backends: str = "offline",
    backends_config: Path | None = None,
    workload: Path | None = None,
    interval_rule: str | None = None,
) -> None:
    """Everything is checked before anything is written: a refused run leaves no file.

    ``deployment`` (the ROS node, :class:`modularhil.ros.feeding_node.FeedingNode`)
    gives the world, wraps the interface and hears every event; it is made by
    ``deployment()`` once the options are checked."""
    need_feeding_extra()
    from modularhil.feeding.session import (
        ResumeError,
        SessionSpec,
        load_spec,
        run_session,
        session_state,
    )
    from modularhil.interfaces.sessionlog import SessionLog

    if interval_rule is not None:
        check_interval_rule(interval_rule)
    config = _backends_config(backends, backends_config)
    if workload is not None:
        from modularhil.workload.loading import load_workload_file

        try:
            load_workload_file(workload)
        except ValueError as e:
            raise fail(f"--workload {e}") from None
    if images is not None:
        if plate_source == "ros":
            raise fail(
                "--images and --plate-source ros exclude each other (the camera gives frames)"
            )
        from modularhil.feeding.photos import pictures_in

        try:
            pictures_in(images)
        except ValueError as e:
            raise fail(str(e)) from None
        plate_source = "photos"
    kinds = (*INTERFACES, "ros") if deployment is not None else INTERFACES
    if interface is not None and interface not in kinds:
        raise fail(f"unknown interface {interface!r} (choose from {', '.join(kinds)})")
    if resume is None:
        if plate is None or method is None:
            raise fail("give --plate and --method (or --resume SESSION)")
        sid = session or f"{participant}-{method}-{plate}-{time.strftime('%Y%m%d-%H%M%S')}"
        try:
            spec = SessionSpec(
                id=sid,
                participant=participant,
                plate=plate,
                method=method,
                interface=interface or "terminal",
                seed=seed,
                bites=bites,
                attempts=attempts,
                heterogeneity=heterogeneity,
                evidence=evidence,
                feedback=feedback,
                questionnaire=questionnaire,
                timeout_s=timeout,
                on_timeout=on_timeout,
                retry_after_s=retry_after,
                plate_source=plate_source,
                images=str(images.resolve()) if images is not None else None,
                backends=config.describe() if config is not None else None,
                workload=str(workload.resolve()) if workload is not None else None,
                interval_rule=interval_rule or "paper",
            )
        except ValueError as e:
            raise fail(str(e)) from None
    elif not db.is_file():
        raise fail(f"no session log {db}: nothing to resume (give the log with --db)")
    models = _models(config, weights)
    confidences = load_confidences(calibration)
    log = _open_log(SessionLog, output_file(db, "--db"))
    left = "bites"
    try:
        if resume is not None:
            try:
                spec = load_spec(log, resume)
            except ResumeError as e:
                raise fail(str(e)) from None
            if spec.plate_source == "photos" and plate_source == "sim":
                plate_source = "photos"  # resumed on the same folder (kept in the spec)
            if spec.plate_source != plate_source:
                where = (
                    "'modularhil ros feeding'"
                    if spec.plate_source == "ros"
                    else ("'modularhil feeding run'")
                )
                raise fail(
                    f"session {resume!r} ran on the {spec.plate_source} plate: resume it "
                    f"with {where}"
                )
            if plate not in (None, spec.plate) or method not in (None, spec.method):
                raise fail(
                    f"session {resume!r} is {spec.method} on {spec.plate}: drop --plate and "
                    "--method when resuming"
                )
            if interval_rule not in (None, spec.interval_rule):
                raise fail(
                    f"session {resume!r} reads the calibration by the {spec.interval_rule} "
                    "interval rule: drop --interval-rule when resuming"
                )
            left = session_state(log, spec)
            if left == "nothing":
                out.print(
                    f"session {spec.id} had already finished ({spec.method} on {spec.plate}): "
                    f"{_tally(log.session_bites(spec.id))}; nothing left to do",
                    highlight=False,
                )
                return
        kind = interface or spec.interface
        pictures = pictures or db.parent / "images" / spec.id
        node = deployment() if deployment is not None else None
        stops: tuple[type[BaseException], ...] = node.stopped_errors() if node else ()
        if node is not None:
            ui = node.interface(kind, lambda: _interface(kind, host, port, token, pictures))
        else:
            ui = _interface(kind, host, port, token, pictures)
        verb = "resuming" if resume else "session"
        out.print(f"{verb} {spec.id}: {spec.method} on {spec.plate}, log {db}", highlight=False)
        if resume and kind != spec.interface:
            out.print(f"(recorded with {spec.interface}; answering by {kind})", highlight=False)
        if resume and left == "questionnaire":
            out.print("(every bite is done: only the questionnaire is left)", highlight=False)
        out.print(f"(if it stops, go on with --resume {spec.id})", highlight=False)
        try:
            result = run_session(
                spec,
                ui,
                log=log,
                backends=models,
                confidences=confidences,
                resume=resume is not None,
                images=pictures,
                world=_world(spec, log, ui, node),
                listener=node.listener if node is not None else None,
            )
        except ResumeError as e:
            raise fail(str(e)) from None
        except _session_faults() as e:
            log.end_session(spec.id, status=f"stopped: {e}")
            raise fail(f"{e}; the session is saved: go on with --resume {spec.id}") from None
        except stops as e:
            reason = node.stop_reason(e) if node is not None else str(e)
            log.end_session(spec.id, status=f"stopped: {reason}")
            raise fail(f"{reason}; the session is saved: go on with --resume {spec.id}") from None
        except _unavailable() as e:
            raise fail(f"{e}; the session is saved: go on with --resume {spec.id}") from None
        except (EOFError, KeyboardInterrupt):
            raise fail(f"stopped; go on with --resume {spec.id}") from None
        finally:
            ui.close()
            if node is not None:
                node.close()
    finally:
        log.close()
    replayed = f" ({result.replayed_events} events replayed from the log)" if resume else ""
    if result.finished_before:
        done = "questionnaire recorded" if result.questionnaire is not None else "done"
        out.print(f"{done}; session {spec.id}: {_tally(result.bites)}", highlight=False)
    else:
        out.print(f"done: {_tally(result.bites)}{replayed}", highlight=False)


@feeding_app.command("run")
def feeding_run(
    interface: Annotated[
        str | None,
        typer.Option(
            help="How the person answers: web (tablet), voice or terminal (default: terminal; "
            "with --resume, the interface the session was recorded with)."
        ),
    ] = None,
    plate: PlateOpt = None,
    method: MethodOpt = None,
    participant: ParticipantOpt = "P01",
    db: DbOpt = Path("sessions.sqlite"),
    resume: ResumeOpt = None,
    session: SessionOpt = None,
    seed: SeedOpt = 0,
    bites: BitesOpt = 5,
    attempts: AttemptsOpt = 3,
    heterogeneity: HeteroOpt = False,
    evidence: EvidenceOpt = False,
    feedback: FeedbackOpt = True,
    questionnaire: QuestionnaireOpt = True,
    timeout: TimeoutOpt = None,
    on_timeout: OnTimeoutOpt = "act",
    retry_after: RetryOpt = 30.0,
    host: HostOpt = "127.0.0.1",
    port: PortOpt = 8765,
    token: TokenOpt = None,
    images: ImagesOpt = None,
    pictures: PicturesOpt = None,
    backends: BackendsOpt = "offline",
    backends_config: BackendsConfigOpt = None,
    workload: WorkloadOpt = None,
    weights: WeightsOpt = None,
    calibration: CalibrationOpt = None,
    interval_rule: SessionIntervalRuleOpt = None,
) -> None:
    """A feeding session with a person, on the simulated plate or on photos (--images),
    with the offline models or real ones (--backends real): every event is logged
    before the robot acts, and a stopped session resumes with --resume."""
    run_command(**locals())


@app.command("serve")
def serve(
    plate: PlateOpt = None,
    method: MethodOpt = None,
    participant: ParticipantOpt = "P01",
    db: DbOpt = Path("sessions.sqlite"),
    resume: ResumeOpt = None,
    session: SessionOpt = None,
    seed: SeedOpt = 0,
    host: HostOpt = "127.0.0.1",
    port: PortOpt = 8765,
    token: TokenOpt = None,
    timeout: TimeoutOpt = None,
    on_timeout: OnTimeoutOpt = "act",
    retry_after: RetryOpt = 30.0,
    questionnaire: QuestionnaireOpt = True,
    images: ImagesOpt = None,
    backends: BackendsOpt = "offline",
    backends_config: BackendsConfigOpt = None,
    workload: WorkloadOpt = None,
    weights: WeightsOpt = None,
    calibration: CalibrationOpt = None,
    interval_rule: SessionIntervalRuleOpt = None,
) -> None:
    """Serve the tablet app and run a feeding session through it (the same as
    'feeding run --interface web')."""
    run_command(
        interface="web",
        bites=5,
        attempts=3,
        heterogeneity=False,
        evidence=False,
        feedback=True,
        **locals(),
    )
