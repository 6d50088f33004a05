"""The Likert response model: deterministic given a seed, answers in 1..5, and each
item moving in its documented direction (on constructed block experiences)."""

from __future__ import annotations

import itertools

import pytest

from modularhil.feeding.likert import (
    THRESHOLDS,
    BlockExperience,
    LikertModel,
    full_chain_cost,
    modelled_questionnaires,
    rating,
)
from modularhil.interfaces.sessionlog import LIKERT

PEOPLE = [f"P{k:02d}" for k in range(1, 41)]


def block(participant="P01", method="ours", *, bites=10, successes=8, cost=3.2, asked=10,
          failed=3, unanswered=0):  # fmt: skip
    per = asked // 4
    questions = {"food_type": per, "bounding_box": per, "skill": per}
    questions["skill_parameters"] = asked - 3 * per
    return BlockExperience(
        participant=participant,
        method=method,
        plates=("savory-salad", "thanksgiving"),
        questions=questions,
        query_cost=cost,
        answered=asked - unanswered,
        unanswered=unanswered,
        executions=successes + failed,
        failed_attempts=failed,
        bites=bites,
        successes=successes,
    )


def items(rows, item):
    return [r[item] for r in rows]


def test_deterministic_given_the_seed_and_in_one_to_five():
    blocks = [block(p, m) for p in PEOPLE for m in ("ours", "never", "always")]
    a = modelled_questionnaires(blocks, LikertModel(), seed=3)
    b = modelled_questionnaires(blocks, LikertModel(), seed=3)
    c = modelled_questionnaires(blocks, LikertModel(), seed=4)
    assert a == b and a != c
    for row in a:
        assert row["modelled"] is True
        for x in LIKERT:
            assert type(row[x]) is int and 1 <= row[x] <= 5
    # one block alone gets the same answer as in the batch (what run_study logs)
    assert modelled_questionnaires([blocks[4]], LikertModel(), seed=3) == [a[4]]
    # identical experiences: people still differ (their scale use and the day's noise)
    assert len({tuple(r[x] for x in LIKERT) for r in a}) > 5


def test_without_noise_the_answers_are_the_anchors():
    quiet = LikertModel(participant_sd=0.0, residual_sd=0.0)
    assert full_chain_cost() == pytest.approx(0.26 + 0.32 + 0.26 + 0.44)
    # every module asked once on every bite, every bite acquired at the first attempt
    full = block(bites=10, successes=10, cost=10 * full_chain_cost(), asked=40, failed=0)
    latent = quiet.latent(full)
    assert latent["mental_physical_demand"] == pytest.approx(4.0)
    assert latent["effort"] == pytest.approx(3.0)
    assert latent["subjective_success"] == pytest.approx(5.0)
    assert latent["satisfaction"] == pytest.approx(5.0 - 0.5 * 3.0)
    (row,) = modelled_questionnaires([full], quiet, seed=0)
    assert [row[x] for x in LIKERT] == [4, 3, 5, 3]  # 3.5 is the top of a 3
    nothing = block(bites=10, successes=0, cost=0.0, asked=0, failed=30)
    (row,) = modelled_questionnaires([nothing], quiet, seed=0)
    assert row["mental_physical_demand"] == 1 and row["subjective_success"] == 1
    assert row["effort"] == 4  # three failed attempts on every bite
    assert [rating(t) for t in THRESHOLDS] == [1, 2, 3, 4]
    assert [rating(t + 1e-9) for t in THRESHOLDS] == [2, 3, 4, 5]
    assert rating(-10.0) == 1 and rating(10.0) == 5


def monotone(model, item, make, levels, seed=11):
    """Per participant (the same draws at every level), the item never goes down as
    the level rises, and it rises on average."""
    means = []
    per_level = []
    for level in levels:
        rows = modelled_questionnaires([make(p, level) for p in PEOPLE], model, seed)
        per_level.append(items(rows, item))
        means.append(sum(per_level[-1]) / len(PEOPLE))
    for lo, hi in itertools.pairwise(per_level):
        assert all(h >= lo_ for lo_, h in zip(lo, hi, strict=True)), item
    assert means[-1] > means[0], item
    return means


def test_more_workload_raises_demand_and_lowers_satisfaction():
    model = LikertModel()
    costs = [0.0, 2.0, 5.0, 10.0, 16.0]
    monotone(model, "mental_physical_demand", lambda p, c: block(p, cost=c), costs)
    means = [
        sum(items(modelled_questionnaires([block(p, cost=c) for p in PEOPLE], model, 11),
                  "satisfaction")) / len(PEOPLE)
        for c in costs
    ]  # fmt: skip
    assert all(b <= a for a, b in itertools.pairwise(means)) and means[-1] < means[0]


def test_more_successes_raise_subjective_success_and_satisfaction():
    model = LikertModel()
    levels = [0, 3, 6, 8, 10]
    monotone(model, "subjective_success", lambda p, s: block(p, successes=s), levels)
    monotone(model, "satisfaction", lambda p, s: block(p, successes=s), levels)


def test_more_questions_and_failed_attempts_raise_effort():
    model = LikertModel()
    monotone(model, "effort", lambda p, q: block(p, asked=q), [0, 10, 20, 40, 60])
    monotone(model, "effort", lambda p, f: block(p, failed=f), [0, 5, 10, 20, 30])
    # and failed attempts lower subjective success
    means = monotone(
        model.scaled("success_per_failure", -1.0),  # flipped: rises with failures
        "subjective_success",
        lambda p, f: block(p, failed=f),
        [0, 10, 20],
    )
    assert means[0] < means[-1]


def test_timeouts_raise_demand():
    model = LikertModel()
    monotone(model, "mental_physical_demand", lambda p, u: block(p, unanswered=u), [0, 3, 10])


def test_parameters_can_be_named_and_scaled():
    model = LikertModel()
    names = LikertModel.parameter_names()
    assert "demand_per_cost" in names and "residual_sd" in names
    assert set(model.to_dict()) == set(names)
    assert all(isinstance(getattr(model, n), float) for n in names)
    double = model.scaled("demand_per_cost", 2.0)
    assert double.demand_per_cost == pytest.approx(2 * model.demand_per_cost)
    assert double.effort_per_question == model.effort_per_question
    b = block(cost=4.0)
    assert double.latent(b)["mental_physical_demand"] > model.latent(b)["mental_physical_demand"]
    with pytest.raises(ValueError, match="unknown Likert-model parameter 'nope'"):
        model.scaled("nope", 2.0)
    with pytest.raises(ValueError, match="residual_sd"):
        model.scaled("residual_sd", -1.0)


def test_block_experience_checks_and_serialises():
    with pytest.raises(ValueError, match="successes"):
        block(bites=2, successes=3)
    d = block().to_dict()
    assert d["plates"] == ["savory-salad", "thanksgiving"] and sum(d["questions"].values()) == 10
    assert block().asked == 10 and block().success_rate == pytest.approx(0.8)
