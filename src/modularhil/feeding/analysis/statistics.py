"""Study analysis: the paper's objective metrics per method and plate, and the
Wilcoxon signed-rank tests between methods across participants.

Input is one row per bite (participant, method, plate, success, queries,
executions), as the session log's ``bites`` table holds for real and simulated
sessions alike. A participant's metric for a plate is (1/B) sum over its B bites
(appendix "User Study Metrics"); over several plates, the participant's value is the
mean of their plates' values. Means and sds (ddof=1; null for one participant) are
over participants; a test pairs the participants who did both methods, and its p is
null when every paired difference is zero (docs/semantics.md#study-json).

The subjective metrics are the four Likert answers (1-5) a participant gives once per
method block; :func:`subjective` treats them the same way (an unanswered item, NULL
in the log, counts for nobody, so n may differ between items). A simulated study's
questionnaires come from a response model (:mod:`modularhil.feeding.likert`): they are
labelled :data:`MODELLED_LABEL` wherever they are shown, and never pooled with real
answers.
"""

from __future__ import annotations

import functools
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from itertools import combinations
from typing import Any

import numpy as np
import numpy.typing as npt

METRICS = ("queries_per_plate", "executions_per_plate", "successful_bites_per_plate")
SUBJECTIVE = ("mental_physical_demand", "effort", "subjective_success", "satisfaction")
ALPHA = 0.05
MODELLED_LABEL = "modelled (simulated participants), not data"
"""How modelled questionnaire scores are labelled wherever they appear."""


def per_plate(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str, str], dict[str, float]]:
    """(participant, method, plate) -> the three metrics over that plate's bites."""
    acc: dict[tuple[str, str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        acc[(str(r["participant"]), str(r["method"]), str(r["plate"]))].append(r)
    out = {}
    for key, bites in acc.items():
        n = len(bites)
        out[key] = {
            "queries_per_plate": sum(int(b["queries"]) for b in bites) / n,
            "executions_per_plate": sum(int(b["executions"]) for b in bites) / n,
            "successful_bites_per_plate": sum(bool(b["success"]) for b in bites) / n,
        }
    return out


def _describe(values: Sequence[float]) -> dict[str, float | int | None]:
    a = np.asarray(values, dtype=float)
    return {
        "mean": float(a.mean()) if a.size else None,
        "sd": float(a.std(ddof=1)) if a.size > 1 else None,
        "n": int(a.size),
    }


DIFFERENCE_DECIMALS = 9
"""Paired differences are rounded to this many decimals before ranking."""


def paired_differences(a: Sequence[float], b: Sequence[float]) -> npt.NDArray[np.float64]:
    """``a - b``, rounded so that equal differences tie: a participant's values are
    means of bite fractions or Likert scores, and float subtraction leaves noise
    (1.0 - 0.8 is 0.19999999999999996, 0.8 - 0.6 is 0.20000000000000007) that would
    break the signed-rank test's ties and change its ranks and p."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    out: npt.NDArray[np.float64] = np.round(d, DIFFERENCE_DECIMALS) + 0.0  # no -0.0
    return out


def wilcoxon(a: Sequence[float], b: Sequence[float]) -> tuple[float | None, float | None]:
    """Two-sided Wilcoxon signed-rank test of paired samples (on
    :func:`paired_differences`); (None, None) when every difference is zero (the test
    is undefined). scipy's test (``zero_method="wilcox"``, ``method="auto"``), with
    its exhaustive permutation test done by :func:`_signed_rank_permutation`
    (same statistic and p, bit for bit), and memoised on the exact differences: the
    sensitivity analysis re-makes a study's summary for every Likert variation."""
    d = paired_differences(a, b)
    if d.size == 0 or np.all(d == 0):
        return None, None
    return _wilcoxon_of(d.tobytes())


PERMUTATION_MAX_N = 13
"""scipy's ``method="auto"`` runs an exhaustive permutation test (2**n sign flips)
for samples of at most this size with ties or zeros."""


@functools.lru_cache(maxsize=4096)
def _wilcoxon_of(differences: bytes) -> tuple[float | None, float | None]:
    d = np.frombuffer(differences, dtype=np.float64)
    nonzero = np.abs(d[d != 0])
    ties = np.unique(nonzero).size < nonzero.size
    if d.size <= PERMUTATION_MAX_N and (ties or nonzero.size < d.size):
        return _signed_rank_permutation(d)
    from scipy.stats import wilcoxon as _w

    res = _w(d, zero_method="wilcox")
    stat, p = float(res.statistic), float(res.pvalue)
    return stat, (None if math.isnan(p) else p)


def _signed_rank_permutation(d: npt.NDArray[np.float64]) -> tuple[float, float]:
    """What scipy's permutation test gives for the signed-rank statistic, without its
    cost (it ranks each of the 2**n sign-flipped samples again, about 0.3 s at
    n = 10): flipping signs leaves the ranks of |d| as they are, so the null
    statistic of every flip is one product with the ranks. Ranks are averages of
    integers (halves), so the sums are exact in any order, and the p is scipy's:
    twice the smaller tail share (with its relative tolerance of 100 eps), at most 1.
    Zeros are dropped from the ranking (``zero_method="wilcox"``) but, as in scipy,
    counted among the 2**n flips."""
    from scipy.stats import rankdata

    n = d.size
    nonzero = d != 0
    twice = np.zeros(n, dtype=np.int64)
    twice[nonzero] = np.rint(2 * rankdata(np.abs(d[nonzero]), method="average"))
    positive, negative = d > 0, d < 0
    keep = ((np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1).astype(bool)
    null = np.where(keep, positive, negative).astype(np.int64) @ twice / 2
    observed = float(twice[positive].sum()) / 2
    gamma = abs(np.finfo(np.float64).eps * 100 * observed)
    less = np.count_nonzero(null <= observed + gamma) / 2**n
    greater = np.count_nonzero(null >= observed - gamma) / 2**n
    p = min(max(min(less, greater) * 2, 0.0), 1.0)
    return min(observed, float(twice[negative].sum()) / 2), float(p)


def summarise(
    rows: Iterable[Mapping[str, Any]],
    methods: Sequence[str] | None = None,
    metrics: Sequence[str] = METRICS,
    values: Mapping[tuple[str, str, str], Mapping[str, float]] | None = None,
) -> dict[str, Any]:
    """``{"methods": {...}, "plates": {...}, "tests": [...]}`` over all plates and per
    plate. ``values`` may add per-(participant, method, plate) scores (e.g. Likert)."""
    table = dict(per_plate(rows))
    if values:
        for key, extra in values.items():
            table.setdefault(key, {}).update(extra)
    names = list(methods) if methods else sorted({k[1] for k in table})
    plates = sorted({k[2] for k in table})
    out: dict[str, Any] = _block(table, names, metrics, plates)
    out["plates"] = {p: _block(table, names, metrics, [p]) for p in plates}
    return out


def _block(
    table: Mapping[tuple[str, str, str], Mapping[str, float]],
    methods: Sequence[str],
    metrics: Sequence[str],
    plates: Sequence[str],
) -> dict[str, Any]:
    # participant -> method -> metric -> mean over the given plates
    by: dict[str, dict[str, dict[str, float]]] = defaultdict(dict)
    for m in methods:
        parts = sorted({k[0] for k in table if k[1] == m and k[2] in plates})
        for part in parts:
            cells = [table[(part, m, p)] for p in plates if (part, m, p) in table]
            by[part][m] = {
                x: float(np.mean([c[x] for c in cells if c.get(x) is not None]))
                for x in metrics
                if any(c.get(x) is not None for c in cells)
            }
    result: dict[str, Any] = {"methods": {}, "tests": []}
    for m in methods:
        result["methods"][m] = {
            x: _describe([by[p][m][x] for p in by if m in by[p] and x in by[p][m]]) for x in metrics
        }
    for a, b in combinations(methods, 2):
        for x in metrics:
            pairs = [
                (by[p][a][x], by[p][b][x])
                for p in sorted(by)
                if a in by[p] and b in by[p] and x in by[p][a] and x in by[p][b]
            ]
            if not pairs:
                continue
            stat, p = wilcoxon([u for u, _ in pairs], [v for _, v in pairs])
            result["tests"].append(
                {
                    "a": a,
                    "b": b,
                    "metric": x,
                    "n": len(pairs),
                    "statistic": stat,
                    "p": p,
                    "significant": p is not None and p < ALPHA,
                }
            )
    return result


def subjective(
    rows: Iterable[Mapping[str, Any]], methods: Sequence[str] | None = None
) -> dict[str, Any]:
    """``{"methods": {m: {item: {mean, sd, n}}}, "tests": [...]}`` over participants'
    questionnaire rows (participant, method, the four items; None = not answered).
    A test pairs the participants who answered the item for both methods."""
    table: dict[tuple[str, str, str], dict[str, float]] = {}
    for r in rows:
        key = (str(r["participant"]), str(r["method"]), "")
        if key in table:
            raise ValueError(f"participant {key[0]!r} answered twice for method {key[1]!r}")
        table[key] = {x: float(r[x]) for x in SUBJECTIVE if r.get(x) is not None}
    names = list(methods) if methods else sorted({k[1] for k in table})
    return _block(table, names, SUBJECTIVE, [""])
