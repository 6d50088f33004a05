"""The signed-rank test's fast exhaustive permutation path gives scipy's statistic
and p exactly (the study's summaries must not change by a bit)."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import wilcoxon as scipy_wilcoxon

from modularhil.feeding.analysis.statistics import paired_differences, wilcoxon

BOUNDARY = (12, 13, 14, 15, 12, 13, 14, 15)
"""Sizes around scipy's switch from the exhaustive path (n <= 13) to the normal one."""


def samples(seed: int, count: int):
    """Tie-heavy paired samples like a study's: bite fractions, Likert scores, means;
    ``count`` of n <= 11, then the boundary sizes (scipy's exhaustive path costs
    about 0.6-0.9 s at n = 12-13, so those are few)."""
    rng = np.random.default_rng(seed)
    sizes = [int(rng.integers(1, 12)) for _ in range(count)] + list(BOUNDARY)
    for i, n in enumerate(sizes):
        kind = i % 3
        if kind == 0:  # fractions of 5 bites
            a, b = rng.integers(0, 6, n) / 5, rng.integers(0, 6, n) / 5
        elif kind == 1:  # Likert scores
            a, b = rng.integers(1, 6, n).astype(float), rng.integers(1, 6, n).astype(float)
        else:  # means over 3 plates of 5 bites
            a, b = rng.integers(0, 16, n) / 15, rng.integers(0, 16, n) / 15
        yield a, b


def test_same_statistic_and_p_as_scipy():
    # a one-off run compared 3000 more cases of every size up to 15
    compared = 0
    for a, b in samples(0, 110):
        d = paired_differences(a, b)
        if np.all(d == 0):
            assert wilcoxon(a, b) == (None, None)
            continue
        res = scipy_wilcoxon(d, zero_method="wilcox")
        p = float(res.pvalue)
        expected = (float(res.statistic), None if math.isnan(p) else p)
        assert wilcoxon(a, b) == expected, (a, b)  # exactly, not approximately
        compared += 1
    assert compared > 90


def test_repeated_tests_are_remembered():
    a, b = [0.2, 0.4, 0.4, 1.0, 0.6, 0.8], [0.0, 0.4, 0.2, 0.6, 0.8, 0.2]
    first = wilcoxon(a, b)
    assert wilcoxon(list(a), list(b)) == first
    assert wilcoxon(b, a) == first  # the two-sided test is symmetric
