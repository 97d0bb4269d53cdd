"""``--executor ray``: the run's stage calls as Ray tasks, on a cluster or a local Ray instance.

Each describe (:meth:`RayExecutor.submit`) is one Ray task (the unit's fit and describe, a GPU
where the method is torch and the device CUDA) with two returns: the small summary for the runner
and the descriptors for the score tasks only, so they never travel to the runner. Each score is a
Ray task whose input is that descriptors reference; Ray schedules the tasks as their inputs become
ready, anywhere in the cluster. The runner takes results in run order, as from the local executor
(:mod:`vprbench.engine.executors`), so the run folder is the same.
Workers that die are retried (:data:`MAX_RETRIES`); a method's own error is never retried (it is a
:class:`~vprbench.engine.tasks.TaskFailure`).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from vprbench.errors import ConfigError
from vprbench.engine.executors import remote_call, worker_setup
from vprbench.engine.tasks import TaskContext, TaskFailure, Unit, guarded

if TYPE_CHECKING:
    from vprbench.engine.preflight import Prepared

#: Times Ray reruns a task whose worker died (killed, out of memory, node lost).
MAX_RETRIES = 3


def _remote(ctx: TaskContext, kind: str, unit: Unit, *args: Any):
    """In a Ray worker: :func:`~vprbench.engine.executors.remote_call` after the process is set up
    for the run; a describe returns ``(summary, descriptors)``, the descriptors apart."""
    def body(unit: Unit, *args: Any) -> Any:
        worker_setup(ctx)
        return remote_call(kind, unit, *args)

    result = guarded(body, unit, *args, fatal_output=True)
    if isinstance(result, TaskFailure):
        return result if kind == "score" else (result, result)
    result.concurrent = True
    if kind == "score":
        return result
    descriptors, result.descriptors = result.descriptors, {}
    return result, descriptors


def node_needs(ctx: TaskContext) -> list[str]:
    """Paths every node must see at the same place: dataset folders, the data root, plugin files."""
    cfg = ctx.cfg
    paths = [s for s in cfg.datasets if "/" in s or s.startswith(".") or Path(s).expanduser().is_dir()]
    if cfg.data_root:
        paths.append(cfg.data_root)
    paths += [p for p in cfg.plugins if p.endswith(".py")]
    return [str(Path(p).expanduser().resolve()) for p in paths]


def _check_node(paths: list[str]) -> dict[str, Any]:
    import socket

    from vprbench._version import __version__

    return {"host": socket.gethostname(), "version": __version__, "missing": [p for p in paths if not Path(p).exists()]}


class _RayPending:
    """A submitted Ray task; ``result()`` is its value, or a ``TaskFailure`` where Ray gave up."""

    def __init__(self, executor: "RayExecutor", ref: Any, kind: str, descriptors: Any = None) -> None:
        self.executor, self.ref, self.kind, self.descriptors = executor, ref, kind, descriptors

    def result(self) -> Any:
        ray = self.executor.ray
        try:
            return ray.get(self.ref)
        except ray.exceptions.RayError as exc:  # retries exhausted (the worker died each time), or cancelled
            return TaskFailure("failed", f"Ray task {self.kind} failed after {self.executor.max_retries} retries: "
                                         f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")

    def cancel(self) -> None:
        self.executor.ray.cancel(self.ref)


class RayExecutor:
    """Stage calls on Ray (module docstring).

    Args:
        address: a running cluster's address (``ray.init(address=…)``); ``None`` starts a local
            instance on this machine (unless the caller already initialised Ray, which is reused).
        init_kwargs: extra ``ray.init`` arguments for a local instance (tests: ``num_cpus=2``).
    """

    name = "ray"
    parallel = True

    def __init__(self, address: str | None = None, init_kwargs: dict[str, Any] | None = None,
                 max_retries: int = MAX_RETRIES) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("--executor ray needs Ray: pip install \"vprbench[ray]\" (or pip install ray), "
                              "or run with --executor local") from None
        self.ray, self.address, self.max_retries = ray, address, max_retries
        self.init_kwargs = dict(init_kwargs or {})
        self._owned = False
        self._pending: list[_RayPending] = []

    def start(self, ctx: TaskContext, prep: "Prepared", log: Path | None = None) -> None:
        ray = self.ray  # (``log``: workers' lines reach the driver's console through Ray, not run.log)
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": True, **self.init_kwargs}
            try:
                ray.init(address=self.address, **kwargs)
            except ConnectionError as exc:
                raise ConfigError(f"cannot connect to the Ray cluster at {self.address!r} ({exc}); start it with "
                                  "`ray start --head` and pass its address (--address HOST:6379), or leave "
                                  "--address out for a local Ray instance") from None
            self._owned = True
        self.ctx, self.methods = ctx, prep.methods
        self._ctx_ref = ray.put(ctx)
        self._check_nodes(ctx)
        opts = {"max_retries": self.max_retries, "retry_exceptions": False}
        self._remote = ray.remote(**opts)(_remote)

    def _check_nodes(self, ctx: TaskContext) -> None:
        """Every alive node imports this vprbench and sees the run's dataset folders and plugin
        files at the same paths; otherwise one error naming each node and what it lacks."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from vprbench._version import __version__

        ray = self.ray
        paths = node_needs(ctx)
        check = ray.remote(num_cpus=0, max_retries=1)(_check_node)
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = {n["NodeManagerAddress"]: check.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["NodeID"], soft=False)).remote(paths) for n in nodes}
        problems = []
        for addr, ref in refs.items():
            try:
                info = ray.get(ref, timeout=120)
            except Exception as exc:  # noqa: BLE001 - e.g. vprbench not importable on that node
                problems.append(f"node {addr}: cannot run vprbench ({type(exc).__name__}: {str(exc).splitlines()[0]})")
                continue
            if info["version"] != __version__:
                problems.append(f"node {addr}: vprbench {info['version']}, the driver has {__version__}")
            if info["missing"]:
                problems.append(f"node {addr}: missing {', '.join(info['missing'])}")
        if problems:
            raise ConfigError("the Ray cluster cannot run this benchmark: " + "; ".join(problems) + ". Every node "
                              "needs the same vprbench version, the dataset folders and plugin files at the same "
                              "paths as on the driver, and a writable $VPRBENCH_CACHE (see README, Running on a cluster)")

    def _track(self, pending: _RayPending) -> _RayPending:
        self._pending.append(pending)
        return pending

    def submit(self, kind: str, unit: Unit, *args: Any) -> _RayPending:
        """One Ray task; a describe gets a GPU for a learned or torch method under ``--device cuda``
        and returns its descriptors apart (``pending.descriptors``, the score tasks' input)."""
        if kind == "score":
            return self._track(_RayPending(self, self._remote.options(num_cpus=1).remote(self._ctx_ref, kind, unit,
                                                                                         *args), kind))
        method = self.methods.get(unit.method, unit.seed)
        gpu = self.ctx.cfg.device.startswith("cuda") and (method.learned or method.device_dependent)
        summary, descriptors = self._remote.options(num_returns=2, num_cpus=1, num_gpus=1 if gpu else 0).remote(
            self._ctx_ref, kind, unit)
        return self._track(_RayPending(self, summary, kind, descriptors))

    def close(self) -> None:
        for pending in self._pending:
            pending.cancel()
        self._pending.clear()
        if self._owned:
            self.ray.shutdown()
            self._owned = False
