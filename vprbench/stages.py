"""Where a run's time goes: named stages, timed where the work happens, summed per task.

A task (fit, describe, score) runs inside :func:`recording`; the code it calls marks its parts
with :func:`stage` — rendering or decoding frames, the training's diagnostics, the distances, each
matcher, the metrics. Time is *exclusive*: seconds spent in a stage nested inside another (frames
decoded while a method trains) count for the inner stage only, so the stages of a task add up to
its wall time. Outside :func:`recording` (or in a thread the task did not start itself), a stage
costs one context-variable read and records nothing.

The stage names are the same under every executor: a task returns its :attr:`StageClock.seconds`
with its result and the driver adds them up per ``<dataset>/<method>`` (``run.json``
``timings.stages``). Timings are measurements, never inputs: no cache key, fingerprint or
``metrics.csv`` column holds one.
"""
from __future__ import annotations

import functools
import time
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, Callable, Iterator, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: The stages in report order, with what each covers (``docs/results-format.md``).
STAGES: dict[str, str] = {
    "startup": "the command's imports before the run starts (torch among them)",
    "preflight": "checks before work, datasets opened, input fingerprints",
    "frames": "rendering (synthetic routes) or decoding and resizing frames, frame cache reads and writes",
    "fit": "a method's fit(), less its frames and diagnostics",
    "diagnostics": "the training diagnostics on training frames (validation retrieval, linear probes)",
    "describe": "describe() on test frames, less their frames; descriptor cache reads and writes",
    "condition": "the condition probe (and remove_condition) on training descriptors, their describe() included",
    "distances": "the difference matrix of a cell",
    "seqslam": "SeqSLAM on a cell (tiled cells: with their distances)",
    "single": "single-image matching and the top-N ranking of a cell (tiled cells: with their distances)",
    "metrics": "PR curves and every metric of a cell",
    "waiting": "(runs made before --jobs only) waiting for the describing-ahead worker",
    "writing": "the run folder's files (metrics, curves, predictions, logs, run.json)",
    "other": "the run's wall time that no stage claims (in-process executor only)",
}


class StageClock:
    """Exclusive seconds per stage name, for the stages entered while it records: wall time
    (:attr:`seconds`) and this process's CPU time (:attr:`cpu_seconds`, every thread's; on a
    shared machine the two differ by what the neighbours took)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self._stack: list[str] = []
        self._mark = (time.perf_counter(), time.process_time())

    def _charge(self) -> None:
        now = (time.perf_counter(), time.process_time())
        if self._stack:
            name = self._stack[-1]
            self.seconds[name] = self.seconds.get(name, 0.0) + (now[0] - self._mark[0])
            self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + (now[1] - self._mark[1])
        self._mark = now

    def enter(self, name: str) -> None:
        self._charge()
        self._stack.append(name)

    def leave(self) -> None:
        self._charge()
        self._stack.pop()

    def table(self) -> dict[str, dict[str, float]]:
        """``{"wall": {stage: s}, "cpu": {stage: s}}``: what a task hands back with its result."""
        return {"wall": dict(self.seconds), "cpu": dict(self.cpu_seconds)}


_CLOCK: ContextVar[StageClock | None] = ContextVar("vprbench_stage_clock", default=None)


@contextmanager
def recording(outer: str | None = None) -> Iterator[StageClock]:
    """Record the stages entered inside the block (this thread) in a new :class:`StageClock`;
    ``outer`` names the stage of time inside the block that no inner stage claims."""
    clock = StageClock()
    token = _CLOCK.set(clock)
    try:
        if outer is None:
            yield clock
        else:
            clock.enter(outer)
            try:
                yield clock
            finally:
                clock.leave()
    finally:
        _CLOCK.reset(token)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Charge the block's wall time (less its inner stages) to stage ``name`` of the recording
    clock, if one records in this context."""
    clock = _CLOCK.get()
    if clock is None:
        yield
        return
    clock.enter(name)
    try:
        yield
    finally:
        clock.leave()


def timed(name: str) -> Callable[[F], F]:
    """Decorator: every call of the function is :func:`stage` ``name``."""
    def decorate(fn: F) -> F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            with stage(name):
                return fn(*args, **kwargs)
        return wrapper  # type: ignore[return-value]
    return decorate


def add_stages(total: dict[str, float], more: dict[str, float]) -> dict[str, float]:
    """``total`` with ``more``'s seconds added per stage, in :data:`STAGES` order (others after)."""
    merged = dict(total)
    for name, seconds in more.items():
        merged[name] = merged.get(name, 0.0) + float(seconds)
    order = [*STAGES, *sorted(set(merged) - set(STAGES))]
    return {name: merged[name] for name in order if name in merged}
