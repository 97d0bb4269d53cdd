"""The run's stage calls, each a function of plain data that *returns* what it computed.

Two stages run per (dataset, method, seed) unit (docs/architecture.md, "A run's data path"):

* :func:`describe_unit` — fit the method (or load its cached checkpoint file), then describe every
  condition's test frames (or read the descriptor files of the cache): the fit and the
  descriptors a later stage reads. A complete cache entry is the stage's output: nothing is
  recomputed for it.
* :func:`score_task` — one (reference, query) cell: distances, both matchers, metrics and
  predictions from the descriptors (arrays, or the files :func:`describe_unit` left).

The runner (:mod:`vprbench.engine.runner`) alone writes the run folder; an executor
(:mod:`vprbench.engine.executors`) decides where the calls run. A call in another process gets a
:class:`TaskContext` and a :class:`Unit` and opens the dataset itself (``get_dataset(spec,
**params)``, the path the preflight checks took), so frames never travel between processes.

A method's own failure is not raised out of a call: :func:`guarded` turns it into a
:class:`TaskFailure` (``skipped`` or ``failed``, with the reason the run records), so one
method's problem never costs the others their work, wherever it ran.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from vprbench.engine.config import RunConfig, learned_matchers, matcher_configs
from vprbench.errors import MethodError, MethodUnavailable, VprbenchError
from vprbench.plugins.containment import contained_reason, kept_process_state, stop_exception
from vprbench.scoring.cell_scoring import NonFiniteDistances, score_cell
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import MatchResult
from vprbench.scoring.settings import CellSettings
from vprbench.scoring.metrics import PRCurve
from vprbench.stages import add_stages, recording, stage
from vprbench.store.atomic import OutputError

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset
    from vprbench.engine.fitting import FitOutcome
    from vprbench.plugins.method import Method


@dataclass(frozen=True)
class TaskContext:
    """What every task of a run needs besides its own arguments (plain, picklable data).

    Attributes:
        cfg: the run's configuration after preflight (device resolved, parameters typed).
        threads: torch intra-op threads of the driver; a remote worker uses the same number, as
            float32 sums (and so descriptors, and the runtime fingerprint) depend on it.
    """

    cfg: RunConfig
    threads: int


@dataclass(frozen=True)
class Unit:
    """One (dataset, method, seed) of the grid, as any process opens it: the dataset's ``spec``
    (name or folder) and typed ``params``, its ``dataset`` name in results, the method and seed."""

    spec: str
    params: dict[str, Any] = field(compare=False, hash=False)  # the name is unique in a run
    dataset: str = ""
    method: str = ""
    seed: str = ""
    recall_over: str = field(default="matchable", compare=False)  # recall@N's denominator on it (metrics.recall_over)

    @property
    def seed_arg(self) -> int | None:
        """The unit's seed as a number, ``None`` for a method without seeds."""
        return int(self.seed) if self.seed else None


@dataclass
class TaskFailure:
    """A task that did not produce its result, and why.

    Attributes:
        status: ``skipped`` (the method cannot run here), ``failed`` (it raised), or ``fatal``
            (an output that cannot be written: the run stops, as in the local executor).
        reason: the one-line reason recorded in ``methods.csv`` and ``run.json``.
        trace: the traceback of an unexpected error (written to ``errors.log``), else ``""``.
    """

    status: str
    reason: str
    trace: str = ""
    fit: Any = None  # the unit's FitOutcome where its fit succeeded and its describe failed


@dataclass
class DescribeResult:
    """Descriptors of every condition's test frames of one unit, and the method row fields.

    Attributes:
        descriptors: condition → ``(N, D)`` float32 (or the ``.npy`` file holding it, where the
            result crossed processes and the descriptor cache has the entry).
        row: ``methods.csv`` fields measured here (timing, descriptor size, warnings, extra).
        timing: ``run.json`` timings of the unit (``ms_per_image``: describe time per frame on this
            run's device and threads; ``descriptors_from_cache``: the conditions read from the cache).
        warnings: why these descriptors cannot tell places apart (empty if they can).
    """

    descriptors: dict[str, np.ndarray | Path]
    row: dict[str, Any]
    timing: dict[str, Any]
    warnings: list[str]
    stages: dict[str, dict[str, float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # the dataset's notes, where another process opened it
    fit: "FitOutcome | None" = None  # the fit the descriptors were made with (its own stages)
    files: dict[str, Path] = field(default_factory=dict)  # condition → descriptor file in the cache
    concurrent: bool = False  # ``stages`` ran in another process, beside this one
    #: Matchers learned on training descriptors (:mod:`~vprbench.engine.sequence_fitting`): matcher →
    #: condition → ``(N, D')``, matcher → why it has none, matcher → what its fit recorded.
    learned: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    learned_skip: dict[str, str] = field(default_factory=dict)
    learned_record: dict[str, Any] = field(default_factory=dict)
    condition: dict[str, Any] = field(default_factory=dict)  # run.json diagnostics: the condition probe


@dataclass
class CellResult:
    """One scored (reference, query) cell: a metrics row per matcher, PR curves, predictions.

    ``seconds`` is distances + matchers + metrics wall time for the ``n_queries`` queries; ``notes``:
    lines for the run log (how a tiled cell used its memory)."""

    ref: str
    query: str
    rows: dict[str, dict[str, Any]]
    curves: dict[str, PRCurve]
    predictions: dict[str, MatchResult] = field(default_factory=dict)
    seconds: float = 0.0
    n_queries: int = 0
    notes: list[str] = field(default_factory=list)
    stages: dict[str, dict[str, float]] = field(default_factory=dict)
    concurrent: bool = False


def guarded(fn: Callable[..., Any], *args: Any, fatal_output: bool = False, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, or a :class:`TaskFailure` for a method's own failure.

    ``OutputError`` stops the run: re-raised, or (``fatal_output``, in a remote worker whose
    exception types the driver should not have to unwrap) returned as a ``fatal`` failure.
    """
    unit = next((a for a in args if isinstance(a, Unit)), None)
    name = unit.method if unit else next((getattr(a, "name", "?") for a in args if hasattr(a, "describe")), "?")
    what = f"method {name!r} ({fn.__name__.removesuffix('_task')})"
    try:
        with kept_process_state(what):  # a chdir, umask, thread count… of its code ends with it
            return fn(*args, **kwargs)
    except MethodUnavailable as exc:
        return TaskFailure("skipped", str(exc))
    except OutputError as exc:
        if fatal_output:
            return TaskFailure("fatal", str(exc))
        raise
    except Exception as exc:  # noqa: BLE001 - one method's failure must not lose the others' work
        if isinstance(exc, VprbenchError):
            return TaskFailure("failed", str(exc))
        return TaskFailure("failed", f"{type(exc).__name__}: {exc}", traceback.format_exc())
    except BaseException as exc:  # sys.exit(), a KeyboardInterrupt it raised itself, GeneratorExit…
        if stop_exception(exc):  # a real Ctrl-C stops the run, keeping what it finished
            raise
        return TaskFailure("failed", contained_reason(exc), traceback.format_exc())


# ----------------------------------------------------------------------------------- tasks
def fit_task(ctx: TaskContext, unit: Unit, *, dataset: "Dataset", method: "Method") -> "FitOutcome":
    """Fit ``method`` on ``dataset``'s training split, or load its cached checkpoint.

    Raises:
        MethodUnavailable: a learned method on a dataset without training frames, or the
            method's own ``prepare()`` says it cannot run here (e.g. missing weights).
    """
    from vprbench.engine.fitting import ensure_fitted

    if method.learned and not dataset.has_train():
        raise MethodUnavailable(f"dataset {dataset.name!r} has no training frames for the learned method {unit.method!r}")
    with recording("fit") as clock:
        method.prepare()  # e.g. missing weights: skip before rendering or decoding any frame
        fit = ensure_fitted(method, dataset)
    fit.stages = clock.table()
    return fit


def describe_unit(ctx: TaskContext, unit: Unit, *, dataset: "Dataset", method: "Method") -> Any:
    """The describe stage of one unit: :func:`fit_task`, then :func:`describe_task` with the fitted
    ``method`` (one object for both). Returns the :class:`DescribeResult` (its ``fit`` set), or the
    :class:`TaskFailure` of whichever step failed."""
    fit = guarded(fit_task, ctx, unit, dataset=dataset, method=method)
    if isinstance(fit, TaskFailure):
        return fit
    described = guarded(describe_task, ctx, unit, fit, dataset=dataset, method=method)
    described.fit = fit  # a failed describe keeps the fit's files (TaskFailure.fit)
    if isinstance(described, DescribeResult) and learned_matchers(ctx.cfg):  # --matchers seqnet…: none by default
        _fit_learned(ctx, unit, fit, described, dataset, method)
    return described


def _fit_learned(ctx: TaskContext, unit: Unit, fit: "FitOutcome", described: DescribeResult, dataset: "Dataset",
                 method: "Method") -> None:
    """:func:`~vprbench.engine.sequence_fitting.fit_sequence_matchers` into ``described`` (whose
    ``fit`` succeeded: a failed fit fails the describe too)."""
    from vprbench.engine.sequence_fitting import fit_sequence_matchers

    seed = unit.seed_arg if unit.seed_arg is not None else ctx.cfg.seed
    specs, configs = learned_matchers(ctx.cfg), dict(matcher_configs(ctx.cfg))
    with recording("fit") as clock:
        learned = guarded(fit_sequence_matchers, specs, configs, seed, method, dataset, fit.identity[:8],
                          described.descriptors)
    if isinstance(learned, TaskFailure):  # the method's own describe() failed on its training frames
        described.learned_skip = {s.name: f"matcher {s.name!r}: {learned.reason}" for s in specs}
        return
    described.learned, described.learned_skip, described.learned_record = learned
    for kind, seconds in clock.table().items():
        described.stages[kind] = add_stages(described.stages.get(kind, {}), seconds)


def describe_task(ctx: TaskContext, unit: Unit, fit: "FitOutcome", *, dataset: "Dataset", method: "Method") -> DescribeResult:
    """Describe every condition's test frames with the fitted ``method`` (descriptor cache first)."""
    import torch

    from vprbench.engine.condition_stage import probe_record, scored_descriptors
    from vprbench.engine.describing import degenerate_warnings

    tag, seed = fit.identity[:8], unit.seed_arg or 0
    with recording("describe") as clock:
        # remove_condition is applied here, by the engine, to any method (docs/condition-invariance.md)
        described, removal = scored_descriptors(method, dataset, checkpoint_tag=tag, seed=seed)
        transform, condition = (None, {}) if removal is None else (removal.transform, {"inlp": removal.record})
        warnings = degenerate_warnings(described.descriptors, method.metric)
        extra = method.test_metrics(_FramesByCondition(dataset, method)) if method.reads_frames else {}
        condition.update(probe_record(method, dataset, checkpoint_tag=tag, seed=seed, transform=transform))
    any_desc = next(iter(described.descriptors.values()))
    timing = {"ms_per_image": described.ms_per_image, "timed_frames": described.timed_frames,
              "device": str(method.device), "threads": torch.get_num_threads(),
              "batch_size": getattr(method, "batch_size", None)}
    row = {**timing, "fit_seconds": fit.fit_seconds, "bytes_per_descriptor": any_desc.shape[1] * any_desc.itemsize,
           "descriptor_dim": any_desc.shape[1], "descriptor_dtype": str(any_desc.dtype),
           "n_described": described.n_frames, "extra": extra, "warnings": "; ".join(warnings)}
    run_timing = {"fit_seconds": fit.fit_seconds, "fit_from_cache": fit.from_cache,
                  "describe_seconds": described.seconds, "descriptors_from_cache": described.from_cache, **timing}
    return DescribeResult(described.descriptors, row, run_timing, warnings, clock.table(), files=dict(described.files),
                          condition=condition)


class _FramesByCondition(Mapping):
    """Condition → the method's own copy of its test frames, made when it is read (one condition
    at a time in memory besides the dataset's shared, read-only frames)."""

    def __init__(self, dataset: "Dataset", method: "Method") -> None:
        self.dataset, self.method = dataset, method

    def __getitem__(self, condition: str) -> np.ndarray:
        if condition not in self.dataset.conditions:
            raise KeyError(condition)
        return self.dataset.frames(condition, "test", self.method.input_size, self.method.color).copy()

    def __iter__(self):
        return iter(self.dataset.conditions)

    def __len__(self) -> int:
        return len(self.dataset.conditions)


def score_task(ctx: TaskContext, unit: Unit, descriptors: dict[str, np.ndarray], ref: str, query: str, metric: str,
               gt: GroundTruth, skip: dict[str, str], learned: dict[str, dict[str, np.ndarray]] | None = None
               ) -> CellResult:
    """Score the cell ``ref → query`` of a described unit (``descriptors``: condition →
    ``(N, D)``, :attr:`DescribeResult.descriptors`) with every matcher of the run; ``learned``:
    :attr:`DescribeResult.learned` (the sequence descriptors of matchers fitted on training frames).
    The cell's settings are made here, in the process that scores it, from the run's
    configuration (a plugin matcher's config class is that process's own).

    Raises:
        MethodError: the distances have NaN/inf values (the method's descriptors are broken), on
            the dense and the tiled path alike.
    """
    cfg = ctx.cfg
    r, q = array_of(descriptors[ref]), array_of(descriptors[query])
    predictions: dict[str, MatchResult] = {}
    t0 = time.perf_counter()
    settings = CellSettings(cfg.matcher, cfg.single_confidence, tuple(cfg.metrics.recall_at), unit.recall_over,
                            cfg.metrics.soft_ground_truth, memory_mb=cfg.matcher.memory_mb, workers=_scoring_workers(cfg),
                            matchers=tuple(cfg.matchers) or None, matcher_configs=matcher_configs(cfg))
    with recording("metrics") as clock:
        try:
            rows, curves, notes = score_cell(r, q, metric, gt, settings, skip=skip, predictions=predictions, timer=stage,
                                             learned={n: (c[ref], c[query]) for n, c in (learned or {}).items()})
        except NonFiniteDistances as exc:
            raise MethodError(f"method {unit.method!r}: the {metric} distances between {ref!r} and {query!r} "
                              f"have {exc.count} NaN/inf values; check its descriptors") from None
    return CellResult(ref, query, rows, curves, predictions, time.perf_counter() - t0, len(q), notes, clock.table())


def _scoring_workers(cfg: RunConfig) -> int:
    """How many processes of this machine may score cells at once: the local executor's ``--jobs``
    workers (they share the tiled matcher's default budget); 1 for Ray, whose tasks own a node."""
    from vprbench.engine.executors import run_jobs

    return run_jobs(cfg) if cfg.executor == "local" else 1


def array_of(descriptors: np.ndarray | Path) -> np.ndarray:
    """Descriptors as an array: given, or read back from the descriptor file the describe stage left."""
    return descriptors if isinstance(descriptors, np.ndarray) else np.load(descriptors, allow_pickle=False)
