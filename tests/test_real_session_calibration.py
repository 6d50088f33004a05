"""Calibrating from real sessions: every answered question labels the module's output
at that moment (feeding/session_labels.py, ``feeding calibrate --from-sessions``).

The logs are made here: by hand, event by event, in the session log's format (so the
scores and agreements are known), and by the simulated study (the real code path).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from modularhil.calibration import IntervalCalibrator, load_calibrator
from modularhil.cli import app
from modularhil.cli.feeding import MIN_INSTANCES as CLI_MIN_INSTANCES
from modularhil.events import ExecutionEvent, ForwardPass, QueryEvent, UnansweredQuery
from modularhil.feeding.belief import differs
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.session_labels import (
    MIN_INSTANCES,
    SessionLabelError,
    agrees,
    iou,
    labels_from_events,
    point_pairs,
    points_agree,
    raw_output,
    read_session_labels,
)
from modularhil.interfaces.sessionlog import SessionLog

runner = CliRunner()
M1, M2, M3, M4 = "food_type", "bounding_box", "skill", "skill_parameters"


def cli(*args: Any) -> Any:
    return runner.invoke(app, [str(a) for a in args])


# -- hand-worked agreement ---------------------------------------------------------------
def test_iou_by_hand():
    assert iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(50 / 150)  # 1/3
    assert iou([0, 0, 10, 10], [0, 0, 10, 20]) == pytest.approx(0.5)
    assert iou([0, 0, 10, 10], [1, 1, 11, 11]) == pytest.approx(81 / 119)
    assert iou([0, 0, 10, 10], [10, 0, 20, 10]) == 0.0  # touching: no overlap
    assert iou([10, 10, 0, 0], [0, 20, 10, 0]) == pytest.approx(0.5)  # corners in any order


def test_a_box_agrees_at_iou_half_and_only_for_the_same_food():
    out = {"food": "banana", "box": [0, 0, 10, 10], "score": 0.7}
    assert agrees(M2, out, {"food": "banana", "box": [0, 0, 10, 20]})  # IoU 0.5 exactly
    assert not agrees(M2, out, {"food": "banana", "box": [5, 0, 15, 10]})  # IoU 1/3
    assert not agrees(M2, out, {"food": "carrot", "box": [0, 0, 10, 10]})  # another food
    assert not agrees(M2, out, {"food": "banana", "box": None})  # "no such item"


def test_points_by_hand_within_ten_percent_of_the_crop_diagonal():
    box = [0, 0, 30, 40]  # diagonal 50: tolerance 5 px
    out = [10, 10, 20, 20]
    assert points_agree("skewer", box, out, [13, 14, 20, 20])  # first point off by 5
    assert not points_agree("skewer", box, out, [14, 14, 20, 20])  # off by 5.66
    assert not points_agree("skewer", box, out, [10, 10, 26, 20])  # second point off by 6
    # skewer and twirl points are unordered, a scoop's are start then end
    assert point_pairs("skewer", out, [20, 20, 10, 10]) == 0.0
    assert points_agree("twirl", box, out, [20, 20, 11, 10])
    assert point_pairs("scoop", out, [20, 20, 10, 10]) == pytest.approx(math.hypot(10, 10))
    assert not points_agree("scoop", box, out, [20, 20, 10, 10])
    output = {"box": box, "skill": "scoop", "params": out, "variance": 0.01}
    assert agrees(M4, output, {**output, "params": [12, 12, 21, 19], "variance": 0.0})
    assert not agrees(M4, output, {**output, "params": [20, 20, 10, 10], "variance": 0.0})


def test_raw_scores_are_what_the_calibrators_take():
    m1 = {"food": "banana", "ranked": [["banana", 40.0], ["carrot", 20.0]], "retrieved": False}
    assert raw_output(M1, m1).score == 40.0  # type: ignore[union-attr]
    assert raw_output(M1, {**m1, "retrieved": True}) == "retrieved"
    assert raw_output(M1, {**m1, "food": "kiwi", "injected_fault": True}) == "injected fault"
    assert raw_output(M1, {"food": "banana"}) == "no raw score"
    assert raw_output(M2, {"food": "banana", "box": None, "score": 0.0}) == "no output"
    m3 = {"food": "banana", "box": [0, 0, 9, 9], "skill": "skewer", "ranked": [["skewer", 90.0]]}
    assert raw_output(M3, m3).score == 90.0  # type: ignore[union-attr]
    assert raw_output(M3, {**m3, "box": None}) == "no output"  # chosen on the whole plate
    assert raw_output(M2, {"food": "banana", "box": [0, 0, 1, 1], "score": 0.61}).score == 0.61  # type: ignore[union-attr]
    m4 = {"box": [0, 0, 9, 9], "params": [1, 1, 2, 2], "variance": 0.001}
    assert raw_output(M4, m4).score == pytest.approx(-3.0)  # type: ignore[union-attr]  # log10
    assert raw_output(M4, {**m4, "variance": None}) == "no raw score"


# -- a log made event by event -----------------------------------------------------------
def _m1(food: str, top: float, second: float = 10.0) -> dict[str, Any]:
    return {
        "food": food,
        "ranked": [[food, top], ["carrot", second], ["kiwi", 5.0]],
        "retrieved": False,
    }


def _bite_events(t0: float, food: str, spec: dict[str, Any], answers: dict[str, Any]) -> list[Any]:
    """One bite as the recovery loop logs it when every module is asked in order:
    a forward pass, then each answer and the forward pass re-running what is below."""
    outs = {
        M1: _m1(food, spec["m1"]),
        M2: {"food": food, "box": [100, 100, 140, 130], "score": spec["m2"]},
    }
    outs[M3] = {
        **outs[M2],
        "skill": "skewer",
        "ranked": [["skewer", spec["m3"]], ["scoop", 100 - spec["m3"] - 1], ["twirl", 1.0]],
        "retrieved": False,
    }
    m4_in = {k: v for k, v in outs[M3].items() if k not in ("ranked", "retrieved")}
    outs[M4] = {**m4_in, "params": [110, 110, 130, 120], "variance": spec["m4"]}
    conf = {m: spec.get("conf", 0.0) for m in outs}
    order = [M1, M2, M3, M4]
    events: list[Any] = [
        ForwardPass(t=0, at=t0, outputs=outs, confidences=conf, recomputed=order, duration_s=0)
    ]
    shown = dict(outs)
    for t, m in enumerate(order):
        if m in spec.get("unanswered", ()):
            events.append(
                UnansweredQuery(t=t, at=t0, module=m, cost=0.3, waited_s=30.0, reason="timeout")
            )
            continue
        answer = answers[m]
        events.append(
            QueryEvent(
                t=t,
                at=t0,
                module=m,
                cost=0.3,
                answer=answer,
                previous_output=shown[m],
                previous_confidence=conf[m],
                invalidated=[],
                compute_time_s=0.0,
                response_time_s=3.0,
            )
        )
        shown[m] = answer
        below = order[order.index(m) :]
        events.append(
            ForwardPass(
                t=t + 1,
                at=t0,
                outputs={n: shown[n] for n in below},
                confidences={n: 1.0 if n == m else conf[n] for n in below},
                recomputed=below,
                duration_s=0,
            )
        )
    events.append(
        ExecutionEvent(t=4, at=t0, action=None, success=True, compute_time_s=0, duration_s=0)
    )
    return events


def _answers(food: str, spec: dict[str, Any]) -> dict[str, Any]:
    ok = spec["agree"]
    box = [100, 100, 140, 130] if ok[M2] else [100, 100, 120, 115]  # IoU 0.25 when wrong
    params = [111, 111, 130, 121] if ok[M4] else [140, 110, 150, 120]
    skill = "skewer" if ok[M3] else "scoop"
    return {
        M1: {"food": food if ok[M1] else "carrot", "ranked": [[food, 100.0]]},
        M2: {"food": food, "box": box, "score": 1.0},
        M3: {"food": food, "box": [100, 100, 140, 130], "score": 1.0, "skill": skill},
        M4: {"food": food, "box": [100, 100, 140, 130], "skill": "skewer", "params": params},
    }


def make_scores(n: int, seed: int = 0) -> list[dict[str, Any]]:
    """Bites with known scores: agreeing outputs score high, disagreeing ones low."""
    rng = np.random.default_rng(seed)
    bites = []
    for i in range(n):
        ok = {M1: i % 4 != 0, M2: i % 3 != 0, M3: i % 5 != 0, M4: i % 2 == 0}
        bites.append(
            {
                "agree": ok,
                "m1": float(rng.uniform(50, 70) if ok[M1] else rng.uniform(20, 30)),
                "m2": float(rng.uniform(0.85, 0.95) if ok[M2] else rng.uniform(0.3, 0.4)),
                "m3": float(rng.uniform(80, 95) if ok[M3] else rng.uniform(40, 50)),
                "m4": float(
                    10 ** rng.uniform(-3.2, -2.8) if ok[M4] else 10 ** rng.uniform(-1.5, -1)
                ),
                "conf": 0.0 if i % 2 else 1.0,
            }
        )
    return bites


def write_log(path: Path, sessions: dict[str, tuple[str, list[dict[str, Any]]]]) -> Path:
    with SessionLog(path) as log:
        for sid, (method, bites) in sessions.items():
            log.start_session(
                sid, participant="P01", method=method, plate="savory-salad", interface="tablet"
            )
            for b, spec in enumerate(bites, start=1):
                for e in _bite_events(time.time(), "banana", spec, _answers("banana", spec)):
                    log.event(sid, b, e)
    return path


@pytest.fixture
def log12(tmp_path: Path) -> tuple[Path, list[dict[str, Any]]]:
    bites = make_scores(24)
    path = write_log(
        tmp_path / "study.sqlite", {"S1": ("always", bites[:12]), "S2": ("ours", bites[12:])}
    )
    return path, bites


def test_each_answer_labels_the_output_of_the_forward_pass_before_it(log12):
    path, bites = log12
    labels = read_session_labels(path)
    assert labels.counts() == {M1: 24, M2: 24, M3: 24, M4: 24}
    assert labels.sessions == {"always": 1, "ours": 1}
    for m, key in ((M1, "m1"), (M2, "m2"), (M3, "m3")):
        assert [x.score for x in labels.of(m)] == [b[key] for b in bites]
    assert [x.score for x in labels.of(M4)] == pytest.approx([math.log10(b["m4"]) for b in bites])
    for m in (M1, M2, M3, M4):
        assert [x.agreed for x in labels.of(m)] == [b["agree"][m] for b in bites]
    assert [x.truth for x in labels.of(M1)][:2] == ["carrot", "banana"]
    assert sum(x.method == "always" for x in labels.of(M2)) == 12 == labels.bias(M2).from_always
    # every model output was seen (the answers re-shown in later forward passes are not)
    assert labels.bias(M4).outputs == 24 * 4  # the first pass and one re-run per answer above


def test_a_newer_forward_pass_and_unanswered_questions():
    """The score is the one the module had when asked (a re-run after an upstream
    answer); an unanswered question gives no label; an answered module's output in
    later passes is the person's answer, not a model output."""
    spec = {**make_scores(1)[0], "unanswered": (M3,)}
    events = _bite_events(0.0, "banana", spec, _answers("banana", spec))
    # the re-run of M2 after M1's answer gives a different score: that one is labelled
    rerun = events[2]
    assert isinstance(rerun, ForwardPass) and M2 in rerun.outputs
    outputs = {**rerun.outputs, M2: {**rerun.outputs[M2], "score": 0.5}}
    events[2] = ForwardPass(
        t=rerun.t,
        at=0.0,
        outputs=outputs,
        confidences=rerun.confidences,
        recomputed=rerun.recomputed,
        duration_s=0,
    )
    labels = labels_from_events(((1, e.to_dict()) for e in events), "S", "ours")
    assert [x.score for x in labels.of(M2)] == [0.5]
    assert labels.of(M3) == [] and labels.skipped[(M3, "unanswered")] == 1
    assert len(labels.of(M4)) == 1
    assert len(labels.outputs[M1]) == 1  # later passes showed the answer


def test_the_cli_writes_a_calibration_that_loads_and_moves_confidences(log12, tmp_path):
    path, bites = log12
    out = tmp_path / "cal"
    r = cli("feeding", "calibrate", "--from-sessions", path, "--out", out)
    assert r.exit_code == 0, r.output
    assert "Selection bias" in r.output and "bounding_box" in r.output
    for name in ("feeding_calibration.json", "calibration.csv", "session_labels.csv"):
        assert (out / name).is_file()
    report = (out / "calibration_report.md").read_text()
    assert "Only asked outputs get labels" in report and "| bounding_box | 24 | 16 | 12 |" in report
    new, shipped = (
        ModuleConfidences.load(out / "feeding_calibration.json"),
        ModuleConfidences.load(),
    )
    # M2 (score-only): I_top from the agreeing outputs' scores, I_second from the others
    ok = [b["m2"] for b in bites if b["agree"][M2]]
    bad = [b["m2"] for b in bites if not b["agree"][M2]]
    want = IntervalCalibrator("higher").fit_scores(ok, bad)
    assert new.calibrators[M2].top == pytest.approx(want.top)
    assert new.calibrators[M2].second == pytest.approx(want.second)
    # the lab's scores, not the plate world's: 0.9 becomes confident, 0.62 unsure
    assert (shipped.binary(M2, 0.9), new.binary(M2, 0.9)) == (0.0, 1.0)
    assert (shipped.binary(M2, 0.62), new.binary(M2, 0.62)) == (1.0, 0.0)
    # M1 (label module): the paper's top vs second scores of every instance
    tops = [b["m1"] for b in bites]
    mu, sd = float(np.mean(tops)), float(np.std(tops))
    assert new.calibrators[M1].top == pytest.approx((mu - sd, mu + sd))
    assert new.calibrators[M1].second == pytest.approx((10.0, 10.0))
    # M4 on log10 variance, lower is surer
    ok4 = [math.log10(b["m4"]) for b in bites if b["agree"][M4]]
    assert new.calibrators[M4].top == pytest.approx(
        (np.mean(ok4) - np.std(ok4), np.mean(ok4) + np.std(ok4))
    )
    assert new.binary(M4, math.log10(0.001)) == 1.0 and new.binary(M4, -1.2) == 0.0
    # feeding run's --calibration reads it
    from modularhil.cli.feeding_common import load_confidences

    assert load_confidences(out / "feeding_calibration.json").to_dict() == new.to_dict()


def test_below_the_minimum_is_refused_in_one_line_and_nothing_is_written(tmp_path):
    path = write_log(tmp_path / "s.sqlite", {"S1": ("always", make_scores(4))})
    out = tmp_path / "cal"
    r = cli("feeding", "calibrate", "--from-sessions", path, "--out", out)
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1, r.output
    assert "food_type has 4" in r.output and "skill_parameters has 4" in r.output
    assert f"--min-instances {MIN_INSTANCES}" in r.output
    assert not out.exists()
    r = cli("feeding", "calibrate", "--from-sessions", path, "--out", out, "--min-instances", 4)
    assert r.exit_code == 0, r.output
    assert MIN_INSTANCES == CLI_MIN_INSTANCES


def test_no_agreeing_box_cannot_be_fitted(tmp_path):
    bites = make_scores(10)
    for b in bites:
        b["agree"][M2] = False
    path = write_log(tmp_path / "s.sqlite", {"S1": ("always", bites)})
    r = cli("feeding", "calibrate", "--from-sessions", path, "--out", tmp_path / "c")
    assert r.exit_code == 1 and "bounding_box: none of its 10" in r.output, r.output


def test_a_log_without_raw_scores_gives_no_labels(tmp_path):
    path = tmp_path / "s.sqlite"
    with SessionLog(path) as log:
        log.start_session("S", participant="P", method="always", plate="p", interface="tablet")
        out = {"food": "banana"}  # no ranking: no raw score
        log.event(
            "S",
            1,
            ForwardPass(
                t=0, at=0, outputs={M1: out}, confidences={M1: 0.0}, recomputed=[M1], duration_s=0
            ),
        )
        log.event(
            "S",
            1,
            QueryEvent(
                t=0,
                at=0,
                module=M1,
                cost=0.3,
                answer=out,
                previous_output=out,
                previous_confidence=0.0,
                invalidated=[],
                compute_time_s=0,
                response_time_s=1.0,
            ),
        )
    labels = read_session_labels(path)
    assert labels.counts()[M1] == 0 and labels.skipped[(M1, "no raw score")] == 1


def test_the_toolkits_other_calibrators_and_the_methods_filter(log12, tmp_path):
    path, _ = log12
    out = tmp_path / "cal"
    r = cli(
        "feeding",
        "calibrate",
        "--from-sessions",
        path,
        "--out",
        out,
        "--calibrator",
        "temperature",
        "--methods",
        "always",
        "--min-instances",
        12,
    )
    assert r.exit_code == 0, r.output
    written = sorted(p.name for p in (out / "calibrators").iterdir())
    assert written == ["bounding_box.json", "food_type.json", "skill.json"]  # M4: variance
    cal = load_calibrator(out / "calibrators" / "bounding_box.json")
    assert cal.method == "temperature" and cal.module == M2
    assert cal.transform([0.9])[0] > cal.transform([0.35])[0]
    report = (out / "calibration_report.md").read_text()
    assert "skill_parameters: skipped temperature scaling needs probability-like" in report
    assert "1 always sessions" in report  # the ours session was left out
    rows = (out / "session_labels.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * 12 and rows[0].startswith("module,session,method,bite,t,")


def test_options_that_do_not_apply_are_one_line(log12, tmp_path):
    path, _ = log12
    for extra in (["--seed", "3"], ["--weights", path], ["--plates-per-kind", "3"]):
        r = cli("feeding", "calibrate", "--from-sessions", path, "--out", tmp_path / "c", *extra)
        assert r.exit_code == 1 and "applies to the plate world" in r.output, r.output
    for extra in (["--min-instances", "3"], ["--calibrator", "isotonic"], ["--methods", "ours"]):
        r = cli("feeding", "calibrate", "--out", tmp_path / "c", *extra)
        assert r.exit_code == 1 and "needs --from-sessions" in r.output, r.output
    r = cli(
        "feeding",
        "calibrate",
        "--from-sessions",
        path,
        "--out",
        tmp_path / "c",
        "--calibrator",
        "magic",
    )
    assert r.exit_code == 1 and "unknown --calibrator 'magic'" in r.output
    assert not (tmp_path / "c").exists()


def test_a_missing_or_foreign_file_is_one_line_and_left_alone(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a database\n" * 50)
    for bad, says in (
        (tmp_path / "none.sqlite", "no such session log"),
        (notes, "not a session log"),
    ):
        r = cli("feeding", "calibrate", "--from-sessions", bad, "--out", tmp_path / "c")
        assert r.exit_code == 1 and says in r.output and len(r.output.strip().splitlines()) == 1
    assert notes.read_text() == "not a database\n" * 50
    with pytest.raises(SessionLabelError):
        read_session_labels(notes)


def test_reading_a_log_changes_nothing(log12):
    """Read-only (SQLite may add its -wal/-shm index files, as any reader does)."""
    path, _ = log12
    before = path.read_bytes()
    read_session_labels(path)
    assert path.read_bytes() == before


# -- the simulated study: the same log format, the real code path --------------------------
@pytest.fixture(scope="module")
def study_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from modularhil.feeding.backends.offline import load_offline_backends
    from modularhil.feeding.pipeline import Backends
    from modularhil.feeding.study import StudyConfig, run_study

    b = load_offline_backends(None)
    db = tmp_path_factory.mktemp("study") / "sessions.sqlite"
    with SessionLog(db) as log:
        run_study(
            StudyConfig(plates=("savory-salad",), methods=("always",), participants=1, seed=0),
            Backends(b.food_type, b.box, b.skill, b.params),
            ModuleConfidences.load(),
            log=log,
        )
    return db


def test_a_simulated_study_log_gives_a_label_or_a_reason_for_every_question(study_log):
    labels = read_session_labels(study_log)
    with SessionLog(study_log) as log:
        queries = {
            (s["id"], bite, e["t"], e["module"]): e
            for s in log.sessions()
            for bite, events in log.events_by_bite(s["id"]).items()
            for e in events
            if e["type"] == "query"
        }
    for m in (M1, M2, M3, M4):
        asked = [k for k in queries if k[3] == m]
        skipped = sum(n for (mod, _), n in labels.skipped.items() if mod == m)
        assert len(labels.of(m)) + skipped == len(asked) > 0
    # a label is about the output the question showed: for food and skill, agreeing
    # is not correcting it
    for x in labels.labels:
        q = queries[(x.session, x.bite, x.t, x.module)]
        if x.module in (M1, M3):
            assert x.agreed == (not differs(x.module, q["previous_output"], q["answer"]))
        if x.module == M2:
            assert x.score == q["previous_output"]["score"]
    assert all(x.method == "always" for x in labels.labels)
    assert labels.counts()[M2] >= 5 and any(x.agreed for x in labels.of(M2))


# -- a live session: the answers a tablet sends, parsed as a real session parses them ------
@pytest.fixture(scope="module")
def live_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from session_players import ScriptedPerson

    from modularhil.feeding.backends.offline import load_offline_backends
    from modularhil.feeding.pipeline import Backends
    from modularhil.feeding.session import SessionSpec, run_session

    b = load_offline_backends(None)
    db = tmp_path_factory.mktemp("live") / "s.sqlite"
    spec = SessionSpec(
        id="S1", participant="P01", plate="savory-salad", method="always", seed=4, feedback=False
    )
    with SessionLog(db) as log:
        run_session(
            spec,
            ScriptedPerson(spec),
            log=log,
            backends=Backends(b.food_type, b.box, b.skill, b.params),
            confidences=ModuleConfidences.load(),
            feedback_dir=db.parent / "fb",
        )
    return db


def test_a_live_sessions_points_are_compared_in_picture_pixels(live_log):
    """The tablet's points are on the crop; the log holds them in picture pixels (the
    frame of the module's own points), inside the box they were asked on."""
    labels = read_session_labels(live_log)
    with SessionLog(live_log) as log:
        queries = {
            (bite, e["t"], e["module"]): e
            for bite, events in log.events_by_bite("S1").items()
            for e in events
            if e["type"] == "query"
        }
    m4 = labels.of(M4)
    assert len(m4) >= 5 and {x.agreed for x in m4} == {True, False}
    for x in m4:
        q = queries[(x.bite, x.t, x.module)]
        box, mine, theirs = (
            q["previous_output"]["box"],
            q["previous_output"]["params"],
            q["answer"]["params"],
        )
        assert box[0] - 1 <= min(theirs[0], theirs[2]) and max(theirs[0], theirs[2]) <= box[2] + 1
        assert box[1] - 1 <= min(theirs[1], theirs[3]) and max(theirs[1], theirs[3]) <= box[3] + 1
        tol = 0.1 * math.hypot(box[2] - box[0], box[3] - box[1])
        d = [math.dist(mine[0:2], theirs[0:2]), math.dist(mine[2:4], theirs[2:4])]
        swapped = [math.dist(mine[0:2], theirs[2:4]), math.dist(mine[2:4], theirs[0:2])]
        best = max(d) if q["previous_output"]["skill"] == "scoop" else min(max(d), max(swapped))
        assert x.agreed == (best <= tol)
    assert labels.counts()[M1] == len([k for k in queries if k[2] == M1])
