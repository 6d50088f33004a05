"""The terminal interface: numbers for choices, coordinates for boxes and points."""

from __future__ import annotations

import io
import os
import re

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


def test_the_box_question_says_what_to_type_and_numbers_no_foods(tmp_path):
    """A box is typed as coordinates: a number does not choose a food, so no food is
    numbered; another food is named after the numbers. Nothing says "tap"."""
    t, out = ui("2\n100 90 150 140 banana\n100 90 150 140 pizza\n150 140 100 90 Cherry Tomatoes\n")
    got = t.ask(_question("bounding_box"), None)
    assert got == {"food": "cherry tomato", "box": [100.0, 90.0, 150.0, 140.0], "score": 1.0}
    text = out.getvalue()
    assert "? [q1] Could you mark two opposite corners of a box around the chicken?" in text
    assert "Type the two opposite corners as x1 y1 x2 y2, in picture pixels" in text
    assert "Not the chicken? Put the food's name after the numbers: lettuce, cherry tomato." in text
    assert not re.search(r"^\s*\d+\)", text, re.MULTILINE)  # no numbered list
    assert "tap" not in text.lower()
    assert "type four numbers" in text  # "2" is not an answer to a box
    assert "'banana' is not one of the foods" in text and "I don't know the food 'pizza'" in text
    t, _ = ui("100 90 150 140\n")
    assert t.ask(_question("bounding_box"), None)["food"] == "chicken"  # the robot's food
    t, out = ui("10 20 30 20 chicken\n10 20 30 20\n", tmp_path)
    assert t.ask(_question("skill_parameters"), None)["params"] == [110.0, 120.0, 130.0, 120.0]
    text = out.getvalue()
    assert "Type the two points as x1 y1 x2 y2, in picture pixels" in text
    assert "tap" not in text.lower() and "type four numbers" in text


def test_a_known_food_that_is_not_on_the_plate_is_asked_again():
    t, out = ui("banana\n1\n")
    assert t.ask(_question("food_type"), None)["food"] == "chicken"
    assert "'banana' is not on the plate; name a food that is: chicken, lettuce" in out.getvalue()
    assert out.getvalue().count("answer> ") == 2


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
