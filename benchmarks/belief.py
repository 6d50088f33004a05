"""Per-update time of the fault beliefs (issue 7: under 1 ms at N = 100, sampling path).

    .venv/bin/python benchmarks/belief.py [--trials 6] [--particles 2048] [--sample 6]

For every N (counting the state: docs/semantics.md#state-source) this plays ``--trials`` synthetic
episodes (``--structure``, default all-AND; confidences (0.8, 0.3), 3 low modules, c_expert 1.0 for half the
trials and 0.8 for the rest; 2N steps, each a query with probability 0.6 -- half the
trials biased to late modules, whose answers constrain whole upstream cones -- or an
execution) and times every ``update`` of :class:`SampledBelief` (``--particles``) and,
for N <= 14, of :class:`ExactBelief`. Every update is timed, the resampling and
rejuvenation ones included: the median and the p90 are over all updates, and the
share of updates that resampled (and so ran Metropolis moves over all evidence) is
shown. The straightforward per-particle Python loop (the same algorithm: per-particle
forward pass, reweighting, resampling, per-particle Metropolis moves over all
evidence) is timed in the same run on the first ``--sample`` updates of the first
trial, and compared with the sampled belief on the same updates.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Keep this folder off the path: it holds selectors.py, which would shadow the standard
# library's ``selectors`` module.
sys.path[0] = str(ROOT / "src")
sys.path.insert(1, str(ROOT / "tests"))  # the shared evidence player

import numpy as np  # noqa: E402
from evidence_players import play  # noqa: E402

from modularhil.belief import Answered, ExactBelief, Executed, SampledBelief  # noqa: E402
from modularhil.graph import ModuleGraph  # noqa: E402
from modularhil.sim.generator import WorldSetting, sample_trial  # noqa: E402

SIZES = (10, 14, 25, 50, 100)
EXACT_MAX_N = 14
TARGET_MS, TARGET_N = 1.0, 100


class LoopBelief:
    """The straightforward reference: one Python list of booleans per particle, every
    gate evaluated per particle, the same resampling and Metropolis moves."""

    def __init__(self, graph: ModuleGraph, particles: int, seed: int, moves: int = 4) -> None:
        self.g = graph
        self.n = len(graph.order)
        self.parents = [graph.parent_indices(i) for i in range(self.n)]
        self.is_and = graph.is_and.tolist()
        self.state = [graph.takes_state(i) for i in range(self.n)]
        self.fp = (1.0 - graph.prior_confidence).tolist()
        self.ce = graph.expert_confidences.tolist()
        self.rng = np.random.default_rng(seed)
        self.moves = moves
        self.z = [[bool(self.rng.random() < f) for f in self.fp] for _ in range(particles)]
        self.logw = [0.0] * particles
        self.ll = [0.0] * particles
        self.items: list[Answered | Executed] = []

    def outputs(self, z: list[bool], cache: dict[int, bool]) -> list[bool]:
        out = [False] * self.n
        for i in range(self.n):
            if i in cache:
                out[i] = cache[i]
                continue
            if self.is_and[i]:
                v = all(out[p] for p in self.parents[i])
            else:
                v = self.state[i] or any(out[p] for p in self.parents[i])
            out[i] = v and not z[i]
        return out

    def loglik(self, z: list[bool], item: Answered | Executed) -> float:
        out = self.outputs(z, dict(item.cache))
        if isinstance(item, Executed):
            return 0.0 if out[-1] == item.success else -math.inf
        m = item.module
        ps = [out[p] for p in self.parents[m]]
        exp = all(ps) if self.is_and[m] else (self.state[m] or any(ps))
        own = exp and not z[m]
        if (own != item.value) != item.differed:
            return -math.inf
        c = self.ce[m]
        p = c if item.value == exp else 1.0 - c
        return math.log(p) if p > 0 else -math.inf

    def update(self, item: Answered | Executed) -> None:
        self.items.append(item)
        for k, z in enumerate(self.z):
            d = self.loglik(z, item)
            self.logw[k] += d
            self.ll[k] += d
        top = max(self.logw)
        if top == -math.inf:
            raise RuntimeError("collapse (not handled by the loop reference)")
        w = [math.exp(x - top) for x in self.logw]
        s = sum(w)
        if s * s / sum(x * x for x in w) < 0.5 * len(w):
            idx = np.searchsorted(
                np.cumsum(w) / s, (self.rng.random() + np.arange(len(w))) / len(w)
            )
            idx = np.minimum(idx, len(w) - 1)
            self.z = [list(self.z[i]) for i in idx]
            self.ll = [self.ll[i] for i in idx]
            self.logw = [0.0] * len(w)
            for _ in range(self.moves):
                for k, z in enumerate(self.z):
                    j = int(self.rng.integers(self.n))
                    f = self.fp[j]
                    if not 0.0 < f < 1.0:
                        continue
                    z2 = list(z)
                    z2[j] = not z2[j]
                    ll2 = sum(self.loglik(z2, it) for it in self.items)
                    lp = math.log(f / (1 - f)) * (1 if z2[j] else -1)
                    if ll2 > -math.inf and self.rng.random() < math.exp(
                        min(0.0, ll2 - self.ll[k] + lp)
                    ):
                        self.z[k], self.ll[k] = z2, ll2


def timed(
    update: Callable[[Answered | Executed], None], items: list[Answered | Executed]
) -> list[float]:
    out = []
    for it in items:
        t0 = time.perf_counter()
        update(it)
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def p90(xs: list[float]) -> float:
    return float(np.percentile(xs, 90))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--particles", type=int, default=2048)
    ap.add_argument("--sample", type=int, default=6, help="updates timed with the loop reference")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--policies", default="random,topo", help="comma-separated: random, deep, topo")
    ap.add_argument("--structure", default="all-and", help="all-and, all-or, and-then-or, ...")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"{args.particles} particles, {args.trials} trials per N; times in ms per update"
    )
    print(
        f"{args.structure}, confidences (0.8, 0.3): every module uncertain (exact: N - 1 <= 13 "
        "modules)"
    )
    head = (
        f"{'policy':>7} {'N':>4} {'edges':>6} {'upd':>5} {'resampl.':>8} | {'sampled med':>11} "
        f"{'p90':>6} {'mean':>6} | {'resampling med':>14} {'max':>6} | {'exact med':>9} "
        f"{'p90':>6} | {'loop med':>8} {'ours med':>8} {'ratio':>6}"
    )
    print(head)
    print("-" * len(head))
    verdict: dict[str, tuple[float, float, float]] = {}
    for policy, n_total in [(p, n) for p in args.policies.split(",") for n in sizes]:
        rng = np.random.default_rng(n_total)
        s_times: list[float] = []
        r_times: list[float] = []
        e_times: list[float] = []
        edges = 0
        loop_med = ours_med = math.nan
        for k in range(args.trials):
            ce = 1.0 if k % 2 == 0 else 0.8
            setting = WorldSetting(
                modules=n_total, structure=args.structure, c_high=0.8, c_low=0.3, expert=ce
            )
            trial = sample_trial(setting, 0, k)
            g = trial.graph
            edges = max(edges, sum(len(g.parent_indices(i)) for i in range(len(g.order))))
            deep = policy == "deep" or (policy == "random" and k % 4 >= 2)
            items = play(trial, rng, 2 * n_total, deep=deep, depth=0.3, topo=policy == "topo")
            sb = SampledBelief(g, particles=args.particles, seed=k)
            for it in items:
                before = sb.resamples
                t0 = time.perf_counter()
                sb.update(it)
                dt = (time.perf_counter() - t0) * 1e3
                s_times.append(dt)
                if sb.resamples != before:
                    r_times.append(dt)
            if n_total <= EXACT_MAX_N:
                eb = ExactBelief(g)
                e_times += timed(eb.update, items)
            if k == 0:
                sample = items[: args.sample]
                ours = timed(SampledBelief(g, particles=args.particles, seed=k).update, sample)
                loop = timed(LoopBelief(g, args.particles, seed=k).update, sample)
                ours_med, loop_med = statistics.median(ours), statistics.median(loop)
        med, mean = statistics.median(s_times), statistics.fmean(s_times)
        if n_total == TARGET_N:
            verdict[policy] = (med, p90(s_times), mean)
        exact = (
            f"{statistics.median(e_times):>9.3f} {p90(e_times):>6.3f}"
            if e_times
            else f"{'-':>9} {'-':>6}"
        )
        rmed = statistics.median(r_times) if r_times else math.nan
        print(
            f"{policy:>7} {n_total:>4} {edges:>6} {len(s_times):>5} "
            f"{len(r_times) / len(s_times):>8.0%} | {med:>11.3f} {p90(s_times):>6.3f} "
            f"{mean:>6.2f} | {rmed:>14.2f} {max(s_times):>6.1f} | {exact} | "
            f"{loop_med:>8.1f} {ours_med:>8.3f} {loop_med / ours_med:>5.0f}x"
        )
    print("\nresampl.: share of updates that resampled and ran Metropolis moves over all")
    print("evidence (their median: 'resampling med'); ratio: the per-particle loop's median")
    print(f"over ours on the first {args.sample} updates of trial 0, in the same run.")

    print("\nExactBelief in the paper's default world (3 modules at 0.1, the rest at 1.0: only")
    print("the 3 uncertain modules are enumerated, 8 vectors at any N), 'topo' evidence:")
    for n_total in sizes:
        trial = sample_trial(WorldSetting(modules=n_total), 0, 0)
        items = play(trial, np.random.default_rng(0), 2 * n_total, topo=True)
        ts = timed(ExactBelief(trial.graph).update, items)
        print(f"  N = {n_total:>3}: median {statistics.median(ts):.3f} ms, p90 {p90(ts):.3f} ms")
    print()
    for policy, (med, q90, mean) in verdict.items():
        ok = "meets" if med < TARGET_MS else "MISSES"
        print(
            f"{policy}: N = {TARGET_N}: median update {med:.3f} ms (p90 {q90:.3f}, mean "
            f"{mean:.2f}), {ok} the {TARGET_MS:g} ms target (every update counted, resampling "
            "and moves included)"
        )


if __name__ == "__main__":
    main()
