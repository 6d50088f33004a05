"""The bite-acquisition loop on a ROS robot: a camera's frames in, attempts out.

``modularhil ros feeding`` plays the same session as ``feeding run`` (same methods,
session log, resume and timeouts), but on the robot's world (:class:`RosWorld`):

* **state**: the latest frame of ``/camera/color/image_raw`` (rgb8 or bgr8; converted
  with numpy), taken fresh at the start of each bite and after every attempt (a
  failed attempt may have pushed the food: the recovery loop then drops the answers
  about the old frame, :class:`~modularhil.events.NewState`). Each frame is kept in
  the session log with its aligned depth before anything uses it, so ``--resume``
  rebuilds the session from the log (a live camera cannot be replayed);
* **attempts**: a JSON request on ``/modularhil/execute`` (the skill, the food, the
  box, the two image keypoints, the depth at the keypoints from
  ``/camera/aligned_depth_to_color/image_raw`` and the camera's intrinsics from
  ``/camera/color/camera_info``), answered on ``/modularhil/execute/result`` with the
  same ``id`` and ``success``. On a resume an attempt the log has is not sent again:
  its logged outcome is used;
* **questions**: through the tablet, voice or terminal, and also on topics:
  ``/modularhil/question`` (each question as JSON, with its picture as base64 PNG),
  ``/modularhil/answer`` (answers, ``{"question": id, "answer": {...}}``; with
  ``--interface ros`` the only way to answer; otherwise the first valid answer, from
  the topic or the interface, wins), ``/modularhil/answer/refused`` (answers that
  were refused, with why), ``/modularhil/status`` and ``/modularhil/events`` (every
  logged event: questions' answers, executions and their outcomes);
* **abort**: any message on ``/modularhil/abort`` stops the loop at once (the arm's
  e-stop path): it is logged, the session stays resumable.

Faults end the node with one line and a resumable session: no frame within
``--camera-timeout``, frames in an unsupported encoding, no reply from the robot
within ``--execute-timeout``, an abort, the master gone or restarted (noticed within
about 2 s). Everything logged stays: every event is committed before the robot acts.
"""

from __future__ import annotations

import base64
import contextlib
import json
import queue
import signal
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from modularhil.events import Event, jsonable
from modularhil.feeding.execution import AttemptResult
from modularhil.feeding.foods import PLATES
from modularhil.feeding.frames import Captured, LoggedFrames
from modularhil.feeding.world import FrameHolder
from modularhil.images import encode_png
from modularhil.interfaces.base import Interface, Status
from modularhil.interfaces.questionnaire import parse_questionnaire
from modularhil.interfaces.questions import AnswerError, Question
from modularhil.interfaces.resume import Replay
from modularhil.interfaces.sessionlog import SessionLog
from modularhil.ros import middleware as mw
from modularhil.ros.images import CameraInfo, Frame

COLOR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"
EXECUTE_TOPIC = "/modularhil/execute"
RESULT_TOPIC = "/modularhil/execute/result"
ABORT_TOPIC = "/modularhil/abort"
QUESTION_TOPIC = "/modularhil/question"
ANSWER_TOPIC = "/modularhil/answer"
REFUSED_TOPIC = "/modularhil/answer/refused"
STATUS_TOPIC = "/modularhil/status"
EVENTS_TOPIC = "/modularhil/events"
DEPTH_WAIT_S = 0.5
"""How long a fresh colour frame waits for its aligned depth (same stamp or newer);
without one the attempt is sent with no depth (``null``) rather than a stale one."""


class NodeStopped(RuntimeError):
    """The session cannot go on (camera, robot, master, abort): one line, resumable."""


class Stopper:
    """Why the node stops, set from any thread; the main thread is interrupted at
    once (SIGINT: a blocked terminal read or tablet wait ends too)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.event = threading.Event()
        self.on_stop: list[Callable[[], None]] = []

    def stop(self, reason: str) -> None:
        if self.event.is_set():
            return
        self.reason = reason
        self.event.set()
        for f in self.on_stop:
            f()
        if threading.current_thread() is not threading.main_thread():
            signal.pthread_kill(threading.main_thread().ident or 0, signal.SIGINT)

    def check(self) -> None:
        if self.reason is not None:
            raise NodeStopped(self.reason)


class RosCamera:
    """The latest colour frame, aligned depth and intrinsics, as they arrive."""

    def __init__(self, stopper: Stopper) -> None:
        self.stopper = stopper
        self.cond = threading.Condition()
        self.color: Frame | None = None
        self.color_at = 0.0  # time.monotonic() of its arrival
        self.depth: Frame | None = None
        self.info: CameraInfo | None = None
        self.bad: str | None = None
        mw.subscribe_image(COLOR_TOPIC, self._color, on_bad=self._bad)
        mw.subscribe_image(DEPTH_TOPIC, self._depth, on_bad=lambda enc, why: None)
        mw.subscribe_camera_info(INFO_TOPIC, self._info)

    def _color(self, frame: Frame) -> None:
        if frame.array.ndim != 3:
            self._bad(frame.encoding, f"{frame.encoding} is not a colour encoding (rgb8, bgr8)")
            return
        with self.cond:
            self.color, self.color_at, self.bad = frame, time.monotonic(), None
            self.cond.notify_all()

    def _bad(self, encoding: str, why: str) -> None:
        with self.cond:
            self.bad = why
            self.cond.notify_all()

    def _depth(self, frame: Frame) -> None:
        with self.cond:
            self.depth = frame
            self.cond.notify_all()

    def _info(self, info: CameraInfo) -> None:
        with self.cond:
            self.info = info

    def fresh(
        self, after: float, timeout_s: float
    ) -> tuple[Frame, Frame | None, CameraInfo | None]:
        """The first colour frame to arrive after ``after`` (monotonic), or NodeStopped."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while self.color is None or self.color_at <= after:
                self.stopper.check()
                left = deadline - time.monotonic()
                if left <= 0:
                    if self.bad is not None:
                        raise NodeStopped(f"camera: frames on {COLOR_TOPIC} refused: {self.bad}")
                    raise NodeStopped(
                        f"camera silent: no frame on {COLOR_TOPIC} within {timeout_s:g} s"
                    )
                self.cond.wait(min(left, 0.2))
            color = self.color
            # the aligned depth of the same instant (same stamp) usually follows at once
            until = time.monotonic() + DEPTH_WAIT_S
            while (self.depth is None or self.depth.stamp < color.stamp) and (
                time.monotonic() < until
            ):
                self.cond.wait(until - time.monotonic())
            depth = self.depth
            if depth is not None and depth.stamp < color.stamp:
                depth = None
            return color, depth, self.info


def depth_at(
    depth: npt.NDArray[np.generic] | None, points: list[list[float]]
) -> list[float | None]:
    """Depth (the depth image's unit: mm for 16UC1, m for 32FC1) at each point; None
    off the image or where the sensor has no reading (0 or NaN)."""
    out: list[float | None] = []
    for x, y in points:
        if depth is None:
            out.append(None)
            continue
        h, w = depth.shape[:2]
        c, r = round(x), round(y)
        if not (0 <= r < h and 0 <= c < w):
            out.append(None)
            continue
        v = float(depth[r, c])
        out.append(v if np.isfinite(v) and v > 0 else None)
    return out


class RosRobot:
    """Attempts as requests on ``/modularhil/execute``, outcomes from its reply topic."""

    def __init__(self, stopper: Stopper, timeout_s: float) -> None:
        self.stopper, self.timeout_s = stopper, timeout_s
        self.pub = mw.JsonPublisher(EXECUTE_TOPIC)
        self.replies: dict[str, dict[str, Any]] = {}
        self.cond = threading.Condition()
        mw.subscribe_json(RESULT_TOPIC, self._reply)

    def _reply(self, msg: dict[str, Any]) -> None:
        rid = msg.get("id")
        if isinstance(rid, str):
            with self.cond:
                self.replies[rid] = msg
                self.cond.notify_all()

    def attempt(self, request: Mapping[str, Any]) -> dict[str, Any]:
        rid = str(request["id"])
        self.pub.wait_for_subscribers(1, timeout_s=min(5.0, self.timeout_s))
        self.pub.publish(request)
        deadline = time.monotonic() + self.timeout_s
        with self.cond:
            while rid not in self.replies:
                self.stopper.check()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NodeStopped(
                        f"robot timeout: no reply to attempt {rid} on {RESULT_TOPIC} within "
                        f"{self.timeout_s:g} s"
                    )
                self.cond.wait(min(left, 0.2))
            reply = self.replies.pop(rid)
        if "error" in reply:
            raise NodeStopped(f"robot refused attempt {rid}: {reply['error']}")
        if not isinstance(reply.get("success"), bool):
            raise NodeStopped(f"robot reply to {rid} has no boolean 'success': {reply}")
        return reply


class RosExecutor:
    """One bite's executor on the robot (logged outcomes are read back on a resume)."""

    def __init__(self, world: RosWorld, bite: int) -> None:
        self.world, self.bite = world, bite
        self.results: list[AttemptResult] = []

    def execute(self, action: Any) -> bool:
        try:
            return self._execute(action)
        finally:  # the next frame must be one taken after this attempt
            self.world.last_attempt_at = time.monotonic()

    def _execute(self, action: Any) -> bool:
        k = len(self.results)
        logged = self.world.replay.logged_outcome(self.bite + 1, k)
        if logged is not None:
            self.results.append(AttemptResult(logged, "logged outcome (resumed)", None))
            return logged
        a = action if isinstance(action, Mapping) else {}
        box, params, skill, food = a.get("box"), a.get("params"), a.get("skill"), a.get("food")
        if box is None or params is None or not skill or not food:
            self.results.append(
                AttemptResult(False, "the pipeline produced no complete action", None)
            )
            return False
        frame = self.world.frames.get(self.bite)
        points = [[float(params[0]), float(params[1])], [float(params[2]), float(params[3])]]
        info = self.world.info
        request = {
            "id": f"{self.world.session}/b{self.bite + 1}-a{k + 1}",
            "session": self.world.session,
            "bite": self.bite + 1,
            "attempt": k + 1,
            "food": food,
            "skill": skill,
            "box": [float(v) for v in box],
            "keypoints": points,
            "depth": depth_at(self.world.depth.get(self.bite), points),
            "depth_unit": self.world.depth_unit.get(self.bite),
            "camera_info": info.to_dict() if info is not None else None,
            "frame": frame.source if frame is not None else None,
        }
        reply = self.world.robot.attempt(request)
        ok = bool(reply["success"])
        self.results.append(AttemptResult(ok, str(reply.get("reason", "")), None))
        return ok


class RosWorld:
    """The robot's world as a :class:`~modularhil.feeding.world.BiteWorld`."""

    renews = True

    def __init__(
        self,
        *,
        plate: str,
        session: str,
        log: SessionLog,
        replay: Replay,
        camera: RosCamera,
        robot: RosRobot,
        camera_timeout_s: float,
    ) -> None:
        self.name, self.foods = plate, PLATES[plate]
        self.session, self.log, self.replay = session, log, replay
        self.camera, self.robot = camera, robot
        self.camera_timeout_s = camera_timeout_s
        self.last_attempt_at = 0.0
        self.frames: dict[int, FrameHolder] = {}
        self.depth: dict[int, npt.NDArray[np.generic] | None] = {}
        self.frames_log = LoggedFrames(log, session)
        self.depth_unit: dict[int, str | None] = {}
        self.info: CameraInfo | None = None

    def has_items(self) -> bool:
        return True  # a camera's plate has no item list: the session's bites count

    def observe(self, bite: int, attempt: int) -> FrameHolder:
        def take() -> Captured:
            color, depth, info = self.camera.fresh(self.last_attempt_at, self.camera_timeout_s)
            return Captured(
                np.asarray(color.array, dtype=np.uint8),
                {
                    "frame": f"b{bite + 1}-f{attempt}",
                    "stamp": color.stamp,
                    "encoding": color.encoding,
                },
                None if depth is None else depth.array,
                None if depth is None else depth.encoding,
                {
                    "camera_info": info.to_dict() if info is not None else None,
                    "depth_stamp": None if depth is None else depth.stamp,
                },
            )

        c = self.frames_log.observe(bite, attempt, take)  # the logged one on a resume
        info = c.extra.get("camera_info")
        if info is not None:
            self.info = CameraInfo(**{**info, "k": tuple(info["k"]), "d": tuple(info["d"])})
        holder = FrameHolder(c.image, c.source)
        self.frames[bite] = holder
        self.depth[bite] = c.depth
        self.depth_unit[bite] = (
            None if c.depth is None else ("mm" if c.depth_encoding == "16UC1" else "m")
        )
        return holder

    def executor(
        self, bite: int, rng: np.random.Generator, images: Path | None, prefix: str
    ) -> RosExecutor:
        return RosExecutor(self, bite)

    def bite_done(self, success: bool, last: AttemptResult | None) -> None:
        self.last_attempt_at = time.monotonic()


def _png_b64(image: np.ndarray | None) -> str | None:
    return None if image is None else base64.b64encode(encode_png(image)).decode("ascii")


class TopicAnswers:
    """Answers from ``/modularhil/answer``: parsed by the open question, refused (and
    published on ``/modularhil/answer/refused``) when not valid, never acted on. A
    valid one is handed to :attr:`deliver` ``(item id, raw, parsed)``."""

    def __init__(self) -> None:
        self.open: Question | None = None
        self.form: str | None = None
        self.lock = threading.Lock()
        self.refused = mw.JsonPublisher(REFUSED_TOPIC)
        self.questions = mw.JsonPublisher(QUESTION_TOPIC, latch=True)
        self.log: Callable[[str], None] = lambda line: None
        self.deliver: Callable[[str, dict[str, Any], dict[str, Any]], None] = (
            lambda item, raw, parsed: None
        )
        mw.subscribe_json(ANSWER_TOPIC, self._answer, on_bad=self._bad)

    def _bad(self, raw: str, why: str) -> None:
        self.log(f"refused an answer on {ANSWER_TOPIC}: {why}: {raw[:200]!r}")
        self.refused.publish({"question": None, "error": why, "raw": raw[:500]})

    def _refuse(self, qid: Any, why: str) -> None:
        self.log(f"refused an answer to {qid!r} on {ANSWER_TOPIC}: {why}")
        self.refused.publish({"question": qid, "error": why})

    def _answer(self, msg: dict[str, Any]) -> None:
        qid, raw = msg.get("question"), msg.get("answer")
        if not isinstance(raw, dict):
            self._refuse(qid, "'answer' must be a JSON object")
            return
        with self.lock:
            q, form = self.open, self.form
        try:
            if q is not None and qid == q.id:
                parsed = q.parse(raw)
            elif form is not None and qid == form:
                parsed = dict(parse_questionnaire(raw))
            else:
                self._refuse(qid, "no such question is open")
                return
        except (AnswerError, ValueError) as e:
            self._refuse(qid, str(e))
            return
        self.deliver(str(qid), raw, parsed)

    def pose(self, question: Question) -> None:
        with self.lock:
            self.open, self.form = question, None
        self.questions.publish(
            {
                **question.to_public(),
                "type": "question",
                "offset": list(question.offset),
                "robot_output": jsonable(question.guess),
                "context": jsonable(dict(question.context)),
                "image_png": _png_b64(question.image),
            }
        )

    def pose_form(self, form_id: str, method: str) -> None:
        from modularhil.interfaces.sessionlog import LIKERT

        with self.lock:
            self.open, self.form = None, form_id
        self.questions.publish(
            {"type": "questionnaire", "id": form_id, "method": method, "items": list(LIKERT)}
        )

    def close(self, item_id: str, how: str) -> None:
        with self.lock:
            if (self.open is not None and self.open.id == item_id) or self.form == item_id:
                self.open, self.form = None, None
        self.questions.publish({"type": "closed", "id": item_id, "how": how})


class RosInterface:
    """``--interface ros``: questions only over topics (a lab's own tablet app)."""

    def __init__(self, answers: TopicAnswers, stopper: Stopper) -> None:
        self.answers, self.stopper = answers, stopper
        self.status_pub = mw.JsonPublisher(STATUS_TOPIC, latch=True)
        self.forms = 0
        self.got: queue.Queue[tuple[str, dict[str, Any]]] = queue.Queue()
        answers.deliver = lambda item, raw, parsed: self.got.put((item, parsed))

    def _wait(self, item_id: str, timeout_s: float | None) -> dict[str, Any]:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            self.stopper.check()
            left = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            if left <= 0:
                self.answers.close(item_id, "timeout")
                raise TimeoutError(f"no answer to {item_id} within {timeout_s:g} s")
            try:
                got_id, parsed = self.got.get(timeout=left)
            except queue.Empty:
                continue
            if got_id == item_id:
                self.answers.close(item_id, "answered")
                return parsed

    def ask(self, question: Question, timeout_s: float | None) -> dict[str, Any]:
        self.answers.pose(question)
        return self._wait(question.id, timeout_s)

    def status(self, state: Status, detail: str = "") -> None:
        self.status_pub.publish({"state": state, "detail": detail})

    def questionnaire(self, method: str, timeout_s: float | None) -> dict[str, int]:
        self.forms += 1
        form_id = f"form-{self.forms}"
        self.answers.pose_form(form_id, method)
        return {k: int(v) for k, v in self._wait(form_id, timeout_s).items()}

    def close(self) -> None:
        pass


class _TopicAnswered(Exception):
    """Raised in the main thread (by the SIGUSR1 handler) inside a terminal or voice
    ask: the question was answered on the topic."""

    def __init__(self, parsed: dict[str, Any]) -> None:
        super().__init__("answered on the topic")
        self.parsed = parsed


class BridgedInterface:
    """A person's interface (tablet, voice, terminal) whose questions are also on the
    topics: the first valid answer, from either, wins. A topic answer to what the
    tablet shows is handed to the tablet as if tapped there (the page shows it
    answered); a terminal prompt or a spoken question is interrupted (SIGUSR1 to the
    main thread, which is waiting in it) and the person is told."""

    def __init__(self, inner: Interface, answers: TopicAnswers, stopper: Stopper) -> None:
        self.inner, self.answers, self.stopper = inner, answers, stopper
        self.ros = RosInterface(answers, stopper)
        self.broker = getattr(inner, "broker", None)
        fallback = getattr(inner, "fallback", None)
        self.fallback_broker = getattr(fallback, "broker", None)
        self.asking: tuple[str, str] | None = None  # (item id, "broker" | "signal")
        self.pending: dict[str, Any] | None = None
        self.raised = False  # the pending answer was raised in the main thread
        answers.deliver = self._deliver
        signal.signal(signal.SIGUSR1, self._interrupted)

    def _route(self, question: Question | None) -> tuple[Any, str]:
        if self.broker is not None:
            return self.broker, "broker"
        if question is not None and question.kind in ("box", "points") and self.fallback_broker:
            return self.fallback_broker, "broker"  # voice shows pointing on the tablet
        return None, "signal"

    def _deliver(self, item: str, raw: dict[str, Any], parsed: dict[str, Any]) -> None:
        asking = self.asking
        if asking is None or asking[0] != item:
            return
        if asking[1] == "broker":
            broker, _ = self._route(self.answers.open)
            is_form = self.answers.form == item
            threading.Thread(
                target=self._submit, args=(broker, item, raw, is_form), daemon=True
            ).start()
            return
        self.pending = parsed
        threading.Thread(target=self._nudge, args=(item,), daemon=True).start()

    def _nudge(self, item: str) -> None:
        """Signal the main thread until it has taken the pending answer. To the main
        thread itself (a process-directed signal may land on another thread and leave
        the main one blocked in its read), and again if a signal was spent before the
        read began. An answer raised but not taken within a second was swallowed by
        code between the handler and :meth:`_ask` (a library's ``except Exception``):
        it is raised again."""
        main = threading.main_thread().ident or 0
        raised_at: float | None = None
        while self.pending is not None and self.asking is not None and self.asking[0] == item:
            if self.raised:
                raised_at = raised_at or time.monotonic()
                if time.monotonic() - raised_at > 1.0:
                    self.raised, raised_at = False, None
            signal.pthread_kill(main, signal.SIGUSR1)
            time.sleep(0.25)

    def _submit(self, broker: Any, item: str, raw: dict[str, Any], is_form: bool) -> None:
        """Hand a topic answer to the tablet once it shows the question (the answer can
        arrive before the tablet has opened it); the tablet parses the raw answer."""
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and self.asking is not None:
            state = broker.state()
            if is_form and state["form"] is not None:
                with contextlib.suppress(Exception):  # answered on the tablet meanwhile
                    broker.submit_questionnaire(state["form"]["id"], raw)
                return
            if not is_form and (state["question"] or {}).get("id") == item:
                with contextlib.suppress(Exception):  # answered on the tablet meanwhile
                    broker.submit(item, raw)
                return
            time.sleep(0.02)

    def _interrupted(self, signum: int, frame: Any) -> None:
        """Raise the pending answer in the main thread, once (the answer stays pending
        until :meth:`_ask` has taken it, so a swallowed raise is not a lost answer)."""
        pending = self.pending
        if self.asking is not None and pending is not None and not self.raised:
            self.raised = True
            raise _TopicAnswered(pending)

    def _ask(
        self,
        item: str,
        route: str,
        pose: Callable[[], None],
        ask: Callable[[], dict[str, Any]],
    ) -> dict[str, Any]:
        self.pending, self.raised = None, False
        self.asking = (item, route)  # before the question is out: its answer may be quick
        held = {signal.SIGUSR1}
        topic: dict[str, Any] | None = None
        try:
            # The handler raises only inside the interface's wait: posing goes through
            # rospy, whose publish swallows exceptions and drops the subscriber's
            # connection (the person would never see the next question).
            signal.pthread_sigmask(signal.SIG_BLOCK, held)
            pose()
            try:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, held)
                got = ask()
            except _TopicAnswered as e:
                topic = e.parsed
            finally:
                signal.pthread_sigmask(signal.SIG_BLOCK, held)
        except _TopicAnswered as e:  # delivered between the wait and the block above
            topic = e.parsed
        finally:
            self.asking, self.pending, self.raised = None, None, False
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)
        if topic is not None:
            got = topic
            self.inner.status("thinking", f"Answered on {ANSWER_TOPIC}: thank you!")
        self.answers.close(item, "answered")
        return dict(got)

    def ask(self, question: Question, timeout_s: float | None) -> dict[str, Any]:
        _, route = self._route(question)
        return self._ask(
            question.id,
            route,
            lambda: self.answers.pose(question),
            lambda: self.inner.ask(question, timeout_s),
        )

    def status(self, state: Status, detail: str = "") -> None:
        self.inner.status(state, detail)
        self.ros.status(state, detail)

    def questionnaire(self, method: str, timeout_s: float | None) -> dict[str, int]:
        self.ros.forms += 1
        form_id = f"form-{self.ros.forms}"
        route = "broker" if self.broker is not None else "signal"
        got = self._ask(
            form_id,
            route,
            lambda: self.answers.pose_form(form_id, method),
            lambda: self.inner.questionnaire(method, timeout_s),
        )
        return {k: int(v) for k, v in got.items()}

    def close(self) -> None:
        self.inner.close()


class FeedingNode:
    """The ROS side of a feeding session: the node, its topics, and its faults."""

    def __init__(
        self,
        *,
        camera_timeout_s: float,
        execute_timeout_s: float,
        say: Callable[[str], None],
        master_wait_s: float = mw.MASTER_WAIT_S,
    ) -> None:
        self.say = say
        self.stopper = Stopper()
        mw.init_node("modularhil_feeding", anonymous=False, master_timeout_s=master_wait_s)
        self.watch = mw.MasterWatch(
            lambda why: self.stopper.stop(f"{why}: the session is saved"), interval_s=1.0
        ).start()
        self.camera = RosCamera(self.stopper)
        self.robot = RosRobot(self.stopper, execute_timeout_s)
        self.answers = TopicAnswers()
        self.answers.log = say
        self.events = mw.JsonPublisher(EVENTS_TOPIC)
        self.camera_timeout_s = camera_timeout_s
        mw.subscribe_json(ABORT_TOPIC, self._abort, on_bad=lambda raw, why: self._abort({}))

    def _abort(self, msg: dict[str, Any]) -> None:
        why = msg.get("reason") if isinstance(msg.get("reason"), str) else None
        self.stopper.stop(f"aborted on {ABORT_TOPIC}" + (f" ({why})" if why else ""))

    def interface(self, kind: str, make: Callable[[], Interface]) -> Interface:
        if kind == "ros":
            return RosInterface(self.answers, self.stopper)
        inner = make()
        if hasattr(inner, "close"):
            self.stopper.on_stop.append(lambda: _quiet_close(inner))
        return BridgedInterface(inner, self.answers, self.stopper)

    def world(self, spec: Any, log: SessionLog) -> Callable[[Replay], RosWorld] | None:
        """The robot's world for ``spec`` (None: the simulated plate, ``--plate-source
        sim``, with questions, answers and events still on the topics)."""
        if spec.plate_source != "ros":
            return None

        def make(replay: Replay) -> RosWorld:
            return RosWorld(
                plate=spec.plate,
                session=spec.id,
                log=log,
                replay=replay,
                camera=self.camera,
                robot=self.robot,
                camera_timeout_s=self.camera_timeout_s,
            )

        return make

    def listener(self, bite: int, event: Event) -> None:
        self.events.publish({"bite": bite, **_jsonable_event(event)})

    def stopped_errors(self) -> tuple[type[BaseException], ...]:
        """What a stop raises in the main thread (SIGINT from the stopper included)."""
        return (NodeStopped, KeyboardInterrupt)

    def stop_reason(self, error: BaseException) -> str:
        if isinstance(error, NodeStopped):
            return str(error)
        return self.stopper.reason or "stopped"

    def close(self) -> None:
        self.watch.stop()
        mw.shutdown("session over")


def _quiet_close(inner: Any) -> None:
    broker = getattr(inner, "broker", None)
    if broker is not None:
        with contextlib.suppress(Exception):  # stopping anyway
            broker.close()


def _jsonable_event(event: Event) -> dict[str, Any]:
    data = event.to_dict()
    try:
        json.dumps(data)
    except (TypeError, ValueError):
        data = json.loads(json.dumps(data, default=str))
    return data
