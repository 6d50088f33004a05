"""The interval rule's two readings: the paper's (0 outside I_top on either side) and
the one-sided one (beyond I_top's confident end counts as confident)."""

from __future__ import annotations

import json
import sqlite3
from importlib import resources

import pytest
from typer.testing import CliRunner

from modularhil.calibration import IntervalCalibrator, load_calibrator
from modularhil.cli import app
from modularhil.feeding.calibration_data import fit_confidences, reading_counts, readings_markdown
from modularhil.feeding.confidence import SHIPPED, ModuleConfidences
from modularhil.feeding.session import SessionSpec
from modularhil.feeding.study import StudyConfig


def fitted(direction: str, rule: str, top: list[float], second: list[float]) -> IntervalCalibrator:
    return IntervalCalibrator(direction, rule).fit_scores(top, second)


def test_higher_is_better_the_two_readings_by_hand():
    # I_top = [0.5, 0.8] (mean 0.65, population sd 0.15), I_second = [0.1, 0.3]
    scores = [0.05, 0.2, 0.4, 0.6, 0.9, 5.0]
    paper = fitted("higher", "paper", [0.5, 0.8], [0.1, 0.3])
    one = fitted("higher", "one-sided", [0.5, 0.8], [0.1, 0.3])
    assert paper.top == pytest.approx((0.5, 0.8)) and paper.second == pytest.approx((0.1, 0.3))
    assert list(paper.transform(scores)) == [0, 0, 0, 1, 0, 0]
    assert list(one.transform(scores)) == [0, 0, 0, 1, 1, 1]  # above I_top: confident
    assert list(paper.beyond_top(scores)) == [False] * 4 + [True, True]
    # the bounds are closed; the unconfident side stays 0 in both readings
    assert one.transform([0.5 - 1e-9, 0.5 + 1e-9]).tolist() == [0.0, 1.0]


def test_lower_is_better_the_confident_side_is_below_i_top():
    # I_top = [-3, -2], I_second = [-1, 0] (log10 variance: lower is surer)
    scores = [-4.0, -2.5, -1.5, -0.5, 0.5]
    paper = fitted("lower", "paper", [-3.0, -2.0], [-1.0, 0.0])
    one = fitted("lower", "one-sided", [-3.0, -2.0], [-1.0, 0.0])
    assert list(paper.transform(scores)) == [0, 1, 0, 0, 0]
    assert list(one.transform(scores)) == [1, 1, 0, 0, 0]  # below I_top: confident
    assert list(one.beyond_top(scores)) == [True, False, False, False, False]


def test_i_second_still_applies_beyond_i_top_in_the_one_sided_reading():
    # I_top = [0.5, 0.8]; I_second = [0.85, 0.95] lies beyond I_top's confident end
    one = fitted("higher", "one-sided", [0.5, 0.8], [0.85, 0.95])
    assert list(one.transform([0.6, 0.9, 1.0])) == [1, 0, 1]


def test_a_bad_rule_is_refused():
    with pytest.raises(ValueError, match="interval rule"):
        IntervalCalibrator("higher", "both-sided")
    with pytest.raises(ValueError, match="interval rule"):
        ModuleConfidences.load(rule="sideways")
    with pytest.raises(ValueError, match="interval rule"):
        StudyConfig(interval_rule="sideways")
    with pytest.raises(ValueError, match="interval rule"):
        SessionSpec(
            id="s", participant="p", plate="savory-salad", method="ours", interval_rule="sideways"
        )


def test_the_rule_is_saved_and_loaded_with_the_calibrator(tmp_path):
    one = fitted("lower", "one-sided", [-3.0, -2.0], [-1.0, 0.0])
    assert one.params()["rule"] == "one-sided"
    one.save(tmp_path / "m4.json")
    back = load_calibrator(tmp_path / "m4.json")
    assert isinstance(back, IntervalCalibrator) and back.rule == "one-sided"
    assert list(back.transform([-4.0, -2.5])) == [1, 1]
    paper = fitted("lower", "paper", [-3.0, -2.0], [-1.0, 0.0])
    assert "rule" not in paper.params()  # the default writes what it always wrote
    assert IntervalCalibrator.from_params(paper.params(), "lower").rule == "paper"


def test_module_confidences_load_with_a_rule_override(tmp_path):
    text = resources.files("modularhil").joinpath("data", SHIPPED).read_text()
    shipped = ModuleConfidences.load()
    assert shipped.rule == "paper"
    assert json.dumps(shipped.to_dict(), indent=2) + "\n" == text  # unchanged, byte for byte
    one = ModuleConfidences.load(rule="one-sided")
    assert one.rule == "one-sided" and shipped.with_rule("one-sided").to_dict() == one.to_dict()
    assert one.with_rule("paper").to_dict() == shipped.to_dict()
    one.save(tmp_path / "c.json")
    assert ModuleConfidences.load(tmp_path / "c.json").rule == "one-sided"
    assert ModuleConfidences.load(tmp_path / "c.json", rule="paper").rule == "paper"
    # a score above M2's I_top: the paper's reading says 0, the one-sided says 1
    hi = shipped.calibrators["bounding_box"].top[1] + 1e-3
    assert shipped.binary("bounding_box", hi) == 0.0 and one.binary("bounding_box", hi) == 1.0
    lo = shipped.calibrators["skill_parameters"].top[0] - 1e-3
    assert shipped.binary("skill_parameters", lo) == 0.0
    assert one.binary("skill_parameters", lo) == 1.0


def _label_rows(module: str, tops: list[float]) -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for i, s in enumerate(tops):
        for rank, (cand, score) in enumerate((("a", s), ("b", 0.0)), start=1):
            rows.append(
                {
                    "module": module,
                    "instance": f"{module}-{i}",
                    "rank": rank,
                    "candidate": cand,
                    "score": score,
                    "ground_truth": "a",
                    "success": "",
                }
            )
    return rows


def _score_rows(module: str, ok: list[float], bad: list[float]) -> list[dict[str, object]]:
    return [
        {
            "module": module,
            "instance": f"{module}-{i}",
            "rank": 1,
            "candidate": "",
            "score": s,
            "ground_truth": "",
            "success": int(good),
        }
        for i, (s, good) in enumerate([(s, True) for s in ok] + [(s, False) for s in bad])
    ]


def small_rows() -> list[dict[str, object]]:
    # tops 1..5: I_top = [3 - sqrt 2, 3 + sqrt 2] = [1.59, 4.41]; seconds/failures 0: I_second [0, 0]
    return (
        _label_rows("food_type", [1, 2, 3, 4, 5])
        + _score_rows("bounding_box", [1, 2, 3, 4, 5], [0, 0])
        + _label_rows("skill", [1, 2, 3, 4, 5])
        + _score_rows("skill_parameters", [-1, -2, -3, -4, -5], [0, 0])
    )


def test_report_counts_on_a_small_dataset():
    rows = small_rows()
    conf = fit_confidences(rows)
    counts = reading_counts(rows, conf)
    label = {
        "instances": 5,
        "beyond_top": 1,
        "paper_confident": 3,
        "paper_not": 2,
        "one_sided_confident": 4,
        "one_sided_not": 1,
    }
    scored = {
        "instances": 7,
        "beyond_top": 1,
        "paper_confident": 3,
        "paper_not": 4,
        "one_sided_confident": 4,
        "one_sided_not": 3,
    }
    assert counts == {
        "food_type": label,
        "bounding_box": scored,
        "skill": label,
        "skill_parameters": scored,
    }
    # the counts do not depend on the reading the calibration was loaded with
    assert reading_counts(rows, conf.with_rule("one-sided")) == counts
    md = readings_markdown(counts)
    assert "| skill_parameters | lower | 7 | 1 | 3 | 4 | 4 | 3 |" in md
    assert fit_confidences(rows, rule="one-sided").rule == "one-sided"


def test_cli_refuses_a_bad_interval_rule(tmp_path):
    r = CliRunner().invoke(app, ["feeding", "study", "--interval-rule", "both"])
    assert r.exit_code != 0 and "unknown --interval-rule 'both'" in r.output
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "run",
            "--plate",
            "savory-salad",
            "--method",
            "ours",
            "--interval-rule",
            "both",
            "--db",
            str(tmp_path / "s.sqlite"),
        ],
    )
    assert r.exit_code != 0 and "unknown --interval-rule 'both'" in r.output
    assert not (tmp_path / "s.sqlite").exists()


def _forward_confidences(db) -> list[dict[str, float]]:
    con = sqlite3.connect(db)
    try:
        data = [
            json.loads(d)
            for (d,) in con.execute(
                "SELECT data FROM events WHERE kind = 'forward' ORDER BY session, seq"
            )
        ]
    finally:
        con.close()
    return [d["confidences"] for d in data]


def test_study_one_sided_runs_and_differs_where_a_score_lies_above_i_top(tmp_path):
    from modularhil.feeding.backends.offline import load_offline_backends
    from modularhil.feeding.pipeline import Backends
    from modularhil.feeding.study import run_study
    from modularhil.interfaces.sessionlog import SessionLog

    b = load_offline_backends()
    backends = Backends(b.food_type, b.box, b.skill, b.params)
    shipped = ModuleConfidences.load()
    got = {}
    for rule in ("paper", "one-sided"):
        cfg = StudyConfig(
            plates=("savory-salad",),
            methods=("never",),
            participants=1,
            bites_per_plate=2,
            seed=5,  # seeds 0 to 4: no score beyond I_top in two bites
            interval_rule=rule,
        )
        db = tmp_path / f"{rule}.sqlite"
        with SessionLog(db) as log:
            # the config decides the reading, whatever the calibration was loaded with
            run_study(cfg, backends, shipped, log=log, workdir=tmp_path / rule)
            config = json.loads(log.sessions()[0]["config"])
        assert config["interval_rule"] == rule
        got[rule] = _forward_confidences(db)
    paper, one = got["paper"], got["one-sided"]
    assert paper and len(paper) == len(one)  # never queries: the same forward passes
    differ = [(p, o) for p, o in zip(paper, one, strict=True) if p != o]
    assert differ, "no score beyond I_top in this design"
    # the one-sided reading only ever adds confidence
    assert all(o[m] >= p[m] for p, o in differ for m in p)


def test_cli_study_interval_rule_is_kept_in_the_config(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "study",
            "--plates",
            "savory-salad",
            "--methods",
            "never",
            "--participants",
            "1",
            "--interval-rule",
            "one-sided",
            "--json",
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["config"]["interval_rule"] == "one-sided"
    sessions = (
        sqlite3.connect(tmp_path / "sessions.sqlite")
        .execute("SELECT study FROM sessions")
        .fetchall()
    )
    assert sessions and all(s[0] == "sim-seed0-one-sided" for s in sessions)


def test_the_session_spec_keeps_the_rule_and_an_old_spec_is_the_papers():
    spec = SessionSpec(
        id="s", participant="p", plate="savory-salad", method="ours", interval_rule="one-sided"
    )
    assert SessionSpec.from_dict(spec.to_dict()).interval_rule == "one-sided"
    old = {k: v for k, v in spec.to_dict().items() if k != "interval_rule"}
    assert SessionSpec.from_dict(old).interval_rule == "paper"
    assert StudyConfig().to_dict()["interval_rule"] == "paper"


def test_calibrate_saves_the_reading_it_is_given(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            *("feeding", "calibrate", "--plates-per-kind", "2"),
            *("--interval-rule", "one-sided", "--out", str(tmp_path / "cal")),
        ],
    )
    assert r.exit_code == 0, r.output
    saved = json.loads((tmp_path / "cal" / "feeding_calibration.json").read_text())
    assert {m: d["params"].get("rule") for m, d in saved.items()} == dict.fromkeys(
        saved, "one-sided"
    )
    assert ModuleConfidences.load(tmp_path / "cal" / "feeding_calibration.json").rule == (
        "one-sided"
    )
    r = CliRunner().invoke(
        app, ["feeding", "calibrate", "--interval-rule", "both", "--out", str(tmp_path / "x")]
    )
    assert r.exit_code != 0 and "unknown --interval-rule 'both'" in r.output
    assert not (tmp_path / "x").exists()


def test_ros_feeding_takes_the_reading_and_refuses_a_bad_one():
    r = CliRunner().invoke(app, ["ros", "feeding", "--help"])
    assert r.exit_code == 0 and "--interval-rule" in r.output
    r = CliRunner().invoke(
        app, ["ros", "feeding", "--plate", "savory-salad", "--interval-rule", "both"]
    )
    assert r.exit_code != 0 and "unknown --interval-rule 'both'" in r.output
