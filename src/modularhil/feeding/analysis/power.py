"""How many participants a finding of the simulated study needs: effect sizes and a
bootstrap power analysis of the paired Wilcoxon signed-rank test.

A finding compares two methods on one metric over the participants who did both:
their paired differences d_i = a_i - b_i. Its effect sizes are the matched-pairs
rank-biserial correlation r = (R+ - R-) / (R+ + R-) over the nonzero differences
(Kerby 2014; +1: every participant higher under a) and Cohen's d_z = mean(d) / sd(d)
(ddof = 1). Power at n participants is estimated by a nonparametric bootstrap of the
observed study: draw n of the observed differences with replacement, apply the same
two-sided test as :func:`modularhil.feeding.analysis.statistics.wilcoxon`, and count
the replicates with p < alpha and the mean difference in the expected direction.
The draws are common random numbers over n (replicate j at n uses the first n of
one sequence of draws), so the power curve is smooth in n; the smallest n reaching
the target is found by scanning n upward (docs/study-report.md).

The test is scipy's with its own choice of method per replicate: exact null
distribution without ties or zeros (n <= 50), the exact permutation distribution
with ties or zeros (n <= 13), else the normal approximation with continuity
correction. scipy makes that choice once per call, so replicates are grouped by it;
its permutation path (slow: one call per replicate) is replaced by the same
enumeration of all 2^n sign flips done as one matrix product, after checking once
that it gives scipy's p.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from modularhil.feeding.analysis.statistics import ALPHA, paired_differences

TARGET_POWER = 0.8
MIN_REPLICATES = 200
MIN_N = 5
MAX_N = 200
PERMUTATION_MAX_N = 13
"""scipy enumerates all sign flips (exactly) for tied samples up to this size."""
POWER_STREAM = 0x50F3
"""Separates the power analysis's draws from every other stream of the study seed."""


@dataclass(frozen=True)
class PowerConfig:
    """The power analysis's settings (``feeding study --power``)."""

    seed: int = 0
    replicates: int = MIN_REPLICATES
    target: float = TARGET_POWER
    alpha: float = ALPHA
    min_n: int = MIN_N
    max_n: int = MAX_N

    def __post_init__(self) -> None:
        if self.replicates < MIN_REPLICATES:
            raise ValueError(f"need at least {MIN_REPLICATES} replicates, got {self.replicates}")
        if not 0 < self.target < 1:
            raise ValueError(f"the target power must be in (0, 1), got {self.target}")
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")
        if self.min_n < 2 or self.max_n < self.min_n:
            raise ValueError(f"need 2 <= min_n <= max_n, got {self.min_n} and {self.max_n}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class EffectSize:
    """A paired comparison's size: its n pairs, mean difference (a - b), matched-pairs
    rank-biserial correlation and Cohen's d_z (None when undefined: no nonzero
    difference for r; fewer than two pairs or no spread for d_z)."""

    n: int
    mean_difference: float | None
    rank_biserial: float | None
    d_z: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def effect_size(a: Sequence[float], b: Sequence[float]) -> EffectSize:
    """The effect sizes of the paired samples ``a`` and ``b``."""
    d = paired_differences(a, b)
    if d.size == 0:
        return EffectSize(0, None, None, None)
    nz = d[d != 0]
    r = None
    if nz.size:
        from scipy.stats import rankdata

        ranks = rankdata(np.abs(nz))
        r = float((ranks[nz > 0].sum() - ranks[nz < 0].sum()) / ranks.sum())
    dz = None
    if d.size > 1:
        sd = float(d.std(ddof=1))
        if sd > 0:
            dz = float(d.mean() / sd)
    return EffectSize(int(d.size), float(d.mean()), r, dz)


def _has_ties_or_zeros(d: np.ndarray) -> np.ndarray:
    s = np.sort(np.abs(d), axis=1)
    zeros = s[:, 0] == 0
    ties = np.any(s[:, 1:] == s[:, :-1], axis=1) if d.shape[1] > 1 else np.zeros(len(d), bool)
    return np.asarray(zeros | ties)


FLIP_CHUNK = 256
"""Rows per sign-flip product (2^13 x 256 floats: 17 MB)."""


def _flip_pvalues(d: np.ndarray) -> np.ndarray:
    """Two-sided p of the signed-rank statistic under all 2^n sign flips (scipy's
    permutation test, exactly), for every row of ``d``, in chunks of rows."""
    if len(d) > FLIP_CHUNK:
        parts = [_flip_pvalues(d[i : i + FLIP_CHUNK]) for i in range(0, len(d), FLIP_CHUNK)]
        return np.concatenate(parts)
    from scipy.stats import rankdata

    n = d.shape[1]
    absd = np.abs(d)
    zeros = absd == 0
    # zeros are the smallest values: ranks of the others among the nonzero ones
    ranks = rankdata(absd, axis=1) - zeros.sum(axis=1, keepdims=True)
    ranks[zeros] = 0.0
    observed = (ranks * (d > 0)).sum(axis=1)
    signs = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
    null = signs.astype(float) @ ranks.T  # (2^n, rows)
    gamma = np.abs(np.finfo(float).eps * 100 * observed)
    less = (null <= observed + gamma).mean(axis=0)
    greater = (null >= observed - gamma).mean(axis=0)
    return np.asarray(np.clip(2 * np.minimum(less, greater), 0.0, 1.0))


@functools.lru_cache(maxsize=1)
def _flips_match_scipy() -> bool:
    """Whether this scipy tests a small tied sample by the sign-flip enumeration
    (scipy >= 1.15 does; older versions use other methods, then called as they are)."""
    from scipy.stats import wilcoxon

    d = np.array([[1.0, 1.0, 2.0, 3.0, 4.0, -1.0, 5.0]])
    p = float(wilcoxon(d[0], zero_method="wilcox").pvalue)
    return bool(np.isclose(p, _flip_pvalues(d)[0], rtol=1e-12, atol=0))


def wilcoxon_pvalues(d: np.ndarray) -> np.ndarray:
    """The two-sided Wilcoxon p of each row of paired differences ``d`` (reps, n),
    equal to :func:`~modularhil.feeding.analysis.statistics.wilcoxon` row by row;
    NaN where every difference is zero (the test is undefined)."""
    from scipy.stats import wilcoxon

    d = np.asarray(d, dtype=float)
    if d.ndim != 2:
        raise ValueError("give a 2-d array: one row of paired differences per replicate")
    out = np.full(d.shape[0], np.nan)
    defined = np.any(d != 0, axis=1)
    tied = _has_ties_or_zeros(d)
    for group, with_ties in ((defined & ~tied, False), (defined & tied, True)):
        if not group.any():
            continue
        rows = d[group]
        if with_ties and d.shape[1] <= PERMUTATION_MAX_N and _flips_match_scipy():
            out[group] = _flip_pvalues(rows)
            continue
        with np.errstate(invalid="ignore", divide="ignore"):
            out[group] = wilcoxon(rows, zero_method="wilcox", axis=1).pvalue
    return out


def power_at(d: np.ndarray, draws: np.ndarray, n: int, sign: int, alpha: float = ALPHA) -> float:
    """Bootstrap power at ``n`` participants: the share of replicates (rows of
    ``draws``, indices into ``d``; the first ``n`` columns are used) with p < alpha
    and the mean difference of sign ``sign``."""
    sample = np.asarray(d, dtype=float)[draws[:, :n]]
    p = wilcoxon_pvalues(sample)
    right = np.sign(sample.mean(axis=1)) == sign
    hit = right & (np.nan_to_num(p, nan=1.0) < alpha)
    return float(hit.mean())


@dataclass(frozen=True)
class PowerResult:
    """One finding's power analysis: ``n_required`` is the smallest n in
    [min_n, max_n] with power >= target (None: not reached by max_n)."""

    finding: str
    sign: int
    effect: EffectSize
    p: float | None
    n_required: int | None
    power_at_required: float | None
    power_at_observed: float | None
    """Bootstrap power at the study's own n (None above max_n)."""
    config: PowerConfig

    @property
    def required_text(self) -> str:
        """``n`` for the table: ``> max_n`` when not reached, ``<= min_n`` at the floor."""
        if self.n_required is None:
            return f"> {self.config.max_n}"
        if self.n_required == self.config.min_n:
            return f"<= {self.config.min_n}"
        return str(self.n_required)

    def to_dict(self) -> dict[str, Any]:
        return {
            "finding": self.finding,
            "expected_sign": self.sign,
            "effect": self.effect.to_dict(),
            "p": self.p,
            "n_required": self.n_required,
            "n_required_text": self.required_text,
            "power_at_required": self.power_at_required,
            "power_at_observed_n": self.power_at_observed,
            "replicates": self.config.replicates,
            "target": self.config.target,
            "alpha": self.config.alpha,
            "min_n": self.config.min_n,
            "max_n": self.config.max_n,
        }


def finding_rng(seed: int, finding: str) -> np.random.Generator:
    """The finding's own generator from the study seed (adding a finding leaves the
    others' draws alone)."""
    ss = np.random.SeedSequence([int(seed), POWER_STREAM, zlib.crc32(finding.encode())])
    return np.random.default_rng(ss)


def required_participants(
    finding: str,
    a: Sequence[float],
    b: Sequence[float],
    sign: int,
    config: PowerConfig,
    p: float | None = None,
) -> PowerResult:
    """The smallest number of participants for which the finding "a - b has sign
    ``sign`` and p < alpha" has bootstrap power >= target, from the paired values
    ``a`` and ``b`` of the observed participants."""
    if sign not in (-1, 1):
        raise ValueError("sign must be -1 or +1")
    d = paired_differences(a, b)
    if d.size < 2:
        raise ValueError(f"{finding}: the power analysis needs at least 2 paired participants")
    effect = effect_size(a, b)
    observed = d.size if d.size <= config.max_n else None
    if not np.any(np.sign(d) == sign):
        # no participant differs in the expected direction: no resample can
        zero_at = 0.0 if observed is not None else None
        return PowerResult(finding, sign, effect, p, None, None, zero_at, config)
    draws = finding_rng(config.seed, finding).integers(
        0, d.size, size=(config.replicates, config.max_n)
    )
    curve: dict[int, float] = {}
    required = None
    for n in range(config.min_n, config.max_n + 1):
        curve[n] = power_at(d, draws, n, sign, config.alpha)
        if curve[n] >= config.target:
            required = n
            break
    at_observed = None
    if observed is not None:
        at_observed = curve.get(observed)
        if at_observed is None:
            at_observed = power_at(d, draws, observed, sign, config.alpha)
    return PowerResult(
        finding,
        sign,
        effect,
        p,
        required,
        curve[required] if required is not None else None,
        at_observed,
        config,
    )


def format_effect(e: EffectSize) -> str:
    """``r = 0.80, d_z = 1.23`` (n/a where undefined)."""

    def f(x: float | None) -> str:
        return "n/a" if x is None or not math.isfinite(x) else f"{x:+.2f}"

    return f"r = {f(e.rank_biserial)}, d_z = {f(e.d_z)}"


def power_markdown(results: Sequence[PowerResult]) -> str:
    """One line per finding: effect sizes, p, and the participants it needs."""
    if not results:
        return "No finding to analyse.\n"
    cfg = results[0].config
    lines = [
        f"Bootstrap over participants, {cfg.replicates} replicates per n, two-sided "
        f"Wilcoxon signed-rank at alpha {cfg.alpha:g}; n searched from {cfg.min_n} to "
        f"{cfg.max_n} for power >= {cfg.target:g} (effect sizes: r = matched-pairs "
        "rank-biserial correlation, d_z = mean / sd of the paired differences).",
        "",
    ]
    for r in results:
        p = "n/a" if r.p is None else f"{r.p:.4f}"
        at = "" if r.power_at_observed is None else f"; power at n = {r.effect.n}: "
        at += "" if r.power_at_observed is None else f"{r.power_at_observed:.2f}"
        lines.append(
            f"- {r.finding}: {format_effect(r.effect)}, p = {p}; participants for "
            f"{cfg.target:.0%} power: {r.required_text}{at}"
        )
    return "\n".join(lines) + "\n"
