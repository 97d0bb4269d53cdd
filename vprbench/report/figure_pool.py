"""The report's figures drawn on every core: worker processes forked from the report's process, each
holding the run set it inherited, draw the figures while the report's process builds the tables.

A figure is one call ``fn(rs, *args)`` of a drawing function (:mod:`vprbench.report.figures`): it
writes its files and returns what it drew. Only ``fn``, its small arguments and the returned
:class:`~vprbench.report.figures.common.Figure` records cross between processes, never the run set.
Results are taken in the order submitted, and every figure is the same bytes whichever process drew
it, so the report is the same for every ``jobs`` (tests/test_report_jobs.py). Where ``fork`` is not
the platform's way to start a process cheaply (Windows, macOS) or ``jobs`` is 1, each call runs at
once in this process.
"""
from __future__ import annotations

import functools
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable

from vprbench.errors import VprbenchError
from vprbench.store.run_reader import RunSet
from vprbench.worker_processes import start_worker

#: In a figure worker: the report's run set, inherited at the fork (``initargs`` are not pickled there).
_RUNS: dict[str, RunSet] = {}


class FigureWorkerError(VprbenchError):
    """A figure worker process died (killed, out of memory)."""


def _worker_died() -> FigureWorkerError:
    return FigureWorkerError("a figure worker process of vprbench report died (killed, or out of memory?); "
                             "rerun with --jobs 1 to draw every figure in one process")


def _start(rs: RunSet, parent: int) -> None:
    start_worker(parent)
    _RUNS["rs"] = rs


def _draw(fn: Callable, args: tuple) -> Any:
    return fn(_RUNS["rs"], *args)


def can_fork() -> bool:
    """Whether worker processes can be forked safely and cheaply here (Linux)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


class FigurePool:
    """``with FigurePool(rs, jobs) as pool: pool.submit(fn, *args) … pool.results()``."""

    def __init__(self, rs: RunSet, jobs: int) -> None:
        self.rs = rs
        self._pending: list[Any] = []
        self._pool = (ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork"), initializer=_start,
                                          initargs=(rs, os.getpid())) if jobs > 1 and can_fork() else None)

    def submit(self, fn: Callable, *args: Any, here: bool = False) -> None:
        """Draw ``fn(rs, *args)``: in a worker, or here and now without one. ``here``: in this
        process, when :meth:`results` is called — for a figure that reads what this process
        computes meanwhile for its tables (the grid's intervals), which the workers, forked before,
        would compute again."""
        if self._pool is None:
            value = fn(self.rs, *args)
            self._pending.append(lambda: value)
        elif here:
            self._pending.append(functools.partial(fn, self.rs, *args))
        else:
            try:
                self._pending.append(self._pool.submit(_draw, fn, args).result)
            except BrokenProcessPool:  # a worker died before this call was handed over
                raise _worker_died() from None

    def results(self) -> list[Any]:
        """Every call's return value, in the order submitted (a call's exception is raised here).
        The workers wrote their files inside the caller's :func:`~vprbench.store.atomic.derived_files`
        block, so their fsyncs were deferred too: the caller passes those files to
        :func:`~vprbench.store.atomic.written_elsewhere`."""
        try:
            return [call() for call in self._pending]
        except BrokenProcessPool:
            raise _worker_died() from None

    def __enter__(self) -> "FigurePool":
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool:  # on an error or Ctrl-C: the figures not started are dropped, those drawing finish
            self._pool.shutdown(wait=True, cancel_futures=True)
