"""Every method's gap to the exact optimum on a fixed set of small worlds (planning issue).

    .venv/bin/python benchmarks/planning.py [--quick] [--worlds 3] [--csv out.csv]
    .venv/bin/python benchmarks/planning.py --skip-small --rollout-speed 10

The worlds: chains and random all-AND graphs, confidences (0.8, 0.3) and (0.7, 0.4)
(3 low modules), Q = 0.32; with a sure expert at N = 8 (N counts the state), with
c_expert = 0.8 at N = 5 (exact planning with a noisy expert stops being tractable
near N = 7: one solve there took 270 s). Each group's worlds are read under both
observation models (``answers-reveal-inputs``, the synthetic expert's; ``changed-only``).

For every method the expected metrics of each world are exact sums over all fault
vectors (:func:`modularhil.sim.enumerated.expected_metrics`; a noisy expert's errors
from 4 noise streams per vector). The optimum is the least mean Query Cost at the
method's own mean Task Cost over the group (one task weight for the group, found by
bisection, two policies mixed at the target: :func:`modularhil.planning.optimum_at`).
The gap is the method's Query Cost over the optimum's, minus one, at equal Task Cost.
Each group prints the task weights solved, the belief states and the time. (The
straightforward reference, an unpruned and unmemoised expectimin, is exponential in
the horizon: tests/test_planning_exact.py holds it and checks the planner against it
on tiny worlds.)
"""

from __future__ import annotations

import argparse
import csv
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT / "src")  # keep this folder (selectors.py) off the path

import numpy as np  # noqa: E402

from modularhil.driver import Outcome, drive, drive_policy  # noqa: E402
from modularhil.graph import ModuleGraph, chain  # noqa: E402
from modularhil.method import Method  # noqa: E402
from modularhil.planning import ExactPlanner, RolloutPolicy, optimum_at  # noqa: E402
from modularhil.querying import RoundState  # noqa: E402
from modularhil.sim.engine import horizon_for  # noqa: E402
from modularhil.sim.enumerated import expected_metrics  # noqa: E402
from modularhil.sim.episode import LogicEpisode, LogicTrial  # noqa: E402
from modularhil.sim.evidence_episode import planner_for, play_evidence, play_planned  # noqa: E402
from modularhil.sim.generator import WorldSetting, sample_trial  # noqa: E402
from modularhil.view import SelectionView  # noqa: E402

METHODS = {
    "paper (graph + quc-wa)": Method("graph", "quc-wa"),
    "topo + qte": Method("topo", "query-then-execute"),
    "evidence (graph + quc-wa)": Method("graph", "quc-wa", evidence=True),
    "evidence voi + quc-wa": Method("voi", "quc-wa", evidence=True),
    "planner (weight 10)": Method("planner", evidence=True, task_weight=10.0),
}
OBSERVATIONS = ("answers-reveal-inputs", "changed-only")
TARGET_GAP = 0.03


def chain_world(n: int, high: float, low: float, expert: float, k: int) -> ModuleGraph:
    """A chain of N-1 modules with 3 low ones at seeded positions."""
    rng = np.random.default_rng([7, n, k])
    conf = np.full(n - 1, high)
    conf[rng.choice(n - 1, size=min(3, n - 1), replace=False)] = low
    names = [f"M{i}" for i in range(1, n)]
    return chain(names, conf.tolist(), 0.32, expert_confidence=expert, name="chain")


def random_world(n: int, high: float, low: float, expert: float, k: int) -> ModuleGraph:
    return sample_trial(WorldSetting(n, "all-and", high, low, 3, 0.32, 0.0, expert), 7, k).graph


def groups(
    quick: bool, worlds: int, experts: str = "both"
) -> list[tuple[str, int, float, float, float, list]]:
    out = []
    sure = [(8, 1.0)] if not quick else [(5, 1.0)]
    noisy = [(5, 0.8)] if not quick else []
    sure = sure if experts in ("both", "sure") else []
    noisy = noisy if experts in ("both", "noisy") else []
    for n, ce in sure + noisy:
        confs = ((0.8, 0.3), (0.7, 0.4)) if ce == 1.0 else ((0.8, 0.3),)
        for kind, make in (("chain", chain_world), ("random", random_world)):
            for hi, lo in confs:
                ws = [make(n, hi, lo, ce, k) for k in range(worlds)]
                out.append((kind, n, hi, lo, ce, ws))
    return out


def player(method: Method, horizon: int) -> Callable[[LogicTrial], Outcome]:
    if method.selector == "planner":
        policy = planner_for(method)
        return lambda lt: play_planned(lt, policy, horizon)
    sel, alg = method.build()
    if method.evidence:
        return lambda lt: play_evidence(lt, sel, alg, horizon)
    return lambda lt: drive(LogicEpisode(lt), sel, alg, horizon)


class AskTheActionUntilTrue:
    """Each round: ask about the action module, then execute. With a noisy expert an
    answer flipped to True makes the action's output True whatever its inputs, and
    the synthetic world counts that execution a success: a bound on what the world's
    Task Cost rewards, not a method (see the closing table)."""

    def next_query(self, state: RoundState, view: SelectionView) -> int | None:
        return len(view) - 1 if state.queries_this_round == 0 else None

    def stop_after_query(self, state: RoundState, view: SelectionView) -> bool:
        return True


def large_worlds(trials: int) -> None:
    """Large N with a noisy expert: the issue's targets (Task Cost <= 0.10 at Query Cost
    <= 10 at N = 25 and 50) against what the world itself rewards."""
    print(
        "\n## large N, all-AND (0.8, 0.3), c_expert = 0.8, seed 7 (exact planning "
        "does not reach here: 24-49 uncertain modules)"
    )
    print(f"{'N':>3} {'method':34} {'TC':>6} {'QC':>7} {'FA':>6} {'ms/trial':>9}")
    for n in (25, 50):
        setting = WorldSetting(n, "all-and", 0.8, 0.3, 3, 0.32, 0.0, 0.8)
        horizon = horizon_for(setting)
        lts = [LogicTrial(sample_trial(setting, 7, k)) for k in range(trials)]
        players: dict[str, Callable[[LogicTrial], Outcome]] = {
            name: player(m, horizon) for name, m in METHODS.items() if m.selector != "planner"
        }

        def ask(lt: LogicTrial, horizon: int = horizon) -> Outcome:
            return drive_policy(LogicEpisode(lt), AskTheActionUntilTrue(), horizon)

        players["ask the action until it says True"] = ask
        for name, play in players.items():
            tic = time.perf_counter()
            outs = [play(lt) for lt in lts]
            ms = 1000 * (time.perf_counter() - tic) / len(lts)
            tc = sum(not o.success for o in outs) / len(outs)
            qc = sum(o.query_cost for o in outs) / len(outs)
            fa = sum(o.failed_attempts for o in outs) / len(outs)
            print(f"{n:3d} {name:34} {tc:6.2f} {qc:7.2f} {fa:6.2f} {ms:9.1f}")


def rollout_speed(trials: int) -> None:
    """The rollout planner's Computation Time per trial, its shortcuts (every candidate
    at once, the base's closed form, branch and bound) against the reference path
    (``fast=False, prune=False``) in the same run, and whether every outcome is the
    same (it must be: the shortcuts change no decision)."""
    print(f"\n## rollout planner speed, all-AND (0.8, 0.3), seed 7, {trials} trials")
    print(f"{'N':>3} {'c_expert':>8} {'reference ms':>13} {'fast ms':>8} {'speed-up':>9}  same")
    for n in (25, 50):
        for ce in (0.8, 1.0):
            setting = WorldSetting(n, "all-and", 0.8, 0.3, 3, 0.32, 0.0, ce)
            horizon = horizon_for(setting)
            lts = [LogicTrial(sample_trial(setting, 7, k)) for k in range(trials)]
            ms, outs = [], []
            for kw in ({"fast": False, "prune": False}, {}):
                policy = RolloutPolicy(10.0, seed=7, **kw)
                played = [play_planned(lt, policy, horizon) for lt in lts]
                ms.append(1000 * sum(o.computation_time_s for o in played) / trials)
                outs.append(
                    [(o.success, o.query_cost, o.failed_attempts, o.timesteps) for o in played]
                )
            same = "yes" if outs[0] == outs[1] else "NO"
            print(f"{n:3d} {ce:8.1f} {ms[0]:13.1f} {ms[1]:8.1f} {ms[0] / ms[1]:8.1f}x  {same}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 5 worlds, a sure expert only")
    ap.add_argument("--skip-small", action="store_true", help="only the --large table")
    ap.add_argument(
        "--experts",
        choices=("both", "sure", "noisy"),
        default="both",
        help="which small-world groups: a sure expert (N = 8), a noisy one (N = 5), both",
    )
    ap.add_argument("--worlds", type=int, default=3, help="worlds per group (default 3)")
    ap.add_argument("--csv", type=Path, help="also write the table here")
    ap.add_argument(
        "--large",
        type=int,
        default=0,
        metavar="TRIALS",
        help="also play N = 25 and 50 with a noisy expert, TRIALS trials each",
    )
    ap.add_argument(
        "--rollout-speed",
        type=int,
        default=0,
        metavar="TRIALS",
        help="also time the rollout planner against its reference path at N = 25 and 50",
    )
    args = ap.parse_args()
    print(
        f"# planning benchmark on {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}"
    )
    rows: list[dict[str, object]] = []
    for kind, n, hi, lo, ce, base in (
        [] if args.skip_small else groups(args.quick, args.worlds, args.experts)
    ):
        horizon = horizon_for(WorldSetting(n))
        for obs in OBSERVATIONS:
            ws = [g.replace(observations=obs) for g in base]
            solved: dict[float, list[ExactPlanner]] = {}
            tic = time.perf_counter()

            def planners(
                w: float,
                ws: list[ModuleGraph] = ws,
                solved: dict[float, list[ExactPlanner]] = solved,
                horizon: int = horizon,
            ) -> list[ExactPlanner]:
                if w not in solved:
                    solved[w] = [ExactPlanner(g, horizon, w) for g in ws]
                return solved[w]

            for name, method in METHODS.items():
                play = player(method, horizon)
                ms = [expected_metrics(g, play, noise_draws=4) for g in ws]
                tc = sum(m["task_cost"] for m in ms) / len(ms)
                qc = sum(m["query_cost"] for m in ms) / len(ms)
                fa = sum(m["failed_attempts"] for m in ms) / len(ms)
                try:
                    opt = optimum_at(planners, tc + 1e-12)
                    below = False
                except ValueError:  # the method's noisy estimate is below the optimum's
                    opt = optimum_at(planners, 1.0, low=1000.0, high=1000.0)  # least TC
                    below = True
                gap = qc / opt.query_cost - 1.0 if opt.query_cost > 0 else float(qc > 0)
                rows.append(
                    {
                        "graphs": kind,
                        "N": n,
                        "c_high": hi,
                        "c_low": lo,
                        "c_expert": ce,
                        "observations": obs,
                        "method": name,
                        "task_cost": tc,
                        "query_cost": qc,
                        "failed_attempts": fa,
                        "optimum_query_cost": opt.query_cost,
                        "optimum_task_cost": opt.task_cost,
                        "optimum_failed_attempts": opt.failed_attempts,
                        "gap": gap,
                        "optimum_tc_above_method": below,
                    }
                )
            took = time.perf_counter() - tic
            states = sum(p.states for ps in solved.values() for p in ps)
            print(
                f"\n## {kind} N={n} ({hi:g}, {lo:g}) c_expert={ce:g} {obs}: "
                f"{len(solved)} task weights solved, {states:,} belief states, {took:.1f} s"
            )
            print(f"{'method':28} {'TC':>6} {'QC':>6} {'FA':>5} {'opt QC':>7} {'gap':>7}")
            for r in rows[-len(METHODS) :]:
                print(
                    f"{r['method']:28} {r['task_cost']:6.3f} {r['query_cost']:6.3f} "
                    f"{r['failed_attempts']:5.2f} {r['optimum_query_cost']:7.3f} "
                    f"{100 * r['gap']:6.1f}%"
                    + (
                        f"  (optimum's least Task Cost {r['optimum_task_cost']:.4f} is above "
                        "this noisy estimate)"
                        if r["optimum_tc_above_method"]
                        else ""
                    )
                )
    gaps = [float(r["gap"]) for r in rows if str(r["method"]).startswith("planner")]
    if gaps:
        worst = max(gaps)
        print(
            f"\nplanner's worst gap {100 * worst:.2f}% "
            f"(target {100 * TARGET_GAP:.0f}%): {'met' if worst <= TARGET_GAP else 'NOT met'}"
        )
    if args.large:
        large_worlds(args.large)
    if args.rollout_speed:
        rollout_speed(args.rollout_speed)
    if args.csv and rows:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
