"""Feedback-store search over many stored corrections: exact and approximate.

    .venv/bin/python benchmarks/feedback.py [--entries 100000] [--dim 512] [--queries 200]

Stores ``--entries`` random unit vectors of one module (one transaction), then times
``FeedbackStore.nearest`` (exact: one matrix-vector product over the normalised
matrix) against a straightforward reference (cosine recomputing every norm per
query) in the same run, and the optional faiss inverted-file index (``approximate_from``),
with its recall@1 against exact search. Queries are stored vectors plus noise (a
correction being looked up again), the store's real use. Targets: exact < 20 ms,
approximate < 5 ms at recall >= 0.99.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT / "src")  # keep this folder (it holds selectors.py) off the path

import numpy as np  # noqa: E402

from modularhil.feedback import FeedbackStore  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--entries", type=int, default=100_000)
    ap.add_argument("--dim", type=int, default=512)
    ap.add_argument("--queries", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    base = rng.normal(size=(args.entries, args.dim)).astype(np.float32)
    picks = rng.choice(args.entries, args.queries, replace=False)
    queries = base[picks] + rng.normal(0, 0.3, size=(args.queries, args.dim)).astype(np.float32)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fb.sqlite"
        tic = time.perf_counter()
        with FeedbackStore(path) as store:
            store.add_many("m", base, list(range(args.entries)))
        fill = time.perf_counter() - tic
        exact = FeedbackStore(path)
        exact.nearest("m", queries[0])  # loads the matrix once
        t_exact, hits_exact = [], []
        for q in queries:
            tic = time.perf_counter()
            entry, _ = exact.nearest("m", q)
            t_exact.append(time.perf_counter() - tic)
            hits_exact.append(entry.id)
        t_ref = []
        for q in queries[: min(30, args.queries)]:
            tic = time.perf_counter()
            sims = (base @ q) / (np.linalg.norm(base, axis=1) * np.linalg.norm(q))
            int(np.argmax(sims))
            t_ref.append(time.perf_counter() - tic)
        approx = FeedbackStore(path, approximate_from=1)
        tic = time.perf_counter()
        approx.nearest("m", queries[0])  # builds the index
        build = time.perf_counter() - tic
        t_ann, agree = [], 0
        for q, want in zip(queries, hits_exact, strict=True):
            tic = time.perf_counter()
            entry, _ = approx.nearest("m", q)
            t_ann.append(time.perf_counter() - tic)
            agree += entry.id == want
        exact.close()
        approx.close()
    med = lambda xs: 1e3 * statistics.median(xs)  # noqa: E731
    print(
        f"Feedback store search: {args.entries:,} entries x {args.dim} dims, {args.queries} queries"
    )
    print(f"{'measurement':<50}{'value':>12}")
    print("-" * 62)
    print(f"{'fill (one transaction), s':<50}{fill:>12.2f}")
    print(f"{'exact nearest, median ms':<50}{med(t_exact):>12.2f}")
    print(f"{'straightforward reference (norms per query), ms':<50}{med(t_ref):>12.2f}")
    print(f"{'  ratio reference / exact':<50}{med(t_ref) / med(t_exact):>11.1f}x")
    print(f"{'approximate (faiss IVF) index build, s':<50}{build:>12.2f}")
    print(f"{'approximate nearest, median ms':<50}{med(t_ann):>12.3f}")
    print(f"{'  ratio exact / approximate':<50}{med(t_exact) / med(t_ann):>11.1f}x")
    recall = agree / args.queries
    print(f"{'approximate recall@1 vs exact':<50}{recall:>12.3f}")
    print()
    print(
        f"target: exact < 20 ms: {'PASS' if med(t_exact) < 20 else 'FAIL'} ({med(t_exact):.2f} ms)"
    )
    ok = med(t_ann) < 5 and recall >= 0.99
    print(f"target: approximate < 5 ms at recall >= 0.99: {'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
