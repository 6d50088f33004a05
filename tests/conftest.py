"""Shared pytest configuration: Hypothesis profiles.

``default``: random examples, no deadline (the reference selectors build networkx
graphs, so per-example time varies). ``ci``: the same but derandomized, so a CI run
is reproducible; it is loaded when the environment variable ``CI`` is set.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("default", deadline=None)
settings.register_profile("ci", deadline=None, derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "default")

from rostools import roscore  # noqa: E402, F401  (the real-ROS fixture, for every test file)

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


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable otherwise
