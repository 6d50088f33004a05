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

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

from modularhil.selectors import make_selector  # noqa: E402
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
    args = parser.parse_args(argv)
    sizes: tuple[int, ...] = args.sizes
    if any(n < 2 for n in sizes):
        parser.error("every N must be >= 2 (N counts the state)")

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
    return 0 if all_pass and not mismatches else 1


if __name__ == "__main__":
    raise SystemExit(main())
