"""A scripted person for live-session tests: answers every question sensibly from
the plate's truth, through the same raw answers a tablet sends, and can 'die' at a
chosen point (a BaseException, as abrupt for the log as kill -9)."""

from __future__ import annotations

from modularhil.feeding.execution import correct_parameters, right_skill
from modularhil.feeding.foods import FOODS
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.session import SessionSpec
from modularhil.interfaces.questions import MIN_BOX_SIDE_PX


def _at_least(box, side):
    """The box grown about its centre to at least ``side`` pixels a side (a person
    marks a tiny piece with a box they can draw)."""
    x1, y1, x2, y2 = box
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    hw, hh = max((x2 - x1) / 2, side / 2 + 1), max((y2 - y1) / 2, side / 2 + 1)
    return [max(cx - hw, 0), max(cy - hh, 0), cx + hw, cy + hh]


class Crash(BaseException):
    """Stands for the process dying: nothing after it runs."""


class ScriptedPerson:
    def __init__(self, spec: SessionSpec, crash_at_ask=None, crash_at_status=None):
        self.plate = generate_plate(spec.plate, spec.plate_seed)
        self.asked: list[str] = []
        self.statuses: list[tuple[str, str]] = []
        self.crash_at_ask, self.crash_at_status = crash_at_ask, crash_at_status
        self.forms = 0

    def _present(self, image, food=None):
        items = [
            i
            for i in self.plate.items
            if i.visible > 0
            and (food is None or i.food == food)
            and (
                image[int(i.center[1]), int(i.center[0])]
                == self.plate.image[int(i.center[1]), int(i.center[0])]
            ).all()
        ]
        return max(items, key=lambda i: i.visible) if items else None

    def raw(self, q):
        if q.kind == "food":
            for f in q.choices:
                if self._present(q.image, f) is not None:
                    return {"food": f}
            return {"food": q.choices[0]}
        if q.kind == "box":
            item = self._present(q.image, q.food) or self._present(q.image)
            if item is None:
                return {"box": [10, 10, 60, 60]}
            return {"box": _at_least(item.bbox, MIN_BOX_SIDE_PX), "food": item.food}
        if q.kind == "skill":
            box = q.context.get("box")
            item = self.plate.item_in_box(tuple(box)) if box else None
            if item is not None:
                return {"skill": right_skill(self.plate, item)}
            return {"skill": FOODS[q.food].skill if q.food in FOODS else "skewer"}
        ox, oy = q.offset
        w, h = q.size
        box = q.context.get("box")
        item = self.plate.item_in_box(tuple(box)) if box else None
        if item is None:
            return {"points": [1, 1, min(w, 5), min(h, 5)]}
        p = correct_parameters(self.plate, item, q.context.get("skill"))
        pts = [p[0] - ox, p[1] - oy, p[2] - ox, p[3] - oy]
        return {"points": [min(max(v, 0), (w, h)[k % 2]) for k, v in enumerate(pts)]}

    def ask(self, question, timeout_s):
        if self.crash_at_ask is not None and len(self.asked) == self.crash_at_ask:
            raise Crash
        self.asked.append(question.id)
        return question.parse(self.raw(question))

    def status(self, state, detail=""):
        self.statuses.append((state, detail))
        if self.crash_at_status is not None and len(self.statuses) == self.crash_at_status:
            raise Crash

    def questionnaire(self, method, timeout_s):
        self.forms += 1
        return {
            "mental_physical_demand": 2,
            "effort": 2,
            "subjective_success": 4,
            "satisfaction": 5,
        }

    def close(self):
        pass


def trace(log, session):
    """Everything that happened, without timings: what a resumed run must equal."""
    out = []
    for bite, events in sorted(log.events_by_bite(session).items()):
        for e in events:
            if e["type"] == "forward":
                out.append(
                    (
                        bite,
                        "forward",
                        tuple(e["recomputed"]),
                        tuple(sorted(e["confidences"].items())),
                    )
                )
            elif e["type"] == "query":
                out.append((bite, "query", e["module"], repr(e["answer"])))
            elif e["type"] == "execution":
                out.append((bite, "execution", e["success"]))
            else:
                out.append((bite, e["type"]))
    return out
