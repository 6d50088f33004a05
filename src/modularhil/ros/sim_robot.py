"""The plate world as a ROS 1 robot: a camera that shows the plate, an arm that tries.

``modularhil ros sim-robot`` stands in for the feeding robot so the ROS deployment
(``modularhil ros feeding``) can be run and tested end to end without hardware. It
publishes the seeded plate (:func:`~modularhil.feeding.plate.generate_plate`) as a
RealSense-like camera would, and answers attempt requests with the plate world's own
outcome model (:func:`~modularhil.feeding.execution.execute_attempt`); an acquired
item leaves the plate and the next frame shows it gone, and a failed attempt may push,
turn or split what it touched (the plate world's dynamics,
:func:`~modularhil.feeding.execution.plate_after_failure`), as the next frame shows.
docs/ros-sim-robot.md documents the topics and messages.

Everything but :func:`run_node` is plain Python (the depth and camera model, request
parsing, the attempt rules, the serving loop over a small :class:`RobotIO`), so it
is tested without ROS; :func:`run_node` wires the loop to
:mod:`modularhil.ros.middleware`, the only module that speaks ROS.
"""

from __future__ import annotations

import json
import math
import queue
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from modularhil.feeding.execution import (
    RESIDUAL_FAILURE,
    Params,
    execute_attempt,
    plate_after_failure,
)
from modularhil.feeding.plate import Box, Plate, generate_plate
from modularhil.feeding.study import plate_seed
from modularhil.ros.images import CameraInfo
from modularhil.ros.middleware import MASTER_WAIT_S

COLOR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"
EXECUTE_TOPIC = "/modularhil/execute"
RESULT_TOPIC = "/modularhil/execute/result"
ABORT_TOPIC = "/modularhil/abort"
FRAME_ID = "camera_color_optical_frame"
NODE_NAME = "sim_robot"
COLOUR_ENCODINGS = ("rgb8", "bgr8")

HFOV_DEG = 60.0
"""Horizontal field of view of the simulated colour camera; pixels are square and the
principal point is the image centre, so fx = fy = (width / 2) / tan(HFOV / 2)."""
TABLE_MM = 500
"""The camera looks straight down at the table from this distance (millimetres)."""
PLATE_MM = 15
"""The plate's surface is this much nearer the camera than the table."""
ITEM_HEIGHT_SCALE = 1.0
"""An item is as tall as its minor semi-axis measured on the plate (its size in
pixels times the millimetres a pixel spans at the plate's distance), flat topped."""
STAMP_GAP_S = 0.001
"""The frame after a reply is stamped at least this much after the reply's stamp
(ROS stamps are integer nanoseconds, so a float that close could round onto it)."""
MAX_REMEMBERED = 10_000
"""Replies kept by id for repeated requests (a session sends a few dozen)."""


# -- the camera ---------------------------------------------------------------------


def camera_info(width: int, height: int, hfov_deg: float = HFOV_DEG) -> CameraInfo:
    """The pinhole model of the simulated camera (no distortion)."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    k = (f, 0.0, width / 2, 0.0, f, height / 2, 0.0, 0.0, 1.0)
    return CameraInfo(width=width, height=height, k=k, frame_id=FRAME_ID)


def item_height_mm(minor_axis_px: float, focal_px: float) -> float:
    """How far an item stands above the plate: see :data:`ITEM_HEIGHT_SCALE`."""
    return ITEM_HEIGHT_SCALE * minor_axis_px * (TABLE_MM - PLATE_MM) / focal_px


def depth_image(plate: Plate, focal_px: float) -> npt.NDArray[np.uint16]:
    """The aligned depth frame (16UC1, millimetres) of ``plate``'s current state.

    The table is :data:`TABLE_MM` from the camera, the plate's disc :data:`PLATE_MM`
    nearer, and each pixel that shows an item (the plate's label map) is raised by
    that item's :func:`item_height_mm`; a picked-up item's pixels are plate again."""
    h, w = plate.labels.shape
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = plate.center
    depth = np.full((h, w), float(TABLE_MM))
    depth[(xx - cx) ** 2 + (yy - cy) ** 2 <= plate.radius**2] = TABLE_MM - PLATE_MM
    raised = np.array([item_height_mm(item.axes[1], focal_px) for item in plate.items] + [0.0])
    shown = plate.labels >= 0
    depth[shown] = TABLE_MM - PLATE_MM - raised[plate.labels[shown]]
    out: npt.NDArray[np.uint16] = np.rint(depth).astype(np.uint16)
    return out


# -- requests -------------------------------------------------------------------------


class BadRequest(ValueError):
    """An execute request that cannot be run; ``request_id`` is echoed in the error
    reply when the request had a usable id (else it is only logged)."""

    def __init__(self, reason: str, request_id: str | int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.request_id = request_id


@dataclass(frozen=True)
class AttemptRequest:
    """One attempt the client asks for (see docs/ros-sim-robot.md)."""

    id: str | int
    skill: str
    food: str
    box: Box
    params: Params
    """The two keypoints flattened (x1, y1, x2, y2), as the outcome model takes them."""
    depth_mm: tuple[float, float] | None = None
    frame_stamp: float | None = None


def _usable_id(value: Any) -> str | int | None:
    if isinstance(value, str) and 0 < len(value) <= 200:
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    return None


def _number(value: Any, what: str, rid: str | int) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise BadRequest(f"{what} must be a finite number, got {value!r}", rid)
    return float(value)


def _numbers(value: Any, n: int, what: str, rid: str | int) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise BadRequest(f"{what} must be a list of {n} numbers, got {value!r}", rid)
    return tuple(_number(v, what, rid) for v in value)


def parse_request(data: Mapping[str, Any]) -> AttemptRequest:
    """The attempt in a decoded request, or :class:`BadRequest` saying what is wrong.

    Required: ``id`` (a non-empty string of at most 200 characters, or an integer),
    ``skill``, ``food`` (non-empty strings), ``box`` (4 numbers) and ``keypoints``
    (two [x, y] pairs). ``depth_mm`` (2 numbers or null) and ``frame_stamp`` (a number
    or null) are optional: the simulated arm does not need them, but a malformed one
    is refused as a real arm would refuse it."""
    raw_id = data.get("id")
    rid = _usable_id(raw_id)
    if rid is None:
        why = "missing field 'id'" if raw_id is None else f"unusable id {raw_id!r}"
        raise BadRequest(f"{why} (a non-empty string of at most 200 characters or an integer)")
    for key in ("skill", "food", "box", "keypoints"):
        if key not in data:
            raise BadRequest(f"missing field {key!r}", rid)
    skill, food = data["skill"], data["food"]
    for key, value in (("skill", skill), ("food", food)):
        if not isinstance(value, str) or not value:
            raise BadRequest(f"{key} must be a non-empty string, got {value!r}", rid)
    box = _numbers(data["box"], 4, "box", rid)
    kps = data["keypoints"]
    if not isinstance(kps, list | tuple) or len(kps) != 2:
        raise BadRequest(f"keypoints must be two [x, y] pairs, got {kps!r}", rid)
    p1 = _numbers(kps[0], 2, "keypoints", rid)
    p2 = _numbers(kps[1], 2, "keypoints", rid)
    depth = data.get("depth_mm")
    depth_mm = None
    if depth is not None:
        d1, d2 = _numbers(depth, 2, "depth_mm", rid)
        depth_mm = (d1, d2)
    stamp = data.get("frame_stamp")
    frame_stamp = None if stamp is None else _number(stamp, "frame_stamp", rid)
    return AttemptRequest(
        id=rid,
        skill=skill,
        food=food,
        box=(box[0], box[1], box[2], box[3]),
        params=(p1[0], p1[1], p2[0], p2[1]),
        depth_mm=depth_mm,
        frame_stamp=frame_stamp,
    )


_ID_IN_TEXT = re.compile(r'"id"\s*:\s*("(?:[^"\\]|\\.)*"|-?\d+)')


def id_in_text(raw: str) -> str | int | None:
    """The id of a request that is not a JSON object, when one can still be read
    from its text, so the client gets an error reply instead of waiting."""
    m = _ID_IN_TEXT.search(raw)
    if m is None:
        return None
    try:
        return _usable_id(json.loads(m.group(1)))
    except ValueError:
        return None


# -- the robot ------------------------------------------------------------------------


def attempt_rng(seed: int, attempt: int) -> np.random.Generator:
    """The outcome model's noise for the ``attempt``-th executed attempt (from 1)."""
    return np.random.default_rng([int(seed), int(attempt)])


class SimRobot:
    """The plate and what was done to it: executes attempts, remembers every reply by
    id, renders frames. Not thread-safe: :func:`serve` calls it from one thread."""

    def __init__(self, plate: Plate, seed: int, residual: float = RESIDUAL_FAILURE) -> None:
        self.plate = plate
        self.seed = int(seed)
        self.residual = float(residual)
        self.executed = 0
        self.replies: OrderedDict[str | int, dict[str, Any]] = OrderedDict()
        self.info = camera_info(plate.image.shape[1], plate.image.shape[0])
        self._depth: npt.NDArray[np.uint16] | None = None

    @classmethod
    def for_plate(cls, name: str, seed: int, residual: float = RESIDUAL_FAILURE) -> SimRobot:
        """The robot in front of plate ``name`` as ``feeding run --seed`` lays it out."""
        return cls(generate_plate(name, plate_seed(seed, 0, name)), seed, residual)

    @property
    def focal_px(self) -> float:
        return self.info.k[0]

    def depth(self) -> npt.NDArray[np.uint16]:
        """The current depth frame (recomputed only when the plate changed)."""
        if self._depth is None:
            self._depth = depth_image(self.plate, self.focal_px)
        return self._depth

    def replied(self, request_id: str | int) -> dict[str, Any] | None:
        """The reply already sent for ``request_id``, marked ``repeated``, if any."""
        reply = self.replies.get(request_id)
        return None if reply is None else {**reply, "repeated": True}

    def execute(self, request: AttemptRequest, stamp: float) -> dict[str, Any]:
        """Run the outcome model on the current plate and return the reply (``stamp``:
        when the outcome takes effect); a successful attempt takes its item off the
        plate."""
        self.executed += 1
        rng = attempt_rng(self.seed, self.executed)
        result = execute_attempt(
            self.plate,
            request.food,
            request.box,
            request.skill,
            request.params,
            rng,
            self.residual,
        )
        if result.success and result.item is not None:
            self.plate = self.plate.without(result.item)
            self._depth = None
        elif not result.success:  # the attempt pushed, turned or split what it touched
            self.plate, _ = plate_after_failure(
                self.plate, result, request.skill, request.params, rng
            )
            self._depth = None
        reply = {
            "id": request.id,
            "success": result.success,
            "reason": result.reason,
            "item": result.item,
            "stamp": stamp,
        }
        self.replies[request.id] = reply
        while len(self.replies) > MAX_REMEMBERED:
            self.replies.popitem(last=False)
        return reply


# -- the serving loop -----------------------------------------------------------------


class RobotIO(Protocol):
    """Where the loop's output goes (ROS in :func:`run_node`; lists in tests)."""

    def frame(self, robot: SimRobot, stamp: float) -> None: ...

    def reply(self, data: Mapping[str, Any]) -> None: ...

    def log(self, line: str) -> None: ...


@dataclass(frozen=True)
class Execute:
    """A JSON object from the execute topic (parsed by the loop, not the receiver)."""

    data: dict[str, Any]


@dataclass(frozen=True)
class Unreadable:
    """A message on the execute topic that is not a JSON object."""

    raw: str
    reason: str


@dataclass(frozen=True)
class Abort:
    """Anything on the abort topic."""

    data: dict[str, Any]


@dataclass(frozen=True)
class Stop:
    """Ends :func:`serve`: a signal, or the master gone."""

    reason: str
    lost: bool = False
    """True when the master went away (the command then exits with code 1)."""


Message = Execute | Unreadable | Abort | Stop
"""What ROS's receive threads (and signal handlers) hand to the one serving thread."""


def serve(
    robot: SimRobot,
    io: RobotIO,
    inbox: queue.SimpleQueue[Message],
    *,
    rate_hz: float = 2.0,
    delay_s: float = 0.5,
    clock: Callable[[], float] = time.monotonic,
    stamps: Callable[[], float] = time.time,
) -> Stop:
    """Publish frames at ``rate_hz`` and run the requests from ``inbox`` one at a time,
    each taking ``delay_s``, until a :class:`Stop` arrives (returned). ``clock``
    schedules, ``stamps`` gives the frames' stamps (wall time, as ROS time is).

    While an attempt runs the camera is paused (a real one would see the arm); its
    reply carries the ``stamp`` at which the outcome took effect, and a frame of the
    new state, stamped later, follows at once, so every frame stamped after the
    reply's ``stamp`` shows the plate after the attempt. An unreadable request gets
    an error reply (when it has an id) and is never run. A request whose id was
    already replied to is not run again: its first reply is sent again (with
    ``"repeated": true``) and a fresh frame follows."""
    period = 1.0 / rate_hz
    pending: list[AttemptRequest] = []
    current: tuple[AttemptRequest, float] | None = None
    next_frame = clock()

    def fresh_frame(after: float) -> None:
        nonlocal next_frame
        io.frame(robot, max(stamps(), after + STAMP_GAP_S))
        next_frame = clock() + period

    while True:
        now = clock()
        if current is None and pending:
            request = pending.pop(0)
            again = robot.replied(request.id)
            if again is not None:
                io.log(f"request {request.id!r} was already answered: sending its reply again")
                io.reply(again)
                fresh_frame(again["stamp"])
                continue
            current = (request, now + delay_s)
            io.log(f"executing {request.id!r}: {request.skill} {request.food}")
        if current is not None and now >= current[1]:
            reply = robot.execute(current[0], stamps())
            current = None
            io.reply(reply)
            io.log(
                f"attempt {reply['id']!r}: {'success' if reply['success'] else 'failure'} "
                f"({reply['reason']})"
            )
            fresh_frame(reply["stamp"])
            continue
        if current is None and now >= next_frame:
            io.frame(robot, stamps())
            next_frame = max(next_frame + period, now + 0.5 * period)
        wake = next_frame if current is None else current[1]
        try:
            message = inbox.get(timeout=max(0.0, wake - clock()))
        except queue.Empty:
            continue
        if isinstance(message, Stop):
            return message
        if isinstance(message, Abort):
            io.log("abort received (a real arm would stop now)")
        elif isinstance(message, Unreadable):
            _refuse(io, BadRequest(message.reason, id_in_text(message.raw)), message.raw)
        else:
            try:
                pending.append(parse_request(message.data))
            except BadRequest as e:
                _refuse(io, e, json.dumps(message.data)[:200])


def _refuse(io: RobotIO, error: BadRequest, raw: str) -> None:
    if error.request_id is not None:
        io.reply({"id": error.request_id, "error": error.reason})
        io.log(f"refused request {error.request_id!r}: {error.reason}")
    else:
        io.log(f"ignored a request without an id ({error.reason}): {raw[:200]}")


# -- on ROS ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SimOptions:
    """The command line's choices (see ``modularhil ros sim-robot --help``)."""

    plate: str = "thanksgiving"
    seed: int = 0
    rate_hz: float = 2.0
    encoding: str = "rgb8"
    residual: float = RESIDUAL_FAILURE
    delay_s: float = 0.5
    node_name: str = NODE_NAME
    master_wait_s: float = MASTER_WAIT_S


class _RosIO:
    """:class:`RobotIO` on the middleware's publishers."""

    def __init__(self, encoding: str, log: Callable[[str], None]) -> None:
        from modularhil.ros import middleware as mw

        self.encoding = encoding
        self._log = log
        self.color = mw.ImagePublisher(COLOR_TOPIC)
        self.depth = mw.ImagePublisher(DEPTH_TOPIC)
        self.info = mw.CameraInfoPublisher(INFO_TOPIC)
        self.result = mw.JsonPublisher(RESULT_TOPIC)

    def frame(self, robot: SimRobot, stamp: float) -> None:
        self.color.publish(robot.plate.image, self.encoding, stamp=stamp, frame_id=FRAME_ID)
        self.depth.publish(robot.depth(), "16UC1", stamp=stamp, frame_id=FRAME_ID)
        self.info.publish(robot.info, stamp=stamp)

    def reply(self, data: Mapping[str, Any]) -> None:
        self.result.publish(data)

    def log(self, line: str) -> None:
        self._log(line)

    def close(self) -> None:
        for pub in (self.color, self.depth, self.info, self.result):
            pub.close()


def run_node(
    options: SimOptions,
    inbox: queue.SimpleQueue[Message],
    log: Callable[[str], None],
) -> Stop:
    """Register the node, serve until a :class:`Stop` arrives in ``inbox`` (the caller
    puts one there on SIGINT/SIGTERM) or the master goes away, and return it. After a
    lost master the node is left registered: the caller should exit at once
    (``os._exit``), since ROS's exit handlers would call the vanished master.
    Raises the middleware's ``MasterLost`` when no master answers at the start."""
    from modularhil.ros import middleware as mw

    if options.encoding not in COLOUR_ENCODINGS:
        raise ValueError(f"encoding must be one of {', '.join(COLOUR_ENCODINGS)}")
    robot = SimRobot.for_plate(options.plate, options.seed, options.residual)
    mw.init_node(options.node_name, master_timeout_s=options.master_wait_s)
    io = _RosIO(options.encoding, log)
    lost = threading.Event()

    def on_lost(reason: str) -> None:
        if not lost.is_set():
            lost.set()
            inbox.put(Stop(reason, lost=True))

    subs = [
        mw.subscribe_json(
            EXECUTE_TOPIC,
            lambda data: inbox.put(Execute(data)),
            on_bad=lambda raw, why: inbox.put(Unreadable(raw, why)),
        ),
        mw.subscribe_json(
            ABORT_TOPIC,
            lambda data: inbox.put(Abort(data)),
            on_bad=lambda raw, why: inbox.put(Abort({"raw": raw})),
        ),
    ]
    watch = mw.MasterWatch(on_lost, interval_s=1.0).start()
    done = threading.Event()

    def watch_node() -> None:
        # rospy shuts a node down when another node registers under its name
        while not done.wait(0.5):
            if mw.is_shutdown():
                on_lost(f"ROS shut node {options.node_name} down (another node took its name?)")
                return

    threading.Thread(target=watch_node, name="node-watch", daemon=True).start()
    visible = len(robot.plate.visible_items())
    log(
        f"sim robot {mw.node_name()} on {mw.master_uri()}: plate {options.plate} "
        f"(seed {options.seed}, {visible} items), "
        f"{options.encoding} frames at {options.rate_hz:g} Hz"
    )
    try:
        stop = serve(
            robot,
            io,
            inbox,
            rate_hz=options.rate_hz,
            delay_s=options.delay_s,
        )
    finally:
        done.set()
        watch.stop()
        if not lost.is_set():  # else unregistering would wait on the vanished master
            for sub in subs:
                sub.close()
            io.close()
            mw.shutdown("sim robot stopped")
    return stop
