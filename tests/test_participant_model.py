"""Simulated participants with people's failure modes: slips at their rates, fatigue,
timeouts that become UnansweredQuery events, virtual response times (nothing sleeps),
and the plate read as it is now."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences

from modularhil.events import QueryEvent, UnansweredQuery
from modularhil.feeding.execution import PlateExecutor, correct_parameters, right_skill
from modularhil.feeding.modules import FeedingModule
from modularhil.feeding.participant import (
    ParticipantProfile,
    QuestionCount,
    SimulatedParticipant,
    sample_profiles,
)
from modularhil.feeding.participant_model import ParticipantModel
from modularhil.feeding.pipeline import BiteAcquisition
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.study import SimulatedBites, bite_rng, build_method, play_plate
from modularhil.recovery import NoAnswer, Query, RecoveryLoop, TimedAnswer

RESTED = ParticipantModel(fatigue_slip_rate=0.0, fatigue_time_rate=0.0)
N = 3000


def within(k: int, n: int, p: float, z: float = 4.0) -> bool:
    """k successes of n are within z binomial sds of rate p."""
    return abs(k / n - p) <= z * math.sqrt(p * (1 - p) / n) + 1e-12


def food_query(food: str) -> Query:
    return Query("food_type", 0, 0.26, {}, {"food": food}, 0.0)


def box_query(food: str) -> Query:
    return Query("bounding_box", 0, 0.32, {"food_type": {"food": food}}, None, 0.0)


def test_slip_rates_are_realised_per_question_kind():
    plate = generate_plate("savory-salad", 3)
    profile = ParticipantProfile(
        "P",
        food_slip=0.2,
        box_slip=0.3,
        skill_slip=0.1,
        points_slip=0.25,
        box_jitter_px=0.0,
        point_jitter_px=1.0,
    )
    model = replace(RESTED, wrong_item_share=1.0, sloppy_factor=20.0)
    p = SimulatedParticipant(profile, plate, np.random.default_rng(1), model=model)
    wrong_food = sum(p.answer(food_query("chicken"))["food"] != "chicken" for _ in range(N))
    assert within(wrong_food, N, 0.2)

    target = max(plate.visible_items("chicken"), key=lambda i: i.visible)
    # jitter 0: a clean box is exactly the item's; a slip is another item's box
    wrong_item = sum(p.answer(box_query("chicken"))["box"] != list(target.bbox) for _ in range(N))
    assert within(wrong_item, N, 0.3)

    parent = {"food": "chicken", "box": list(target.bbox)}
    right = right_skill(plate, plate.item_in_box(target.bbox))
    skill_query = Query("skill", 0, 0.26, {"bounding_box": parent}, None, 0.0)
    wrong_skill = sum(p.answer(skill_query)["skill"] != right for _ in range(N))
    assert within(wrong_skill, N, 0.1)

    ref = correct_parameters(plate, target, right)
    query = Query("skill_parameters", 0, 0.44, {"skill": {**parent, "skill": right}}, None, 0.0)
    sloppy = 0
    for _ in range(N):
        params = p.answer(query)["params"]
        sloppy += max(abs(params[k] - ref[k]) for k in range(4)) > 6.0  # 6 sd of a clean tap
    assert within(sloppy, N, 0.25 * (1 - 0.236**4), z=4.5)


def test_the_population_draws_slip_rates_around_the_model_means():
    model = ParticipantModel()
    people = sample_profiles(400, seed=5, model=model)
    for name, mean in (
        ("food_slip", model.food_slip_mean),
        ("box_slip", model.box_slip_mean),
        ("skill_slip", model.skill_slip_mean),
        ("points_slip", model.points_slip_mean),
        ("lapse", model.lapse_mean),
    ):
        rates = np.array([getattr(p, name) for p in people])
        assert rates.mean() == pytest.approx(mean, rel=0.2), name
        assert rates.std() > 0  # people differ
    speeds = np.log([p.speed for p in people])
    assert speeds.std() == pytest.approx(model.speed_sigma, rel=0.15)
    assert sample_profiles(5, 1) == sample_profiles(5, 1) != sample_profiles(5, 2)


def test_response_times_follow_the_documented_log_normal():
    plate = generate_plate("savory-salad", 3)
    model = RESTED
    p = SimulatedParticipant(
        ParticipantProfile("P", speed=1.3), plate, np.random.default_rng(2), model=model
    )
    times = []
    for _ in range(N):
        p.answer(food_query("chicken"))
        times.append(p.last_response_time_s)
    median = model.median_s(FeedingModule.FOOD_TYPE, len(plate.foods), len(plate.visible_items()))
    # KLM M + Hick-Hyman over 3 foods + one button tap
    assert median == pytest.approx(1.35 + 0.2 + 0.15 * 2 + 0.2 + 0.15 * 2)
    logs = np.log(times)
    assert np.exp(np.median(logs)) == pytest.approx(1.3 * median, rel=0.03)
    assert logs.std() == pytest.approx(model.rt_sigma, rel=0.05)
    # a box needs a search and two corner taps; points two precise taps and a hard judgement
    n = len(plate.visible_items())
    label = model.median_s(FeedingModule.SKILL, 3, n)
    box = model.median_s(FeedingModule.BOUNDING_BOX, 3, n)
    points = model.median_s(FeedingModule.SKILL_PARAMETERS, 3, n)
    assert label < box < points
    assert model.median_s(FeedingModule.BOUNDING_BOX, 3, 2 * n) > box  # more to search


def test_fatigue_raises_slips_and_response_times():
    plate = generate_plate("savory-salad", 3)
    model = ParticipantModel(fatigue_slip_rate=0.01, fatigue_time_rate=0.005, lapse_mean=0.0)
    profile = ParticipantProfile("P", food_slip=0.1)

    def answers(person: ParticipantProfile, asked: int, seed: int) -> tuple[int, float]:
        count = QuestionCount()
        p = SimulatedParticipant(
            person, plate, np.random.default_rng(seed), model=model, fatigue=count
        )
        wrong, total_s = 0, 0.0
        for _ in range(N):
            count.asked = asked  # hold the fatigue level fixed
            wrong += p.answer(food_query("chicken"))["food"] != "chicken"
            total_s += p.last_response_time_s or 0.0
        return wrong, total_s

    rested, _ = answers(profile, 0, 7)
    tired, _ = answers(profile, 100, 7)
    assert within(rested, N, 0.1) and within(tired, N, 0.1 * (1 + 0.01 * 100))
    assert tired > rested
    steady = ParticipantProfile("P")  # never slips: the same draws, only fatigue differs
    _, rested_s = answers(steady, 0, 8)
    _, tired_s = answers(steady, 100, 8)
    assert tired_s / rested_s == pytest.approx(1 + 0.005 * 100)
    # the counter grows with every question put, answered or not
    count = QuestionCount()
    p = SimulatedParticipant(profile, plate, np.random.default_rng(0), model=model, fatigue=count)
    for _ in range(7):
        p.answer(food_query("chicken"))
    assert count.asked == 7


def test_timeouts_happen_at_the_lapse_rate_and_past_the_interface_timeout():
    plate = generate_plate("savory-salad", 3)
    p = SimulatedParticipant(
        ParticipantProfile("P", lapse=0.1), plate, np.random.default_rng(3), model=RESTED
    )
    lapses = 0
    for _ in range(N):
        try:
            p.answer(food_query("chicken"))
        except NoAnswer as e:
            assert (e.reason, e.waited_s) == ("timeout", RESTED.timeout_s)
            lapses += 1
    assert within(lapses, N, 0.1)
    # a timeout shorter than the typical time: most answers come too late
    short = replace(RESTED, timeout_s=2.0)
    median = short.median_s(FeedingModule.FOOD_TYPE, 3, len(plate.visible_items()))
    late = 0
    p = SimulatedParticipant(ParticipantProfile("P"), plate, np.random.default_rng(4), model=short)
    for _ in range(N):
        try:
            p.answer(food_query("chicken"))
        except NoAnswer as e:
            assert e.waited_s == 2.0
            late += 1
    from scipy.stats import norm

    expected = 1 - norm.cdf(math.log(2.0 / median) / short.rt_sigma)
    assert within(late, N, float(expected))


def run_bite(profile, model, seed=0, method="always"):
    plate = generate_plate("savory-salad", 3)
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    rng = np.random.default_rng(seed)
    human = SimulatedParticipant(profile, plate, rng, model=model, timed=True)
    loop = RecoveryLoop(
        pipeline.graph(), pipeline.policies(plate.image, rng), *build_method(method)
    )
    return loop.run(plate.image, human, PlateExecutor(plate, rng))


def test_a_timeout_becomes_an_unanswered_query_and_the_robot_acts():
    record = run_bite(ParticipantProfile("P", lapse=1.0), RESTED)
    unanswered = record.of_type(UnansweredQuery)
    assert unanswered and not record.queries
    assert all(e.reason == "timeout" and e.waited_s == RESTED.timeout_s for e in unanswered)
    assert record.executions  # nothing was answered: the robot acted on its own outputs


class Recording:
    """Passes a participant's timed answers on and keeps their virtual times."""

    def __init__(self, inner):
        self.inner, self.times = inner, []

    def answer(self, query):
        a = self.inner.answer(query)
        assert isinstance(a, TimedAnswer)
        self.times.append(a.response_time_s)
        return a


def test_the_logged_response_time_is_the_virtual_one_and_nothing_sleeps():
    plate = generate_plate("savory-salad", 3)
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    queries: list[QueryEvent] = []
    virtual: list[float] = []
    tic = time.perf_counter()
    for b in range(20):
        rng = np.random.default_rng(b)
        human = Recording(SimulatedParticipant(ParticipantProfile("P"), plate, rng, timed=True))
        loop = RecoveryLoop(
            pipeline.graph(), pipeline.policies(plate.image, rng), *build_method("always")
        )
        record = loop.run(plate.image, human, PlateExecutor(plate, rng))
        queries += record.queries
        virtual += human.times
    wall = time.perf_counter() - tic
    assert len(queries) >= 80
    assert [q.response_time_s for q in queries] == virtual
    assert min(virtual) > 1.0  # seconds a person takes, not microseconds of code
    assert wall < sum(virtual) / 20  # far faster than the people it simulates


def test_the_participant_reads_the_plate_as_it_is_now():
    shown = [generate_plate("savory-salad", 3)]
    p = SimulatedParticipant(ParticipantProfile("P"), lambda: shown[0], np.random.default_rng(0))
    assert p.answer(food_query("green beans"))["food"] != "green beans"  # not on this plate
    shown[0] = generate_plate("thanksgiving", 3)
    assert p.answer(food_query("green beans"))["food"] == "green beans"
    assert p.plate is shown[0]


def test_the_fatigue_count_runs_on_across_a_blocks_plates():
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    count = QuestionCount()
    profile = sample_profiles(1, 0)[0]
    asked = 0
    for plate_name in ("savory-salad", "thanksgiving"):
        hooks = SimulatedBites(
            profile, lambda b, s, n=plate_name: bite_rng(0, 0, n, b, s), "R", fatigue=count
        )
        rows = play_plate(
            pipeline, generate_plate(plate_name, 3), hooks, *build_method("always"), bites=2
        )
        for r in rows:
            asked += len(r["record"].queries) + len(r["record"].of_type(UnansweredQuery))
    assert asked >= 16 and count.asked == asked


def test_bad_profiles_and_models_are_refused():
    with pytest.raises(ValueError, match="probability"):
        ParticipantProfile("P", box_slip=1.5)
    with pytest.raises(ValueError, match="speed"):
        ParticipantProfile("P", speed=0.0)
    with pytest.raises(ValueError, match="must be < 1"):
        ParticipantModel(food_slip_mean=1.0)
    with pytest.raises(ValueError, match="timeout_s"):
        ParticipantModel(timeout_s=0.0)
    legacy = ParticipantProfile("P", label_accuracy=0.9)
    assert legacy.food_slip == pytest.approx(0.1) and legacy.skill_slip == pytest.approx(0.1)
    assert "label_accuracy" not in legacy.to_dict()
