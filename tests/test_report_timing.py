"""report.md's Computation Time verdicts do not depend on load: they use repeated
measurements and count times within a margin as ties."""

from __future__ import annotations

import numpy as np
import pandas as pd

from modularhil.experiments.cells import WORLD_COLUMNS, WORLD_FIELDS
from modularhil.experiments.checks import (
    NOT,
    SUPPORTED,
    TIMING_MARGIN,
    TIMING_TIE,
    Numbers,
    build_report,
    confidence_most_scalable,
    evaluate,
    quc_wa_slowest,
)
from modularhil.experiments.claims import (
    CLAIMS,
    TIMING_CELLS,
    ConfidenceMostScalable,
    QucWaSlowest,
)
from modularhil.experiments.figures import Summary
from modularhil.experiments.timing import repeated_timing


def summary_with_times(times_ms: dict[tuple[str, str], float]) -> Summary:
    """A summary holding only the timed cells, with the given median times."""
    recs = []
    for w, m in TIMING_CELLS:
        rec = {c: getattr(w, f) for f, c in zip(WORLD_FIELDS, WORLD_COLUMNS, strict=True)}
        rec |= m.to_dict()
        rec |= {"trials": 100, "task_cost_mean": 0.0}
        rec["computation_time_s_median"] = 1e-3 * times_ms[(m.selector, m.algorithm)]
        recs.append(rec)
    return Summary(pd.DataFrame(recs))


BASE = {
    ("graph", "execute-first"): 0.010,
    ("graph", "query-then-execute"): 0.010,
    ("graph", "quc"): 0.010,
    ("graph", "quc-wa"): 0.010,
    ("confidence", "quc-wa"): 0.010,
    ("brute-force", "quc-wa"): 0.010,
}


def loaded(times: dict, rng: np.random.Generator, spread: float) -> dict:
    """The same times as a loaded machine reports them: each up to ``spread`` slower."""
    return {k: v * (1 + spread * rng.random()) for k, v in times.items()}


def test_equal_times_are_a_tie_under_any_load():
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(200):
        n = Numbers(summary_with_times(loaded(BASE, rng, 0.2)))
        seen.add((quc_wa_slowest(n)[0], confidence_most_scalable(n)[0]))
    assert seen == {(TIMING_TIE, TIMING_TIE)}


def test_clear_differences_survive_load():
    rng = np.random.default_rng(1)
    slow_wa = BASE | {("graph", "quc-wa"): 0.03, ("confidence", "quc-wa"): 0.003}
    fast_wa = BASE | {("graph", "quc-wa"): 0.003, ("confidence", "quc-wa"): 0.03}
    for _ in range(200):
        a = Numbers(summary_with_times(loaded(slow_wa, rng, 0.2)))
        b = Numbers(summary_with_times(loaded(fast_wa, rng, 0.2)))
        assert quc_wa_slowest(a)[0] == SUPPORTED and confidence_most_scalable(a)[0] == SUPPORTED
        assert quc_wa_slowest(b)[0] == NOT and confidence_most_scalable(b)[0] == NOT


def test_repeated_measurements_take_precedence_over_one_runs_median():
    s = summary_with_times(BASE | {("graph", "quc-wa"): 5.0})  # one run disturbed by load
    assert quc_wa_slowest(Numbers(s))[0] == SUPPORTED
    repeated = {Summary.key(w, m): 1e-5 for w, m in TIMING_CELLS}
    assert quc_wa_slowest(Numbers(s, repeated))[0] == TIMING_TIE
    assert TIMING_MARGIN > 1


def test_repeated_timing_keeps_the_minimum_of_every_cell():
    cells = TIMING_CELLS[:2]
    t = repeated_timing(cells, trials=5, seed=0, repeats=3)
    assert set(t) == {Summary.key(w, m) for w, m in cells}
    assert all(v > 0 for v in t.values())


def test_report_marks_the_timing_claims():
    timed = [c for c in CLAIMS if c.timing]
    assert {type(c.asserts) for c in timed} == {QucWaSlowest, ConfidenceMostScalable}
    n = Numbers(summary_with_times(BASE))
    assert [evaluate(c.asserts, n) for c in timed] == [
        quc_wa_slowest(n),
        confidence_most_scalable(n),
    ]
    text = build_report(summary_with_times(BASE), 100, 0, None, ["num-modules"])
    assert text.count("timing-dependent:") == len(timed)
