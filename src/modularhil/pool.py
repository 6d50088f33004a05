"""Worker processes that never outlive the process that started them.

``concurrent.futures.ProcessPoolExecutor`` workers block on a pipe waiting for work;
when their parent is killed (``kill -9``, the OOM killer, a lost session) nobody
closes that pipe cleanly, and the orphans sit re-parented for minutes holding
memory. :func:`process_pool` gives every worker a watchdog thread that exits it
within :data:`WATCH_INTERVAL_S` of its parent's death. (Linux's parent-death signal
is not used: it fires when the *thread* that forked the worker ends, which would
kill a pool driven from a short-lived thread.)
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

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
