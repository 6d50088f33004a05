"""The study report: numbers by hand and against scipy, its files, incomplete and
several studies in one database, the command line, and a real simulated study."""

from __future__ import annotations

import csv
import json
import math
import sqlite3

import numpy as np
import pytest
from scipy.stats import wilcoxon as scipy_wilcoxon
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.analysis.charts import _levels
from modularhil.feeding.analysis.report import ReportError, study_report
from modularhil.feeding.analysis.statistics import MODELLED_LABEL as LABEL
from modularhil.feeding.analysis.statistics import subjective, summarise
from modularhil.interfaces.sessionlog import SCHEMA_VERSION, SessionLog

# (participant, method, plate) -> bites as (success, queries, executions)
BITES = {
    ("P1", "ours", "a"): [(1, 1, 1), (1, 0, 1)],  # q .5  x 1   s 1
    ("P1", "ours", "b"): [(1, 2, 1), (0, 1, 3)],  # q 1.5 x 2   s .5
    ("P1", "never", "a"): [(0, 0, 3), (1, 0, 2)],  # q 0   x 2.5 s .5
    ("P1", "never", "b"): [(1, 0, 1), (1, 0, 1)],  # q 0   x 1   s 1
    ("P2", "ours", "a"): [(1, 1, 1), (1, 1, 1)],  # q 1   x 1   s 1
    ("P2", "ours", "b"): [(1, 0, 1), (1, 0, 2)],  # q 0   x 1.5 s 1
    ("P2", "never", "a"): [(0, 0, 3), (0, 0, 3)],  # q 0   x 3   s 0
    ("P2", "never", "b"): [(1, 0, 2), (0, 0, 3)],  # q 0   x 2.5 s .5
    ("P3", "ours", "a"): [(1, 3, 1), (1, 1, 1)],  # q 2   x 1   s 1
    ("P3", "ours", "b"): [(1, 1, 1), (1, 1, 1)],  # q 1   x 1   s 1
    ("P3", "never", "a"): [(1, 0, 1), (0, 0, 3)],  # q 0   x 2   s .5
    ("P3", "never", "b"): [(1, 0, 1), (1, 0, 1)],  # q 0   x 1   s 1
}
ITEMS = ("mental_physical_demand", "effort", "subjective_success", "satisfaction")
ANSWERS = {
    ("P1", "ours"): (2, 2, 4, 5),
    ("P1", "never"): (4, 4, 2, 2),
    ("P2", "ours"): (1, 2, 5, 5),
    ("P2", "never"): (3, 4, 2, 3),
    ("P3", "ours"): (2, None, 4, 4),  # P3 skipped "effort" for ours
    ("P3", "never"): (5, 5, 1, 1),
}


def make_db(path, bites=BITES, answers=ANSWERS, study="lab", heterogeneity=False, running=()):
    """A session log written the way a real study writes it."""
    with SessionLog(path) as log:
        log_sessions(log, bites, answers, study, heterogeneity, running)
    return path


def log_sessions(log, bites, answers, study, heterogeneity=False, running=()):
    for (p, m, plate), outcomes in bites.items():
        sid = f"{study}-{p}-{m}-{plate}-{int(heterogeneity)}"
        log.start_session(
            sid,
            participant=p,
            method=m,
            plate=plate,
            interface="terminal",
            study=study,
            heterogeneity=heterogeneity,
        )
        for i, (s, q, x) in enumerate(outcomes, 1):
            log.bite(sid, i, success=bool(s), queries=q, executions=x, query_cost=0.3 * q)
        if (p, m, plate) not in running:
            log.end_session(sid)
    for (p, m), scores in answers.items():
        log.questionnaire(p, m, dict(zip(ITEMS, scores, strict=True)), study=study)


def read_csv(path):
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """One report of the hand-built study, read (never changed) by several tests."""
    tmp = tmp_path_factory.mktemp("lab")
    return study_report(make_db(tmp / "lab.sqlite"), tmp / "out"), tmp / "out"


def test_objective_numbers_by_hand(report):
    summary, _ = report
    assert list(summary["groups"]) == ["lab"]
    g = summary["groups"]["lab"]
    assert g["methods"] == ["ours", "never"] and g["plates"] == ["a", "b"]
    assert (g["participants"], g["sessions"], g["bites"], g["incomplete_sessions"]) == (
        3,
        12,
        24,
        0,
    )
    ours = g["objective"]["methods"]["ours"]
    # participant values over both plates: queries 1.0, 0.5, 1.5; executions 1.5, 1.25, 1.0
    assert ours["queries_per_plate"] == {
        "mean": pytest.approx(1.0),
        "sd": pytest.approx(0.5),
        "n": 3,
    }
    assert ours["executions_per_plate"]["mean"] == pytest.approx(1.25)
    assert ours["executions_per_plate"]["sd"] == pytest.approx(0.25)
    assert ours["successful_bites_per_plate"]["mean"] == pytest.approx((0.75 + 1 + 1) / 3)
    never = g["objective"]["methods"]["never"]
    assert never["queries_per_plate"] == {"mean": 0.0, "sd": 0.0, "n": 3}
    assert never["executions_per_plate"]["mean"] == pytest.approx((1.75 + 2.75 + 1.5) / 3)
    plate_a = g["objective"]["plates"]["a"]["methods"]["ours"]["queries_per_plate"]
    assert plate_a["mean"] == pytest.approx((0.5 + 1 + 2) / 3)
    assert plate_a["sd"] == pytest.approx(np.std([0.5, 1, 2], ddof=1))
    tests = {t["metric"]: t for t in g["objective"]["tests"]}
    # queries: every participant asked more with ours -> W = 0, exact p = 2/8
    assert tests["queries_per_plate"]["statistic"] == 0.0
    assert tests["queries_per_plate"]["p"] == pytest.approx(0.25)
    ref = scipy_wilcoxon([0.75, 1, 1], [0.75, 0.25, 0.75])
    assert tests["successful_bites_per_plate"]["p"] == pytest.approx(ref.pvalue)
    assert tests["successful_bites_per_plate"]["statistic"] == pytest.approx(ref.statistic)
    assert not any(t["significant"] for t in g["objective"]["tests"])  # 3 pairs: p >= 0.25


def test_subjective_numbers_by_hand(report):
    summary, _ = report
    s = summary["groups"]["lab"]["subjective"]
    demand = s["methods"]["ours"]["mental_physical_demand"]
    assert demand["mean"] == pytest.approx(5 / 3) and demand["sd"] == pytest.approx(
        math.sqrt(1 / 3)
    )
    # P3 did not answer "effort" for ours: n is 2 there, and the test pairs P1, P2 only
    assert s["methods"]["ours"]["effort"] == {"mean": 2.0, "sd": 0.0, "n": 2}
    assert s["methods"]["never"]["effort"]["n"] == 3
    tests = {t["metric"]: t for t in s["tests"]}
    assert {(t["a"], t["b"]) for t in s["tests"]} == {("ours", "never")}
    assert tests["effort"]["n"] == 2
    ref = scipy_wilcoxon([2, 2], [4, 4])
    assert tests["effort"]["p"] == pytest.approx(ref.pvalue)
    ref = scipy_wilcoxon([5, 5, 4], [2, 3, 1])
    assert tests["satisfaction"]["p"] == pytest.approx(ref.pvalue)
    assert tests["satisfaction"]["statistic"] == pytest.approx(ref.statistic)
    assert summary["groups"]["lab"]["answered_questionnaires"] == 6


def test_subjective_ignores_unanswered_items_and_refuses_double_answers():
    rows = [
        {"participant": "P1", "method": "ours", **dict.fromkeys(ITEMS)},
        {"participant": "P2", "method": "ours", "effort": 3, "satisfaction": None},
        {"participant": "P2", "method": "never", "effort": 3},
    ]
    s = subjective(rows, ["ours", "never"])
    assert s["methods"]["ours"]["effort"] == {"mean": 3.0, "sd": None, "n": 1}
    assert s["methods"]["ours"]["satisfaction"] == {"mean": None, "sd": None, "n": 0}
    # the one pair's difference is zero: the test is undefined, p null
    (t,) = s["tests"]
    assert (t["metric"], t["n"], t["p"], t["significant"]) == ("effort", 1, None, False)
    with pytest.raises(ValueError, match="answered twice"):
        subjective([*rows, {"participant": "P2", "method": "never", "effort": 1}])


def test_the_files(report):
    summary, out = report
    per = read_csv(out / "per_plate.csv")
    assert len(per) == 12
    row = next(r for r in per if (r["participant"], r["method"], r["plate"]) == ("P1", "ours", "b"))
    assert row["study"] == "lab" and row["bites"] == "2" and row["complete"] == "True"
    assert float(row["queries_per_plate"]) == 1.5
    assert float(row["executions_per_plate"]) == 2.0
    assert float(row["successful_bites_per_plate"]) == 0.5
    qs = read_csv(out / "questionnaires.csv")
    assert len(qs) == 6
    p3 = next(r for r in qs if (r["participant"], r["method"]) == ("P3", "ours"))
    assert p3["effort"] == "" and p3["satisfaction"] == "4"
    rows = {(r["method"], r["plate"], r["metric"]): r for r in read_csv(out / "summary.csv")}
    r = rows[("ours", "all", "queries_per_plate")]
    assert (float(r["mean"]), float(r["sd"]), r["n"]) == (1.0, 0.5, "3")
    assert float(rows[("ours", "a", "queries_per_plate")]["mean"]) == pytest.approx(3.5 / 3)
    assert rows[("ours", "all", "effort")]["n"] == "2"
    assert ("ours", "a", "effort") not in rows  # the questionnaire covers all plates
    assert len(rows) == 2 * 3 * 3 + 2 * 4
    tests = read_csv(out / "tests.csv")
    assert len(tests) == 3 * 3 + 4  # objective overall and per plate, subjective
    sat = next(t for t in tests if t["metric"] == "satisfaction")
    assert (sat["plate"], sat["method_a"], sat["method_b"], sat["n_pairs"]) == (
        "all",
        "ours",
        "never",
        "3",
    )
    assert float(sat["p"]) == pytest.approx(scipy_wilcoxon([5, 5, 4], [2, 3, 1]).pvalue)
    assert sat["significant"] == "False"
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    for name in ("objective", "subjective"):
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
    assert summary["groups"]["lab"]["charts"] == {
        "objective": "objective.png",
        "subjective": "subjective.png",
    }
    md = (out / "report.md").read_text()
    assert "| Ours | 1.00 ± 0.50 (n=3) | 1.25 ± 0.25 (n=3) | 0.92 ± 0.14 (n=3) |" in md
    assert "![objective metrics](objective.png)" in md and "(subjective.pdf)" in md
    assert "| Effort | Ours vs Never Query | 2 |" in md


def test_the_report_leaves_the_database_alone(tmp_path):
    db = make_db(tmp_path / "lab.sqlite")
    before = db.read_bytes()
    study_report(db, tmp_path / "out")
    assert db.read_bytes() == before


def test_running_sessions_count_their_finished_bites(tmp_path):
    bites = dict(BITES)
    bites[("P2", "never", "b")] = [(0, 0, 3)]  # one bite finished, the session still running
    db = tmp_path / "live.sqlite"
    with SessionLog(db) as log:  # still open: the study is being logged while we report
        log_sessions(log, bites, {}, "live", running={("P2", "never", "b")})
        summary = study_report(db, tmp_path / "out")
    g = summary["groups"]["live"]
    assert g["incomplete_sessions"] == 1 and g["bites"] == 23
    assert g["incomplete"] == [{"session": "live-P2-never-b-0", "status": "running", "bites": 1}]
    # P2's never value over plates: executions (3 + 3) / 2 = 3.0 with the one finished bite
    never_x = g["objective"]["methods"]["never"]["executions_per_plate"]["mean"]
    assert never_x == pytest.approx((1.75 + 3.0 + 1.5) / 3)
    per = read_csv(tmp_path / "out" / "per_plate.csv")
    live = next(
        r for r in per if (r["participant"], r["method"], r["plate"]) == ("P2", "never", "b")
    )
    assert (live["bites"], live["complete"]) == ("1", "False")
    assert sum(r["complete"] == "True" for r in per) == 11
    assert (
        "1 incomplete (1 running; their finished bites count)"
        in (tmp_path / "out" / "report.md").read_text()
    )
    assert g["answered_questionnaires"] == 0 and "subjective" not in g["charts"]


def test_studies_and_heterogeneity_are_analysed_apart(tmp_path):
    db = tmp_path / "all.sqlite"
    two = {k: v for k, v in BITES.items() if k[0] in ("P1", "P2")}
    with SessionLog(db) as log:
        log_sessions(log, BITES, ANSWERS, "lab")
        log_sessions(log, two, {}, None)  # real sessions without a study id
        log_sessions(log, two, {}, None, heterogeneity=True)
        # asked after the heterogeneity block: belongs to that analysis
        log.questionnaire("P1", "ours", dict(zip(ITEMS, (1, 1, 5, 5), strict=True)))
        log.start_session(
            "empty", participant="P9", method="ours", plate="a", interface="x", study="pilot"
        )
    summary = study_report(db, tmp_path / "out")
    assert list(summary["groups"]) == ["lab", "sessions", "sessions-heterogeneity"]
    assert summary["skipped"] == {"pilot": {"sessions": 1, "reason": "no finished bites"}}
    lab, real, het = (summary["groups"][k] for k in summary["groups"])
    assert (lab["participants"], real["participants"], het["participants"]) == (3, 2, 2)
    assert (real["study"], real["heterogeneity"], het["heterogeneity"]) == (None, False, True)
    assert real["answered_questionnaires"] == 0 and het["answered_questionnaires"] == 1
    assert het["subjective"]["methods"]["ours"]["satisfaction"] == {"mean": 5.0, "sd": None, "n": 1}
    # the lab's numbers do not change when other studies share the database
    assert lab["objective"]["methods"]["ours"]["queries_per_plate"]["mean"] == pytest.approx(1.0)
    assert real["objective"]["methods"]["ours"]["queries_per_plate"]["mean"] == pytest.approx(0.75)
    out = tmp_path / "out"
    assert het["charts"]["objective"] == "objective-sessions-heterogeneity.png"
    assert (out / "objective-lab.png").exists() and (out / "subjective-lab.pdf").exists()
    assert (out / "subjective-sessions-heterogeneity.png").exists()
    assert not (out / "subjective-sessions.png").exists()
    studies = {r["study"] for r in read_csv(out / "per_plate.csv")}
    assert studies == {"lab", "sessions", "sessions-heterogeneity"}


def test_clear_errors(tmp_path):
    with pytest.raises(ReportError, match="no such file"):
        study_report(tmp_path / "nope.sqlite", tmp_path / "out")
    text = tmp_path / "notes.sqlite"
    text.write_text("participant,method\n" * 200)
    with pytest.raises(ReportError, match="not a session database"):
        study_report(text, tmp_path / "out")
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.commit()
    with pytest.raises(ReportError, match=r"not a session database \(no bites or sessions table"):
        study_report(other, tmp_path / "out")
    empty = tmp_path / "empty.sqlite"
    with SessionLog(empty) as log:
        log.start_session("s", participant="P1", method="ours", plate="a", interface="x")
    with pytest.raises(ReportError, match=r"no finished bites .*\(1 sessions logged\)"):
        study_report(empty, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_significance_brackets_never_share_a_level_where_they_meet():
    # ours-never and never-always meet at "never"; ours-always spans both
    assert _levels([(0, 1), (1, 2), (0, 2)]) == [0, 1, 2]
    assert _levels([(0, 1), (2, 3), (0, 3)]) == [0, 0, 1]


runner = CliRunner()


def test_cli_report(tmp_path):
    db = make_db(tmp_path / "study" / "lab.sqlite")
    r = runner.invoke(app, ["study", "report", str(db)])
    assert r.exit_code == 0, r.output
    assert "Ours" in r.output and "Never Query" in r.output
    line = next(ln for ln in r.output.splitlines() if "Queries / plate" in ln)
    assert "1.00 ± 0.50" in line and "0.00 ± 0.00" in line
    line = next(ln for ln in r.output.splitlines() if "Effort" in ln)
    assert "2.00 ± 0.00 (n=2)" in line  # P3 did not answer
    assert "no significant difference at p < 0.05 (7 tests" in r.output
    assert "report.md" in r.output and str(tmp_path / "study" / "report") in r.output
    assert (tmp_path / "study" / "report" / "tests.csv").exists()
    r = runner.invoke(app, ["study", "report", str(db), "--out", str(tmp_path / "o"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["groups"]["lab"]["objective"]["methods"]["ours"]["queries_per_plate"]["n"] == 3
    assert d["files"]["report"] == "report.md" and (tmp_path / "o" / "report.md").exists()
    for cmd in (["study"], ["study", "report"]):
        h = runner.invoke(app, [*cmd, "--help"])
        assert h.exit_code == 0 and "Usage" in h.output
    assert "DB's folder" in runner.invoke(app, ["study", "report", "--help"]).output


def test_cli_report_errors(tmp_path):
    r = runner.invoke(app, ["study", "report", str(tmp_path / "missing.sqlite")])
    assert r.exit_code == 1 and "no such file" in r.output
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(b"\x00not sqlite at all" * 100)
    r = runner.invoke(app, ["study", "report", str(bad)])
    assert r.exit_code == 1 and "not a session database" in r.output
    empty = tmp_path / "empty.sqlite"
    SessionLog(empty).close()
    r = runner.invoke(app, ["study", "report", str(empty)])
    assert r.exit_code == 1 and "no finished bites" in r.output


def test_report_on_a_real_simulated_study(tmp_path):
    from modularhil.feeding.backends.offline import load_offline_backends
    from modularhil.feeding.confidence import ModuleConfidences
    from modularhil.feeding.pipeline import Backends
    from modularhil.feeding.study import StudyConfig, run_study, study_summary

    b = load_offline_backends(None)
    backends = Backends(b.food_type, b.box, b.skill, b.params)
    config = StudyConfig(plates=("savory-salad",), methods=("ours", "never"), participants=2)
    db = tmp_path / "sessions.sqlite"
    with SessionLog(db) as log:
        result = run_study(
            config, backends, ModuleConfidences.load(None), log=log, workdir=tmp_path
        )
    summary = study_report(db, tmp_path / "report")
    (name,) = summary["groups"]
    g = summary["groups"][name]
    assert name == "sim-seed0" and g["sessions"] == 4 and g["incomplete_sessions"] == 0
    assert g["bites"] == len(result.rows) == 20
    expected = summarise([r.__dict__ for r in result.rows], methods=["ours", "never"])
    assert g["objective"]["methods"] == expected["methods"]
    assert g["objective"]["tests"] == expected["tests"]
    assert g["objective"]["plates"] == expected["plates"]
    # the simulated study logs modelled questionnaires: apart from answers, and labelled
    assert (g["questionnaires"], g["answered_questionnaires"]) == (4, 0)
    assert g["modelled_questionnaires"] == 4
    assert g["subjective"]["methods"]["ours"]["satisfaction"]["n"] == 0
    modelled = g["modelled_subjective"]
    assert modelled["modelled"] is True and modelled["label"] == LABEL
    expected = study_summary(result)["methods"]
    for m in ("ours", "never"):
        for x in ITEMS:
            assert modelled["methods"][m][x]["n"] == 2
            assert modelled["methods"][m][x]["mean"] == pytest.approx(expected[m][x]["mean"])
    assert g["charts"] == {
        "objective": "objective.png",
        "subjective_modelled": "subjective-modelled.png",
    }
    out = tmp_path / "report"
    md = (out / "report.md").read_text()
    assert f"### Subjective metrics (Likert 1-5): {LABEL}" in md
    assert "No questionnaire answers from people in this study." in md
    assert f"4 of them {LABEL}" in md
    assert f"| Satisfaction, {LABEL} | Ours vs Never Query |" in md
    assert (out / "subjective-modelled.png").exists() and not (out / "subjective.png").exists()
    qs = read_csv(out / "questionnaires.csv")
    assert len(qs) == 4 and all(r["modelled"] == "True" and r["effort"] for r in qs)
    summary_rows = read_csv(out / "summary.csv")
    item_rows = [r for r in summary_rows if r["metric"] in ITEMS]
    assert sum(r["modelled"] == "True" and r["n"] == "2" for r in item_rows) == 2 * 4
    assert all(r["n"] == "0" for r in item_rows if r["modelled"] == "False")  # no people
    assert {r["modelled"] for r in summary_rows if r["metric"] not in ITEMS} == {"False"}


def test_rerunning_into_the_same_folder_removes_the_files_of_groups_that_are_gone(tmp_path):
    db = tmp_path / "all.sqlite"
    two = {k: v for k, v in BITES.items() if k[0] in ("P1", "P2")}
    with SessionLog(db) as log:
        log_sessions(log, BITES, ANSWERS, "lab")
        log_sessions(log, two, {}, "pilot")
    out = tmp_path / "out"
    study_report(db, out)
    assert (out / "objective-pilot.png").exists() and (out / "objective-pilot.pdf").exists()
    mine = out / "notes.txt"  # not the report's: never touched
    mine.write_text("keep me")
    db.unlink()
    make_db(db)  # the pilot is gone: one study left, so its charts lose the suffix
    summary = study_report(db, out)
    assert list(summary["groups"]) == ["lab"]
    left = {p.name for p in out.iterdir()}
    assert not {n for n in left if "pilot" in n or "-lab" in n}, left
    assert {"objective.png", "objective.pdf", "subjective.png", "notes.txt"} <= left
    assert mine.read_text() == "keep me"


def test_a_tampered_summary_never_removes_files_outside_the_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.csv"
    victim.write_text("x")
    (out / "summary.json").write_text(json.dumps({"files": {"x": "../victim.csv"}}))
    study_report(make_db(tmp_path / "lab.sqlite"), out)
    assert victim.exists()


def test_real_and_modelled_answers_in_one_study_are_kept_apart(tmp_path):
    db = tmp_path / "mixed.sqlite"
    real = {k: v for k, v in ANSWERS.items() if k[0] != "P3"}
    with SessionLog(db) as log:
        log_sessions(log, BITES, real, "lab")
        for m, scores in (("ours", (1, 1, 1, 1)), ("never", (5, 5, 5, 5))):
            log.questionnaire(
                "P3", m, dict(zip(ITEMS, scores, strict=True)), study="lab", modelled=True
            )
    summary = study_report(db, tmp_path / "out")
    g = summary["groups"]["lab"]
    assert (g["questionnaires"], g["answered_questionnaires"], g["modelled_questionnaires"]) == (
        6,
        4,
        2,
    )
    # real answers: P1 and P2 only; the model's P3 is not pooled with them
    assert g["subjective"]["methods"]["ours"]["satisfaction"] == {"mean": 5.0, "sd": 0.0, "n": 2}
    assert g["modelled_subjective"]["methods"]["ours"]["satisfaction"]["mean"] == 1.0
    assert g["modelled_subjective"]["methods"]["never"]["effort"]["n"] == 1
    md = (tmp_path / "out" / "report.md").read_text()
    real_part, modelled_part = md.split(f"### Subjective metrics (Likert 1-5): {LABEL}")
    assert "### Subjective metrics (Likert 1-5)\n" in real_part
    assert "also holds real answers, analysed apart above" in modelled_part
    assert "| Ours | 5.00 ± 0.00 (n=2) |" not in modelled_part
    qs = read_csv(tmp_path / "out" / "questionnaires.csv")
    assert [r["participant"] for r in qs if r["modelled"] == "True"] == ["P3", "P3"]
    assert g["charts"]["subjective"] == "subjective.png"
    assert g["charts"]["subjective_modelled"] == "subjective-modelled.png"


def test_an_older_log_gains_the_modelled_column_and_keeps_its_answers(tmp_path):
    import shutil
    from pathlib import Path

    old = tmp_path / "old.sqlite"
    shutil.copyfile(Path(__file__).parent / "data" / "old_sessions.sqlite", old)
    con = sqlite3.connect(old)
    before = con.execute("SELECT * FROM questionnaires").fetchall()
    assert "modelled" not in {r[1] for r in con.execute("PRAGMA table_info(questionnaires)")}
    con.close()
    assert before  # the old log has real answers
    with SessionLog(old) as log:
        rows = log.questionnaires()
        assert len(rows) == len(before) and all(r["modelled"] == 0 for r in rows)
        log.questionnaire("P9", "ours", dict.fromkeys(ITEMS, 3), modelled=True)
        assert {r["participant"]: r["modelled"] for r in log.questionnaires()}["P9"] == 1
    con = sqlite3.connect(old)
    version = con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    con.close()
    assert version == (str(SCHEMA_VERSION),) and SCHEMA_VERSION == 2
