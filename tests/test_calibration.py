import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from modularhil.calibration import (
    CalibrationDataError,
    ConformalCalibrator,
    IntervalCalibrator,
    IsotonicCalibrator,
    TemperatureCalibrator,
    brier_score,
    expected_calibration_error,
    load_calibration,
    load_calibrator,
    mc_dropout,
    parse_rows,
)
from modularhil.calibration.isotonic import pool_adjacent_violators
from modularhil.cli import app

runner = CliRunner()
SD = math.sqrt(200 / 3)  # population sd of (90, 80, 70) and of (20, 10, 30)


def test_interval_rule_hand_computed():
    cal = IntervalCalibrator().fit_scores([90, 80, 70], [20, 10, 30])
    assert cal.top == pytest.approx((80 - SD, 80 + SD))
    assert cal.second == pytest.approx((20 - SD, 20 + SD))
    # 80 in I_top; 90 above it; 72 in I_top; 25 in I_second (and outside I_top); 50 outside both
    assert cal.transform([80, 90, 72, 25, 50]).tolist() == [1, 0, 1, 0, 0]
    # overlapping intervals: inside I_second wins
    over = IntervalCalibrator().fit_scores([50, 60, 70], [55, 65, 45])
    assert over.transform([60]).tolist() == [0]
    assert cal.normalised([45, 90, 100]).tolist() == pytest.approx([0.5, 1.0, 1.0])


def label_rows():
    rows = []
    data = [  # (instance, [(candidate, score)], truth)
        ("a", [("carrot", 90.0), ("celery", 20.0)], "carrot"),
        ("b", [("carrot", 80.0), ("celery", 10.0)], "carrot"),
        ("c", [("grape", 70.0), ("olive", 30.0)], "grape"),
    ]
    for inst, cands, truth in data:
        for rank, (c, s) in enumerate(cands, 1):
            rows.append(
                {
                    "module": "food_type",
                    "instance": inst,
                    "rank": rank,
                    "candidate": c,
                    "score": s,
                    "ground_truth": truth,
                    "success": "",
                }
            )
    for inst, s, ok in (("x", 0.9, 1), ("y", 0.8, 1), ("z", 0.3, 0), ("w", 0.2, 0)):
        rows.append(
            {
                "module": "bbox",
                "instance": inst,
                "rank": 1,
                "candidate": "",
                "score": s,
                "ground_truth": "",
                "success": ok,
            }
        )
    return rows


def test_full_format_and_detector_intervals(tmp_path):
    data = parse_rows(label_rows())
    assert set(data) == {"food_type", "bbox"}
    ft = IntervalCalibrator().fit(data["food_type"])
    assert ft.top == pytest.approx((80 - SD, 80 + SD)) and ft.second == pytest.approx(
        (20 - SD, 20 + SD)
    )
    det = IntervalCalibrator().fit(data["bbox"])
    assert det.top == pytest.approx((0.85 - 0.05, 0.85 + 0.05))
    assert det.second == pytest.approx((0.25 - 0.05, 0.25 + 0.05))
    # CSV round trip through the loader
    import csv

    p = tmp_path / "cal.csv"
    with p.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(label_rows()[0]))
        w.writeheader()
        w.writerows(label_rows())
    assert load_calibration(p)["food_type"].top.tolist() == [90.0, 80.0, 70.0]


def test_variance_modules_are_lower_is_better():
    data = parse_rows(
        [
            {"module": "m4", "instance": str(i), "rank": 1, "score": v, "success": ok}
            for i, (v, ok) in enumerate([(0.01, 1), (0.02, 1), (0.03, 1), (0.2, 0), (0.3, 0)])
        ]
    )
    cal = IntervalCalibrator("lower").fit(data["m4"])
    assert cal.transform([0.02, 0.25]).tolist() == [1, 0]
    assert cal.normalised([0.01, 0.02, 0.1]).tolist() == pytest.approx([1.0, 0.5, 0.1])


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ({"score": "high"}, "row 2: score 'high' is not a number"),
        ({"rank": "0"}, "row 2: rank must be a positive integer"),
        ({"ground_truth": "", "success": ""}, "row 2: needs a ground_truth"),
        ({"success": "maybe", "ground_truth": ""}, "row 2: success must be 1/0"),
        ({"module": ""}, "row 2: empty module"),
        ({"score": "nan"}, "row 2: score must be finite"),
    ],
)
def test_malformed_rows_are_named(row, message):
    base = {
        "module": "m",
        "instance": "1",
        "rank": "1",
        "candidate": "x",
        "score": "50",
        "ground_truth": "x",
        "success": "",
    }
    with pytest.raises(CalibrationDataError, match=message):
        parse_rows([{**base, **row}])


def test_rank_problems():
    base = {"module": "m", "instance": "1", "candidate": "x", "score": "50", "ground_truth": "x"}
    with pytest.raises(CalibrationDataError, match="row 3: rank 1 repeated"):
        parse_rows([{**base, "rank": "1"}, {**base, "rank": "1"}])
    with pytest.raises(CalibrationDataError, match=r"ranks must be 1\.\.2"):
        parse_rows([{**base, "rank": "1"}, {**base, "rank": "3"}])


def test_isotonic():
    assert pool_adjacent_violators(np.array([1.0, 0.0, 1.0, 1.0])).tolist() == [0.5, 0.5, 1.0, 1.0]
    cal = IsotonicCalibrator().fit_scores([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0, 0, 1, 0, 1, 1])
    out = cal.transform([0.1, 0.35, 0.6])
    assert out.tolist() == pytest.approx([0.0, 0.5, 1.0])
    assert np.all(np.diff(cal.transform(np.linspace(0, 1, 50))) >= 0)
    low = IsotonicCalibrator("lower").fit_scores([0.1, 0.2, 0.8, 0.9], [1, 1, 0, 0])
    assert low.transform([0.1, 0.9]).tolist() == [1.0, 0.0]


def test_temperature_recovers_a_known_temperature():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.05, 0.95, size=20000)
    z = np.log(s / (1 - s))
    correct = rng.random(s.size) < 1 / (1 + np.exp(-z / 2.0))
    cal = TemperatureCalibrator().fit_scores(100 * s, correct)  # percentages, as M1 stores them
    assert cal.scale == 100.0
    assert cal.temperature == pytest.approx(2.0, rel=0.05)
    with pytest.raises(ValueError):
        TemperatureCalibrator("lower")


def test_conformal_quantile_and_coverage():
    cal = ConformalCalibrator(alpha=0.2).fit_nonconformity([0.1, 0.2, 0.3, 0.4])
    assert cal.q_hat == 0.4  # ceil(5 * 0.8) / 4 = 1 -> the largest
    assert cal.transform([0.7, 0.5]).tolist() == [1.0, 0.0]  # nonconformity 0.3 and 0.5
    rng = np.random.default_rng(1)

    def draw(n):
        p_true = rng.beta(5, 2, size=n)
        return 1 - p_true

    cal = ConformalCalibrator(alpha=0.1).fit_nonconformity(draw(2000))
    covered = np.mean(draw(20000) <= cal.q_hat)
    assert covered >= 0.89
    assert cal.set_confidence([0.95, 0.03, 0.02]) == 1.0
    data = parse_rows(label_rows())
    fitted = ConformalCalibrator(alpha=0.25).fit(data["food_type"])
    assert fitted.scale == 100.0 and fitted.q_hat == pytest.approx(0.3)


def test_reliability_metrics_known_values():
    assert expected_calibration_error([1.0, 0.0], [1, 0]) == 0.0
    assert brier_score([1.0, 0.0], [1, 0]) == 0.0
    conf, correct = [0.8] * 10, [1] * 8 + [0] * 2
    assert expected_calibration_error(conf, correct) == pytest.approx(0.0)
    assert brier_score(conf, correct) == pytest.approx(0.16)
    assert expected_calibration_error([0.9] * 4, [1, 0, 0, 0]) == pytest.approx(0.65)


def test_mc_dropout_batches_the_passes():
    calls = []

    def deterministic(x):
        calls.append(x.shape[0])
        return x * 2

    r = mc_dropout(deterministic, np.ones((3, 2)), passes=16)
    assert calls == [48] and r.variance.tolist() == [0.0, 0.0, 0.0]
    assert r.confidence.tolist() == [1.0, 1.0, 1.0] and r.mean.tolist() == [[2, 2]] * 3
    rng = np.random.default_rng(0)
    noisy = mc_dropout(
        lambda x: x + rng.normal(0, 0.5, size=x.shape), np.zeros((2, 1)), passes=4000
    )
    assert noisy.variance == pytest.approx([0.25, 0.25], rel=0.1)
    assert np.all(noisy.confidence < 1)


def test_every_calibrator_round_trips(tmp_path):
    data = parse_rows(label_rows())["food_type"]
    for cal in (
        IntervalCalibrator(),
        IsotonicCalibrator(),
        TemperatureCalibrator(),
        ConformalCalibrator(),
    ):
        cal.fit(data)
        p = tmp_path / f"{cal.method}.json"
        cal.save(p)
        back = load_calibrator(p)
        assert back.to_dict() == cal.to_dict()
        xs = [85.0, 50.0, 20.0]
        assert back.transform(xs).tolist() == cal.transform(xs).tolist()


def test_cli_fit_apply_report(tmp_path):
    simple = tmp_path / "simple.csv"
    simple.write_text("top_score,second_score\n90,20\n80,10\n70,30\n")
    scores = tmp_path / "scores.csv"
    scores.write_text("score\n80\n90\n72\n25\n50\n")
    cal = tmp_path / "cal.json"
    r = runner.invoke(
        app, ["calibrate", "fit", str(simple), "--method", "intervals", "--out", str(cal)]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["calibrate", "apply", str(cal), str(scores), "--json"])
    assert r.exit_code == 0 and json.loads(r.output) == [1, 0, 1, 0, 0]
    r = runner.invoke(app, ["calibrate", "apply", str(cal), str(scores)])
    assert r.exit_code == 0 and "confidence" in r.output
    # the full format, several modules: --module chooses
    import csv

    full = tmp_path / "full.csv"
    with full.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(label_rows()[0]))
        w.writeheader()
        w.writerows(label_rows())
    assert runner.invoke(app, ["calibrate", "fit", str(full), "--out", str(cal)]).exit_code == 1
    for method in ("intervals", "isotonic", "temperature", "conformal"):
        r = runner.invoke(
            app,
            [
                "calibrate",
                "fit",
                str(full),
                "--module",
                "bbox",
                "--method",
                method,
                "--out",
                str(tmp_path / f"{method}.json"),
            ],
        )
        assert r.exit_code == 0, (method, r.output)
    r = runner.invoke(
        app,
        [
            "calibrate",
            "report",
            str(full),
            str(tmp_path / "isotonic.json"),
            "--out",
            str(tmp_path / "rep"),
        ],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary["module"] == "bbox" and summary["ece"] == pytest.approx(0.0)
    assert (tmp_path / "rep" / "reliability.png").stat().st_size > 5000
    # bad input: one clear line, exit 1
    bad = tmp_path / "bad.csv"
    bad.write_text("top_score,second_score\n90,x\n")
    r = runner.invoke(app, ["calibrate", "fit", str(bad), "--out", str(cal)])
    assert r.exit_code == 1
    assert (
        runner.invoke(
            app, ["calibrate", "fit", str(simple), "--method", "magic", "--out", str(cal)]
        ).exit_code
        == 1
    )


def test_mc_dropout_on_a_torch_model():
    import torch

    from modularhil.calibration import torch_dropout_predictor

    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Dropout(0.5), torch.nn.Linear(32, 4)
    )
    x = np.random.default_rng(0).normal(size=(5, 4))
    r = mc_dropout(torch_dropout_predictor(net), x, passes=16)
    assert r.mean.shape == (5, 4) and np.all(r.variance > 0)
    net_plain = torch.nn.Sequential(torch.nn.Linear(4, 4))
    assert np.allclose(mc_dropout(torch_dropout_predictor(net_plain), x).variance, 0.0)
