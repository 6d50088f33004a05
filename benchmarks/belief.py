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

    .venv/bin/python benchmarks/belief.py --per-trial [--trial-count 20] [--profile] [--beyond]

``--per-trial`` (the performance issue's evidence-aware recovery at scale: under 20 ms
per trial at N = 100) times whole evidence-aware trials instead: GraphQuery + QUC-WA
and ValueOfInformation + QUC-WA, each through ``play_evidence`` (exact belief up to 14
uncertain modules, particles beyond), at N = 10, 25, 50, 100 on ``--trial-count``
trials of the same worlds, against the paper's GraphQuery + QUC-WA played one episode
at a time on the same trials in the same run. ``--profile`` adds a cProfile of one
N = 100 trial per method; ``--beyond`` times the beyond part of reproduce
(``run_beyond`` with 1 and 2 workers, target under 10 s), each method's share of it, and
the four methods it had when the target was set (all but evidence-changed), played.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import platform
import pstats
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Keep this folder off the path: it holds selectors.py, which would shadow the standard
# library's ``selectors`` module.
sys.path[0] = str(ROOT / "src")
sys.path.insert(1, str(ROOT / "tests"))  # the shared evidence player

import numpy as np  # noqa: E402
from evidence_players import play  # noqa: E402

from modularhil.belief import Answered, ExactBelief, Executed, SampledBelief  # noqa: E402
from modularhil.driver import Outcome, drive  # noqa: E402
from modularhil.experiments.beyond import METHODS, run_beyond  # noqa: E402
from modularhil.experiments.cells import play_world  # noqa: E402
from modularhil.experiments.grids import BeyondGrid  # noqa: E402
from modularhil.graph import ModuleGraph  # noqa: E402
from modularhil.method import Method  # noqa: E402
from modularhil.sim.engine import horizon_for  # noqa: E402
from modularhil.sim.episode import LogicEpisode, LogicTrial  # noqa: E402
from modularhil.sim.evidence_episode import gate_belief, play_evidence  # noqa: E402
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


def update_table(args: argparse.Namespace) -> None:
    """The per-update table (the default section)."""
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


# ---- per trial: the evidence-aware methods at scale ------------------------------------

PER_TRIAL_SIZES = (10, 25, 50, 100)
TRIAL_TARGET_MS = 20.0
BEYOND_TARGET_S = 10.0
PAPER = Method("graph", "quc-wa")
"""The reference: the paper's GraphQuery + QUC-WA, one episode at a time."""
EVIDENCE_METHODS = {
    "graph": Method("graph", "quc-wa", evidence=True),
    "voi": Method("voi", "quc-wa", evidence=True),
}


@dataclass
class TrialTimes:
    """Per-trial wall and decision times (ms) of one method at one N."""

    wall: list[float] = field(default_factory=list)
    decide: list[float] = field(default_factory=list)
    successes: int = 0
    queries: list[int] = field(default_factory=list)
    beliefs: Counter[str] = field(default_factory=Counter)

    def add(self, wall_s: float, outcome: Outcome, belief: str) -> None:
        self.wall.append(wall_s * 1e3)
        self.decide.append(outcome.computation_time_s * 1e3)
        self.successes += outcome.success
        self.queries.append(outcome.queries)
        self.beliefs[belief] += 1

    def row(self, name: str, n_total: int, ref_med: float) -> str:
        med = statistics.median(self.wall)
        belief = "+".join(
            f"{b}" if c == len(self.wall) else f"{b}x{c}" for b, c in self.beliefs.items()
        )
        return (
            f"{name:>6} {n_total:>4} {belief:>8} {len(self.wall):>3} "
            f"{self.successes / len(self.wall):>5.0%} {statistics.fmean(self.queries):>6.1f} | "
            f"{med:>8.2f} {p90(self.wall):>8.2f} {statistics.fmean(self.wall):>8.2f} | "
            f"{statistics.median(self.decide):>8.2f} | {med / ref_med:>6.0f}x"
        )


def belief_name(trial: LogicTrial) -> str:
    """Which belief ``play_evidence`` builds for ``trial`` (built here, outside the timer)."""
    kind = type(gate_belief(trial)).__name__
    return {"ExactBelief": "exact", "SampledBelief": "sampled"}.get(kind, kind)


def trial_setting(n_total: int, structure: str, k: int) -> WorldSetting:
    """Trial ``k``'s world: confidences (0.8, 0.3), 3 low modules, Q = 0.32, c_expert 1.0
    for even trials and 0.8 for odd ones."""
    return WorldSetting(n_total, structure, 0.8, 0.3, 3, 0.32, 0.0, 1.0 if k % 2 == 0 else 0.8)


def per_trial(args: argparse.Namespace) -> None:
    """Whole-trial wall time of the evidence-aware methods, against the paper's method
    played one episode at a time on the same trials, interleaved trial by trial so that
    both see the same machine load."""
    sizes = [int(s) for s in args.trial_sizes.split(",")]
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"{args.trial_count} trials per N ({args.structure}, (0.8, 0.3), 3 low, Q 0.32, "
        "c_expert 1.0 / 0.8 half each, horizon 2N); times in ms per whole trial"
    )
    head = (
        f"{'method':>6} {'N':>4} {'belief':>8} {'n':>3} {'succ.':>5} {'quer.':>6} | "
        f"{'wall med':>8} {'p90':>8} {'mean':>8} | {'decide':>8} | {'ratio':>7}"
    )
    print(head)
    print("-" * len(head))
    verdict: dict[str, tuple[float, float]] = {}
    for n_total in sizes:
        paper = TrialTimes()
        ours = {name: TrialTimes() for name in EVIDENCE_METHODS}
        paper_pair = PAPER.build()
        pairs = {name: m.build() for name, m in EVIDENCE_METHODS.items()}
        for k in range(args.trial_count):
            setting = trial_setting(n_total, args.structure, k)
            trial = LogicTrial(sample_trial(setting, args.seed, k))
            horizon = horizon_for(setting)
            belief = belief_name(trial)
            t0 = time.perf_counter()
            outcome = drive(LogicEpisode(trial), *paper_pair, horizon)
            paper.add(time.perf_counter() - t0, outcome, "-")
            for name, (sel, alg) in pairs.items():
                t0 = time.perf_counter()
                outcome = play_evidence(trial, sel, alg, horizon)
                ours[name].add(time.perf_counter() - t0, outcome, belief)
        ref = statistics.median(paper.wall)
        print(paper.row("paper", n_total, ref))
        for name, times in ours.items():
            print(times.row(name, n_total, ref))
            if n_total == TARGET_N:
                verdict[name] = (statistics.median(times.wall), p90(times.wall))
        sys.stdout.flush()
    print("\nwall: time.perf_counter around the whole trial (episode and belief built, every")
    print("decision, every belief update); decide: the driver's Computation Time (selector,")
    print("algorithm and posterior view; belief updates excluded); ratio: wall median over the")
    print("paper's GraphQuery + QUC-WA (drive(LogicEpisode(trial)), no belief) on the same")
    print("trials in the same run; belief: gate_belief's choice (exact up to 14 uncertain")
    print("modules, 2048 particles beyond); succ./quer.: success rate and mean queries.")
    for name, (med, q90) in verdict.items():
        ok = "PASS" if med < TRIAL_TARGET_MS else "MISS"
        print(
            f"{ok}: {EVIDENCE_METHODS[name].label}: N = {TARGET_N}: median {med:.1f} ms per "
            f"trial (p90 {q90:.1f}) against the {TRIAL_TARGET_MS:g} ms target"
        )


def profile_trial(args: argparse.Namespace) -> None:
    """cProfile of one N = 100 trial (trial 0, c_expert 1.0) per evidence-aware method:
    the library functions (and builtins) with the most cumulative and own time."""
    setting = trial_setting(TARGET_N, args.structure, 0)
    trial = LogicTrial(sample_trial(setting, args.seed, 0))
    for m in EVIDENCE_METHODS.values():
        sel, alg = m.build()
        prof = cProfile.Profile()
        prof.enable()
        outcome = play_evidence(trial, sel, alg, horizon_for(setting))
        prof.disable()
        st = pstats.Stats(prof)
        raw: dict[tuple[str, int, str], tuple[int, int, float, float, object]]
        raw = st.stats  # type: ignore[attr-defined]
        total = max(ct for _, _, _, ct, _ in raw.values())
        print(
            f"\nprofile: {m.label}, N = {TARGET_N}, trial 0: {total * 1e3:.0f} ms under "
            f"cProfile, {outcome.queries} queries, {outcome.executions} executions"
        )
        print(f"    {'function':<60} {'calls':>7} {'own ms':>8} {'cum ms':>8} {'cum %':>6}")
        lib = [(k, v) for k, v in raw.items() if "modularhil" in k[0] or k[0] == "~"]
        for title, col in (("cumulative", 3), ("own", 2)):
            print(f"  by {title} time:")
            for (path, line, func), (_, calls, tt, ct, _) in sorted(
                lib, key=lambda kv: -kv[1][col]
            )[: args.profile_rows]:
                where = f"{path.split('modularhil/')[-1]}:{line} {func}"[:60]
                print(
                    f"    {where:<60} {calls:>7} {tt * 1e3:>8.1f} {ct * 1e3:>8.1f} "
                    f"{ct / total:>6.0%}"
                )


def beyond_timing(args: argparse.Namespace) -> None:
    """Wall time of the beyond part of reproduce, and each method's share of it."""
    grid = BeyondGrid()
    worlds = grid.worlds()
    trials = args.beyond_trials
    print(
        f"run_beyond(BeyondGrid(), {trials}, 0): {len(worlds)} worlds x {len(METHODS)} methods "
        f"({', '.join(METHODS)}) x {trials} trials, N = {grid.modules}"
    )
    walls: dict[int, float] = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        rows = run_beyond(grid, trials, 0, workers=workers)
        walls[workers] = time.perf_counter() - t0
        ok = "PASS" if walls[workers] < BEYOND_TARGET_S else "MISS"
        print(
            f"  workers={workers}: {walls[workers]:.1f} s wall ({len(rows)} rows), {ok} "
            f"against the {BEYOND_TARGET_S:g} s target"
        )
        sys.stdout.flush()
    sample = worlds[:: args.share_stride]
    spent = dict.fromkeys(METHODS, 0.0)
    for w in sample:
        for name, m in METHODS.items():
            t0 = time.perf_counter()
            play_world(asdict(w), [m.to_dict()], trials, 0)
            spent[name] += time.perf_counter() - t0
    total = sum(spent.values())
    print(
        f"  per method: play_world on every {args.share_stride}th world ({len(sample)} of "
        f"{len(worlds)}), {total:.1f} s in all; projected = share x the workers=1 wall"
    )
    for name, s in spent.items():
        print(
            f"    {name:<17} {s:>6.2f} s  {s / total:>5.1%}  projected {s / total * walls[1]:>5.1f} s"
        )
    # the issue's budget is for the methods the beyond part had when it was filed:
    # every method but evidence-changed (added later, by the planning issue), played
    # as such, not projected
    earlier = {k: v for k, v in METHODS.items() if k != "evidence-changed"}
    for workers in (1, 2):
        t0 = time.perf_counter()
        rows = run_beyond(grid, trials, 0, workers=workers, methods=earlier)
        wall = time.perf_counter() - t0
        ok = "PASS" if wall < BEYOND_TARGET_S else "MISS"
        print(
            f"  the {len(earlier)} earlier methods ({', '.join(earlier)}), workers={workers}: "
            f"{wall:.1f} s wall ({len(rows)} rows), {ok} (projected from the shares: "
            f"{walls[workers] * (1.0 - spent['evidence-changed'] / total):.1f} s)"
        )
        sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--particles", type=int, default=2048)
    ap.add_argument("--sample", type=int, default=6, help="updates timed with the loop reference")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--policies", default="random,topo", help="comma-separated: random, deep, topo")
    ap.add_argument("--structure", default="all-and", help="all-and, all-or, and-then-or, ...")
    ap.add_argument("--seed", type=int, default=0, help="trial seed of the per-trial section")
    ap.add_argument("--per-trial", action="store_true", help="time whole evidence-aware trials")
    ap.add_argument("--trial-count", type=int, default=20, help="trials per N (--per-trial)")
    ap.add_argument("--trial-sizes", default=",".join(map(str, PER_TRIAL_SIZES)))
    ap.add_argument("--profile", action="store_true", help="cProfile one N = 100 trial")
    ap.add_argument("--profile-rows", type=int, default=12)
    ap.add_argument("--beyond", action="store_true", help="time the beyond part of reproduce")
    ap.add_argument("--beyond-trials", type=int, default=100)
    ap.add_argument("--share-stride", type=int, default=7, help="every k-th world, per method")
    args = ap.parse_args()
    if not (args.per_trial or args.profile or args.beyond):
        update_table(args)
    if args.per_trial:
        per_trial(args)
    if args.profile:
        profile_trial(args)
    if args.beyond:
        beyond_timing(args)


if __name__ == "__main__":
    main()
