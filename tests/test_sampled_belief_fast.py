"""The fast paths of the sampled belief give the numbers of the straightforward code.

Each fast path (the Metropolis step on packed rows, the bin lookup, the flattened
log-likelihood, the batched value of asking, the popcount frequencies) is checked
against a kept straightforward version on random states of played worlds: particles,
log-likelihoods, random draws and probabilities must be equal, bit for bit -- the
point of these paths is that every number stays the same, so the comparisons are exact.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pytest
from evidence_players import play

from modularhil.belief import ExactBelief, SampledBelief
from modularhil.belief.evidence import (
    Answered,
    EvidenceLog,
    Executed,
    FloatArray,
    PackedBelief,
    PackedWorld,
    _without_answers_below,
    bool_to_rows,
    row_to_bool,
    rows_to_bool,
)
from modularhil.belief.sampled import bins, row_popcounts
from modularhil.sim.generator import WorldSetting, sample_trial

# ---- the straightforward versions ---------------------------------------------------


def slow_loglik(
    world: PackedWorld, notz: Sequence[int], full: int, width: int, log: EvidenceLog
) -> FloatArray:
    """Item by item: each item's value and consistent bits, the OR of the inconsistent."""
    bad = 0
    agrees: list[int] = []
    gain: list[float] = []
    base = 0.0
    out = [0] * world.n
    for item, count, step in zip(log.items, log.counts, log.steps, strict=True):
        ok, agree = world.item_bits(item, world.value(item, step, out, notz, full), notz, full)
        bad |= ~ok & full
        if agree is not None and isinstance(item, Answered):
            m = item.module
            agrees.append(agree)
            gain.append(count * (world._log_c[m] - world._log_1mc[m]))
            base += count * world._log_1mc[m]
    total = np.full(width, base)
    if agrees:
        total += np.asarray(gain) @ rows_to_bool(agrees, width)
    out_ll: FloatArray = np.where(row_to_bool(bad, width), -np.inf, total)
    return out_ll


def slow_move(b: SampledBelief) -> None:
    """The Metropolis step on the boolean particle matrix, one draw after another."""
    nf = int(b.free.size)
    if nf == 0 or not len(b._log):
        return
    p = b.particles
    cols = np.arange(p)
    q = np.full(nf, 1.0 / nf)
    f = b._z[b.free].astype(np.float64) @ b._weights()
    spread = f * (1.0 - f)
    if spread.sum() > 0.0:
        q = 0.5 * q + 0.5 * spread / spread.sum()
    cdf = np.cumsum(q)
    cdf[-1] = 1.0
    j = b.free[np.minimum(np.searchsorted(cdf, b._rng.random(p), side="right"), nf - 1)]
    was = b._z[j, cols]
    z_new = b._z.copy()
    z_new[j, cols] = ~was
    full = b._full
    notz_new = [~r & full for r in bool_to_rows(z_new)]
    ll_new = slow_loglik(b.world, notz_new, full, p, b._log)
    log_prior = np.where(was, -b._log_odds[j], b._log_odds[j])
    a = np.full(p, -np.inf)
    fin = np.isfinite(ll_new)
    a[fin] = ll_new[fin] - b._ll[fin] + log_prior[fin]
    accept = b._rng.random(p) < np.exp(np.minimum(a, 0.0))
    b.proposed += p
    b.accepted += int(accept.sum())
    if accept.any():
        b._set_faults(np.where(accept, z_new, b._z))
        b._ll = np.where(accept, ll_new, b._ll)


def slow_success_if_asked(b: PackedBelief, module: int, cache: Mapping[int, bool]) -> float:
    """A forward pass over every module per answer sense."""
    c = _without_answers_below(b.world.graph, cache, module)
    c.pop(module, None)
    w = b._weights()
    ce = float(b.world.expert[module])

    def success(row_i: int) -> float:
        notz = list(b._notz)
        notz[module] = row_i
        leaf = b.world.forward(notz, b._full, c)[b.world.leaf]
        if leaf == 0 or leaf == b._full:
            return 1.0 if leaf else 0.0
        return float(w[row_to_bool(leaf, b._width)].sum())

    fixed = success(b._full)
    return fixed if ce >= 1.0 else ce * fixed + (1.0 - ce) * success(0)


# ---- worlds -------------------------------------------------------------------------


def played(structure: str, n_total: int, expert: float, k: int, steps: int) -> tuple:
    setting = WorldSetting(n_total, structure, 0.8, 0.3, 3, 0.32, 0.0, expert)
    trial = sample_trial(setting, 7, k)
    rng = np.random.default_rng(100 + k)
    return trial, play(trial, rng, steps, deep=k % 2 == 1, depth=0.3)


CASES = [
    ("all-and", 30, 1.0, 0, 2048),
    ("all-and", 30, 0.8, 1, 1000),
    ("and-then-or", 25, 0.8, 2, 512),
    ("or-then-and", 25, 1.0, 3, 300),
    ("all-or", 20, 0.8, 4, 256),
]


def same_state(a: SampledBelief, b: SampledBelief) -> None:
    np.testing.assert_array_equal(a.packed, b.packed)
    np.testing.assert_array_equal(a._ll, b._ll)
    np.testing.assert_array_equal(a._logw, b._logw)
    assert a._rng.bit_generator.state == b._rng.bit_generator.state
    assert (a.proposed, a.accepted) == (b.proposed, b.accepted)


# ---- tests --------------------------------------------------------------------------


@pytest.mark.parametrize(("structure", "n_total", "expert", "k", "particles"), CASES)
def test_the_packed_move_is_the_straightforward_move(structure, n_total, expert, k, particles):
    """After every update, two beliefs in the same state take several Metropolis steps,
    one fast and one straightforward: same particles, draws and log-likelihoods (on equal
    weights, as after a resampling, and on uneven ones)."""
    trial, items = played(structure, n_total, expert, k, 2 * n_total)
    fast = SampledBelief(trial.graph, particles=particles, seed=k)
    slow = SampledBelief(trial.graph, particles=particles, seed=k)
    for item in items[: n_total + 5]:
        fast.update(item)
        slow.update(item)
        same_state(fast, slow)
        for _ in range(3):
            fast._move()
            slow_move(slow)
            same_state(fast, slow)
    assert fast.accepted > 0  # the steps moved particles: the comparison is not vacuous


@pytest.mark.parametrize(("structure", "n_total", "expert", "k", "particles"), CASES)
def test_the_flattened_loglik_is_the_item_by_item_one(structure, n_total, expert, k, particles):
    """On random vectors, with sure, always-wrong and noisy experts mixed (so blocked
    cones, clauses and noise terms all occur), after every item."""
    trial, items = played(structure, n_total, expert, k, 2 * n_total)
    g = trial.graph
    rng = np.random.default_rng(k)
    n = len(g.order)
    ce = rng.choice([1.0, 0.0, 0.8, 0.6], size=n)
    world = PackedWorld(g, expert=ce)
    log = EvidenceLog(world)
    full = (1 << particles) - 1
    impossible = 0
    for item in items:
        log.add(item)
        z = rng.random((n, particles)) < rng.uniform(0.0, 0.3)
        notz = [~r & full for r in bool_to_rows(z)]
        fast = world.loglik(notz, full, particles, log)
        np.testing.assert_array_equal(fast, slow_loglik(world, notz, full, particles, log))
        impossible += int(np.isinf(fast).all())
    assert impossible < len(items)  # some vectors stay possible: the test is not vacuous


@pytest.mark.parametrize(("structure", "n_total", "expert", "k", "particles"), CASES)
def test_success_if_asked_many_is_one_forward_pass_per_module(
    structure, n_total, expert, k, particles
):
    """Under the current answers and under a random one, for the sampled and exact
    beliefs (the exact one on a world with few uncertain modules)."""
    trial, items = played(structure, n_total, expert, k, n_total)
    g = trial.graph
    n = len(g.order)
    rng = np.random.default_rng(k)
    sampled = SampledBelief(g, particles=particles, seed=k)
    prior = np.where(np.arange(n) % 3 == 0, g.prior_confidence, 1.0)  # about n/3 uncertain
    exact = ExactBelief(g, prior=prior)
    for belief in (sampled, exact):
        for item in items:
            try:
                belief.update(item)
            except ValueError:  # the exact world rules this item out; skip it
                continue
            modules = np.arange(n)
            caches = [
                belief.current_cache,
                {
                    int(m): bool(rng.random() < 0.7)
                    for m in rng.choice(n, size=n // 4, replace=False)
                },
            ]
            for cache in caches:
                got = belief.success_if_asked_many(modules, cache)
                want = [slow_success_if_asked(belief, int(m), cache) for m in modules]
                np.testing.assert_array_equal(got, want)
            assert belief.success_if_asked(n // 2) == slow_success_if_asked(
                belief, n // 2, belief.current_cache
            )


def test_bins_is_searchsorted():
    """Random and adversarial keys: on cdf values, on cell boundaries, at 0."""
    rng = np.random.default_rng(0)
    for t in range(400):
        nf = int(rng.integers(1, 150))
        q = rng.random(nf) ** rng.uniform(1, 6) + 1e-9
        cdf = np.cumsum(q / q.sum())
        if t % 4 == 0:  # cdf values exactly on cell boundaries
            cdf = np.maximum.accumulate(np.round(cdf * 64) / 64)
        cdf[-1] = 1.0
        u = rng.random(int(rng.integers(1, 3000)))
        u[: min(u.size, 10)] = cdf[rng.integers(0, nf, min(u.size, 10))] % 1.0
        u[-1] = 0.0
        want = np.minimum(np.searchsorted(cdf, u, side="right"), nf - 1)
        np.testing.assert_array_equal(bins(cdf, u), want)


@pytest.mark.parametrize("rejuvenate", [True, False])
def test_frequencies_are_the_weighted_sums(rejuvenate):
    """Uniform weights (popcounts) and uneven ones (the matrix product, in the memory
    order the straightforward code had: column-major right after a resampling, which
    without moves lasts until the next one), after every update of a played stream."""
    trial, items = played("and-then-or", 40, 0.8, 2, 80)
    b = SampledBelief(trial.graph, particles=1024, seed=1, rejuvenate=rejuvenate)
    kinds = set()
    for item in items:
        b.update(item)
        order = "F" if b._fortran else "C"
        want = np.clip(b._z.astype(np.float64, order=order) @ b._weights(), 0.0, 1.0)
        np.testing.assert_array_equal(b.fault_probability(), want)
        kinds.add(b._uniform())
        bits = np.packbits(~b._z, axis=1, bitorder="little")
        np.testing.assert_array_equal(row_popcounts(bits), [r.bit_count() for r in b._notz])
    assert kinds == {True, False}


def test_the_particle_forms_agree():
    """Rows, packed bytes and the boolean matrix are rebuilt from one another exactly."""
    trial, items = played("and-then-or", 25, 1.0, 2, 40)
    b = SampledBelief(trial.graph, particles=300, seed=2)
    for item in items:
        b.update(item)
        z = b._z.copy()
        rows = list(b._notz)
        b._set_rows(rows)
        np.testing.assert_array_equal(b._z, z)
        b._set_bytes(np.packbits(~z, axis=1, bitorder="little"))
        assert b._notz == rows
        assert all(0 <= r <= b._full for r in rows)
    # read-only weights: a caller cannot change the belief through them
    with pytest.raises(ValueError):
        b._weights()[0] = 1.0


def test_execution_steps_are_memoised_by_cache():
    """The memoised steps: the same cache gives the same (immutable) step."""
    trial, _ = played("all-and", 20, 1.0, 0, 1)
    world = PackedWorld(trial.graph)
    a = world.compile(Executed(False, {3: True}))
    assert world.compile(Executed(True, {3: True})) is a
    assert world.leaf_step({3: True}) is a
    assert world.compile(Executed(False, {3: False})) is not a
