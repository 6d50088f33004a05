"""The terminal interface: numbers for choices, coordinates for boxes and points."""

from __future__ import annotations

import io
import os

import pytest
from test_interfaces_questions import _question

from modularhil.interfaces.terminal import TerminalInterface


def ui(text, tmp_path=None):
    out = io.StringIO()
    return TerminalInterface(io.StringIO(text), out, images=tmp_path), out


def test_choices_by_number_or_name_and_bad_input_is_explained():
    t, out = ui("9\npizza\n2\n")
    assert t.ask(_question("food_type"), None)["food"] == "lettuce"
    text = out.getvalue()
    assert "? [q1] Could you tell me a food item that is on the plate?" in text
    assert "(I think: chicken)" in text and "1) chicken" in text
    assert "choose a number from 1 to 3" in text and "I don't know the food 'pizza'" in text
    t, _ = ui("cherry tomatoes\n")
    assert t.ask(_question("food_type"), None)["food"] == "cherry tomato"
    t, _ = ui("3\n")
    assert t.ask(_question("skill"), None)["skill"] == "twirl"


def test_box_and_points_as_coordinates_with_the_picture_written(tmp_path):
    t, out = ui("1 2 3\n10 10 900 20\n150, 140, 100, 90\n", tmp_path)
    assert t.ask(_question("bounding_box"), None)["box"] == [100.0, 90.0, 150.0, 140.0]
    text = out.getvalue()
    assert "four numbers" in text and "inside the picture (640 x 480 pixels)" in text
    assert (tmp_path / "q1-box.png").read_bytes()[:4] == b"\x89PNG"
    t, out = ui("10 20 30 20\n", tmp_path)
    assert t.ask(_question("skill_parameters"), None)["params"] == [110.0, 120.0, 130.0, 120.0]
    assert "longer edge" in out.getvalue() and "(60 x 50 pixels)" in out.getvalue()


def test_questionnaire_and_status():
    t, out = ui("0\n2\n3\nfive\n5\n4\n")
    got = t.questionnaire("the last method", None)
    assert got == {
        "mental_physical_demand": 2,
        "effort": 3,
        "subjective_success": 5,
        "satisfaction": 4,
    }
    assert out.getvalue().count("choose a number from 1 to 5") == 2
    t.status("executing", "Picking up the chicken")
    assert out.getvalue().endswith("[executing] Picking up the chicken\n")


def test_end_of_input_and_timeout():
    t, _ = ui("")
    with pytest.raises(EOFError):
        t.ask(_question("food_type"), None)
    r, w = os.pipe()
    try:
        with os.fdopen(r) as stdin:
            t = TerminalInterface(stdin, io.StringIO())
            with pytest.raises(TimeoutError):
                t.ask(_question("food_type"), 0.2)
    finally:
        os.close(w)
