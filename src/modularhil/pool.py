"""Worker processes that never outlive the process that started them.

``concurrent.futures.ProcessPoolExecutor`` workers block on a pipe waiting for work;
when their parent is killed (``kill -9``, the OOM killer, a lost session) nobody
closes that pipe cleanly, and the orphans sit re-parented for minutes holding
memory. :func:`process_pool` gives every worker a watchdog thread that exits it
within :data:`WATCH_INTERVAL_S` of its parent's death. (Linux's parent-death signal
is not used: it fires when the *thread* that forked the worker ends, which would
kill a pool driven from a short-lived thread.)

:func:`run_jobs` is the one way the experiments run work in parallel.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, TypeVar

R = TypeVar("R")

WATCH_INTERVAL_S = 0.2
"""How often a worker checks that its parent is alive."""


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_INTERVAL_S)
    os._exit(1)


def _init_worker(parent: int) -> None:
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()


def process_pool(max_workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers exit when this process dies."""
    return ProcessPoolExecutor(
        max_workers=max_workers, initializer=_init_worker, initargs=(os.getpid(),)
    )


def run_jobs(
    fn: Callable[..., R],
    jobs: Sequence[tuple[Any, ...]],
    workers: int,
    on_done: Callable[[int, R], None],
) -> None:
    """Call ``fn(*job)`` for every job and hand each result to ``on_done(index, result)``
    as it finishes: in this process when ``workers <= 1`` or there is one job, else in
    a :func:`process_pool` (results then arrive in completion order; ``index`` says
    which job each one is)."""
    if workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            on_done(i, fn(*job))
        return
    with process_pool(min(workers, len(jobs))) as pool:
        pending = {pool.submit(fn, *job): i for i, job in enumerate(jobs)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                on_done(pending.pop(f), f.result())
