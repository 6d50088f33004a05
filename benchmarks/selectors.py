"""Per-call time of the seven module selectors against the straightforward references.

    .venv/bin/python benchmarks/selectors.py [--repeats 2000] [--sizes 3,5,10,25,50,100]

For every N and every selector this builds the paper-like view (all-AND, 3 modules at
confidence 0.1 and the rest at 1.0, q = 0.32, c_expert = 1, low positions seeded by N)
and times ``select`` of our fast selector and of the reference in
``tests/reference_selectors.py`` (plain loops and explicit networkx graphs), in the
same run. N counts the implicit ``state`` source (docs/semantics.md#state-source; N = 10: 9
queryable modules), so the view has N - 1 modules. The reference is timed on a few
calls only (GraphQuery's takes a fraction of a second per call at N = 100). MIP's
reference is the brute-force one, and MIP's own time is the SCIP solve (two solves per
call); MIP is excluded from the 50 µs target (docs/semantics.md#reference-timings-and-targets).

Small graphs (the common case on robots): a second table times ConfidenceQuery,
BruteForce and BinaryTreeQuery at N = 3 and N = 10 against a plain Python loop over the
modules, in the same run (batches of the two interleaved, so both see the same machine
load), target at most LOOP_RATIO times the loop; and topo, confidence, brute-force,
binary-tree and graph at N = 100, target at most SMALL_TARGET_US per call. The loops
(``loop_*`` below) take the view's numbers as Python lists, converted once before
timing (the selector's own ``tolist()`` calls are part of its time), and compute the
same objective in the obvious way: ``range`` loops with ``append``, two passes for the
choice (the smallest score among the modules not asked, then the first module within
TIE_TOL of it). BruteForce's loop takes one pass for the AND product P and the OR
uncertainty sum S and scores module i as q_i + (1 - P ce_i / c_i) + S (AND) or
q_i + (1 - P) + S - (1 - c_i) + (1 - ce_i) (OR); BinaryTreeQuery's scores
q_i + 1 - P / c_i with P the product of all confidences. Both divide by c_i, which the
benchmark's view allows (no zero confidence, no underflow); the loop's choice is
checked against the selector's.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# This file is called selectors.py: keep its folder off the path so it never shadows the
# standard library's ``selectors`` module; the repository root gives ``tests``.
sys.path[0] = str(ROOT)

import math  # noqa: E402

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

from modularhil.selectors import TIE_TOL, make_selector  # noqa: E402
from modularhil.view import SelectionView  # noqa: E402
from tests.reference_selectors import REFERENCES  # noqa: E402

SELECTOR_NAMES = ("never", "topo", "confidence", "brute-force", "mip", "binary-tree", "graph")
DEFAULT_SIZES = (3, 5, 10, 25, 50, 100)
TARGET_US = 50.0
TARGET_N = 100
GROWTH_FROM = 10
LOW_COUNT, C_LOW, C_HIGH, Q = 3, 0.1, 1.0, 0.32
BATCH = 20  # our selectors are timed in batches of this many calls
MIP_CALLS = 40  # SCIP takes milliseconds a call
REFERENCE_BUDGET_S = 0.25  # per (selector, N): calls until this is spent, 3 to 200
REFERENCE_MIN_CALLS, REFERENCE_MAX_CALLS = 3, 200
LOOP_SIZES = (3, 10)  # N (counting the state) where selectors are held to the plain loop
LOOP_RATIO = 1.5  # target: selector time <= LOOP_RATIO x the plain loop's
SMALL_TARGET_N, SMALL_TARGET_US = 100, 10.0
SMALL_TARGET_NAMES = ("topo", "confidence", "brute-force", "binary-tree", "graph")
LOOP_BATCHES = 400  # interleaved batches of BATCH calls of the selector and of its loop


def paper_view(n_total: int, seed: int = 0) -> SelectionView:
    """N counts the state: N - 1 modules, LOW_COUNT of them (or all, if fewer) low."""
    n = n_total - 1
    rng = np.random.default_rng(seed + n_total)
    confidence = np.full(n, C_HIGH)
    confidence[rng.choice(n, size=min(LOW_COUNT, n), replace=False)] = C_LOW
    return SelectionView.create(confidence, np.full(n, Q), True, None, 1.0)


def time_ours(
    select: Callable[[SelectionView], int | None], view: SelectionView, calls: int
) -> float:
    """Median per-call time in µs over batches of BATCH calls (after a short warm-up)."""
    for _ in range(min(calls, 50)):
        select(view)
    batch = min(BATCH, calls)
    per_call = []
    for _ in range(max(1, calls // batch)):
        start = time.perf_counter_ns()
        for _ in range(batch):
            select(view)
        per_call.append((time.perf_counter_ns() - start) / batch / 1e3)
    return statistics.median(per_call)


def time_reference(
    select: Callable[[SelectionView], int | None], view: SelectionView
) -> tuple[float, int]:
    """Median per-call time in µs of a few calls, and how many were made."""
    start = time.perf_counter_ns()
    select(view)
    first = (time.perf_counter_ns() - start) / 1e9
    calls = int(
        min(REFERENCE_MAX_CALLS, max(REFERENCE_MIN_CALLS, REFERENCE_BUDGET_S / max(first, 1e-9)))
    )
    per_call = []
    for _ in range(calls):
        start = time.perf_counter_ns()
        select(view)
        per_call.append((time.perf_counter_ns() - start) / 1e3)
    return statistics.median(per_call), calls


# --------------------------------------------------------------------------------------
# Plain Python loops over the modules (the small-graph yardstick; see the docstring)
# --------------------------------------------------------------------------------------

Lists = tuple[list[float], list[float], list[bool], list[bool], list[float]]


def earliest_best(scores: list[float], asked: list[bool]) -> int | None:
    """The first module not asked whose score is within TIE_TOL of the smallest."""
    best = math.inf
    for i in range(len(scores)):
        if not asked[i] and scores[i] < best:
            best = scores[i]
    for i in range(len(scores)):
        if not asked[i] and scores[i] <= best + TIE_TOL:
            return i
    return None


def loop_confidence(
    c: list[float], q: list[float], g: list[bool], a: list[bool], ce: list[float]
) -> int | None:
    """ConfidenceQuery: the lowest confidence among the modules not asked."""
    return earliest_best(c, a)


def loop_brute_force(
    c: list[float], q: list[float], g: list[bool], a: list[bool], ce: list[float]
) -> int | None:
    """BruteForce: q_i + P3 with i answered, from the AND product and the OR sum."""
    p = 1.0
    s = 0.0
    for i in range(len(c)):
        if g[i]:
            p *= c[i]
        else:
            s += 1.0 - c[i]
    scores = []
    for i in range(len(c)):
        if g[i]:
            scores.append(q[i] + (1.0 - p * ce[i] / c[i]) + s)
        else:
            scores.append(q[i] + (1.0 - p) + s - (1.0 - c[i]) + (1.0 - ce[i]))
    return earliest_best(scores, a)


def loop_binary_tree(
    c: list[float], q: list[float], g: list[bool], a: list[bool], ce: list[float]
) -> int | None:
    """BinaryTreeQuery: q_i + 1 - prod_{j != i} c_j, as P / c_i."""
    p = 1.0
    for x in c:
        p *= x
    scores = []
    for i in range(len(c)):
        scores.append(q[i] + 1.0 - p / c[i])
    return earliest_best(scores, a)


LOOPS: dict[str, Callable[..., int | None]] = {
    "confidence": loop_confidence,
    "brute-force": loop_brute_force,
    "binary-tree": loop_binary_tree,
}


def as_lists(view: SelectionView) -> Lists:
    return (
        view.confidence.tolist(),
        view.cost.tolist(),
        view.is_and.tolist(),
        view.asked.tolist(),
        view.expert_confidence.tolist(),
    )


def time_against_loop(
    select: Callable[[SelectionView], int | None],
    loop: Callable[..., int | None],
    view: SelectionView,
    batches: int,
) -> tuple[float, float]:
    """Median per-call µs of ``select(view)`` and of ``loop(*lists)``, over interleaved
    batches of BATCH calls each (after a short warm-up of both)."""
    lists = as_lists(view)
    for _ in range(50):
        select(view)
        loop(*lists)
    ours, plain = [], []
    for _ in range(batches):
        start = time.perf_counter_ns()
        for _ in range(BATCH):
            select(view)
        middle = time.perf_counter_ns()
        for _ in range(BATCH):
            loop(*lists)
        end = time.perf_counter_ns()
        ours.append((middle - start) / BATCH / 1e3)
        plain.append((end - middle) / BATCH / 1e3)
    return statistics.median(ours), statistics.median(plain)


def small_graph_table(batches: int) -> tuple[bool, list[tuple[str, int, object, object]]]:
    """Print the small-graph table; whether every row passes, and any choice mismatch."""
    print(
        f"Small graphs: selector vs a plain Python loop over the modules (target <= "
        f"{LOOP_RATIO}x the loop at N in {LOOP_SIZES}), and <= {SMALL_TARGET_US:.0f} µs at "
        f"N = {SMALL_TARGET_N}"
    )
    print(f"median of {batches} interleaved batches of {BATCH} calls each")
    header = (
        f"{'selector':<12} {'N':>4} {'µs/call':>9} {'loop µs/call':>13} {'ratio':>6} "
        f"{'target':>12}  result"
    )
    print(header)
    print("-" * len(header))
    all_pass = True
    mismatches: list[tuple[str, int, object, object]] = []
    for name, loop in LOOPS.items():
        selector = make_selector(name)
        for n_total in LOOP_SIZES:
            view = paper_view(n_total)
            got, want = selector.select(view), loop(*as_lists(view))
            if got != want:
                mismatches.append((name, n_total, got, want))
            ours, plain = time_against_loop(selector.select, loop, view, batches)
            ok = ours <= LOOP_RATIO * plain
            all_pass &= ok
            print(
                f"{name:<12} {n_total:>4} {ours:>9.2f} {plain:>13.2f} {ours / plain:>6.2f} "
                f"{f'<= {LOOP_RATIO}x':>12}  {'PASS' if ok else 'FAIL'}"
            )
    for name in SMALL_TARGET_NAMES:
        selector = make_selector(name)
        ours = time_ours(selector.select, paper_view(SMALL_TARGET_N), batches * BATCH)
        ok = ours <= SMALL_TARGET_US
        all_pass &= ok
        print(
            f"{name:<12} {SMALL_TARGET_N:>4} {ours:>9.2f} {'-':>13} {'-':>6} "
            f"{f'<= {SMALL_TARGET_US:.0f} µs':>12}  {'PASS' if ok else 'FAIL'}"
        )
    print(f"  small-graph targets: {'PASS' if all_pass else 'FAIL'}")
    if mismatches:
        print(f"  MISMATCH between a selector and its plain loop: {mismatches}")
    return all_pass and not mismatches, mismatches


def fmt_us(us: float) -> str:
    return f"{us:.2f}" if us < 100 else f"{us:,.0f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=2000, help="calls per timing of our selectors (MIP: fewer)"
    )
    parser.add_argument(
        "--sizes",
        type=lambda s: tuple(int(x) for x in s.split(",") if x.strip()),
        default=DEFAULT_SIZES,
        help="comma-separated N values (N counts the state: N - 1 modules); each >= 2",
    )
    parser.add_argument(
        "--loop-batches",
        type=int,
        default=LOOP_BATCHES,
        help="interleaved batches per cell of the small-graph table",
    )
    parser.add_argument(
        "--small-only", action="store_true", help="print only the small-graph table"
    )
    args = parser.parse_args(argv)
    sizes: tuple[int, ...] = args.sizes
    if any(n < 2 for n in sizes):
        parser.error("every N must be >= 2 (N counts the state)")

    small_ok, _ = small_graph_table(args.loop_batches)
    print()
    if args.small_only:
        return 0 if small_ok else 1

    print("Module selectors: our fast implementation vs the straightforward reference")
    print(
        f"view: all-AND, {LOW_COUNT} modules at c = {C_LOW} (positions seeded by N), the rest "
        f"at {C_HIGH}, q = {Q}, c_expert = 1"
    )
    print(
        "N counts the implicit state source (docs/semantics.md#state-source): "
        "N - 1 queryable modules per view"
    )
    print(
        f"ours: median of batches of {BATCH} calls, {args.repeats} calls (MIP: {MIP_CALLS}); "
        f"reference: {REFERENCE_MIN_CALLS}-{REFERENCE_MAX_CALLS} calls (~{REFERENCE_BUDGET_S} s) "
        "per cell, median"
    )
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, networkx {nx.__version__}, "
        f"{os.cpu_count()} CPUs, {platform.machine()}"
    )
    print("mip*: our time is the SCIP solve; its reference is the brute-force reference")
    print()

    header = (
        f"{'selector':<12} {'N':>4} {'modules':>7} {'ours µs':>10} {'ref µs':>12} "
        f"{'ref calls':>9} {'ref/ours':>10}  same"
    )
    print(header)
    print("-" * len(header))
    ours_us: dict[tuple[str, int], float] = {}
    mismatches = []
    for name in SELECTOR_NAMES:
        selector = make_selector(name)
        reference = REFERENCES[name]
        for n_total in sizes:
            view = paper_view(n_total)
            same = selector.select(view) == reference(view)
            if not same:
                mismatches.append((name, n_total, selector.select(view), reference(view)))
            calls = MIP_CALLS if name == "mip" else args.repeats
            ours = time_ours(selector.select, view, calls)
            ref, ref_calls = time_reference(reference, view)
            ours_us[name, n_total] = ours
            label = "mip*" if name == "mip" else name
            print(
                f"{label:<12} {n_total:>4} {n_total - 1:>7} {fmt_us(ours):>10} {fmt_us(ref):>12} "
                f"{ref_calls:>9} {ref / ours:>10,.1f}  {'yes' if same else 'NO'}"
            )
        print()

    print(
        f"Target (docs/semantics.md#reference-timings-and-targets): every selector except MIP "
        f"<= {TARGET_US:.0f} µs per call "
        f"at N = {TARGET_N}"
    )
    all_pass = True
    for name in SELECTOR_NAMES:
        at_target = ours_us.get((name, TARGET_N))
        at_base = ours_us.get((name, GROWTH_FROM))
        growth = (
            f"ours({TARGET_N})/ours({GROWTH_FROM}) = {at_target / at_base:.2f}"
            if at_target is not None and at_base is not None
            else f"growth n/a (needs N = {GROWTH_FROM} and {TARGET_N})"
        )
        if at_target is None:
            verdict = f"n/a (N = {TARGET_N} not measured)"
        elif name == "mip":
            verdict = f"excluded ({fmt_us(at_target)} µs, SCIP solve)"
        else:
            ok = at_target <= TARGET_US
            all_pass &= ok
            verdict = f"{'PASS' if ok else 'FAIL'} ({fmt_us(at_target)} µs)"
        print(f"  {name:<12} {verdict:<34} {growth}")
    print(f"  all non-MIP selectors within target: {'PASS' if all_pass else 'FAIL'}")
    if mismatches:
        print(f"  MISMATCH between ours and the reference: {mismatches}")
    else:
        print("  every selection equals the reference's")
    return 0 if all_pass and not mismatches and small_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
