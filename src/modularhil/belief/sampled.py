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
parent over all particles; a Metropolis step flips and accepts on the rows too (one
flip row per module), and the boolean particle matrix is only rebuilt when a
resampling or a repair needs it. Moves run right after a resampling, when the weights
are equal, so the population's fault frequencies are popcounts (exact: with a power
of two particles the weighted sum is exactly the popcount over the particle count). The
same seed gives the same numbers.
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

U8Array = npt.NDArray[np.uint8]
IntArray = npt.NDArray[np.intp]

_POP8 = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)
_CELLS = 1024  # a power of two: u * _CELLS and cdf * _CELLS are exact


def row_popcounts(a: U8Array) -> IntArray:
    """Set bits of every row of a byte matrix (numpy's ufunc where it has one, numpy >=
    2, on 64-bit words when the rows allow)."""
    count = getattr(np, "bitwise_count", None)
    if count is None:
        table: IntArray = _POP8[a].sum(axis=1, dtype=np.intp)
        return table
    if a.shape[1] % 8 == 0 and a.flags.c_contiguous:
        a = a.view(np.uint64)
    out: IntArray = count(a).sum(axis=1, dtype=np.intp)
    return out


def bins(cdf: FloatArray, u: FloatArray) -> IntArray:
    """``min(searchsorted(cdf, u, side="right"), len(cdf) - 1)`` for a sorted ``cdf`` in
    [0, 1] and ``u`` in [0, 1), the same integers, faster (a binary search per random
    key is slow): split [0, 1) into equal cells; a cell that no ``cdf`` value falls
    strictly inside gives every ``u`` in it the same bin, the count of ``cdf`` values
    at or below the cell's start; only the ``u`` in the other cells are searched."""
    s = cdf * _CELLS
    floor = np.floor(s)
    table = np.cumsum(np.bincount(np.ceil(s).astype(np.intp), minlength=_CELLS))
    table[floor[floor != s].astype(np.intp)] = -1  # cells with a cdf value inside
    k = table[(u * _CELLS).astype(np.intp)]
    split = np.flatnonzero(k < 0)
    if split.size:
        k[split] = np.searchsorted(cdf, u[split], side="right")
    out: IntArray = np.minimum(k, cdf.size - 1)
    return out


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
        self._pow2 = particles & (particles - 1) == 0
        columns = np.arange(particles)
        self._byte = columns >> 3  # a particle's byte in a packed row, and its bit
        self._bit = (1 << (columns & 7)).astype(np.float64)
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
        self._set_logw(np.zeros(p))  # log weights, maximum kept at 0
        self._wsum = float(p)  # sum of exp(log weights)
        self._ll: FloatArray = np.zeros(p)  # log-likelihood of all evidence, per particle
        self._log = EvidenceLog(self.world)
        self._evidence: list[Evidence] = []
        self._log_evidence = 0.0
        self.resamples = 0
        self.collapses = 0
        self.proposed = 0
        self.accepted = 0

    # The particles are kept as notz bit rows (Python integers, what the gates read)
    # and/or as their packed bytes (what the Metropolis steps flip), each rebuilt from
    # the other when first needed; the boolean matrix is rebuilt the same way.
    def _set_faults(self, z: BoolArray, fortran: bool = False) -> None:
        self._set_bytes(np.packbits(~z, axis=1, bitorder="little"), z)
        self._fortran = fortran

    def _set_rows(self, notz: list[int]) -> None:
        self._rows: list[int] | None = notz
        self._bytes: U8Array | None = None
        self._changed(None)

    def _set_bytes(self, notz: U8Array, z: BoolArray | None = None) -> None:
        self._rows = None
        self._bytes = notz
        self._changed(z)

    def _changed(self, z: BoolArray | None) -> None:
        self._zmat = z
        self._zfloat: FloatArray | None = None
        self._fp: FloatArray | None = None
        # the float matrix's memory order for the weighted sums: the order the
        # particle matrix had in the straightforward form of this code (column-major
        # right after a resampling, else row-major), which the matrix-vector product's
        # rounding depends on; kept so that every number stays the same
        self._fortran = False

    @property
    def _notz(self) -> list[int]:
        """Row i: the particles with module i correct."""
        if self._rows is None:
            assert self._bytes is not None
            b, nb = self._bytes.tobytes(), self._bytes.shape[1]
            self._rows = [int.from_bytes(b[k : k + nb], "little") for k in range(0, len(b), nb)]
        return self._rows

    @_notz.setter
    def _notz(self, notz: list[int]) -> None:
        self._set_rows(notz)

    @property
    def _notz_bytes(self) -> U8Array:
        """The notz rows packed little-endian, one row of bytes per module."""
        if self._bytes is None:
            assert self._rows is not None
            nb = (self._width + 7) // 8
            buf = b"".join(r.to_bytes(nb, "little") for r in self._rows)
            self._bytes = np.frombuffer(buf, dtype=np.uint8).reshape(len(self._rows), nb)
        return self._bytes

    def _set_logw(self, logw: FloatArray) -> None:
        self._logw: FloatArray = logw
        self._wcache: FloatArray | None = None
        self._fp = None
        self._equal = not logw.any()

    @property
    def _z(self) -> BoolArray:
        """The particles as an (n, particles) boolean matrix: True where faulty."""
        if self._zmat is None:
            bits = np.unpackbits(~self._notz_bytes, axis=1, count=self._width, bitorder="little")
            self._zmat = bits.view(np.bool_)
        return self._zmat

    @property
    def packed(self) -> npt.NDArray[np.uint64]:
        """The particles' fault bits: row i, bit p set iff particle p has module i faulty."""
        full = self._full
        return rows_to_words([~r & full for r in self._notz], self.particles)

    def _weights(self) -> FloatArray:
        """The normalised weights (one read-only array per weight state)."""
        if self._wcache is None:
            w = np.exp(self._logw)
            w /= w.sum()
            w.flags.writeable = False
            self._wcache = w
        return self._wcache

    def _uniform(self) -> bool:
        return self._equal and self._pow2

    def _frequencies(self, modules: npt.NDArray[np.intp] | None = None) -> FloatArray:
        """Weighted fault frequencies of ``modules`` (default all): popcounts when the
        weights are uniform (:meth:`_uniform`, exactly the weighted sum), else the
        particle matrix times the weights."""
        if self._uniform():
            p = self.particles
            if self._rows is not None:
                rows = self._rows
                idx = range(len(rows)) if modules is None else modules.tolist()
                correct = np.array([rows[i].bit_count() for i in idx], dtype=np.float64)
            else:
                nb = self._notz_bytes
                if modules is not None and modules.size != nb.shape[0]:  # (sorted, unique)
                    nb = nb[modules]
                correct = row_popcounts(nb).astype(np.float64)
            return (p - correct) / p
        if modules is not None:
            sub: FloatArray = self._z[modules].astype(np.float64) @ self._weights()
            return sub
        if self._zfloat is None:
            self._zfloat = self._z.astype(np.float64, order="F" if self._fortran else "C")
        f: FloatArray = self._zfloat @ self._weights()
        return f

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
        self._set_logw(new - top)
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
        self._set_faults(np.take(self._z, idx, axis=1), fortran=True)
        self._ll = self._ll[idx]
        self._set_logw(np.zeros(p))
        self._wsum = float(p)
        self.resamples += 1

    def _move(self) -> None:
        """One Metropolis step: each particle proposes flipping one uncertain module;
        accepted with the prior ratio times the likelihood ratio of all evidence.

        The module is drawn from one distribution for all particles (so the proposal is
        symmetric): half uniform, half in proportion to the population's spread
        p(1 - p) per module, so moves go where the posterior is uncertain.

        On the packed rows: the particles proposing module i are the bits of its flip
        row, so the proposal is ``notz[i] ^ flip[i]`` and the new state
        ``notz[i] ^ (flip[i] & accepted)``.
        """
        nf = int(self.free.size)
        if nf == 0 or not len(self._log):
            return
        p = self.particles
        q = np.full(nf, 1.0 / nf)
        f = self._frequencies(self.free)
        spread = f * (1.0 - f)
        total = spread.sum()
        if total > 0.0:
            q = 0.5 * q + 0.5 * spread / total
        cdf = np.cumsum(q)
        cdf[-1] = 1.0
        k = bins(cdf, self._rng.random(p))
        now = self._notz_bytes
        nb = now.shape[1]
        # flip row of module i: the bits of the particles proposing it; a particle's bit
        # is one of 8 in its byte, so summing them sets them (exact in float64)
        flips = (
            np.bincount(k * nb + self._byte, weights=self._bit, minlength=nf * nb)
            .astype(np.uint8)
            .reshape(nf, nb)
        )
        every = nf == now.shape[0]  # every module uncertain: no row gathers
        free_now = now if every else now[self.free]
        if every:
            proposed = free_now ^ flips
        else:
            proposed = now.copy()
            proposed[self.free] = free_now ^ flips
        # the particles whose proposed module is faulty now
        was = np.unpackbits(
            np.bitwise_or.reduce(flips & ~free_now, axis=0), count=p, bitorder="little"
        ).view(np.bool_)
        # the proposal as rows, only those the likelihood reads
        buf = proposed.tobytes()
        rows = [0] * self.world.n
        for i in self.world.replay(self._log).reads:
            rows[i] = int.from_bytes(buf[i * nb : (i + 1) * nb], "little")
        ll_new = self.world.loglik(rows, self._full, p, self._log)
        lo = self._log_odds[self.free[k]]
        log_prior = np.where(was, -lo, lo)
        # a proposal of likelihood 0 gets -inf, never accepted (nan if the particle's own
        # likelihood is 0 too, rejected all the same; after a resampling there are none)
        with np.errstate(invalid="ignore"):
            a = ll_new - self._ll + log_prior
        accept = self._rng.random(p) < np.exp(np.minimum(a, 0.0))
        self.proposed += p
        n_acc = int(np.count_nonzero(accept))
        self.accepted += n_acc
        if n_acc == p:
            self._set_bytes(proposed)
            self._ll = ll_new
        elif n_acc:
            moved = flips & np.packbits(accept, bitorder="little")[None, :]
            if every:
                new = free_now ^ moved
            else:
                new = now.copy()
                new[self.free] = free_now ^ moved
            self._set_bytes(new)
            self._ll = np.where(accept, ll_new, self._ll)

    def _repair(self, log: EvidenceLog, item: Evidence) -> None:
        """Push the previous posterior's particles into the set consistent with the
        evidence in ``log`` by monotone repairs, then equalise weights and move them."""
        w = self.world
        p = self.particles
        fp = w.fault_prior
        saved = (self._notz, self._ll, self._logw, self._wsum, self._fortran)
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
            self._set_rows(saved[0])
            self._ll, self._wsum, self._fortran = saved[1], saved[3], saved[4]
            self._set_logw(saved[2])
            raise InconsistentEvidenceError(
                f"evidence item {len(self._evidence)} ({item!r}): no fault vector consistent "
                f"with the evidence was found (tried {self.repair_rounds} repair rounds); "
                "the evidence is most likely inconsistent with the world model"
            )
        self._set_faults(z)
        self._ll = ll
        self._set_logw(np.where(good, 0.0, -np.inf))
        self._log = log
        self._resample()
        self.resamples -= 1
        if self.rejuvenate:
            for _ in range(self.repair_moves):
                self._move()

    # ---- queries ---------------------------------------------------------------------
    def fault_probability(self) -> FloatArray:
        """Posterior P(module i faulty | evidence) (weighted particle frequencies)."""
        if self._fp is None:
            self._fp = np.clip(self._frequencies(), 0.0, 1.0)
        return self._fp.copy()

    def evidence_probability(self) -> float:
        """The particle estimate of P(evidence so far): the product of each step's mean
        weighted likelihood. After a repair (``collapses`` > 0) that step's factor is
        only known to be below 1 / particles and is set to 0.5 / particles."""
        return math.exp(self._log_evidence)
