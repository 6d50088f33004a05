"""``modularhil ros feeding``: the feeding session of ``feeding run`` on a ROS robot
(camera frames in, attempts out; see :mod:`modularhil.ros.feeding_node`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from modularhil.cli.common import fail, out
from modularhil.cli.feeding_common import check_interval_rule, need_feeding_extra
from modularhil.cli.options import CalibrationOpt, SeedOpt, SessionIntervalRuleOpt, WeightsOpt
from modularhil.cli.ros_common import MasterWaitOpt, need_ros, ros_app
from modularhil.cli.session import (
    AttemptsOpt,
    BackendsConfigOpt,
    BackendsOpt,
    BitesOpt,
    DbOpt,
    EvidenceOpt,
    FeedbackOpt,
    HostOpt,
    MethodOpt,
    OnTimeoutOpt,
    ParticipantOpt,
    PicturesOpt,
    PortOpt,
    QuestionnaireOpt,
    ResumeOpt,
    RetryOpt,
    SessionOpt,
    TimeoutOpt,
    TokenOpt,
    WorkloadOpt,
    run_command,
)
from modularhil.ros.middleware import MASTER_WAIT_S

PLATE_SOURCES = ("ros", "sim")


@ros_app.command("feeding")
def ros_feeding(
    plate_source: Annotated[
        str,
        typer.Option(
            help="Where the plate is: ros (the camera on /camera/color/image_raw and the "
            "arm behind /modularhil/execute) or sim (the simulated plate, with the "
            "questions and events still on the topics)."
        ),
    ] = "ros",
    plate: Annotated[
        str | None,
        typer.Option(help="The plate's menu (savory-salad, thanksgiving, mixed-salad, ...)."),
    ] = None,
    method: MethodOpt = None,
    interface: Annotated[
        str | None,
        typer.Option(
            help="How the person answers: web (tablet), voice, terminal, or ros (only "
            "/modularhil/answer: a lab's own tablet app). With web, voice and terminal, "
            "answers on /modularhil/answer count too: the first valid one wins. Default: "
            "terminal (with --resume: as recorded)."
        ),
    ] = None,
    participant: ParticipantOpt = "P01",
    db: DbOpt = Path("sessions.sqlite"),
    resume: ResumeOpt = None,
    session: SessionOpt = None,
    seed: SeedOpt = 0,
    bites: BitesOpt = 5,
    attempts: AttemptsOpt = 3,
    evidence: EvidenceOpt = False,
    feedback: FeedbackOpt = True,
    questionnaire: QuestionnaireOpt = True,
    timeout: TimeoutOpt = None,
    on_timeout: OnTimeoutOpt = "act",
    retry_after: RetryOpt = 30.0,
    camera_timeout: Annotated[
        float,
        typer.Option(min=0.1, help="Seconds to wait for a fresh camera frame before stopping."),
    ] = 10.0,
    execute_timeout: Annotated[
        float,
        typer.Option(min=0.1, help="Seconds to wait for the robot's reply to an attempt."),
    ] = 60.0,
    master_wait: MasterWaitOpt = MASTER_WAIT_S,
    host: HostOpt = "127.0.0.1",
    port: PortOpt = 8765,
    token: TokenOpt = None,
    pictures: PicturesOpt = None,
    backends: BackendsOpt = "offline",
    backends_config: BackendsConfigOpt = None,
    workload: WorkloadOpt = None,
    weights: WeightsOpt = None,
    calibration: CalibrationOpt = None,
    interval_rule: SessionIntervalRuleOpt = None,
) -> None:
    """A feeding session on a ROS robot: the same loop, log, resume and timeouts as
    'feeding run', on the camera's latest frame (a fresh one after every attempt),
    with each attempt sent to the arm on /modularhil/execute. Any message on
    /modularhil/abort stops it at once; --resume goes on."""
    if interval_rule is not None:
        check_interval_rule(interval_rule)  # before the ROS check: a typo is one line anywhere
    need_feeding_extra()
    need_ros()
    if plate_source not in PLATE_SOURCES:
        raise fail(f"unknown plate source {plate_source!r} (choose from ros, sim)")

    def deployment() -> Any:
        from modularhil.ros.feeding_node import FeedingNode
        from modularhil.ros.middleware import MasterLost

        try:
            return FeedingNode(
                camera_timeout_s=camera_timeout,
                execute_timeout_s=execute_timeout,
                master_wait_s=master_wait,
                say=lambda line: out.print(line, highlight=False, markup=False),
            )
        except MasterLost as e:
            raise fail(str(e)) from None

    run_command(
        interface=interface,
        plate=plate,
        method=method,
        participant=participant,
        db=db,
        resume=resume,
        session=session,
        seed=seed,
        bites=bites,
        attempts=attempts,
        heterogeneity=False,
        evidence=evidence,
        feedback=feedback,
        questionnaire=questionnaire,
        timeout=timeout,
        on_timeout=on_timeout,
        retry_after=retry_after,
        host=host,
        port=port,
        token=token,
        images=None,
        pictures=pictures,
        backends=backends,
        backends_config=backends_config,
        workload=workload,
        weights=weights,
        calibration=calibration,
        interval_rule=interval_rule,
        plate_source=plate_source,
        deployment=deployment,
    )
