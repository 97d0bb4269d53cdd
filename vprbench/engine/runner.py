"""The runner: the one place that knows the whole order of a benchmark run.

A run is stages that hand each other files (docs/architecture.md, "A run's data path"; hloc's shape):

1. **preflight** (:func:`~vprbench.engine.preflight.prepare`): every check, every method built
   once per (method, seed), every pair's ground truth made once;
2. **frames**, per dataset: each traversal split decoded once for every size the run's methods
   want, into the frame cache (:meth:`~vprbench.datasets.base.Dataset.cache_frames`);
3. **describe**, per (dataset, method, seed) unit: fit (a checkpoint file) and describe (a
   descriptor file per condition) — :func:`~vprbench.engine.tasks.describe_unit`;
4. **score**, per condition pair of the unit not yet in ``metrics.csv``: distances, matchers,
   metrics, predictions — :func:`~vprbench.engine.tasks.score_task`;
5. the unit's results written to the run folder (:class:`~vprbench.engine.unit_writer.Writer`): rows appended.

A stage whose output is complete is skipped: a cached checkpoint is loaded, a cached descriptor
file read, a cell already in ``metrics.csv`` (a resumed run) not scored again. The executor
(:mod:`vprbench.engine.executors`) maps the describe and score calls — here, on ``--jobs``
worker processes, or on Ray; the units that fit are handed over first (:func:`fits_first`) — and
the loop below takes their results **in run order** (datasets, then methods and seeds, then
condition pairs), so the run folder is the same bytes whichever executor ran them, in whatever
order; nothing is re-sorted afterwards.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from vprbench.store.cache import anchor_cache_root, fingerprint
from vprbench.engine.config import EXECUTION_KEYS, RunConfig
from vprbench.engine.executors import make_executor, run_jobs
from vprbench.scoring.soft_ground_truth import has_soft
from vprbench.engine.preflight import MethodCache, Prepared, prepare
from vprbench.progress import logging_to, say
from vprbench.store.path_names import check_run_id
from vprbench.store.provenance import git_commit, machine, source_info, versions
from vprbench.store.protocol import build_protocol, write_protocol_csv
from vprbench.plugins.containment import kept_process_state, watching_interrupts
from vprbench.plugins.method import Method
from vprbench.engine.resume import cell_inputs, open_run_folder
from vprbench.store.run_format import RUN_LOG, method_key, scoring_record
from vprbench.engine.tasks import TaskContext, TaskFailure
from vprbench.engine.threads import cpu_policy
from vprbench.engine.timings import RunTimings
from vprbench.engine.unit_writer import UnitState, Writer
from vprbench.stages import StageClock, recording, stage

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset


@dataclass
class RunSummary:
    path: Path
    failed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    resumed: bool = False


def run(cfg: RunConfig, out_dir: Path, *, run_id: str | None = None, resume: bool = True, command: str = "",
        startup_seconds: float = 0.0) -> RunSummary:
    """Run the benchmark described by ``cfg`` into ``out_dir/<run-id>``.

    A partial run with the same config is resumed unless ``resume`` is false or ``run_id`` names
    another folder. Errors in the configuration, datasets or method names are raised before any
    work starts; a method that fails or is unavailable is recorded and the others go on.
    ``cfg.executor`` and ``cfg.jobs`` pick where the stage calls run; the run folder is written
    here, by this process alone, whichever it is. ``startup_seconds``: what the command spent
    before calling this (its imports), recorded as the run's ``startup`` stage.
    """
    if run_id is not None:
        check_run_id(run_id)  # one folder under out_dir, or an error before any work
    # Paths are fixed before any method code runs: a plugin that changes the working directory
    # moves neither the run folder nor the cache.
    out_dir = Path(os.path.abspath(os.path.expanduser(out_dir)))
    anchor_cache_root()
    with watching_interrupts(), recording() as clock:
        return _run(cfg, out_dir, run_id, resume, command, clock, startup_seconds)


def _run(cfg: RunConfig, out_dir: Path, run_id: str | None, resume: bool, command: str, clock: StageClock,
         startup_seconds: float) -> RunSummary:
    started = (time.perf_counter(), time.process_time())
    with stage("preflight"):
        prep = prepare(cfg)
        jobs = run_jobs(cfg)
        executor = make_executor(cfg.executor, cfg.ray_address, jobs)  # before any folder: a missing Ray is one line
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)

        config_dict = run_key(cfg, prep.names)
        plan = seed_plan(prep.names, cfg, prep.methods)
        inputs = {}
        for ds in prep.datasets:
            for n, s in plan:
                with kept_process_state(f"method {n!r} (fingerprint)"):
                    inputs[method_key(ds.name, n, s)] = cell_inputs(ds, prep.methods.get(n, s))
        folder, resumed = open_run_folder(out_dir, run_id, resume, config_dict, inputs)
    record = _record(cfg, prep, folder.read_record() if resumed else {}, folder.run_id, command, config_dict,
                     inputs, jobs, plan)
    timings = RunTimings(record["timings"], clock, startup_seconds, executor.parallel, started)
    folder.write_record(record)
    write_protocol_csv(folder.path, record)
    summary = RunSummary(path=folder.path, resumed=resumed)
    with logging_to(folder.path / RUN_LOG):
        say(f"run {folder.run_id}: {command or 'vprbench run'}")
        if resumed:
            say(f"resuming run {folder.run_id} ({len(folder.done_cells())} cells already done)")
        writer = Writer(prep, folder, record, summary, timings, inputs)
        try:
            executor.start(TaskContext(cfg, torch.get_num_threads()), prep, folder.path / RUN_LOG)
            units = _open_units(cfg, prep, plan, writer, executor)
            pending = {id(u): executor.submit("describe", u.unit) for u in fits_first(units)}
            for u in units:  # taken in run order, whichever order the workers ran them
                _score_unit(executor, writer, u, pending[id(u)])
        finally:
            executor.close()
            writer.write_record()
        record["status"] = "complete"
        record["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        writer.write_record()
    return summary


def run_key(cfg: RunConfig, names: list[str]) -> dict[str, Any]:
    """The configuration a run folder belongs to (``run.json`` ``config``, fingerprinted): ``cfg``
    with the resolved method ``names``, without what changes no number."""
    config_dict = dataclasses.asdict(cfg)
    for key in EXECUTION_KEYS:  # where tasks run changes no number: a run resumes under either executor
        config_dict.pop(key)
    config_dict["matcher"].pop("memory_mb")  # nor does the tiled matcher's budget: recorded apart
    for key in ("matchers", "matcher_config"):  # the default matchers: the record of runs before --matchers
        if not config_dict[key]:
            config_dict.pop(key)
    config_dict["methods"] = names
    return config_dict


def _record(cfg: RunConfig, prep: Prepared, record: dict[str, Any], run_id: str, command: str,
            config_dict: dict[str, Any], inputs: dict[str, Any], jobs: int, plan: list[tuple[str, str]]
            ) -> dict[str, Any]:
    """``run.json`` as the run starts (``record``: what a resumed run's folder holds), with the
    protocol card (docs/results-format.md)."""
    record.update({
        "run_id": run_id,
        "created": record.get("created") or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "status": "partial",
        "command": command,
        "config": config_dict,
        "config_fingerprint": fingerprint(config_dict),
        "seed": cfg.seed,
        "seeds": cfg.run_seeds(),
        "threads": torch.get_num_threads(),
        "cpu_policy": cpu_policy(cfg.threads),
        "executor": {**{key: getattr(cfg, key) for key in EXECUTION_KEYS},
                     "jobs": jobs if cfg.executor == "local" else None},  # the worker processes it had
        "matcher_memory_mb": cfg.matcher.memory_mb,  # None: half the memory available as each tiled cell starts
        "datasets": {d.name: {**d.info(), "pairs": [list(p) for p in prep.pairs[d.name]],
                              "recall_over": cfg.metrics.over_for(d), **_soft_record(d, cfg, prep)}
                     for d in prep.datasets},
        "scoring": scoring_record(cfg.matchers or None),
        "inputs": inputs,
        "methods": record.get("methods") or {},
        "versions": versions(),
        "git_commit": git_commit(),
        "source": source_info(),
        "machine": machine(),
        "timings": record.get("timings") or {},
    })
    sizes = {n: "{}×{} {}".format(*m.input_size, m.color) for n, s in plan for m in [prep.methods.get(n, s)]}
    record["protocol"] = build_protocol(record, sizes)
    return record


def _open_units(cfg: RunConfig, prep: Prepared, plan: list[tuple[str, str]], writer: Writer,
                executor: Any) -> list[UnitState]:
    """Every unit with work left, in run order, registered in ``run.json``; then the frames stage
    of each dataset (charged to the first unit that reads its frames), on the ``executor``'s
    workers where it has them and can (the local executor with ``jobs > 1``), else here."""
    units, needs = [], {}
    for ds in prep.datasets:
        writer.dataset_lines(ds)
        for name, seed in plan:
            with kept_process_state(f"method {name!r} (config)"):  # its label, config_dict, fingerprint
                u = writer.open_unit(ds, name, seed)
            if u is not None:
                units.append(u)
                needs.setdefault(ds.name, (u.key, u.unit, []))[2].extend(frame_needs(u.method, ds))
    on_workers = getattr(executor, "frames", None) if executor.parallel else None
    for ds in prep.datasets:
        if ds.name in needs and hasattr(ds, "cache_frames"):
            first, unit, wanted = needs[ds.name]
            with recording() as clock:
                if on_workers is None:
                    ds.cache_frames(wanted)
                    tables = []
                else:  # each traversal split on a --jobs worker (the same bytes: one frame, one render)
                    tables = ds.cache_frames(wanted, lambda plan, unit=unit: on_workers(unit, plan))
            writer.timings.add(first, clock.table())
            for table in tables or []:
                writer.timings.add(first, table, concurrent=True)
    return units


def fits_first(units: list[UnitState]) -> list[UnitState]:
    """``units`` in the order their describe calls are handed to the workers: the units whose
    method fits first (a fit takes most of a minute in the default run, a describe seconds), so
    no worker idles at the end while another still trains; otherwise in run order."""
    return sorted(units, key=lambda u: not fits(u.method))


def fits(method: Method) -> bool:
    """Whether ``method`` is fitted on the training split (learned, or a ``fit`` of its own)."""
    return method.learned or type(method).fit is not Method.fit


def frame_needs(method: Method, dataset: "Dataset") -> list[tuple[str, tuple[int, int], str]]:
    """``(split, (W, H), color)`` of the frames ``method`` will read from ``dataset``, for the frames
    stage to decode each image once per split for every size: the test split, and the training split
    where it fits on frames (learned, or a ``fit`` of its own). Methods that cannot run here (missing
    weights) and methods that read no frames want none, so no frame is made for nothing."""
    if not method.reads_frames or type(method).availability():
        return []
    size, color = tuple(method.input_size), method.color
    needs = [("test", size, color)]
    if fits(method) and dataset.has_train():
        needs.insert(0, ("train", size, color))
    return needs


def _score_unit(executor: Any, writer: Writer, u: UnitState, described: Any) -> None:
    """One unit's results in order: its describe, then each cell, then its summary (or the
    first failure, which ends the unit: its other cells are cancelled)."""
    result = described.result()
    if isinstance(result, TaskFailure):
        return writer.problem(u, result)
    writer.described(u, result)
    data = getattr(described, "descriptors", None)  # Ray: the descriptors' object, kept apart from the runner
    data, skip = result.descriptors if data is None else data, {**u.skip, **result.learned_skip}
    cells = [executor.submit("score", u.unit, data, ref, query, u.method.metric, writer.truth(u.ds, ref, query), skip,
                             result.learned or None) for ref, query in u.todo]
    for pending in cells:
        cell = pending.result()
        if isinstance(cell, TaskFailure):
            for rest in cells:
                rest.cancel()
            return writer.problem(u, cell)
        writer.cell(u, cell)
    writer.finish(u)


def _soft_record(ds: "Dataset", cfg: RunConfig, prep: Prepared) -> dict[str, str]:
    """``soft_ground_truth`` for a dataset whose ground truth has soft references (how its numbers
    treat them); nothing for the others, whose numbers the setting does not change."""
    soft = any(has_soft(gt) for gt in prep.truths[ds.name].values())
    return {"soft_ground_truth": cfg.metrics.soft_ground_truth} if soft else {}


def seed_plan(names: list[str], cfg: RunConfig, methods: MethodCache) -> list[tuple[str, str]]:
    """``(method, seed)`` in run order: a learned method once per seed of ``cfg.run_seeds()``,
    a method that learns nothing once with seed ``""`` (its descriptors do not depend on it)."""
    plan = []
    for name in names:
        plan += [(name, str(s)) for s in cfg.run_seeds()] if methods.get(name).learned else [(name, "")]
    return plan
