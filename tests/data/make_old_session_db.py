"""Make ``old_sessions.sqlite``: a session log written by a given checkout of the code,
for the on-disk compatibility tests (tests/test_session_compat.py).

Run it with the checkout to capture on the path, e.g. the code before the
architecture refactor::

    PYTHONPATH=/path/to/old/checkout/src python tests/data/make_old_session_db.py OUT.sqlite

It needs only the package (the offline backends and the calibration it ships) and
works with the layout before the refactor (``modularhil.interfaces.session``,
``modularhil.feeding.sessionlog``) and after it (``modularhil.feeding.session``,
``modularhil.interfaces.sessionlog``). The log holds two sessions of participant
P01, both answered by a scripted person from the plate's truth (the raw answers a
tablet sends):

- ``old-stopped``: Always Query on the savory salad (seed 3), stopped part-way
  through the plate: the process "dies" right after the 7th answer arrived, so
  that answer is kept (``received_answers``) but the robot never used it;
- ``old-finished``: Ours on the Thanksgiving plate (seed 3), finished, with the
  questionnaire answered.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import tempfile
from pathlib import Path
from typing import Any

from modularhil.feeding.backends.offline import load_offline_backends
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.execution import correct_parameters
from modularhil.feeding.foods import FOODS
from modularhil.feeding.pipeline import Backends
from modularhil.feeding.plate import generate_plate

try:  # the layout before the refactor, else the one after it
    _session = importlib.import_module("modularhil.interfaces.session")
    _log = importlib.import_module("modularhil.feeding.sessionlog")
except ImportError:
    _session = importlib.import_module("modularhil.feeding.session")
    _log = importlib.import_module("modularhil.interfaces.sessionlog")
SessionSpec, run_session, SessionLog = _session.SessionSpec, _session.run_session, _log.SessionLog

STOP_AFTER_ANSWER = 7
SCORES = {"mental_physical_demand": 2, "effort": 3, "subjective_success": 4, "satisfaction": 4}


class Died(BaseException):
    """The process dying (nothing after it runs, as with kill -9)."""


class Person:
    """Answers from the plate's truth; ``die_after`` answers, dies (see the module)."""

    def __init__(self, spec: Any, die_after: int | None = None) -> None:
        self.plate = generate_plate(spec.plate, spec.plate_seed)
        self.die_after = die_after
        self.answers = 0

    def _present(self, image: Any, food: str | None = None) -> Any:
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

    def raw(self, q: Any) -> dict[str, Any]:
        if q.kind == "food":
            for f in q.choices:
                if self._present(q.image, f) is not None:
                    return {"food": f}
            return {"food": q.choices[0]}
        if q.kind == "box":
            item = self._present(q.image, q.food) or self._present(q.image)
            if item is None:
                return {"box": [10, 10, 60, 60]}
            return {"box": list(item.bbox), "food": item.food}
        if q.kind == "skill":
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

    def ask(self, question: Any, timeout_s: float | None) -> dict[str, Any]:
        self.answers += 1
        parsed: dict[str, Any] = question.parse(self.raw(question))
        return parsed

    def status(self, state: str, detail: str = "") -> None:
        # "Thank you!" follows the moment an answer was kept in the log
        if detail.startswith("Thank you!") and self.answers == self.die_after:
            raise Died

    def questionnaire(self, method: str, timeout_s: float | None) -> dict[str, int]:
        return dict(SCORES)

    def close(self) -> None:
        pass


def make(out: Path) -> Path:
    if out.exists():
        raise SystemExit(f"{out} exists: remove it first")
    b = load_offline_backends(None)
    backends = Backends(b.food_type, b.box, b.skill, b.params)
    confidences = ModuleConfidences.load()
    stopped = SessionSpec(
        id="old-stopped", participant="P01", plate="savory-salad", method="always", seed=3
    )
    finished = SessionSpec(
        id="old-finished", participant="P01", plate="thanksgiving", method="ours", seed=3
    )
    with tempfile.TemporaryDirectory() as feedback, SessionLog(out) as log:
        for spec, die_after in ((stopped, STOP_AFTER_ANSWER), (finished, None)):
            with contextlib.suppress(Died):  # the stopped session dies part-way
                run_session(
                    spec,
                    Person(spec, die_after),
                    log=log,
                    backends=backends,
                    confidences=confidences,
                    feedback_dir=feedback,
                )
    return out


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    print(make(Path(sys.argv[1])))
