"""Many trials of one cell at once: the paper's selectors and algorithms over a batch.

Every trial of a cell has the same number of modules, so the selectors' inputs stack
into (trials x modules) arrays and each selector's closed form runs once for the
whole batch. The trials advance in lockstep, one round step at a time, following
exactly the state machine of :func:`modularhil.driver.drive`; only answers (rare)
are applied trial by trial, through the same :class:`LogicEpisode` code as the
per-trial engine. Results equal the per-trial engine's (the tests check this).

Computation Time is not measured here (its Outcomes carry NaN): one array call
decides for many trials at once, so no share of it is any one trial's own time.
:func:`modularhil.sim.engine.play_trials` takes each trial's own from
:mod:`modularhil.sim.decision_time`.

Only the built-in selectors and algorithms are batched; anything else runs through
the per-trial engine (:func:`supports` tells which).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from modularhil.driver import EndReason, Outcome
from modularhil.objectives import reward_estimate
from modularhil.querying import (
    ExecuteFirst,
    QueryForAll,
    QueryingAlgorithm,
    QueryThenExecute,
    QueryUntilConfident,
    QueryUntilConfidentWorkloadAware,
)
from modularhil.selectors import (
    BinaryTreeQuery,
    BruteForce,
    ConfidenceQuery,
    GraphQuery,
    ModuleSelector,
    NeverQuery,
    TopoQuery,
)
from modularhil.selectors.base import TIE_TOL
from modularhil.selectors.closed_forms import SAFE_PRODUCT, product_excluding_each
from modularhil.sim.episode import LogicEpisode, LogicTrial

F = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]
I = npt.NDArray[np.int64]  # noqa: E741


class Batch:
    """The selectors' inputs for a batch of trials, one row per trial."""

    def __init__(self, trials: Sequence[LogicTrial]) -> None:
        self.conf = np.stack([t.prior for t in trials]).astype(np.float64)
        self.cost = np.stack([t.cost for t in trials]).astype(np.float64)
        self.is_and = np.stack([t.is_and for t in trials])
        self.asked = np.zeros_like(self.conf, dtype=bool)
        self.expert = np.stack([t.expert for t in trials]).astype(np.float64)


def earliest_min_rows(values: F, mask: B) -> I:
    """Per row, the earliest index within TIE_TOL of the row's minimum over ``mask``; -1 if none."""
    v = np.where(mask, values, np.inf)
    best = v.min(axis=1)
    has = mask.any(axis=1)
    idx = (v <= (best + TIE_TOL)[:, None]).argmax(axis=1)
    all_inf = has & np.isinf(best)
    if all_inf.any():
        idx = np.where(all_inf, mask.argmax(axis=1), idx)
    return np.where(has, idx, -1)


def _row_log_products(c: F) -> tuple[F, B]:
    """exp(sum log c) per row as the scalar code computes it, and which rows are safe."""
    positive = c.min(axis=1) > 0.0
    p = np.zeros(c.shape[0])
    logs = np.log(np.where(positive[:, None], c, 1.0)).sum(axis=1)
    for r in np.flatnonzero(positive):
        p[r] = math.exp(float(logs[r]))
    return p, positive & (p >= SAFE_PRODUCT)


def _exact_rows(values: F, rows: I, fn: Callable[[int], F]) -> None:
    for r in rows:
        values[r] = fn(int(r))


def brute_force_rows(b: Batch) -> F:
    c, ce, g, q = b.conf, b.expert, b.is_and, b.cost
    c_and = np.where(g, c, 1.0)
    p, safe = _row_log_products(c_and)
    s = np.sum(1.0 - c, where=~g, axis=1)  # as the scalar closed form sums (same rounding)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        and_term = p[:, None] * ce / c_and
    out = q - np.where(g, and_term, (p[:, None] + ce) - c) + (1.0 + s)[:, None]
    all_and: B = np.asarray(g.all(axis=1))
    if all_and.any():  # the scalar code's all-AND branch groups the terms differently
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            pure = q - (p[:, None] * ce / c) + 1.0
        out = np.where(all_and[:, None], pure, out)

    def exact(r: int) -> F:
        _, without = product_excluding_each(c[r], g[r])
        and_prod = np.where(g[r], without * ce[r], without)
        unc = 1.0 - c[r]
        or_sum = float(unc[~g[r]].sum())
        res: F = q[r] + (1.0 - and_prod + np.where(g[r], or_sum, or_sum - unc + (1.0 - ce[r])))
        return res

    _exact_rows(out, np.flatnonzero(~safe), exact)
    res: F = out
    return res


def binary_tree_rows(b: Batch) -> F:
    c, q = b.conf, b.cost
    p, safe = _row_log_products(c)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = q - p[:, None] / c + 1.0

    def exact(r: int) -> F:
        _, without = product_excluding_each(c[r], np.ones(c.shape[1], dtype=bool))
        res: F = q[r] + (1.0 - without)
        return res

    _exact_rows(out, np.flatnonzero(~safe), exact)
    return out


def select_rows(selector: ModuleSelector, b: Batch, rows: I) -> I:
    """The selector's choice for each of ``rows`` (-1: none)."""
    sub = _Sub(b, rows)
    cand = ~sub.asked
    if isinstance(selector, NeverQuery):
        return np.full(rows.size, -1)
    if isinstance(selector, TopoQuery):
        return np.where(cand.any(axis=1), cand.argmax(axis=1), -1)
    if isinstance(selector, ConfidenceQuery):
        return earliest_min_rows(sub.conf, cand)
    if isinstance(selector, BruteForce):
        return earliest_min_rows(brute_force_rows(sub), cand)
    if isinstance(selector, BinaryTreeQuery):
        return earliest_min_rows(binary_tree_rows(sub), cand)
    if isinstance(selector, GraphQuery):
        auto = 1.0 - sub.conf
        query = selector.eps * sub.cost
        cheaper = query < auto - TIE_TOL
        first = np.where(cheaper.any(axis=1), cheaper.argmax(axis=1), -1)
        if not selector.forced:
            return first
        forced = earliest_min_rows(np.maximum(query - auto, 0.0), cand)
        earlier = (first >= 0) & (first < forced)
        return np.where(forced < 0, -1, np.where(earlier, first, forced))
    raise TypeError(f"no batched form for {type(selector).__name__}")


class _Sub(Batch):
    """Rows of a batch (copies; the batch's arrays stay the episode state)."""

    def __init__(self, b: Batch, rows: I) -> None:
        self.conf = b.conf[rows]
        self.cost = b.cost[rows]
        self.is_and = b.is_and[rows]
        self.asked = b.asked[rows]
        self.expert = b.expert[rows]


def reward_estimate_rows(b: Batch, rows: I) -> F:
    """r_hat per row, computed exactly as the scalar code does (only after answers)."""
    return np.array([reward_estimate(b.conf[r], b.is_and[r]) for r in rows.tolist()])


def ask_rows(alg: QueryingAlgorithm, b: Batch, rows: I, m: I, executions: I, round_q: I) -> B:
    """Does the algorithm ask about each row's candidate ``m`` (>= 0) now?"""
    if isinstance(alg, ExecuteFirst):
        first: B = (executions > 0) & (round_q == 0)
        return first
    if isinstance(alg, QueryThenExecute):
        one: B = round_q == 0
        return one
    if isinstance(alg, QueryUntilConfidentWorkloadAware):
        gain = b.expert[rows, m] - b.conf[rows, m]
        out: B = gain >= alg.lam * b.cost[rows, m] - TIE_TOL
        return out
    if isinstance(alg, QueryUntilConfident | QueryForAll):
        return np.ones(rows.size, dtype=bool)
    raise TypeError(f"no batched form for {type(alg).__name__}")


def stop_rows(alg: QueryingAlgorithm, b: Batch, rows: I) -> B:
    """After an answer: stop querying and execute?"""
    if isinstance(alg, QueryUntilConfident):
        out: B = reward_estimate_rows(b, rows) > alg.tau
        return out
    return np.zeros(rows.size, dtype=bool)


_BATCHED_SELECTORS = (
    NeverQuery,
    TopoQuery,
    ConfidenceQuery,
    BruteForce,
    BinaryTreeQuery,
    GraphQuery,
)
_BATCHED_ALGORITHMS = (
    ExecuteFirst,
    QueryThenExecute,
    QueryUntilConfident,
    QueryUntilConfidentWorkloadAware,
    QueryForAll,
)


def supports(selector: ModuleSelector, algorithm: QueryingAlgorithm) -> bool:
    """Whether this pair has a batched form (the exact built-in classes)."""
    return type(selector) in _BATCHED_SELECTORS and type(algorithm) in _BATCHED_ALGORITHMS


SELECT, EXECUTE, DONE = 0, 1, 2


def run_batch(
    trials: Sequence[LogicTrial],
    selector: ModuleSelector,
    algorithm: QueryingAlgorithm,
    horizon: int,
) -> list[Outcome]:
    """Play every trial with one method in lockstep; one Outcome per trial (Computation
    Time NaN: see the module's docstring)."""
    n_trials = len(trials)
    if n_trials == 0:
        return []
    b = Batch(trials)
    eps = [LogicEpisode(lt) for lt in trials]
    for r, ep in enumerate(eps):  # the episodes' state is the batch's rows
        ep.conf = b.conf[r]
        ep.asked = b.asked[r]
    last = np.array([ep.out[-1] is True for ep in eps])
    t = np.zeros(n_trials, dtype=np.int64)
    phase = np.full(n_trials, SELECT)
    executions = np.zeros(n_trials, dtype=np.int64)
    round_q = np.zeros(n_trials, dtype=np.int64)
    queries = np.zeros(n_trials, dtype=np.int64)
    failed = np.zeros(n_trials, dtype=np.int64)
    qcost = [0.0] * n_trials
    success = np.zeros(n_trials, dtype=bool)

    def execute(rows: I) -> None:
        ok = last[rows]
        t[rows] += 1
        executions[rows] += 1
        success[rows[ok]] = True
        phase[rows[ok]] = DONE
        bad = rows[~ok]
        failed[bad] += 1
        round_q[bad] = 0
        phase[bad] = SELECT

    while True:
        live = phase != DONE
        out_of_time = live & (t >= horizon)
        phase[out_of_time] = DONE
        live &= ~out_of_time
        if not live.any():
            break
        to_execute = np.flatnonzero(live & (phase == EXECUTE))
        rows = np.flatnonzero(live & (phase == SELECT))
        if rows.size:
            m = select_rows(selector, b, rows)
            has = m >= 0
            go = np.zeros(rows.size, dtype=bool)
            if has.any():
                go[has] = ask_rows(
                    algorithm, b, rows[has], m[has], executions[rows[has]], round_q[rows[has]]
                )
            q_rows, q_mods = rows[go], m[go]
            for r, mod in zip(q_rows.tolist(), q_mods.tolist(), strict=True):
                ep = eps[r]
                ep.t = int(t[r])
                cost = float(b.cost[r, mod])
                ep.query(mod, cost, 0.0)
                qcost[r] += cost
                last[r] = ep.out[-1] is True
            if q_rows.size:
                t[q_rows] += 1
                queries[q_rows] += 1
                round_q[q_rows] += 1
                stop = stop_rows(algorithm, b, q_rows)
                phase[q_rows] = np.where(stop, EXECUTE, SELECT)
            to_execute = np.concatenate([to_execute, rows[~go]])
        if to_execute.size:
            still = to_execute[t[to_execute] < horizon]
            phase[to_execute[t[to_execute] >= horizon]] = DONE
            if still.size:
                execute(still)
    return [
        Outcome(
            success=bool(success[r]),
            reason=EndReason.SUCCESS if success[r] else EndReason.HORIZON,
            queries=int(queries[r]),
            executions=int(executions[r]),
            failed_attempts=int(failed[r]),
            query_cost=qcost[r],
            computation_time_s=math.nan,
            timesteps=int(t[r]),
        )
        for r in range(n_trials)
    ]
