"""Where the run's stage calls run (:mod:`vprbench.engine.tasks`): ``local`` (this machine: in this
process with ``jobs = 1``, else on ``jobs`` worker processes) or ``ray`` (a Ray cluster,
:mod:`vprbench.engine.ray_executor`).

An executor maps stage calls: ``submit("describe", unit)`` (one unit's fit and describe) and
``submit("score", unit, …)`` (one cell) each return a pending call whose ``result()`` the runner
takes **in run order**, so the run folder is written the same way whichever executor computed it
and however many workers it had. A pending call's result is the call's return value or a
:class:`~vprbench.engine.tasks.TaskFailure` — never an exception of the method's.

The worker processes (issue 28: all cores for independent work) each run one torch thread
(``threads``, the run's setting, as in this process), so float32 sums — and every number — are
those of the one-process run. A worker opens datasets from their spec and builds each
(method, seed) it is given once; frames come from the frame cache the runner filled before the
first call, descriptors travel as the cache's ``.npy`` files where the cache holds them. A worker
that dies costs only the parallelism: its call and every later one run in this process.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from vprbench.errors import ConfigError
from vprbench.worker_processes import cpus_available, start_worker
from vprbench.engine.tasks import DescribeResult, TaskContext, TaskFailure, Unit, describe_unit, guarded, score_task

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset
    from vprbench.engine.preflight import Prepared

#: Seconds an idle worker gets to exit at the end of a run before it is terminated.
WORKER_EXIT_SECONDS = 60


class Deferred:
    """A stage call run in this process when its result is first asked for (so in run order)."""

    def __init__(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        self.call: tuple | None = (fn, args, kwargs)
        self.value: Any = None

    def result(self) -> Any:
        if self.call is not None:
            fn, args, kwargs = self.call
            self.call = None
            self.value = fn(*args, **kwargs)
        return self.value

    def cancel(self) -> None:
        self.call = None


class LocalExecutor:
    """The local path: ``jobs = 1`` runs every call here, one after another, when the runner asks
    for its result; ``jobs > 1`` runs them on that many spawned worker processes (module docstring)."""

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(int(jobs), 1)
        self.parallel = self.jobs > 1
        self._pool: ProcessPoolExecutor | None = None
        self._futures: list[Future] = []
        self.lingering: dict[int, list[str]] = {}  # worker pid → threads of plugin code still running there

    def start(self, ctx: TaskContext, prep: "Prepared", log: Path | None = None) -> None:
        """Ready to take calls; ``log``: the run's ``run.log``, where the workers' lines go too. The
        calls made here use the runner's own datasets and methods (:func:`remote_call`)."""
        self.datasets = {d.name: d for d in prep.datasets}
        _WORKER.update(ctx=ctx, datasets=dict(self.datasets), methods=prep.methods)
        if self.parallel:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_init_worker, initargs=(ctx, log))

    def submit(self, kind: str, unit: Unit, *args: Any) -> Any:
        """The stage call ``kind`` (``describe``, ``score``, ``frames``) of ``unit``, pending."""
        if self._pool is None:
            return Deferred(remote_call, kind, unit, *args)
        try:
            future = self._pool.submit(_in_worker, kind, unit, *args)
        except (BrokenProcessPool, RuntimeError):  # a worker died earlier: the rest runs here
            return Deferred(remote_call, kind, unit, *args)
        self._futures.append(future)
        notes = getattr(self.datasets[unit.dataset], "order_notes", None)
        return _Pooled(future, lambda: remote_call(kind, unit, *args), notes, self.lingering)

    def frames(self, unit: Unit, plan: list) -> list[dict[str, dict[str, float]]]:
        """The frames stage of ``unit``'s dataset on the workers: one call per entry of its
        :meth:`~vprbench.datasets.base.Dataset.frame_plan` (a traversal split rendered or decoded
        into the frame cache, each file written atomically), all taken before this returns; each
        call's stage table, in plan order. A call whose worker died or raised runs again here (so a
        dataset's error is raised here, as under ``jobs = 1``)."""
        pending = [self.submit("frames", unit, *entry) for entry in plan]
        tables = []
        for entry, call in zip(plan, pending):
            table = call.result()
            tables.append(table if table is not None else frames_task(self.datasets[unit.dataset], *entry))
        return tables

    def close(self) -> None:
        """Stop the workers: they exit once idle; one still running a call (an interrupted or
        failed run) or kept alive by a thread of plugin code is terminated, not waited for."""
        _WORKER.update(ctx=None, datasets={}, methods=None)  # the run's datasets and methods are let go
        if self._pool is None:
            return
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        busy = not all(f.done() for f in self._futures)
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if not busy and process.pid not in self.lingering:
                process.join(WORKER_EXIT_SECONDS)
            if process.is_alive():
                process.terminate()
                process.join(5)
        if self.lingering:
            names = sorted({n for names in self.lingering.values() for n in names})
            print(f"warning: {len(names)} thread(s) that are not daemons were still running in a worker process "
                  f"when vprbench finished: {', '.join(names)}; exiting without waiting for them (a plugin that "
                  "starts a thread should make it a daemon or stop it)", file=sys.stderr)
        self._pool, self._futures = None, []


class _Pooled:
    """A call on a worker process; ``fallback`` runs it here where the worker died; ``notes``: the
    runner's copy of the dataset's notes, where the worker's copy adds its own (e.g. mixed sizes)."""

    def __init__(self, future: Future, fallback: Callable[[], Any], notes: list[str] | None,
                 lingering: dict[int, list[str]]) -> None:
        self.future, self.fallback, self.notes, self.lingering = future, fallback, notes, lingering
        self.value, self.done = None, False

    def result(self) -> Any:
        if not self.done:
            try:
                self.value, pid, threads = self.future.result()
                if threads:
                    self.lingering[pid] = threads
                for note in getattr(self.value, "notes", []) if self.notes is not None else []:
                    if note not in self.notes:
                        self.notes.append(note)
            except BrokenProcessPool:  # killed, out of memory: this call runs in this process
                self.value = self.fallback()
            self.done = True
        return self.value

    def cancel(self) -> None:
        self.future.cancel()


# ------------------------------------------------------------- processes other than the runner's
_WORKER: dict[str, Any] = {"ctx": None, "loaded": set()}


def _init_worker(ctx: TaskContext, log: Path | None) -> None:
    """A ``--jobs`` worker ignores Ctrl-C (the runner stops it), draws no progress bars, writes its
    lines (a training's epochs) to the run's ``run.log`` as the runner does, and runs as the
    runner's process does (:func:`worker_setup`)."""
    from vprbench.progress import logging_to

    start_worker(os.getppid())
    os.environ["VPRBENCH_PROGRESS"] = "0"
    if log is not None:
        _WORKER["log"] = logging_to(log)
        _WORKER["log"].__enter__()  # for the worker's life
    worker_setup(ctx)


def worker_setup(ctx: TaskContext) -> None:
    """A process other than the runner's, before its calls: the run's plugins (each loaded once
    per process), the allocator setting, the runner's torch threads and seeds; a new run's
    datasets are opened and its methods built once per process (:func:`remote_call`)."""
    import numpy as np
    import torch

    from vprbench.engine.allocator import keep_large_blocks
    from vprbench.engine.preflight import MethodCache
    from vprbench.plugins.method_registry import load_plugin

    keep_large_blocks()
    for plugin in ctx.cfg.plugins:
        if plugin not in _WORKER["loaded"]:
            load_plugin(plugin)
            _WORKER["loaded"].add(plugin)
    torch.set_num_threads(ctx.threads)
    torch.manual_seed(ctx.cfg.seed)
    np.random.seed(ctx.cfg.seed)
    if _WORKER["ctx"] != ctx:
        _WORKER.update(ctx=ctx, datasets={}, methods=MethodCache(ctx.cfg))


def open_dataset(cache: dict, unit: Unit):
    """The unit's dataset, opened once per process from its spec and typed parameters."""
    from vprbench.plugins.dataset_registry import get_dataset

    if unit.dataset not in cache:  # names are unique in a run; a new run starts a new cache
        cache[unit.dataset] = get_dataset(unit.spec, **unit.params)
    return cache[unit.dataset]


def frames_task(dataset: "Dataset", condition: str, split: str, group: list) -> dict[str, dict[str, float]]:
    """One frames-stage call: :meth:`~vprbench.datasets.base.Dataset.cache_group`; its stage table."""
    from vprbench.stages import recording

    with recording() as clock:
        dataset.cache_group(condition, split, group)
    return clock.table()


def remote_call(kind: str, unit: Unit, *args: Any) -> Any:
    """One stage call in a process other than the runner's, after :func:`worker_setup`: ``frames``
    (``None`` where it raised: the runner makes those frames again and reports the error),
    ``describe`` (the dataset opened and the method built once per process; its result carries
    the dataset's notes) or ``score``. The runner's own process makes its calls here too, with its
    own datasets and methods (:meth:`LocalExecutor.start`)."""
    import warnings

    ctx, datasets = _WORKER["ctx"], _WORKER["datasets"]
    if kind == "frames":
        try:
            return frames_task(open_dataset(datasets, unit), *args)
        except Exception:  # noqa: BLE001 - the runner's process makes these frames again, and reports its error
            return None
    if kind == "score":
        with warnings.catch_warnings():  # Ray's zero-copy arrays are read-only; the distances only read them
            warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
            result = guarded(score_task, ctx, unit, *args, fatal_output=True)
    else:
        ds = guarded(open_dataset, datasets, unit, fatal_output=True)
        if isinstance(ds, TaskFailure):
            return ds
        method = guarded(_WORKER["methods"].get, unit.method, unit.seed, unit.dataset, fatal_output=True)
        result = method if isinstance(method, TaskFailure) else describe_unit(ctx, unit, dataset=ds, method=method)
        if isinstance(result, DescribeResult):
            result.notes = list(getattr(ds, "order_notes", []))
    return result


def _in_worker(kind: str, unit: Unit, *args: Any) -> tuple[Any, int, list[str]]:
    """One stage call on a ``--jobs`` worker: ``(result, pid, threads)``, ``threads`` naming those
    that are no daemons and still run (plugin code's: the worker could not exit while they do).
    A describe result's descriptors travel as their cache files where the cache holds each one
    (read back by the score calls)."""
    import threading

    result = remote_call(kind, unit, *args)
    if hasattr(result, "concurrent"):  # its stages ran beside the runner's
        result.concurrent = True
    files = getattr(result, "files", None) or {}
    if files and set(files) == set(result.descriptors) and all(Path(p).is_file() for p in files.values()):
        result.descriptors = dict(files)
    threads = [repr(t.name) for t in threading.enumerate()
               if t is not threading.main_thread() and t.is_alive() and not t.daemon]
    return result, os.getpid(), threads


def default_jobs(threads: int, device: str) -> int:
    """``jobs = 0``: the CPUs this process may use divided by the torch threads per worker (one
    worker where torch chooses its own count, or on a CUDA device: one GPU, one process)."""
    if threads == 0 or device.startswith("cuda"):
        return 1
    return max(cpus_available() // threads, 1)


def run_jobs(cfg: Any) -> int:
    """The worker processes of a run: ``cfg.jobs``, or :func:`default_jobs` for ``0``."""
    return int(cfg.jobs) if cfg.jobs else default_jobs(cfg.threads, cfg.device)


def make_executor(name: str, address: str | None = None, jobs: int = 1, **kwargs: Any):
    """The executor called ``name`` (``local`` with ``jobs`` workers, or ``ray``: the only values
    ``RunConfig.executor`` takes)."""
    if name == "local":
        if address:
            raise ConfigError("--address is for --executor ray (the Ray cluster to run on); leave it out or add "
                              "--executor ray")
        return LocalExecutor(jobs)
    from vprbench.engine.ray_executor import RayExecutor

    return RayExecutor(address, **kwargs)
