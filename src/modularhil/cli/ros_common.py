"""The ``modularhil ros`` command group (``advisor``, ``feeding``, ``sim-robot``) and
the check every ROS command makes first: rospy importable, else one line."""

from __future__ import annotations

from typing import Annotated

import typer

from modularhil.cli.common import app, fail
from modularhil.cli.options import finite

ros_app = typer.Typer(
    help="Run on a ROS 1 robot stack: the decision service any modular robot can call, "
    "the bite-acquisition loop on a ROS camera and arm, and the plate world as a "
    "simulated ROS robot.",
    no_args_is_help=True,
)
app.add_typer(ros_app, name="ros")

MasterWaitOpt = Annotated[
    float,
    typer.Option(
        help="Seconds to wait for the ROS master at start (a launch may start the node "
        "before roscore answers), in [0, 600]; then one error line and exit code 1.",
        callback=finite(0, 600),
    ),
]
"""``--master-wait``, the same on every ROS command."""


def need_ros() -> None:
    """Exit with one line (naming the apt packages) when rospy is not importable."""
    from modularhil.ros.middleware import RosUnavailable, require_ros

    try:
        require_ros()
    except RosUnavailable as e:
        raise fail(str(e)) from None
