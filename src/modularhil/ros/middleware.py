"""The one module that speaks to ROS 1 (rospy): everything else uses these calls.

The nodes of :mod:`modularhil.ros` exchange JSON objects in ``std_msgs/String``
(no catkin build, no generated message types: a lab's tablet app reads them through
rosbridge as they are) and camera frames as ``sensor_msgs/Image`` and
``sensor_msgs/CameraInfo``, converted with numpy (:mod:`modularhil.ros.images`).
Porting to ROS 2 means rewriting this file on rclpy (docs/ros.md says how each call
maps); no other module imports rospy, and tests/test_architecture.py checks it.

API (one node per process, as rospy requires):

* :func:`init_node` -- checks the master answers (else :class:`MasterLost`, one line),
  then registers the node with signals left to Python (Ctrl-C is KeyboardInterrupt);
* :class:`JsonPublisher` / :func:`subscribe_json` -- JSON objects on String topics; a
  message that is not a JSON object goes to ``on_bad(raw, reason)``, never to the
  callback;
* :class:`ImagePublisher` / :func:`subscribe_image`, :class:`CameraInfoPublisher` /
  :func:`subscribe_camera_info` -- frames as :class:`~modularhil.ros.images.Frame`;
* :class:`MasterWatch` -- notices within ``interval_s`` + 1 s that the master has gone
  or was restarted (a restarted master has forgotten every registration).

Callbacks run on rospy's receive threads: keep them short, hand work to a queue.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import xmlrpc.client
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from modularhil.ros.images import CameraInfo, Frame, ImageEncodingError, decode_image, encode_image

APT_PACKAGES = (
    "ros-core python3-rospy python3-sensor-msgs python3-std-msgs python3-geometry-msgs "
    "python3-std-srvs python3-rostopic"
)
"""Debian's ROS 1 packages the nodes need (rospy lives under /usr/bin/python3)."""


class RosUnavailable(RuntimeError):
    """rospy cannot be imported in this interpreter."""


class MasterLost(RuntimeError):
    """No ROS master answers at ROS_MASTER_URI, or it went away or restarted."""


def _rospy() -> Any:
    try:
        import rospy
    except ImportError:
        raise RosUnavailable(
            "ROS 1 is not importable here (rospy): install it with apt-get install "
            f"{APT_PACKAGES}, and use a venv made by /usr/bin/python3 -m venv "
            "--system-site-packages"
        ) from None
    return rospy


def ros_available() -> bool:
    """Whether rospy and the message packages import in this interpreter."""
    try:
        _rospy()
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    except (RosUnavailable, ImportError):
        return False
    return True


def require_ros() -> None:
    """Raise :class:`RosUnavailable` (with how to install ROS) where rospy is absent."""
    _rospy()


def master_uri() -> str:
    """The master this process talks to (ROS_MASTER_URI, rospy's default otherwise)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311/")


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> Any:
        conn = super().make_connection(host)
        conn.timeout = self.timeout_s
        return conn


def master_pid(uri: str | None = None, timeout_s: float = 1.0) -> int:
    """The master's process id (it changes when the master restarts); raises
    :class:`MasterLost` when nothing answers within ``timeout_s``."""
    uri = uri or master_uri()
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))
    try:
        reply: Any = proxy.getPid("/modularhil")
        code, msg, pid = reply
    except (OSError, xmlrpc.client.Error) as e:
        raise MasterLost(
            f"no ROS master at {uri} ({e}): start roscore or set ROS_MASTER_URI"
        ) from None
    if code != 1:
        raise MasterLost(f"the ROS master at {uri} refused getPid: {msg}")
    return int(pid)


MASTER_WAIT_S = 5.0
"""How long a node waits for the master at start by default (``--master-wait``)."""


def init_node(
    name: str, *, anonymous: bool = False, master_timeout_s: float = MASTER_WAIT_S
) -> None:
    """Register this process as node ``name`` (see the module doc), once a master
    answers; raises :class:`MasterLost` if none does within ``master_timeout_s``."""
    rospy = _rospy()
    deadline = time.monotonic() + master_timeout_s
    while True:
        try:
            master_pid(timeout_s=max(0.1, min(1.0, master_timeout_s)))
            break
        except MasterLost:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.2)
    rospy.init_node(name, anonymous=anonymous, disable_signals=True)
    _quiet_console()


def _quiet_console() -> None:
    """rospy's own log lines stay in its log files (ROS_HOME/log), off the console: a
    node says what went wrong in one line of its own (a lost master otherwise comes
    with rospy's warnings about the connections it broke)."""
    for name in ("rosout", "rospy"):
        for handler in logging.getLogger(name).handlers:
            console = type(handler).__name__ == "RosStreamHandler" or (
                isinstance(handler, logging.StreamHandler)
                and not isinstance(handler, logging.FileHandler)
            )
            if console:  # rosgraph's RosStreamHandler is a plain logging.Handler
                handler.setLevel(logging.CRITICAL + 1)


def is_shutdown() -> bool:
    return bool(_rospy().is_shutdown())


def shutdown(reason: str) -> None:
    _rospy().signal_shutdown(reason)


def node_name() -> str:
    return str(_rospy().get_name())


def _string_type() -> Any:
    from std_msgs.msg import String

    return String


class JsonPublisher:
    """Publishes JSON objects on a ``std_msgs/String`` topic."""

    def __init__(self, topic: str, *, latch: bool = False, queue_size: int = 100) -> None:
        rospy = _rospy()
        self.topic = topic
        self._string = _string_type()
        self._pub = rospy.Publisher(
            topic, self._string, queue_size=queue_size, latch=latch, tcp_nodelay=True
        )

    def publish(self, data: Mapping[str, Any]) -> None:
        self._pub.publish(self._string(data=json.dumps(dict(data), separators=(",", ":"))))

    def subscribers(self) -> int:
        return int(self._pub.get_num_connections())

    def wait_for_subscribers(self, n: int = 1, timeout_s: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while self.subscribers() < n:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        self._pub.unregister()


class Subscription:
    """A live subscription; :meth:`close` ends it."""

    def __init__(self, sub: Any) -> None:
        self._sub = sub

    @property
    def publishers(self) -> int:
        return int(self._sub.get_num_connections())

    def close(self) -> None:
        self._sub.unregister()


def parse_json_object(raw: str) -> dict[str, Any]:
    """``raw`` as a JSON object, or ValueError saying why not."""
    try:
        data = json.loads(raw)
    except (TypeError, ValueError) as e:
        raise ValueError(f"not JSON ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"a JSON object was expected, got {type(data).__name__}")
    return data


def subscribe_json(
    topic: str,
    callback: Callable[[dict[str, Any]], None],
    *,
    on_bad: Callable[[str, str], None] | None = None,
    queue_size: int = 100,
) -> Subscription:
    """Call ``callback(obj)`` for each JSON object published on ``topic``."""
    rospy = _rospy()

    def receive(msg: Any) -> None:
        raw = msg.data
        try:
            data = parse_json_object(raw)
        except ValueError as e:
            if on_bad is not None:
                on_bad(raw, str(e))
            return
        callback(data)

    return Subscription(
        rospy.Subscriber(topic, _string_type(), receive, queue_size=queue_size, tcp_nodelay=True)
    )


def _header(stamp: float | None, frame_id: str) -> Any:
    rospy = _rospy()
    from std_msgs.msg import Header

    return Header(
        stamp=rospy.Time.from_sec(time.time() if stamp is None else stamp), frame_id=frame_id
    )


class ImagePublisher:
    """Publishes numpy frames as ``sensor_msgs/Image`` (colour arrays are RGB)."""

    def __init__(self, topic: str, *, queue_size: int = 2, latch: bool = False) -> None:
        from sensor_msgs.msg import Image

        self._image = Image
        self._pub = _rospy().Publisher(topic, Image, queue_size=queue_size, latch=latch)
        self.topic = topic

    def publish(
        self,
        array: np.ndarray,
        encoding: str,
        *,
        stamp: float | None = None,
        frame_id: str = "camera_color_optical_frame",
    ) -> None:
        height, width, step, data, big = encode_image(array, encoding)
        self._pub.publish(
            self._image(
                header=_header(stamp, frame_id),
                height=height,
                width=width,
                encoding=encoding,
                is_bigendian=int(big),
                step=step,
                data=data,
            )
        )

    def subscribers(self) -> int:
        return int(self._pub.get_num_connections())

    def close(self) -> None:
        self._pub.unregister()


def subscribe_image(
    topic: str,
    callback: Callable[[Frame], None],
    *,
    on_bad: Callable[[str, str], None] | None = None,
) -> Subscription:
    """Call ``callback(frame)`` for each image on ``topic``; an unreadable one (say an
    unsupported encoding) goes to ``on_bad(encoding, reason)``."""
    from sensor_msgs.msg import Image

    def receive(msg: Any) -> None:
        try:
            array = decode_image(
                msg.encoding, msg.height, msg.width, msg.step, msg.data, bool(msg.is_bigendian)
            )
        except ImageEncodingError as e:
            if on_bad is not None:
                on_bad(str(msg.encoding), str(e))
            return
        callback(Frame(array, str(msg.encoding), msg.header.stamp.to_sec(), msg.header.frame_id))

    return Subscription(_rospy().Subscriber(topic, Image, receive, queue_size=1, buff_size=2**24))


class CameraInfoPublisher:
    def __init__(self, topic: str, *, latch: bool = False) -> None:
        from sensor_msgs.msg import CameraInfo as Info

        self._info = Info
        self._pub = _rospy().Publisher(topic, Info, queue_size=2, latch=latch)

    def publish(self, info: CameraInfo, *, stamp: float | None = None) -> None:
        k = list(info.k)
        p = [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]
        self._pub.publish(
            self._info(
                header=_header(stamp if stamp is not None else info.stamp or None, info.frame_id),
                height=info.height,
                width=info.width,
                distortion_model=info.distortion_model,
                D=list(info.d),
                K=k,
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=p,
            )
        )

    def close(self) -> None:
        self._pub.unregister()


def subscribe_camera_info(topic: str, callback: Callable[[CameraInfo], None]) -> Subscription:
    from sensor_msgs.msg import CameraInfo as Info

    def receive(msg: Any) -> None:
        callback(
            CameraInfo(
                width=int(msg.width),
                height=int(msg.height),
                k=tuple(float(v) for v in msg.K),
                frame_id=str(msg.header.frame_id),
                distortion_model=str(msg.distortion_model),
                d=tuple(float(v) for v in msg.D),
                stamp=msg.header.stamp.to_sec(),
            )
        )

    return Subscription(_rospy().Subscriber(topic, Info, receive, queue_size=2))


class MasterWatch:
    """Calls ``on_lost(reason)`` once when the master stops answering or restarts."""

    def __init__(self, on_lost: Callable[[str], None], interval_s: float = 1.0) -> None:
        self.on_lost = on_lost
        self.interval_s = float(interval_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="master-watch", daemon=True)
        self._pid: int | None = None

    def start(self) -> MasterWatch:
        self._pid = master_pid(timeout_s=1.0)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        uri = master_uri()
        while not self._stop.wait(self.interval_s):
            try:
                pid = master_pid(uri, timeout_s=1.0)
            except MasterLost:
                self.on_lost(f"the ROS master at {uri} stopped answering")
                return
            if pid != self._pid:
                self.on_lost(f"the ROS master at {uri} restarted (pid {self._pid} -> {pid})")
                return
