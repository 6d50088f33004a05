"""Study metrics (the paper's formulas), Wilcoxon tests, the session log, charts."""

from __future__ import annotations

import sqlite3
import time

import numpy as np
import pytest
from scipy.stats import wilcoxon as scipy_wilcoxon

from modularhil.events import ExecutionEvent
from modularhil.feeding.analysis.charts import bar_chart
from modularhil.feeding.analysis.statistics import per_plate, summarise, wilcoxon
from modularhil.interfaces.sessionlog import SessionLog


def bites(participant, method, plate, outcomes):
    return [
        {
            "participant": participant,
            "method": method,
            "plate": plate,
            "success": s,
            "queries": q,
            "executions": x,
        }
        for s, q, x in outcomes
    ]


def test_per_plate_metrics_follow_the_paper():
    rows = bites("P1", "ours", "a", [(1, 2, 1), (0, 1, 3), (1, 0, 1), (1, 3, 2), (0, 0, 3)])
    m = per_plate(rows)[("P1", "ours", "a")]
    assert m == {
        "queries_per_plate": 6 / 5,
        "executions_per_plate": 10 / 5,
        "successful_bites_per_plate": 3 / 5,
    }


def test_summary_means_sds_and_tests():
    rng = np.random.default_rng(0)
    rows = []
    for k in range(8):
        for plate in ("a", "b"):
            rows += bites(
                f"P{k}", "ours", plate, [(1, int(rng.integers(0, 3)), 1) for _ in range(5)]
            )
            rows += bites(f"P{k}", "always", plate, [(1, 4, 1) for _ in range(5)])
            rows += bites(
                f"P{k}", "never", plate, [(int(rng.random() < 0.5), 0, 3) for _ in range(5)]
            )
    s = summarise(rows, methods=["ours", "never", "always"])
    assert set(s["methods"]) == {"ours", "never", "always"}
    assert set(s["plates"]) == {"a", "b"}
    table = per_plate(rows)
    ours = [
        np.mean([table[(f"P{k}", "ours", p)]["queries_per_plate"] for p in "ab"]) for k in range(8)
    ]
    got = s["methods"]["ours"]["queries_per_plate"]
    assert got["mean"] == pytest.approx(np.mean(ours))
    assert got["sd"] == pytest.approx(np.std(ours, ddof=1))
    assert s["methods"]["always"]["queries_per_plate"] == {"mean": 4.0, "sd": 0.0, "n": 8}
    tests = {(t["a"], t["b"], t["metric"]): t for t in s["tests"]}
    assert len(tests) == 3 * 3
    t = tests[("ours", "always", "queries_per_plate")]
    ref = scipy_wilcoxon(ours, [4.0] * 8)
    assert t["p"] == pytest.approx(ref.pvalue) and t["statistic"] == pytest.approx(ref.statistic)
    assert t["significant"] is bool(ref.pvalue < 0.05)
    # every bite succeeded for both: every difference is zero -> p is null
    same = tests[("ours", "always", "successful_bites_per_plate")]
    assert same["p"] is None and same["statistic"] is None and same["significant"] is False
    assert s["plates"]["a"]["methods"]["ours"]["queries_per_plate"]["n"] == 8


def test_wilcoxon_null_only_when_all_differences_vanish():
    assert wilcoxon([1, 2, 3], [1, 2, 3]) == (None, None)
    _, p = wilcoxon([1, 2, 3, 4, 5, 7], [0, 0, 1, 1, 2, 2])
    assert p is not None and 0 < p < 1


def test_session_log_schema_and_validation(tmp_path):
    db = tmp_path / "s.sqlite"
    with SessionLog(db) as log:
        log.start_session(
            "s1",
            participant="P1",
            method="ours",
            plate="savory-salad",
            interface="simulated",
            plate_seed=7,
        )
        log.event(
            "s1",
            1,
            ExecutionEvent(
                t=0,
                at=time.time(),
                action={"food": "chicken"},
                success=True,
                compute_time_s=0.0,
                duration_s=0.0,
            ),
        )
        log.bite("s1", 1, success=True, queries=0, executions=1, query_cost=0.0, reason="acquired")
        log.end_session("s1")
        log.questionnaire("P1", "ours", {"effort": 2, "satisfaction": 5})
        with pytest.raises(ValueError, match="1 to 5"):
            log.questionnaire("P1", "ours", {"effort": 6})
        with pytest.raises(ValueError, match="unknown questionnaire item"):
            log.questionnaire("P1", "ours", {"fun": 3})
    # a second process (here: a plain connection) sees everything committed
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("SELECT status FROM sessions").fetchone()[0] == "completed"
    assert con.execute("SELECT kind FROM events").fetchone()[0] == "execution"
    q = con.execute(
        "SELECT effort, satisfaction, mental_physical_demand FROM questionnaires"
    ).fetchone()
    assert q == (2, 5, None)
    with SessionLog(db) as log:
        assert log.bites()[0]["success"] == 1 and log.bites()[0]["plate"] == "savory-salad"
        assert next(log.events("s1"))["type"] == "execution"


def test_bar_chart_writes_a_png(tmp_path):
    rows = bites("P1", "ours", "a", [(1, 1, 1)]) + bites("P1", "never", "a", [(0, 0, 3)])
    rows += bites("P2", "ours", "a", [(1, 2, 1)]) + bites("P2", "never", "a", [(1, 0, 2)])
    s = summarise(rows, methods=["ours", "never"])
    path = bar_chart(
        s, ["queries_per_plate", "successful_bites_per_plate"], tmp_path / "f.png", "t"
    )
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
