import numpy as np
import pytest

from modularhil import (
    episode_objective,
    product_of_confidences,
    proxy_objective,
    redundancy_dependent,
    reward_estimate,
    sum_of_uncertainties,
)
from modularhil.selectors.closed_forms import product_excluding_each


def test_proxies_by_hand():
    c = np.array([0.5, 0.8, 1.0])
    assert product_of_confidences(c) == pytest.approx(1 - 0.4)
    assert sum_of_uncertainties(c) == pytest.approx(0.7)
    is_and = np.array([True, False, True])
    assert redundancy_dependent(c, is_and) == pytest.approx((1 - 0.5) + 0.2)
    assert reward_estimate(c, is_and) == pytest.approx(1 - 0.7)


def test_reward_estimate_is_not_clipped():
    c = np.full(5, 0.2)
    assert reward_estimate(c, np.zeros(5, dtype=bool)) == pytest.approx(1 - 4.0)


def test_zero_confidence_makes_product_zero():
    assert product_of_confidences(np.array([0.0, 0.5])) == 1.0


def test_no_underflow_at_n_100():
    c = np.full(100, 0.1)
    # 0.1**100 is tiny but exact in log space
    assert product_of_confidences(c) == pytest.approx(1.0)
    # products without one element stay accurate even when the full product underflows
    c = np.array([1e-200, 1e-200, 0.5])
    full, without = product_excluding_each(c, np.ones(3, dtype=bool))
    assert full == 0.0  # 5e-401 underflows
    assert without[2] == 0.0  # 1e-400 is below the smallest double
    assert without[0] == pytest.approx(0.5e-200, rel=1e-12)
    c = np.full(100, 0.1)
    _, without = product_excluding_each(c, np.ones(100, dtype=bool))
    assert without[0] == pytest.approx(1e-99, rel=1e-9)


def test_proxy_objective_replaces_queried_by_expert_confidence():
    c = np.array([0.1, 1.0, 1.0])
    q = np.array([0.32, 0.32, 0.32])
    is_and = np.ones(3, dtype=bool)
    none = np.zeros(3, dtype=bool)
    first = np.array([True, False, False])
    assert proxy_objective("redundancy", c, q, none, 1.0, is_and) == pytest.approx(0.5 * 0.9)
    assert proxy_objective("redundancy", c, q, first, 1.0, is_and) == pytest.approx(0.5 * 0.32)
    assert proxy_objective("product", c, q, first, 0.8, is_and) == pytest.approx(
        0.5 * 0.32 + 0.5 * 0.2
    )
    assert proxy_objective("sum", c, q, first, 0.8) == pytest.approx(0.5 * 0.32 + 0.5 * 0.2)
    with pytest.raises(ValueError):
        proxy_objective("nope", c, q, none, 1.0)


def test_episode_objective():
    assert episode_objective([0.32, 0.0], [0.0, 1.0]) == pytest.approx((0.5 * 0.32 + 0.5) / 2)
    with pytest.raises(ValueError):
        episode_objective([0.1], [1.0, 0.0])
