"""The evidence-aware option for bite acquisition: the chain posterior and the study."""

from __future__ import annotations

import time

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences

from modularhil.events import ExecutionEvent, ForwardPass, QueryEvent
from modularhil.feeding.belief import ChainEvidence, differs
from modularhil.feeding.confidence import MODULES
from modularhil.feeding.study import StudyConfig, run_study
from modularhil.view import SelectionView


def forward(conf):
    return ForwardPass(
        t=0,
        at=time.time(),
        outputs={m: {} for m in MODULES},
        confidences=dict(zip(MODULES, conf, strict=True)),
        recomputed=list(MODULES),
        duration_s=0.0,
    )


def executed(ok):
    return ExecutionEvent(
        t=1, at=time.time(), action={}, success=ok, compute_time_s=0, duration_s=0
    )


def test_posterior_after_a_failure_by_hand():
    ev = ChainEvidence(residual=0.05, floor=0.05)
    ev.observe(forward([1.0, 1.0, 0.0, 1.0]))  # priors of a fault: 0.05, 0.05, 0.95, 0.05
    p = np.array([0.05, 0.05, 0.95, 0.05])
    all_right = np.prod(1 - p)
    assert ev.success_now() == pytest.approx(0.95 * all_right)
    ev.observe(executed(False))
    p_fail = 1 - 0.95 * all_right
    # P(module 0 faulty | fail) = P(faulty) / P(fail), since a fault always fails
    assert ev.fault_probability()[0] == pytest.approx(0.05 / p_fail)
    ev.observe(executed(False))
    p2 = 1 - all_right * (1 - 0.05**2)
    assert ev.fault_probability()[0] == pytest.approx(0.05 / p2)


def test_answers_pin_the_module_and_the_view_carries_the_posterior():
    ev = ChainEvidence()
    ev.observe(forward([1.0, 1.0, 1.0, 1.0]))
    q = QueryEvent(
        t=0,
        at=time.time(),
        module="skill",
        cost=0.26,
        answer={"skill": "scoop"},
        previous_output={"skill": "skewer"},
        previous_confidence=1.0,
        invalidated=[],
        compute_time_s=0,
        response_time_s=0,
    )
    ev.observe(q)
    assert ev.fault_probability()[2] == 1.0  # the person corrected it
    view = SelectionView.create([1, 1, 1, 1], [0.26, 0.32, 0.26, 0.44], asked=[0, 0, 1, 0])
    post = ev.view(view)
    assert post.confidence[2] == view.confidence[2]  # answered: its expert confidence
    assert post.confidence[0] == pytest.approx(0.95)
    assert post.belief is ev
    assert ev.success_now() == pytest.approx(0.95 * 0.95**3)


def test_differs_ignores_tap_jitter():
    assert not differs(
        "bounding_box", {"food": "a", "box": [0, 0, 10, 10]}, {"food": "a", "box": [2, 1, 11, 9]}
    )
    assert differs(
        "bounding_box", {"food": "a", "box": [0, 0, 10, 10]}, {"food": "b", "box": [0, 0, 10, 10]}
    )
    assert differs("skill_parameters", {"params": [0, 0, 5, 5]}, {"params": [30, 0, 5, 5]})
    assert differs("food_type", {"food": "a"}, {"food": "b"}) and not differs(
        "skill", {"skill": "x"}, {"skill": "x"}
    )


def test_study_with_evidence_runs_and_is_deterministic():
    cfg = StudyConfig(
        plates=("savory-salad",), methods=("ours", "never"), participants=2, evidence=True
    )
    a = run_study(cfg, fake_backends(), fake_confidences())
    b = run_study(cfg, fake_backends(), fake_confidences())
    assert [r.__dict__ for r in a.rows] == [r.__dict__ for r in b.rows]
    assert all(r.queries == 0 for r in a.rows if r.method == "never")  # never stays never
