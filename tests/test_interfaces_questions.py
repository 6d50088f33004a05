"""The four questions: what each shows, and validation of raw answers at the boundary."""

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences

from modularhil import RecoveryLoop, make_algorithm, make_selector
from modularhil.feeding.execution import PlateExecutor
from modularhil.feeding.participant import ParticipantProfile, SimulatedParticipant
from modularhil.feeding.pipeline import BiteAcquisition, crop_box
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.questions import PlateQuestions, make_question, normalise_food
from modularhil.interfaces import (
    AnswerError,
    InterfaceHuman,
    TimeoutPolicy,
    parse_questionnaire,
)
from modularhil.recovery import NoAnswer, Query


def plate():
    return generate_plate("savory-salad", 3)


def raw_from(question, answer):
    """What a person would tap/say to give ``answer`` (a simulated participant's)."""
    if question.kind == "food":
        return {"food": answer["food"]}
    if question.kind == "box":
        return {"box": answer["box"], "food": answer["food"]}
    if question.kind == "skill":
        return {"skill": answer["skill"]}
    ox, oy = question.offset
    x1, y1, x2, y2 = answer["params"]
    return {"points": [x1 - ox, y1 - oy, x2 - ox, y2 - oy]}


class Recorder:
    """A participant whose answers go through the question as raw taps."""

    def __init__(self, p):
        self.plate = p
        self.participant = SimulatedParticipant(
            ParticipantProfile("P1", label_accuracy=1.0), p, np.random.default_rng(0)
        )
        self.questions = []

    def answer(self, query):
        q = make_question(query, self.plate.image, self.plate.foods, f"q{len(self.questions)}")
        self.questions.append(q)
        truth = self.participant.answer(query)
        raw = raw_from(q, truth)
        if q.kind == "points":  # keep only what the crop can show
            w, h = q.size
            raw["points"] = [min(max(v, 0), (w, h)[i % 2]) for i, v in enumerate(raw["points"])]
        parsed = q.parse(raw)
        if q.kind != "points":
            assert (
                parsed["food" if q.kind in ("food", "box") else "skill"]
                == truth["food" if q.kind in ("food", "box") else "skill"]
            )
        return parsed


def test_each_module_gets_its_question_and_raw_taps_parse_to_the_pipeline_format():
    p = plate()
    pipe = BiteAcquisition(fake_backends(), fake_confidences())
    human = Recorder(p)
    loop = RecoveryLoop(
        pipe.graph(),
        pipe.policies(p.image, np.random.default_rng(0)),
        make_selector("topo"),
        make_algorithm("query-for-all"),
        max_executions=1,
    )
    rec = loop.run(p.image, human, PlateExecutor(p, np.random.default_rng(1)))
    kinds = [q.kind for q in human.questions]
    assert kinds == ["food", "box", "skill", "points"]
    food, box, skill, points = human.questions
    assert food.prompt == "Could you tell me a food item that is on the plate?"
    assert skill.prompt == "For the food item on the plate, what skill should I use?"
    assert food.choices[:3] == p.foods and food.image.shape == p.image.shape
    assert box.size == (640, 480)
    # the skill and points questions show the crop of the current box
    x1, y1, x2, y2 = crop_box(rec.queries[1].answer["box"], p.image.shape)
    assert points.offset == (x1, y1) and points.size == (x2 - x1, y2 - y1)
    assert (
        "longer edge" in points.instructions
        or "scoop" in points.instructions.lower()
        or "twirl" in points.instructions
    )
    # the answers the loop got are full module outputs, in plate-image pixels
    params = rec.queries[3].answer["params"]
    assert x1 <= params[0] <= x2 and y1 <= params[1] <= y2
    assert rec.queries[3].answer["skill"] == rec.queries[2].answer["skill"]
    public = points.to_public()
    assert public["kind"] == "points" and public["image_size"] == [x2 - x1, y2 - y1]


def test_free_text_food_is_forgiven_but_must_be_a_food():
    assert normalise_food("  Cherry   Tomatoes ") == "cherry tomato"
    assert normalise_food("Green-Bean") == "green beans"
    assert normalise_food("pizza") is None
    q = _question("food_type")
    assert q.parse({"food": "LETTUCE"})["food"] == "lettuce"
    for bad in ({"food": "pizza"}, {"food": ""}, {"food": 3}, {}, {"food": "x" * 65}):
        with pytest.raises(AnswerError):
            q.parse(bad)


def test_a_food_answer_must_be_on_the_plate_when_the_plate_is_known():
    q = _question("food_type")
    assert q.on_plate == plate().foods == ("chicken", "lettuce", "cherry tomato")
    for known_elsewhere in ("banana", "Bananas", "rice"):
        with pytest.raises(AnswerError, match="is not on the plate; name a food that is: chicken"):
            q.parse({"food": known_elsewhere})
    assert q.parse({"food": "Cherry Tomatoes"})["food"] == "cherry tomato"
    # the menu unknown: the robot's guesses are the choices, and any known food goes
    guesses = {"food": "chicken", "ranked": [["chicken", 90.0], ["rice", 5.0]]}
    unknown = make_question(Query("food_type", 0, 0.3, {}, guesses, 0.0), plate().image, (), "q")
    assert unknown.choices == ("chicken", "rice") and unknown.on_plate == ()
    assert unknown.parse({"food": "banana"})["food"] == "banana"


def test_the_box_question_still_takes_another_food_when_the_robots_is_not_on_the_plate():
    query = Query("bounding_box", 0, 0.3, {"food_type": {"food": "banana"}}, None, 0.0)
    q = make_question(query, plate().image, plate().foods, "q1")
    assert q.food == "banana" and "banana" not in plate().foods
    assert q.parse({"box": [10, 10, 60, 60], "food": "lettuce"})["food"] == "lettuce"
    assert q.parse({"box": [10, 10, 60, 60]})["food"] == "banana"  # as the robot has it
    with pytest.raises(AnswerError, match="not one of the foods"):
        q.parse({"box": [10, 10, 60, 60], "food": "rice"})


@pytest.mark.parametrize("module", ["food_type", "bounding_box", "skill", "skill_parameters"])
def test_the_wording_fits_every_interface(module):
    """The tablet taps, the terminal types, the voice speaks: the shared text does
    not say how (each interface adds its own line)."""
    q = _question(module)
    bad = {"box": [0, 0, 700, 10], "points": [0, 0, 700, 10], "food": "x"}
    for raw in ({}, bad, {"box": [1, 1, 2, 2]}, {"points": [1, 1, 1, 1]}):
        try:
            q.parse(raw)
        except AnswerError as e:
            assert "tap" not in str(e).lower(), e
    assert "tap" not in (q.prompt + " " + q.instructions).lower()


def _question(module):
    p = plate()
    food_out = {"food": "chicken", "ranked": [["chicken", 90.0], ["rice", 5.0]]}
    box_out = {"food": "chicken", "box": [100.0, 100.0, 160.0, 150.0], "score": 0.8}
    skill_out = {**box_out, "skill": "skewer", "ranked": [["skewer", 90.0]]}
    inputs = {
        "food_type": {"state": p.image},
        "bounding_box": {"food_type": food_out},
        "skill": {"bounding_box": box_out},
        "skill_parameters": {"skill": skill_out},
    }[module]
    output = {
        "food_type": food_out,
        "bounding_box": box_out,
        "skill": skill_out,
        "skill_parameters": {},
    }[module]
    return make_question(Query(module, 0, 0.3, inputs, output, 0.0), p.image, p.foods, "q1")


@pytest.mark.parametrize(
    "module,bad,why",
    [
        ("bounding_box", {"box": [0, 0, 700, 10]}, "inside the picture"),
        ("bounding_box", {"box": [-1, 0, 10, 10]}, "inside the picture"),
        ("bounding_box", {"box": [10, 10, 11, 40]}, "too small"),
        ("bounding_box", {"box": [1, 2, 3]}, "four numbers"),
        ("bounding_box", {"box": [1, 2, 3, "4"]}, "four numbers"),
        ("bounding_box", {"box": [1, 2, 30, True]}, "four numbers"),
        ("bounding_box", {"box": [1, 2, 30, float("nan")]}, "finite"),
        ("bounding_box", {"box": [1, 2, 30, 40], "food": "pizza"}, "not one of the foods"),
        ("skill", {"skill": "stab"}, "choose a skill"),
        ("skill", {"skill": None}, "choose a skill"),
        ("skill_parameters", {"points": [0, 0, 61, 10]}, "inside the picture"),
        ("skill_parameters", {"points": [5, 5, 5.5, 5]}, "two different points"),
    ],
)
def test_bad_answers_are_refused_with_a_reason(module, bad, why):
    with pytest.raises(AnswerError, match=why):
        _question(module).parse(bad)


def test_good_box_and_points_are_normalised_and_moved_to_plate_pixels():
    box = _question("bounding_box").parse({"box": [150, 140, 100, 90]})
    assert box == {"food": "chicken", "box": [100.0, 90.0, 150.0, 140.0], "score": 1.0}
    pts = _question("skill_parameters").parse({"points": [10, 20, 30, 20]})
    assert pts["params"] == [110.0, 120.0, 130.0, 120.0]
    assert pts["skill"] == "skewer" and "ranked" not in pts and pts["variance"] == 0.0
    sk = _question("skill").parse({"skill": " Scoop "})
    assert sk["skill"] == "scoop" and sk["box"] == [100.0, 100.0, 160.0, 150.0]


def test_questionnaire_needs_four_integers_from_one_to_five():
    good = {"mental_physical_demand": 2, "effort": 1, "subjective_success": 5, "satisfaction": 4}
    assert parse_questionnaire(good) == good
    for bad in (
        {**good, "effort": 0},
        {**good, "effort": 6},
        {**good, "effort": "3"},
        {**good, "effort": True},
        {k: v for k, v in good.items() if k != "effort"},
        {**good, "joy": 3},
    ):
        with pytest.raises(AnswerError):
            parse_questionnaire(bad)


class _Silent:
    def __init__(self, answers_after=None):
        self.calls, self.statuses, self.answers_after = 0, [], answers_after

    def ask(self, question, timeout_s):
        self.calls += 1
        if self.answers_after is not None and self.calls > self.answers_after:
            return question.parse({"food": "chicken"})
        raise TimeoutError

    def status(self, state, detail=""):
        self.statuses.append((state, detail))

    def questionnaire(self, method, timeout_s):
        raise TimeoutError

    def close(self):
        pass


def test_timeout_policy_act_raises_no_answer_and_says_so():
    ui = _Silent()
    human = InterfaceHuman(ui, TimeoutPolicy(5.0, "act"))
    human.new_episode(1, PlateQuestions(plate().image, plate().foods))
    with pytest.raises(NoAnswer):
        human.answer(_query("food_type"))
    assert ui.calls == 1 and "on my own" in ui.statuses[-1][1]


def test_timeout_policy_ask_again_waits_and_asks_the_same_question():
    ui = _Silent(answers_after=2)
    slept = []
    human = InterfaceHuman(ui, TimeoutPolicy(5.0, "ask-again", retry_after_s=7), sleep=slept.append)
    human.new_episode(2, PlateQuestions(plate().image, plate().foods))
    assert human.answer(_query("food_type"))["food"] == "chicken"
    assert ui.calls == 3 and slept == [7, 7]
    assert any("ask again in 7 s" in d for _, d in ui.statuses)
    assert human.question(_query("food_type")).id == "b2-q2"


def _query(module):
    q = _question(module)
    return Query(module, 0, 0.3, {"state": plate().image}, {"food": q.food, "ranked": []}, 0.0)


def test_timeout_policy_is_validated():
    for bad in (dict(seconds=0), dict(seconds=-1), dict(action="shrug"), dict(retry_after_s=-1)):
        with pytest.raises(ValueError):
            TimeoutPolicy(**bad)


def test_the_interfaces_layer_loads_no_feeding_module():
    """interfaces/ is shared: importing all of it pulls in nothing of the feeding wing."""
    import subprocess
    import sys

    code = (
        "import sys, importlib\n"
        "for m in ('modularhil.interfaces', 'modularhil.interfaces.voice',\n"
        "          'modularhil.interfaces.resume', 'modularhil.interfaces.web.broker'):\n"
        "    importlib.import_module(m)\n"
        "print(sorted(m for m in sys.modules if m.startswith('modularhil.feeding')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_a_question_of_another_application_needs_no_feeding_code():
    """The generic protocol: choices, a vocabulary for free text, an output builder."""
    from modularhil.interfaces import Question, Vocabulary

    words = Vocabulary(foods=("bolt", "washer"), skills=("grip", "push"))
    q = Question(
        "b1-q1",
        "food",
        "part",
        "Which part?",
        ("bolt", "washer"),
        None,
        None,
        vocabulary=words,
        build=lambda question, answer: {"part": answer["food"], "by": question.module},
    )
    assert q.parse({"food": " Bolts "}) == {"part": "bolt", "by": "part"}
    with pytest.raises(AnswerError, match="try one of: bolt, washer"):
        q.parse({"food": "nut"})
    skill = Question("b1-q2", "skill", "how", "How?", (), None, None, vocabulary=words)
    assert skill.parse({"skill": "Grip"}) == {"skill": "grip"}  # the validated answer as is
    with pytest.raises(AnswerError, match="choose a skill: grip, push"):
        skill.parse({"skill": "twirl"})


def test_interface_human_asks_with_the_episodes_question_maker():
    from modularhil.interfaces import Question

    class Ui:
        def ask(self, question, timeout_s):
            return question.parse({"food": question.choices[0]})

        def status(self, state, detail=""):
            pass

    def maker(query, qid):
        return Question(qid, "food", query.module, "?", ("bolt",), None, None)

    human = InterfaceHuman(Ui())
    with pytest.raises(RuntimeError, match="new_episode"):
        human.answer(_query("food_type"))
    human.new_episode(3, maker)
    assert human.answer(Query("part", 0, 0.3, {}, None, 0.0)) == {"food": "bolt"}
    assert human.next_id == "b3-q2"


def test_timeout_policy_of_plain_values():
    assert TimeoutPolicy.of(5.0, "ask-again", 2.0) == TimeoutPolicy(5.0, "ask-again", 2.0)
    with pytest.raises(ValueError, match="'act' or 'ask-again'"):
        TimeoutPolicy.of(5.0, "shrug")
