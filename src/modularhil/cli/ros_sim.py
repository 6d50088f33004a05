"""``modularhil ros sim-robot`` (the plate world as a ROS robot) and ``modularhil ros
launch`` (roslaunch on the shipped deployment, no catkin workspace needed)."""

from __future__ import annotations

import os
import queue
import shutil
import signal
import stat
import sys
import tempfile
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from modularhil.cli.common import err, fail
from modularhil.cli.options import SeedOpt, finite
from modularhil.cli.ros_common import MasterWaitOpt, need_ros, ros_app
from modularhil.feeding.execution import RESIDUAL_FAILURE
from modularhil.feeding.foods import PLATES
from modularhil.ros.middleware import MASTER_WAIT_S


def _plate(value: str) -> str:
    if value not in PLATES:
        raise typer.BadParameter(f"unknown plate {value!r} (choose from {', '.join(PLATES)})")
    return value


def _encoding(value: str) -> str:
    if value not in ("rgb8", "bgr8"):
        raise typer.BadParameter(f"must be rgb8 or bgr8, got {value!r}")
    return value


def _log(line: str) -> None:
    err.print(line, highlight=False, markup=False, soft_wrap=True)


@ros_app.command("sim-robot")
def sim_robot(
    plate: Annotated[
        str,
        typer.Option(
            help=f"The plate in front of the robot: {', '.join(PLATES)}.", callback=_plate
        ),
    ] = "thanksgiving",
    seed: SeedOpt = 0,
    rate: Annotated[
        float,
        typer.Option(
            help="Camera frames per second, in (0, 30].", callback=finite(0, 30, lo_open=True)
        ),
    ] = 2.0,
    encoding: Annotated[
        str,
        typer.Option(
            help="Colour image encoding: rgb8 or bgr8 (as many drivers send).", callback=_encoding
        ),
    ] = "rgb8",
    residual: Annotated[
        float,
        typer.Option(
            help="Probability that a correct attempt still fails (the item slips), in [0, 1].",
            callback=finite(0, 1),
        ),
    ] = RESIDUAL_FAILURE,
    delay: Annotated[
        float,
        typer.Option(
            help="Simulated execution time of an attempt, seconds in [0, 60].",
            callback=finite(0, 60),
        ),
    ] = 0.5,
    master_wait: MasterWaitOpt = MASTER_WAIT_S,
) -> None:
    """The plate world as a ROS 1 robot: publishes camera frames of the seeded plate
    (the same plate as 'feeding run --seed') and executes attempts sent on
    /modularhil/execute, replying on /modularhil/execute/result. Runs until Ctrl-C or
    SIGTERM; exits with code 1 when the ROS master goes away."""
    need_ros()
    from modularhil.ros.middleware import MasterLost
    from modularhil.ros.sim_robot import Message, SimOptions, Stop, run_node

    # SimpleQueue.put may be called from a signal handler (Queue.put could deadlock)
    inbox: queue.SimpleQueue[Message] = queue.SimpleQueue()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        inbox.put(Stop(f"stopped by {signal.Signals(signum).name}"))

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    options = SimOptions(plate, seed, rate, encoding, residual, delay, master_wait_s=master_wait)
    try:
        stop = run_node(options, inbox, _log)
    except MasterLost as e:
        raise fail(str(e)) from None
    if stop.lost:
        fail(f"{stop.reason}; the sim robot stops")
        sys.stderr.flush()
        os._exit(1)  # ROS's exit handlers would wait on the vanished master
    _log(f"sim robot: {stop.reason}")


LAUNCH_DIR = Path(__file__).resolve().parent.parent / "ros" / "launch"
"""The roslaunch package ``modularhil_ros`` shipped inside the Python package."""
LAUNCH_NODE = "scripts/modularhil_node"


def _package_dir() -> Path:
    """The package dir with its node script executable (an install may have dropped
    the bit; then a private copy is made)."""
    script = LAUNCH_DIR / LAUNCH_NODE
    if not script.is_file():
        raise fail(f"{LAUNCH_DIR}: the roslaunch package is missing from this install")
    mode = script.stat().st_mode
    if mode & stat.S_IXUSR:
        return LAUNCH_DIR
    try:
        script.chmod(mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return LAUNCH_DIR
    except OSError:
        copy = Path(tempfile.mkdtemp(prefix="modularhil-ros-")) / "launch"
        shutil.copytree(LAUNCH_DIR, copy)
        (copy / LAUNCH_NODE).chmod(mode | stat.S_IXUSR)
        return copy


@ros_app.command(
    "launch",
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
)
def launch(
    ctx: typer.Context,
    file: Annotated[
        str, typer.Option(help="Launch file of the shipped package to run.")
    ] = "deployment.launch",
) -> None:
    """Run roslaunch on the shipped deployment (a master, the sim robot and the feeding
    loop) without a catkin workspace. Pass launch arguments as NAME:=VALUE: plate,
    seed, method, interface, db, port, rate, encoding, feeding (false: no feeding
    loop); relative paths are taken from this directory."""
    need_ros()
    extra = list(ctx.args)
    for arg in extra:
        if ":=" not in arg:
            raise fail(f"unexpected argument {arg!r}: launch arguments are NAME:=VALUE")
    roslaunch = shutil.which("roslaunch")
    if roslaunch is None:
        raise fail("roslaunch is not on PATH: apt-get install ros-core")
    package = _package_dir()
    if not (package / file).is_file():
        raise fail(f"no launch file {file!r} in {package}")
    env = dict(os.environ)
    paths = [str(package), *(p for p in env.get("ROS_PACKAGE_PATH", "").split(":") if p)]
    env["ROS_PACKAGE_PATH"] = ":".join(paths)
    env["MODULARHIL_PYTHON"] = sys.executable
    env["PWD"] = os.getcwd()  # the launch file's workdir: where relative paths start
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(roslaunch, [roslaunch, str(package / file), *extra], env)
