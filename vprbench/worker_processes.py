"""What every worker process vprbench starts does first (a run's ``--jobs`` workers, the report's
figure workers): ignore Ctrl-C — its parent stops it, so an interrupt prints one line, not a
traceback per worker — and exit when its parent dies without stopping it.
"""
from __future__ import annotations

import os
import signal
import threading
import time


def start_worker(parent: int) -> None:
    """In a new worker process whose parent is ``parent`` (its pid, taken before the fork)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), name="vprbench-parent-watch", daemon=True).start()


def _exit_with_parent(parent: int) -> None:
    """A worker whose parent died (``kill -9``, an unhandled SIGTERM) exits within a second instead
    of computing on for nobody: orphaned, it is re-parented and its ``getppid`` changes. (A killed
    27,592-frame route's two workers went on holding 4 GB.)"""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def cpus_available() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
