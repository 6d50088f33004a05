"""The planner as a study method (beyond the paper): it plays every bite through the
chain belief, deciding which module to ask and whether, and the study treats it as
any other method."""

from __future__ import annotations

import json

from feeding_fakes import FixedFood, fake_backends, fake_confidences
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.study import METHODS, PLANNER, StudyConfig, build_method, run_study
from modularhil.interfaces.sessionlog import SessionLog


def _study(tmp_path, name: str):
    config = StudyConfig(
        plates=("savory-salad",),
        methods=("ours", PLANNER),
        participants=2,
        seed=4,
        bites_per_plate=3,
    )
    backends = fake_backends(food=FixedFood([("chicken", 55.0), ("lettuce", 40.0)]))
    with SessionLog(tmp_path / f"{name}.sqlite") as log:
        result = run_study(config, backends, fake_confidences(), log=log, workdir=tmp_path / name)
        starts = [
            json.loads(d) for (d,) in log.db.execute("SELECT data FROM events WHERE kind = 'start'")
        ]
    return result, starts


def test_the_planner_plays_the_study_deterministically(tmp_path):
    assert PLANNER in METHODS and build_method(PLANNER) == (None, None)
    first, starts = _study(tmp_path, "a")
    again, _ = _study(tmp_path, "b")
    rows = [r for r in first.rows if r.method == PLANNER]
    assert len(rows) == 2 * 3  # every participant's bites of the plate
    assert [r.__dict__ for r in first.rows] == [r.__dict__ for r in again.rows]
    planned = [s for s in starts if s["algorithm"] == "planner"]
    assert len(planned) == len(rows) and all("ChainPlanner" in s["selector"] for s in planned)
    # it asks when the food label is unsure (the fixed detector says chicken at 55)
    assert sum(r.queries for r in rows) > 0


def test_the_cli_lists_and_runs_the_planner():
    r = CliRunner().invoke(app, ["feeding", "study", "--help"])
    assert r.exit_code == 0 and "planner" in r.output
    bad = CliRunner().invoke(app, ["feeding", "study", "--methods", "ours,plan"])
    assert bad.exit_code != 0 and "planner" in bad.output
