"""Approximate posterior over fault vectors with weighted particles (large graphs).

Sequential importance resampling: particles are fault vectors drawn from the prior;
each evidence item multiplies their weights by its likelihood; when the effective
sample size (ESS) falls below ``ess_threshold`` times the particle count they are
resampled (systematic) and rejuvenated by Metropolis steps -- ``moves`` per halving
of the ESS, at most ``max_moves`` -- each proposing to flip one uncertain module per
particle and accepting against the likelihood of *all* evidence so far, so the
population keeps its diversity after hard evidence (a failed execution or a
noise-free answer zeroes many particles). With 2 instead of 4 moves per halving, the
worst marginal error against the exact posterior over 500 small played worlds rose
from 0.035 to 0.061 (4096 particles).

When an item zeroes every particle (the consistent fault vectors were too rare to be
drawn), the population is repaired: particles of the previous posterior are pushed
into the consistent set by monotone repairs (the world is monotone: removing faults
can only turn outputs True, adding faults only False) -- a constraint that needs a
True value clears the faults upstream of it, one that needs False adds one fault
upstream -- and then moved by Metropolis steps, which leave the posterior invariant.

Fault vectors are bit rows (one row per module, one bit per particle; see
:mod:`modularhil.belief.evidence`), so every gate is one integer ``&``/``|`` per
parent over all particles. The same seed gives the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from modularhil.belief.evidence import (
    BoolArray,
    Evidence,
    EvidenceLog,
    FloatArray,
    InconsistentEvidenceError,
    PackedBelief,
    PackedWorld,
    bool_to_rows,
    row_to_bool,
    rows_to_words,
)
from modularhil.graph import ModuleGraph


class SampledBelief(PackedBelief):
    """P(fault vector | evidence) approximated by ``particles`` weighted fault vectors.

    ``prior`` and ``expert``: prior and expert confidences per module (topological
    order), default the graph's. ``rejuvenate``: run the Metropolis moves after each
    resampling and after a repair (a collapse is repaired either way). ``seed`` fixes
    every random draw. ``resamples``, ``collapses``, ``proposed`` and ``accepted``
    count what happened since the last :meth:`reset`.
    """

    def __init__(
        self,
        graph: ModuleGraph,
        prior: npt.ArrayLike | None = None,
        expert: npt.ArrayLike | None = None,
        particles: int = 2048,
        seed: int = 0,
        rejuvenate: bool = True,
        moves: int = 4,
        ess_threshold: float = 0.5,
        max_moves: int = 20,
        repair_rounds: int = 30,
        repair_moves: int = 10,
    ) -> None:
        if isinstance(particles, bool) or not isinstance(particles, int) or particles < 1:
            raise ValueError(f"particles must be a positive integer, got {particles!r}")
        if not 0.0 <= ess_threshold <= 1.0:
            raise ValueError(f"ess_threshold must be in [0, 1], got {ess_threshold!r}")
        if min(moves, max_moves, repair_rounds, repair_moves) < 0:
            raise ValueError("moves, max_moves, repair_rounds and repair_moves must be >= 0")
        self.world = PackedWorld(graph, prior, expert)
        self.particles = particles
        self.seed = seed
        self.rejuvenate = rejuvenate
        self.moves = moves
        self.max_moves = max_moves
        self.ess_threshold = ess_threshold
        self.repair_rounds = repair_rounds
        self.repair_moves = repair_moves
        fp = self.world.fault_prior
        self.free = np.flatnonzero((fp > 0.0) & (fp < 1.0))
        self._width = particles
        self._full = (1 << particles) - 1
        odds = np.zeros(self.world.n)
        pf = fp[self.free]
        odds[self.free] = np.log(pf) - np.log1p(-pf)
        self._log_odds: FloatArray = odds  # log p/(1-p): log prior ratio of adding a fault
        self.reset()

    # ---- state -----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all evidence: fresh particles from the prior (same seed, same particles)."""
        self._rng = np.random.default_rng(self.seed)
        n, p = self.world.n, self.particles
        fp = self.world.fault_prior
        z = np.zeros((n, p), dtype=bool)
        z[fp >= 1.0] = True
        if self.free.size:
            z[self.free] = self._rng.random((self.free.size, p)) < fp[self.free, None]
        self._set_faults(z)
        self._logw: FloatArray = np.zeros(p)  # log weights, maximum kept at 0
        self._wsum = float(p)  # sum of exp(log weights)
        self._ll: FloatArray = np.zeros(p)  # log-likelihood of all evidence, per particle
        self._log = EvidenceLog(self.world)
        self._evidence: list[Evidence] = []
        self._log_evidence = 0.0
        self.resamples = 0
        self.collapses = 0
        self.proposed = 0
        self.accepted = 0

    def _set_faults(self, z: BoolArray) -> None:
        self._z = z
        rows = bool_to_rows(z)
        full = self._full
        self._notz = [~r & full for r in rows]
        self._rows = rows

    @property
    def packed(self) -> npt.NDArray[np.uint64]:
        """The particles' fault bits: row i, bit p set iff particle p has module i faulty."""
        return rows_to_words(self._rows, self.particles)

    def _weights(self) -> FloatArray:
        w = np.exp(self._logw)
        w /= w.sum()
        return w

    def effective_sample_size(self) -> float:
        """(sum w)^2 / sum w^2 of the current weights."""
        w = np.exp(self._logw)
        return float(w.sum() ** 2 / (w @ w))

    # ---- updates ---------------------------------------------------------------------
    def update(self, item: Evidence) -> None:
        """Condition on one more evidence item.

        Raises :class:`InconsistentEvidenceError` (and keeps the belief as it was) if no
        fault vector consistent with all the evidence can be found.
        """
        w = self.world
        w.check(item)
        log = self._log.copy()
        step = log.add(item)
        value = w.value(item, step, [0] * w.n, self._notz, self._full)
        ok, agree = w.item_bits(item, value, self._notz, self._full)
        if agree is None and ok == self._full:  # every particle agrees: weights unchanged
            self._log = log
            self._evidence.append(item)
            return
        ll_item = w.item_loglik(item, ok, agree, self.particles)
        new = self._logw + ll_item
        top = float(new.max())
        if top == -math.inf:
            self._repair(log, item)  # raises before changing anything if it fails
            self.collapses += 1
            self._log_evidence += math.log(0.5 / self.particles)
            self._evidence.append(item)
            return
        wv = np.exp(new - top)
        total = float(wv.sum())
        # the weights' maximum is kept at 0, so their sum is self._wsum
        self._log_evidence += math.log(total / self._wsum) + top
        self._logw = new - top
        self._wsum = total
        self._ll = self._ll + ll_item
        self._log = log
        self._evidence.append(item)
        ess = total * total / float(wv @ wv)
        if ess < self.ess_threshold * self.particles:
            self._resample()
            if self.rejuvenate:
                # about ESS distinct particles survive: the harder the evidence, the more
                # moves it takes to spread them again (moves per halving of the ESS)
                halvings = max(1, math.ceil(math.log2(self.particles / ess)))
                for _ in range(min(self.max_moves, self.moves * halvings)):
                    self._move()

    def _resample(self) -> None:
        """Systematic resampling to equal weights."""
        p = self.particles
        w = self._weights()
        c = np.cumsum(w)
        c[-1] = 1.0
        u = (self._rng.random() + np.arange(p)) / p
        idx = np.minimum(np.searchsorted(c, u, side="right"), p - 1)
        self._set_faults(self._z[:, idx])
        self._ll = self._ll[idx]
        self._logw = np.zeros(p)
        self._wsum = float(p)
        self.resamples += 1

    def _move(self) -> None:
        """One Metropolis step: each particle proposes flipping one uncertain module;
        accepted with the prior ratio times the likelihood ratio of all evidence.

        The module is drawn from one distribution for all particles (so the proposal is
        symmetric): half uniform, half in proportion to the population's spread
        p(1 - p) per module, so moves go where the posterior is uncertain.
        """
        nf = int(self.free.size)
        if nf == 0 or not len(self._log):
            return
        p = self.particles
        cols = np.arange(p)
        q = np.full(nf, 1.0 / nf)
        f = self._z[self.free].astype(np.float64) @ self._weights()
        spread = f * (1.0 - f)
        if spread.sum() > 0.0:
            q = 0.5 * q + 0.5 * spread / spread.sum()
        cdf = np.cumsum(q)
        cdf[-1] = 1.0
        j = self.free[np.minimum(np.searchsorted(cdf, self._rng.random(p), side="right"), nf - 1)]
        was = self._z[j, cols]
        z_new = self._z.copy()
        z_new[j, cols] = ~was
        full = self._full
        notz_new = [~r & full for r in bool_to_rows(z_new)]
        ll_new = self.world.loglik(notz_new, full, p, self._log)
        log_prior = np.where(was, -self._log_odds[j], self._log_odds[j])
        a = np.full(p, -np.inf)
        fin = np.isfinite(ll_new)
        a[fin] = ll_new[fin] - self._ll[fin] + log_prior[fin]
        accept = self._rng.random(p) < np.exp(np.minimum(a, 0.0))
        self.proposed += p
        self.accepted += int(accept.sum())
        if accept.any():
            self._set_faults(np.where(accept, z_new, self._z))
            self._ll = np.where(accept, ll_new, self._ll)

    def _repair(self, log: EvidenceLog, item: Evidence) -> None:
        """Push the previous posterior's particles into the set consistent with the
        evidence in ``log`` by monotone repairs, then equalise weights and move them."""
        w = self.world
        p = self.particles
        fp = w.fault_prior
        saved = (self._z, self._ll, self._logw, self._wsum)
        self._resample()
        self.resamples -= 1
        z = self._z.copy()
        full = self._full
        for _ in range(self.repair_rounds):
            notz = [~r & full for r in bool_to_rows(z)]
            found = w.violations(notz, full, log)
            if not found:
                break
            for k in self._rng.permutation(len(found)):
                it, con, bad = found[int(k)]
                badb = row_to_bool(bad, p)
                sup = w.support(con, it.cache)
                if con.value:  # needs True: clear the faults that can block it
                    clear = np.array([s for s in sup if fp[s] < 1.0], dtype=np.intp)
                    if clear.size:
                        z[np.ix_(clear, np.flatnonzero(badb))] = False
                else:  # needs False: add one fault upstream
                    cand = np.array([s for s in sup if fp[s] > 0.0], dtype=np.intp)
                    if cand.size:
                        ps = np.flatnonzero(badb)
                        z[cand[self._rng.integers(cand.size, size=ps.size)], ps] = True
        notz = [~r & full for r in bool_to_rows(z)]
        ll = w.loglik(notz, full, p, log)
        good = np.isfinite(ll)
        if not good.any():
            self._set_faults(saved[0])
            self._ll, self._logw, self._wsum = saved[1], saved[2], saved[3]
            raise InconsistentEvidenceError(
                f"evidence item {len(self._evidence)} ({item!r}): no fault vector consistent "
                f"with the evidence was found (tried {self.repair_rounds} repair rounds); "
                "the evidence is most likely inconsistent with the world model"
            )
        self._set_faults(z)
        self._ll = ll
        self._logw = np.where(good, 0.0, -np.inf)
        self._log = log
        self._resample()
        self.resamples -= 1
        if self.rejuvenate:
            for _ in range(self.repair_moves):
                self._move()

    # ---- queries ---------------------------------------------------------------------
    def fault_probability(self) -> FloatArray:
        """Posterior P(module i faulty | evidence) (weighted particle frequencies)."""
        return np.clip(self._z.astype(np.float64) @ self._weights(), 0.0, 1.0)

    def evidence_probability(self) -> float:
        """The particle estimate of P(evidence so far): the product of each step's mean
        weighted likelihood. After a repair (``collapses`` > 0) that step's factor is
        only known to be below 1 / particles and is set to 0.5 / particles."""
        return math.exp(self._log_evidence)
