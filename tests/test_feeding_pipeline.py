"""The bite-acquisition pipeline: graph, policies, heterogeneity, feedback reuse."""

from __future__ import annotations

import numpy as np
import pytest
from feeding_fakes import FixedFood, FixedSkill, fake_backends, fake_confidences

from modularhil.events import QueryEvent
from modularhil.feedback import FeedbackStore
from modularhil.feeding.confidence import ModuleConfidences, variance_score
from modularhil.feeding.execution import PlateExecutor
from modularhil.feeding.participant import ParticipantProfile, SimulatedParticipant
from modularhil.feeding.pipeline import FAULTY_CONFIDENCE, FAULTY_LABELS, BiteAcquisition
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.study import build_method
from modularhil.recovery import Query, RecoveryLoop

PERFECT = ParticipantProfile("P", label_accuracy=1.0, box_jitter_px=0.0, point_jitter_px=0.0)


def run_bite(pipeline, plate, method="ours", seed=0):
    sel, alg = build_method(method)
    rng = np.random.default_rng(seed)
    human = SimulatedParticipant(PERFECT, plate, rng)

    class Learning:
        def answer(self, q):
            a = human.answer(q)
            pipeline.remember(plate.image, q, a)
            return a

    loop = RecoveryLoop(
        pipeline.graph(), pipeline.policies(plate.image, rng), sel, alg, max_executions=3
    )
    return loop.run(plate.image, Learning(), PlateExecutor(plate, rng))


def test_graph_is_the_chain_with_workload_costs():
    p = BiteAcquisition(fake_backends(), fake_confidences())
    g = p.graph()
    assert g.order == ("food_type", "bounding_box", "skill", "skill_parameters")
    assert np.allclose(g.costs(), [0.26, 0.32, 0.26, 0.44])
    assert np.allclose(p.graph(cost_scale=1.5).costs(), 1.5 * np.array([0.26, 0.32, 0.26, 0.44]))
    with pytest.raises(ValueError, match="cost_scale"):
        p.graph(cost_scale=0)


def test_policies_pass_context_downstream_and_calibrate():
    plate = generate_plate("savory-salad", 1)
    p = BiteAcquisition(fake_backends(), fake_confidences())
    pol = p.policies(plate.image, np.random.default_rng(0))
    m1 = pol["food_type"]({"state": plate.image})
    assert m1.value["food"] == "chicken" and m1.confidence == 1.0  # 90 in [70, 100]
    m2 = pol["bounding_box"]({"food_type": m1.value})
    assert m2.value["box"] == [100.0, 100.0, 160.0, 150.0] and m2.confidence == 1.0
    m3 = pol["skill"]({"bounding_box": m2.value})
    assert m3.value["food"] == "chicken" and m3.value["skill"] == "skewer"
    m4 = pol["skill_parameters"]({"skill": m3.value})
    # crop pixels (0.25w, 0.5h, 0.75w, 0.5h) of the 60x50 box, moved to image pixels
    assert m4.value["params"] == pytest.approx([115.0, 125.0, 145.0, 125.0])
    assert m4.confidence == 1.0
    low = BiteAcquisition(fake_backends(food=FixedFood([("chicken", 50.0)])), fake_confidences())
    assert low.policies(plate.image, np.random.default_rng(0))["food_type"]({}).confidence == 0.0


def test_heterogeneity_faulty_detector_and_normalised_confidences():
    plate = generate_plate("savory-salad", 1)
    p = BiteAcquisition(fake_backends(), fake_confidences(), heterogeneity=True)
    faults, n = 0, 2000
    for k in range(n):
        out = p.policies(plate.image, np.random.default_rng(k))["food_type"]({})
        if out.value.get("injected_fault"):
            faults += 1
            assert out.value["food"] in FAULTY_LABELS and out.confidence == FAULTY_CONFIDENCE
            assert out.value["food"] not in ("chicken", "lettuce", "green beans")
        else:
            assert out.confidence == pytest.approx(90.0 / 100.0)  # c*/c_max
    assert abs(faults / n - 0.9) < 0.03
    pol = p.policies(plate.image, np.random.default_rng(0))
    m2 = pol["bounding_box"]({"food_type": {"food": "chicken"}})
    assert m2.confidence == pytest.approx(0.8 / 1.0)
    m4 = pol["skill_parameters"]({"skill": {**m2.value, "skill": "skewer"}})
    assert m4.confidence in (0.0, 1.0)  # M4 keeps its binary confidence


def test_a_food_correction_removes_the_same_query_on_a_similar_plate(tmp_path):
    """The paper's retrieval: once corrected, a similar plate reuses the answer."""
    food = FixedFood([("strawberry", 55.0), ("cherry tomato", 40.0)])  # low: 55 not in I_top
    db = tmp_path / "fb.sqlite"
    with FeedbackStore(db) as store:
        p = BiteAcquisition(
            fake_backends(food=food), fake_confidences(), feedback=store, similarity_threshold=0.9
        )
        first = run_bite(p, generate_plate("savory-salad", 3))
        asked = [q.module for q in first.queries]
        assert "food_type" in asked
        assert store.count("food_type") == 1
    # a new session: the store is reopened from disk
    with FeedbackStore(db) as store:
        p = BiteAcquisition(
            fake_backends(food=food), fake_confidences(), feedback=store, similarity_threshold=0.9
        )
        plate = generate_plate("savory-salad", 4)
        second = run_bite(p, plate)
        assert "food_type" not in [q.module for q in second.queries]
        start = second.events[1]  # the first forward pass
        m1 = start.outputs["food_type"]
        assert m1["retrieved"] is True and m1["food"] in plate.foods
        assert start.confidences["food_type"] == 1.0
    # without the store the same plate is asked about again
    p = BiteAcquisition(fake_backends(food=food), fake_confidences())
    assert "food_type" in [q.module for q in run_bite(p, plate).queries]


def test_a_skill_correction_is_reused_for_the_same_food(tmp_path):
    skill = FixedSkill((("twirl", 50.0), ("skewer", 45.0), ("scoop", 5.0)))
    with FeedbackStore(tmp_path / "fb.sqlite") as store:
        p = BiteAcquisition(
            fake_backends(skill=skill), fake_confidences(), feedback=store, similarity_threshold=0.9
        )
        plate = generate_plate("savory-salad", 3)
        first = run_bite(p, plate)
        assert "skill" in [q.module for q in first.queries]
        assert store.count("skill") == 1
        second = run_bite(p, plate, seed=1)
        assert "skill" not in [q.module for q in second.queries]
        fp = second.events[1]
        assert fp.outputs["skill"]["retrieved"] is True


def test_a_box_answer_for_another_food_corrects_m1(tmp_path):
    plate = generate_plate("savory-salad", 2)
    with FeedbackStore(tmp_path / "fb.sqlite") as store:
        p = BiteAcquisition(fake_backends(), fake_confidences(), feedback=store)
        q = Query("bounding_box", 0, 0.3, {"food_type": {"food": "banana"}}, None, 0.0)
        human = SimulatedParticipant(PERFECT, plate, np.random.default_rng(0))
        answer = human.answer(q)
        assert answer["food"] in plate.foods and answer["food"] != "banana"
        assert p.remember(plate.image, q, answer) == ["food_type"]
        assert store.count("food_type") == 1


def test_participant_answers_what_is_right_for_the_plate():
    plate = generate_plate("thanksgiving", 5)
    human = SimulatedParticipant(PERFECT, plate, np.random.default_rng(0))
    a = human.answer(Query("food_type", 0, 0.3, {}, {"food": "strawberry"}, 0.0))
    assert a["food"] in plate.foods
    a = human.answer(Query("food_type", 0, 0.3, {}, {"food": "green beans"}, 0.0))
    assert a["food"] == "green beans"  # the robot's choice is right: the person keeps it
    box = human.answer(Query("bounding_box", 1, 0.3, {"food_type": {"food": "chicken"}}, None, 0))
    item = plate.item_in_box(tuple(box["box"]))
    assert item is not None and item.food == "chicken"
    sk = human.answer(Query("skill", 2, 0.3, {"bounding_box": box}, None, 0))
    assert sk["skill"] == "skewer"
    pts = human.answer(Query("skill_parameters", 3, 0.4, {"skill": sk}, None, 0))
    ex = PlateExecutor(plate, np.random.default_rng(0), residual=0.0)
    assert ex.execute(pts) is True
    with pytest.raises(ValueError, match="cannot answer"):
        human.answer(Query("gripper", 0, 0.1, {}, None, 0))


def test_confidences_round_trip(tmp_path):
    conf = fake_confidences()
    path = conf.save(tmp_path / "cal.json")
    back = ModuleConfidences.load(path)
    assert back.to_dict() == conf.to_dict()
    assert back.binary("skill_parameters", variance_score(0.001)) == 1.0
    assert back.binary("skill_parameters", variance_score(0.02)) == 0.0
    with pytest.raises(FileNotFoundError):
        ModuleConfidences.load(tmp_path / "nope.json")


def test_always_query_asks_every_module_once_per_attempt():
    plate = generate_plate("savory-salad", 1)
    p = BiteAcquisition(fake_backends(), fake_confidences())
    rec = run_bite(p, plate, method="always")
    assert [q.module for q in rec.queries][:4] == [
        "food_type",
        "bounding_box",
        "skill",
        "skill_parameters",
    ]
    assert all(isinstance(e, QueryEvent) for e in rec.queries)
    never = run_bite(p, plate, method="never")
    assert len(never.queries) == 0 and 1 <= len(never.executions) <= 3
