"""The power analysis: effect sizes, the vectorised Wilcoxon test and the bootstrap
search for the participants a finding needs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from modularhil.feeding.analysis.power import (
    MIN_REPLICATES,
    PowerConfig,
    effect_size,
    finding_rng,
    power_at,
    power_markdown,
    required_participants,
    wilcoxon_pvalues,
)
from modularhil.feeding.analysis.statistics import wilcoxon


def _draws(seed: int, size: int, n: int, reps: int = MIN_REPLICATES) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, size, size=(reps, n))


@pytest.mark.parametrize("n", [1, 2, 4, 6, 9, 13, 14, 25, 51, 80])
def test_vectorised_wilcoxon_equals_the_studys_test_row_by_row(n):
    rng = np.random.default_rng(n)
    tied = 15 if n < 10 else 2  # scipy's own permutation test is slow at n = 13
    rows = [
        rng.normal(0.3, 1.0, size=(15, n)),  # no ties: scipy's exact test
        rng.integers(-2, 4, size=(tied, n)) * 0.2,  # ties and zeros: permutation / normal
        np.zeros((1, n)),  # undefined
    ]
    d = np.vstack(rows)
    p = wilcoxon_pvalues(d)
    for i in range(len(d)):
        _, q = wilcoxon(d[i], np.zeros(n))
        if q is None:
            assert np.isnan(p[i])
        else:
            assert p[i] == pytest.approx(q, rel=1e-9, abs=1e-15)


def test_effect_sizes_by_hand():
    a, b = [3.0, 5.0, 2.0, 4.0], [1.0, 1.0, 3.0, 4.0]
    e = effect_size(a, b)  # d = 2, 4, -1, 0: ranks of |2|, |4|, |-1| are 2, 3, 1
    assert e.n == 4 and e.mean_difference == pytest.approx(1.25)
    assert e.rank_biserial == pytest.approx((2 + 3 - 1) / 6)
    assert e.d_z == pytest.approx(1.25 / np.std([2, 4, -1, 0], ddof=1))
    flat = effect_size([1.0, 1.0], [1.0, 1.0])
    assert flat.rank_biserial is None and flat.d_z is None
    assert effect_size([2.0, 2.0], [1.0, 1.0]).d_z is None  # no spread
    assert effect_size([2.0, 2.0], [1.0, 1.0]).rank_biserial == pytest.approx(1.0)


def test_a_large_effect_needs_few_participants():
    rng = np.random.default_rng(1)
    a = rng.normal(2.0, 1.0, size=10)
    r = required_participants("big", a, np.zeros(10), +1, PowerConfig(seed=3))
    assert r.n_required is not None and r.n_required <= 8
    assert r.power_at_required is not None and r.power_at_required >= 0.8
    # the smallest such n: one participant fewer falls short (when above the floor)
    if r.n_required > r.config.min_n:
        d = a - np.zeros(10)
        draws = finding_rng(3, "big").integers(0, 10, size=(MIN_REPLICATES, r.config.max_n))
        assert power_at(d, draws, r.n_required - 1, +1) < 0.8
    # and the wrong expected direction is never reached
    wrong = required_participants("big", a, np.zeros(10), -1, PowerConfig(seed=3))
    assert wrong.n_required is None and wrong.required_text == "> 200"


def test_a_null_effect_never_reaches_the_target_within_the_cap():
    d = np.array([-3.0, -2.0, -1.0, 1.0, 2.0, 3.0, -0.5, 0.5, 0.0, -4.0, 4.0])
    assert d.mean() == pytest.approx(0.0)
    cfg = PowerConfig(seed=0, max_n=120)
    for sign in (-1, 1):
        r = required_participants("null", d, np.zeros_like(d), sign, cfg)
        assert r.n_required is None and r.required_text == "> 120"
        assert r.power_at_observed is not None and r.power_at_observed < 0.2
    draws = _draws(5, d.size, 120)
    for n in (6, 30, 120):
        assert power_at(d, draws, n, +1) < 0.2  # about alpha / 2 in one direction


def test_power_grows_with_n_for_a_real_effect():
    rng = np.random.default_rng(7)
    d = rng.normal(0.5, 1.0, size=12)
    draws = _draws(11, d.size, 80)
    ns = list(range(6, 81, 2))
    curve = [power_at(d, draws, n, int(np.sign(d.mean()))) for n in ns]
    # common random numbers make the curve nearly monotone: no drop beyond noise
    assert all(later >= earlier - 0.05 for earlier, later in itertools.pairwise(curve))
    assert curve[-1] > curve[0] + 0.3


def test_deterministic_given_the_seed_and_different_across_seeds():
    rng = np.random.default_rng(2)
    a, b = rng.normal(0.4, 1.0, size=9), np.zeros(9)
    one = required_participants("f", a, b, +1, PowerConfig(seed=4)).to_dict()
    again = required_participants("f", a, b, +1, PowerConfig(seed=4)).to_dict()
    assert one == again
    draws_a = finding_rng(4, "f").integers(0, 9, size=(MIN_REPLICATES, 50))
    draws_b = finding_rng(5, "f").integers(0, 9, size=(MIN_REPLICATES, 50))
    d = a - b
    assert [power_at(d, draws_a, n, 1) for n in (10, 20, 40)] != [
        power_at(d, draws_b, n, 1) for n in (10, 20, 40)
    ]


def test_at_least_200_replicates_and_the_config_is_checked():
    with pytest.raises(ValueError, match="200 replicates"):
        PowerConfig(replicates=199)
    with pytest.raises(ValueError, match="min_n"):
        PowerConfig(min_n=10, max_n=9)
    rng = np.random.default_rng(3)
    a = rng.normal(1.0, 1.0, size=8)
    for reps in (200, 250):
        r = required_participants("g", a, np.zeros(8), +1, PowerConfig(seed=1, replicates=reps))
        assert r.to_dict()["replicates"] == reps
        k = r.power_at_required * reps  # a share of the replicates
        assert k == pytest.approx(round(k), abs=1e-9)
    with pytest.raises(ValueError, match="at least 2"):
        required_participants("h", [1.0], [0.0], +1, PowerConfig())


def test_the_markdown_lines_name_every_finding():
    rng = np.random.default_rng(4)
    rs = [
        required_participants(name, rng.normal(m, 1.0, size=8), np.zeros(8), +1, PowerConfig())
        for name, m in (("strong", 3.0), ("none", 0.0))
    ]
    text = power_markdown(rs)
    assert "strong" in text and "none" in text and "200 replicates" in text
    assert "rank-biserial" in text


def test_equal_differences_tie_whatever_the_float_noise_of_the_subtraction():
    """1.0 - 0.8 and 0.8 - 0.6 differ in the last bit; ranked as they are, the one
    negative difference would take the top rank alone and p would double."""
    from scipy.stats import wilcoxon as scipy_wilcoxon

    from modularhil.feeding.analysis.statistics import paired_differences, wilcoxon

    a = [0.6, 1.0, 0.8, 1.0, 1.0, 1.0, 0.8, 1.0, 1.0, 1.0]
    b = [0.8, 1.0, 0.8, 0.8, 0.8, 1.0, 0.8, 1.0, 0.8, 0.8]
    assert 1.0 - 0.8 != 0.8 - 0.6  # the noise is real
    exact = [-0.2, 0.0, 0.0, 0.2, 0.2, 0.0, 0.0, 0.0, 0.2, 0.2]
    assert list(paired_differences(a, b)) == exact
    assert wilcoxon(a, b)[1] == pytest.approx(scipy_wilcoxon(exact).pvalue)
    assert wilcoxon(a, b)[1] == pytest.approx(0.375)
    assert scipy_wilcoxon(a, b).pvalue > 0.7  # what the unrounded differences give
