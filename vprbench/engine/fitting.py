"""Train learned methods once and cache their checkpoints.

The file is the ``fitted`` checkpoint envelope of :mod:`vprbench.store.checkpoints`.
Checkpoint path: ``<cache>/checkpoints/<dataset>-<dataset fp>/<method>-<training fp>[-<runtime>].pt``.
The training fingerprint covers config, seed and code; ``<runtime>`` (torch methods) covers the
torch version, thread count and device, which change the learned weights. A changed anything
trains anew; an unchanged one is reused. Per-epoch partial checkpoints (for resuming an
interrupted training) live beside it in a folder of the same name. Two runs needing the same
checkpoint take turns (a lock): the second waits and loads what the first saved. A checkpoint that
cannot be loaded is reported, deleted and trained again.
"""
from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from vprbench.store.cache import cache_root, cache_writable, damaged, fingerprint
from vprbench.plugins.method import FitReport, Method
from vprbench.store.atomic import atomic_write, locked, sha256_file
from vprbench.store.checkpoints import checkpoint_bytes, envelope, load_checkpoint, open_envelope
from vprbench.store.path_names import cache_component
from vprbench.plugins.epoch_loop import discard_partial


@dataclass
class FitOutcome:
    """What fitting a method gave the runner to record (plain data: it crosses processes).

    Attributes:
        checkpoint: the cached checkpoint (learned methods), else ``None``.
        fit_seconds: training wall time, every resumed segment included (``None``: nothing to fit).
        from_cache: the checkpoint was loaded, not trained now.
        provenance: how the weights were made (torch version, threads, device, fit seconds).
        log: one dict per epoch (written to the run's ``training/``).
        diagnostics: the fit's end-of-training diagnostics (:class:`~vprbench.plugins.method.FitReport`).
        stages: the fit stage's :meth:`~vprbench.stages.StageClock.table` (wall and CPU seconds).
    """

    checkpoint: Path | None
    fit_seconds: float | None
    from_cache: bool
    provenance: dict[str, Any] = field(default_factory=dict)
    log: list[dict[str, float]] = field(default_factory=list)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    stages: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def identity(self) -> str:
        """Content hash of the checkpoint (keys the descriptors made from it); ``""`` without one."""
        return sha256_file(self.checkpoint)[:16] if self.checkpoint is not None and self.checkpoint.is_file() else ""


def checkpoint_path(method: Method, dataset) -> Path:
    runtime = method.runtime_identity()
    tag = f"-{fingerprint(runtime, 8)}" if runtime else ""
    return (cache_root() / "checkpoints" / f"{cache_component(dataset.name)}-{dataset.fingerprint()}"
            / f"{cache_component(method.name)}-{method.training_fingerprint()}{tag}.pt")


def _load(method: Method, path: Path) -> FitOutcome | None:
    """The cached checkpoint at ``path`` loaded into ``method``, or ``None`` (absent or damaged)."""
    if not path.is_file():
        return None
    try:
        state = open_envelope(load_checkpoint(path), "fitted", method.name, "")  # weights only: runs nothing
        method.load_state_dict(state["state"])
    except Exception as exc:  # noqa: BLE001 - truncated, empty, or not ours: train again
        damaged(path, f"cannot be loaded: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        return None
    return FitOutcome(path, float(state.get("fit_seconds", 0.0)), True, dict(state.get("provenance") or {}),
                      list(method.training_log), dict(state.get("diagnostics") or {}))


def ensure_fitted(method: Method, dataset, *, force: bool = False) -> FitOutcome:
    """Load the cached checkpoint of ``method`` on ``dataset``, or fit and store it.

    Methods that learn nothing still get ``fit`` called (a no-op by default) and no checkpoint.
    ``fit_seconds`` of a training resumed after an interruption includes the earlier part.
    """
    if not method.learned:
        # Not checkpointed; a plugin may still override fit() (e.g. a PCA projection) without
        # declaring itself learned, so call it when there is something to fit on.
        if type(method).fit is Method.fit or not dataset.has_train():
            return FitOutcome(None, None, False)
        t0 = time.perf_counter()
        report = method.fit(dataset.train_set(method.input_size, method.color))
        return FitOutcome(None, time.perf_counter() - t0, False, log=list(report.log) if report else [])
    path = checkpoint_path(method, dataset)
    if not cache_writable():
        return _fit(method, dataset, None)
    with locked(path):  # a second run on this cache waits here, then loads the first's checkpoint
        loaded = None if force else _load(method, path)
        return loaded or _fit(method, dataset, path)


def _call_fit(method: Method, train, workdir: Path | None) -> FitReport | None:
    """``method.fit(train, workdir)``; a plugin written as ``fit(self, train)`` (no resumable state)
    is called without the folder rather than refused."""
    try:
        params = inspect.signature(method.fit).parameters
    except (TypeError, ValueError):
        params = {}
    takes_workdir = len(params) >= 2 or any(p.kind == p.VAR_POSITIONAL for p in params.values())
    return method.fit(train, workdir) if takes_workdir else method.fit(train)


def _fit(method: Method, dataset, path: Path | None) -> FitOutcome:
    workdir = path.with_suffix("") if path is not None else None  # partial checkpoints live here
    train = dataset.train_set(method.input_size, method.color)
    t0 = time.perf_counter()
    report = _call_fit(method, train, workdir) or FitReport(list(method.training_log))
    seconds = time.perf_counter() - t0 + report.resumed_seconds
    provenance = {**method.runtime_identity(), "fit_seconds": seconds}
    diagnostics = dict(getattr(report, "diagnostics", None) or {})
    if path is None:
        return FitOutcome(None, seconds, False, provenance, report.log, diagnostics)
    data = checkpoint_bytes(envelope("fitted", method.name, state=method.state_dict(), fit_seconds=seconds,
                                     config=method.config_dict(), dataset=dataset.name, seed=method.seed,
                                     provenance=provenance, diagnostics=diagnostics), f"method {method.name!r}")
    with atomic_write(path) as fh:
        fh.write(data)
    discard_partial(workdir)
    return FitOutcome(path, seconds, False, provenance, report.log, diagnostics)
