"""Calibration datasets from the plate world, and the shipped calibration."""

from __future__ import annotations

import json
from importlib import resources

from approx import assert_close, differences
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.backends.offline import load_offline_backends
from modularhil.feeding.calibration_data import build_rows, calibration_plates, fit_confidences
from modularhil.feeding.confidence import ModuleConfidences
from modularhil.feeding.execution import right_skill
from modularhil.feeding.foods import SKILLS
from modularhil.feeding.pipeline import Backends


def offline() -> Backends:
    b = load_offline_backends()
    return Backends(b.food_type, b.box, b.skill, b.params)


def test_rows_follow_the_paper_rules():
    plates = list(calibration_plates(1, plates=("savory-salad", "thanksgiving"), stages=2))
    rows = build_rows(offline(), plates)
    by = {}
    for r in rows:
        by.setdefault((r["module"], r["instance"]), []).append(r)
    states = {name: p for name, p in plates}
    m1 = [v for (m, _), v in by.items() if m == "food_type"]
    assert len(m1) == len(plates)  # every plate state contributes an entry
    for inst_rows in m1:
        assert [r["rank"] for r in inst_rows] == list(range(1, len(inst_rows) + 1)) and len(
            inst_rows
        ) <= 5
        plate = states[inst_rows[0]["instance"]]
        assert inst_rows[0]["ground_truth"] in plate.foods  # substitution keeps a food of the plate
        scores = [r["score"] for r in inst_rows]
        assert scores == sorted(scores, reverse=True) and all(round(s, 2) == s for s in scores)
    m2 = [v[0] for (m, _), v in by.items() if m == "bounding_box"]
    m3 = [v for (m, _), v in by.items() if m == "skill"]
    m4 = [v[0] for (m, _), v in by.items() if m == "skill_parameters"]
    assert m2 and all(r["success"] in (0, 1) for r in m2)
    # M3 and M4 only on the boxes that held the right food
    assert len(m3) == len(m4) == sum(r["success"] for r in m2)
    backends = offline()
    for inst_rows in m3:  # the truth is the skill of the item in the box, by its form
        state, food, j = inst_rows[0]["instance"].rsplit("-", 2)
        plate = states[state]
        item = plate.item_in_box(backends.boxes.detect(plate.image, food)[int(j)].box)
        assert item is not None and item.food == food
        assert inst_rows[0]["ground_truth"] == right_skill(plate, item)
    assert {r[0]["ground_truth"] for r in m3} <= set(SKILLS)
    assert all(r["score"] < 0 for r in m4)  # log10 of a variance below 1
    conf = fit_confidences(rows)
    assert conf.calibrators["skill_parameters"].direction == "lower"
    for m in ("food_type", "bounding_box", "skill"):
        lo, hi = conf.calibrators[m].top
        assert conf.binary(m, (lo + hi) / 2) in (0.0, 1.0)


def test_the_shipped_calibration_is_what_the_command_makes(tmp_path):
    r = CliRunner().invoke(app, ["feeding", "calibrate", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    made = json.loads((tmp_path / "feeding_calibration.json").read_text())
    shipped = json.loads(
        resources.files("modularhil").joinpath("data", "feeding_calibration.json").read_text()
    )
    # BLAS rounding differs across CPUs and may move a score's last decimals, so the
    # whole calibration (params, directions) is compared with a tolerance
    assert_close(made, shipped)
    assert_close(ModuleConfidences.from_dict(made).to_dict(), ModuleConfidences.load().to_dict())


def test_the_shipped_calibration_check_tolerates_another_cpus_rounding():
    """The difference seen on another CPU (skill_parameters, -2.54279535 vs -2.54287669)
    passes; a real change of an interval does not."""
    shipped = ModuleConfidences.load().to_dict()
    other_cpu = json.loads(json.dumps(shipped))
    params = other_cpu["skill_parameters"]["params"]
    params["second_interval"][0] *= -2.54287669 / -2.54279535
    assert ModuleConfidences.from_dict(other_cpu).to_dict() != shipped  # exact equality fails
    assert_close(ModuleConfidences.from_dict(other_cpu).to_dict(), shipped)
    params["second_interval"][0] += 0.1
    assert differences(ModuleConfidences.from_dict(other_cpu).to_dict(), shipped)
