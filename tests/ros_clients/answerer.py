"""A scripted person on the ROS topics: answers every question on /modularhil/question
on /modularhil/answer, truthfully (it keeps its own copy of the simulated robot, fed
every attempt request the robot gets, so its plate is the robot's: eaten items gone,
failed attempts' pushes, turns and splits applied), and prints one JSON line per thing
it did.

``--bad-first``: before each first answer, send one malformed message and one invalid
answer (both must be refused). ``--stop-after N``: exit after N answers (a test then
kills the node). Used by tests/test_ros_feeding.py."""

from __future__ import annotations

import argparse
import json
import threading

from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.pipeline import crop_box
from modularhil.ros import middleware as mw
from modularhil.ros.sim_robot import BadRequest, SimRobot, parse_request


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plate", default="thanksgiving")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bad-first", action="store_true")
    ap.add_argument("--stop-after", type=int, default=0)
    ap.add_argument("--likert", default="4,2,5,4")
    ap.add_argument(
        "--tablet", default="", help="answer through this tablet's HTTP API instead of the topic"
    )
    args = ap.parse_args()
    mw.init_node("scripted_answerer", anonymous=True)
    mirror = SimRobot.for_plate(args.plate, args.seed)
    state = {"plate": mirror.plate}
    pub = mw.JsonPublisher("/modularhil/answer")
    raw = mw.JsonPublisher("/modularhil/answer_raw_unused")
    answered: set[str] = set()
    pending: dict[str, dict] = {}
    done = threading.Event()
    lock = threading.Lock()
    n = {"answers": 0, "bad": 0}

    def say(obj: dict) -> None:
        print(json.dumps(obj), flush=True)

    def attempt(msg: dict) -> None:
        """The robot's attempt, run on the mirror (same seed, same counter: same plate)."""
        try:
            request = parse_request(msg)
        except BadRequest:
            return
        with lock:
            if mirror.replied(request.id) is None:
                mirror.execute(request, 0.0)
                state["plate"] = mirror.plate

    def truth(q: dict) -> dict:
        plate = state["plate"]
        kind = q["kind"]
        visible = plate.visible_items()
        if kind == "food":
            foods = [i.food for i in visible]
            guess = q.get("guess")
            return {"food": guess if guess in foods else foods[0]}
        if kind == "box":
            food = q["food"] if any(i.food == q["food"] for i in visible) else visible[0].food
            item = max((i for i in visible if i.food == food), key=lambda i: i.visible)
            return {"box": list(item.bbox), "food": food}
        if kind == "skill":
            box = q["context"].get("box")
            item = plate.item_in_box(box) if box else None
            item = item or max(visible, key=lambda i: i.visible)
            return {"skill": right_skill(plate, item)}
        box = q["context"].get("box")
        item = plate.item_in_box(box) if box else None
        item = item or max(visible, key=lambda i: i.visible)
        ox, oy = q["offset"]
        x1, y1, x2, y2 = correct_parameters(plate, item, q["context"].get("skill"))
        if box:  # a person taps inside the crop they are shown
            cx0, cy0, cx1, cy1 = crop_box(box, plate.image.shape)
            x1, x2 = (min(max(x, cx0), cx1 - 1) for x in (x1, x2))
            y1, y2 = (min(max(y, cy0), cy1 - 1) for y in (y1, y2))
        return {"points": [x1 - ox, y1 - oy, x2 - ox, y2 - oy]}

    def question(q: dict) -> None:
        if q.get("type") == "questionnaire":
            if args.tablet:
                return  # answered on the tablet's page
            vals = [int(v) for v in args.likert.split(",")]
            pub.publish({"question": q["id"], "answer": dict(zip(q["items"], vals, strict=True))})
            say({"questionnaire": q["id"]})
            return
        if q.get("type") != "question" or q["id"] in answered:
            return
        if args.stop_after and n["answers"] >= args.stop_after:
            return  # done: later questions stay open (the process is exiting)
        answered.add(q["id"])
        with lock:
            answer = truth(q)
        if args.tablet:
            pending[q["id"]] = answer
            return
        if args.bad_first and n["bad"] == 0:
            n["bad"] += 1
            pub.publish({"question": q["id"], "answer": "not an object"})
            pub.publish({"question": q["id"], "answer": {"nonsense": 1}})
            say({"sent_bad": q["id"]})
        pub.publish({"question": q["id"], "answer": answer})
        n["answers"] += 1
        say({"answered": q["id"], "kind": q["kind"], "answer": answer})
        if args.stop_after and n["answers"] >= args.stop_after:
            done.set()

    refused: list[dict] = []
    mw.subscribe_json("/modularhil/execute", attempt)
    mw.subscribe_json("/modularhil/answer/refused", lambda m: say({"refused": m}))
    mw.subscribe_json("/modularhil/question", question)
    del raw, refused
    say({"ready": True})
    if args.tablet:
        _drive_tablet(args.tablet, pending, args.likert, say, done)
    done.wait(600)
    mw.shutdown("done")


def _drive_tablet(url: str, pending: dict, likert: str, say, done: threading.Event) -> None:
    """Poll the tablet's state; answer its open question (or form) through its HTTP API."""
    import time

    import httpx

    with httpx.Client(base_url=url, timeout=10) as client:
        while not done.is_set():
            try:
                state = client.get("/api/state").json()
            except httpx.TransportError:
                time.sleep(0.2)
                continue
            q, form = state.get("question"), state.get("form")
            if q is not None and q["id"] in pending:
                answer = pending.pop(q["id"])
                r = client.post(
                    "/api/answer",
                    json={"question_id": q["id"], "answer": answer, "serial": q["serial"]},
                )
                say(
                    {
                        "answered": q["id"],
                        "kind": q["kind"],
                        "answer": answer,
                        "http": r.status_code,
                    }
                )
            elif form is not None:
                keys = [item["key"] for item in form["items"]]
                vals = [int(v) for v in likert.split(",")]
                r = client.post(
                    "/api/questionnaire",
                    json={
                        "form_id": form["id"],
                        "answers": dict(zip(keys, vals, strict=True)),
                        "serial": form["serial"],
                    },
                )
                say({"questionnaire": form["id"], "http": r.status_code})
                done.set()
            time.sleep(0.1)


if __name__ == "__main__":
    main()
