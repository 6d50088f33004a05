"""The advisor as a ROS 1 node: recovery decisions for any modular robot on ROS.

Topics (``std_msgs/String`` holding JSON, under ``namespace``, by default
``/modularhil/advisor``):

* ``request`` -- every op of :mod:`modularhil.advisor.schema`; each request gets
  exactly one reply on ``reply``, with the request's ``id`` and ``episode``, in the
  order the requests came (one publisher's messages arrive in order);
* ``state`` -- ``state`` ops streamed by the robot (``op`` and ``id`` may be left
  out). No reply on success, so a robot may stream at its camera's rate; an invalid
  or refused one is logged and answered on ``reply`` when it carries an ``id``.
  ROS delivers each topic on its own thread, so a state that a decision must see
  goes on ``request`` instead (or in ``answer``'s ``confidences``);
* ``reply`` -- the replies.

A message that is not JSON, or not the schema, is never acted on: it is logged on
stderr and answered with an error reply when an ``id`` can be read from it. Every
request is handled on the receive thread (a decision takes microseconds, under the
advisor's lock). The node never imports rospy: it speaks through
:mod:`modularhil.ros.middleware`. When the master goes away or restarts (and so
forgets the node's topics), :func:`run` raises
:class:`~modularhil.ros.middleware.MasterLost`; the command line prints one line
and exits with code 1. SIGINT and SIGTERM stop it cleanly (exit code 0).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

from modularhil.advisor.schema import SchemaError, decode, error_reply, parse_request, salvage
from modularhil.advisor.service import Advisor
from modularhil.ros import middleware as mw

NAMESPACE = "/modularhil/advisor"
NODE_NAME = "modularhil_advisor"


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class AdvisorNode:
    """The advisor's topics on a node that is already initialised."""

    def __init__(
        self,
        advisor: Advisor,
        namespace: str = NAMESPACE,
        *,
        log: Callable[[str], None] = _stderr,
    ) -> None:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        self.advisor = advisor
        self.log = log
        self.topics = {k: f"{ns}/{k}" for k in ("request", "state", "reply")}
        self._reply = mw.JsonPublisher(self.topics["reply"], queue_size=1000)
        self._subs = [
            mw.subscribe_json(
                self.topics["request"], self._on_request, on_bad=self._bad("request")
            ),
            mw.subscribe_json(self.topics["state"], self._on_state, on_bad=self._bad("state")),
        ]

    def _on_request(self, obj: dict[str, Any]) -> None:
        reply = self.advisor.handle(obj)
        if not reply["ok"]:
            self.log(f"advisor: refused a request on {self.topics['request']}: {reply['error']}")
        self._reply.publish(reply)

    def _on_state(self, obj: dict[str, Any]) -> None:
        has_id = "id" in obj
        request = {"op": "state", "id": "state", **obj}
        if request["op"] != "state":  # anything else belongs on the request topic
            reply = error_reply(
                request,
                f"only state ops go on {self.topics['state']} (send {request['op']!r} "
                f"on {self.topics['request']})",
                "invalid",
            )
        else:
            reply = self.advisor.handle(request)
        if reply["ok"]:
            return
        self.log(f"advisor: refused a state on {self.topics['state']}: {reply['error']}")
        if has_id and reply["id"] is not None:
            self._reply.publish(reply)

    def _bad(self, topic: str) -> Callable[[str, str], None]:
        def on_bad(raw: str, reason: str) -> None:
            # The schema's message, the one a client sees on every transport.
            try:
                parse_request(decode(raw))
                message = reason
            except SchemaError as e:
                message = str(e)
            self.log(f"advisor: bad message on {self.topics[topic]}: {message}")
            found = salvage(raw)
            if "id" in found:
                self._reply.publish(error_reply(found, message, "invalid"))

        return on_bad

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        self._reply.close()


def run(
    advisor: Advisor,
    namespace: str = NAMESPACE,
    *,
    node_name: str = NODE_NAME,
    on_ready: Callable[[AdvisorNode], None] | None = None,
    master_interval_s: float = 1.0,
    master_wait_s: float = mw.MASTER_WAIT_S,
) -> str:
    """Register the node and serve until SIGINT or SIGTERM (or a ROS shutdown);
    returns what stopped it (``"SIGINT"``, ``"SIGTERM"``, ``"shutdown"``).

    Raises :class:`~modularhil.ros.middleware.MasterLost` when no master answers at
    start, or when it stops answering or restarts while serving.
    """
    mw.init_node(node_name, master_timeout_s=master_wait_s)
    lost: list[str] = []
    stopped: list[str] = []
    stop = threading.Event()

    def on_lost(reason: str) -> None:
        lost.append(reason)
        stop.set()

    def on_signal(signum: int, frame: Any) -> None:
        stopped.append(signal.Signals(signum).name)
        stop.set()

    handlers: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = AdvisorNode(advisor, namespace)
    try:
        watch = mw.MasterWatch(on_lost, interval_s=master_interval_s).start()
        try:
            if on_ready is not None:
                on_ready(node)
            while not stop.wait(0.2):
                if mw.is_shutdown():
                    break
        finally:
            watch.stop()
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        if not lost:
            node.close()
        mw.shutdown("advisor stopped")
    if lost:
        raise mw.MasterLost(lost[0])
    return stopped[0] if stopped else "shutdown"
