"""Shared pytest configuration: Hypothesis profiles.

``default``: random examples, no deadline (the reference selectors build networkx
graphs, so per-example time varies). ``ci``: the same but derandomized, so a CI run
is reproducible; it is loaded when the environment variable ``CI`` is set.
"""

from __future__ import annotations

import compileall
import os
from pathlib import Path

from hypothesis import settings

settings.register_profile("default", deadline=None)
settings.register_profile("ci", deadline=None, derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "default")

# the ROS fixtures, for every test file
from rostools import no_master, real_roscore, roscore  # noqa: E402, F401

# The files that take longest (wall time on 2 cores), started first: the workers take
# whole files (``--dist loadfile``) in collection order, so a long file collected last
# would run alone at the end while the other worker sits idle.
LONGEST_FIRST = (
    "test_ros_feeding.py",
    "test_feeding_study.py",
    "test_session_kill.py",
    "test_frame_cache.py",
    "test_ros_sim_robot.py",
    "test_selectors_reference.py",
    "test_session_kill_web.py",
    "test_feeding_calibration.py",
    "test_ros_advisor.py",
    "test_small_graph_selectors.py",
    "test_beyond.py",
)


def pytest_configure(config):
    """Byte-compile the package once, before any worker or subprocess starts.

    Where ``PYTHONDONTWRITEBYTECODE`` is set (as on the CI machines) Python never
    caches the package's bytecode, so each of the suite's few hundred subprocesses
    (the CLI, the ROS nodes, the kill-and-resume sessions) would compile all of it
    again: 0.5 s instead of 0.3 s to import the CLI. The cache is read even when
    writing is off; compiling is skipped for files already up to date."""
    if not hasattr(config, "workerinput"):  # the controller, not an xdist worker
        package = Path(__file__).resolve().parents[1] / "src" / "modularhil"
        compileall.compile_dir(package, quiet=1)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable otherwise
