"""The runner: the one place that knows the whole order of a benchmark run.

dataset → (fit) → describe → distances → matchers → metrics → run folder, for every dataset ×
method × condition pair, resumable cell by cell (see ``docs/results-format.md``).
"""
from __future__ import annotations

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
from vprbench.engine.executors import make_executor
from vprbench.engine.frame_plan import frame_needs
from vprbench.scoring.pairs import pair_labels
from vprbench.scoring.soft_ground_truth import has_soft, scored_ground_truth
from vprbench.engine.preflight import dataset_notes, describe_conditions, load_datasets, make_method, method_label, prepare_run
from vprbench.progress import logging_to, say
from vprbench.store.path_names import check_run_id
from vprbench.store.provenance import git_commit, machine, source_info, versions
from vprbench.plugins.containment import kept_process_state, watching_interrupts
from vprbench.plugins.method_registry import method_source
from vprbench.store.run_writer import RunFolder
from vprbench.engine.resume import cell_inputs, inputs_fingerprint, open_run_folder
from vprbench.store.run_format import ERRORS_LOG, RUN_LOG, matcher_specs, method_key, scoring_record
from vprbench.store.atomic import OutputError
from vprbench.engine.tasks import CellResult, DatasetRef, DescribeResult, FitResult, TaskContext, TaskFailure, Unit
from vprbench.engine.threads import cpu_policy
from vprbench.engine.timings import RunTimings
from vprbench.stages import StageClock, recording, stage

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset

__all__ = ["RunSummary", "load_datasets", "prepare_run", "run", "seed_plan"]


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
    ``cfg.executor`` picks where the tasks run (:mod:`vprbench.engine.executors`); the run folder is
    written here, by this process alone, whichever it is. ``startup_seconds``: what the command
    spent before calling this (its imports), recorded as the run's ``startup`` stage.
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
        names, datasets = prepare_run(cfg)
        executor = make_executor(cfg.executor, cfg.ray_address, cfg.overlap)  # before any folder: a missing Ray is one line
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)

        config_dict = cfg.to_dict()
        for key in EXECUTION_KEYS:  # where tasks run changes no number: a run resumes under either executor
            config_dict.pop(key)
        config_dict["matcher"].pop("memory_mb")  # nor does the tiled matcher's budget: recorded apart
        for key in ("matchers", "matcher_config"):  # the default matchers: the record of runs before --matchers
            if not config_dict[key]:
                config_dict.pop(key)
        config_dict["methods"] = names
        config_fp = fingerprint(config_dict)
        plan = seed_plan(names, cfg)
        inputs = {}
        for ds in datasets:
            for n, s in plan:
                method = make_method(n, cfg, s or None)
                with kept_process_state(f"method {n!r} (fingerprint)"):
                    inputs[method_key(ds.name, n, s)] = cell_inputs(ds, method)
        folder, resumed = open_run_folder(out_dir, run_id, resume, config_dict, inputs)
    path = folder.path
    record = folder.read_record() if resumed else {}
    record.update({
        "run_id": folder.run_id,
        "created": record.get("created") or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "status": "partial",
        "command": command,
        "config": config_dict,
        "config_fingerprint": config_fp,
        "seed": cfg.seed,
        "seeds": cfg.run_seeds(),
        "threads": torch.get_num_threads(),
        "cpu_policy": cpu_policy(cfg.threads),
        "executor": {key: getattr(cfg, key) for key in EXECUTION_KEYS},
        "matcher_memory_mb": cfg.matcher.memory_mb,  # None: half the memory available as each tiled cell starts
        "datasets": {d.name: {**d.info(), "pairs": [list(p) for p in d.condition_pairs(cfg.ordered_pairs)],
                              "recall_over": cfg.metrics.over_for(d), **_soft_record(d, cfg)} for d in datasets},
        "scoring": scoring_record(cfg.matchers or None),
        "inputs": inputs,
        "methods": record.get("methods") or {},
        "versions": versions(),
        "git_commit": git_commit(),
        "source": source_info(),
        "machine": machine(),
        "timings": record.get("timings") or {},
    })
    timings = RunTimings(record["timings"], clock, startup_seconds, executor.name != "local", started)
    folder.write_record(record)
    summary = RunSummary(path, resumed=resumed)
    with logging_to(path / RUN_LOG):
        say(f"run {folder.run_id}: {command or 'vprbench run'}")
        if resumed:
            say(f"resuming run {folder.run_id} ({len(folder.done_cells())} cells already done)")
        driver = _Driver(cfg, datasets, plan, folder, record, summary, inputs, timings)
        try:
            executor.start(TaskContext(cfg, torch.get_num_threads()), {d.name: d for d in datasets})
            driver.drive(executor)
        finally:
            executor.close()
            driver.write_record()
        if executor.name != "local":  # results arrived as they finished: the local executor's row order
            driver.restore_order()
        record["status"] = "complete"
        record["finished"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        driver.write_record()
    return summary


def _soft_record(ds: "Dataset", cfg: RunConfig) -> dict[str, str]:
    """``soft_ground_truth`` for a dataset whose ground truth has soft references (how its numbers
    treat them); nothing for the others, whose numbers the setting does not change."""
    soft = any(has_soft(ds.ground_truth(r, q)) for r, q in ds.condition_pairs(cfg.ordered_pairs))
    return {"soft_ground_truth": cfg.metrics.soft_ground_truth} if soft else {}


def seed_plan(names: list[str], cfg: RunConfig) -> list[tuple[str, str]]:
    """``(method, seed)`` in run order: a learned method once per seed of ``cfg.run_seeds()``,
    a method that learns nothing once with seed ``""`` (its descriptors do not depend on it)."""
    plan = []
    for name in names:
        learned = make_method(name, cfg).learned
        plan += [(name, str(s)) for s in cfg.run_seeds()] if learned else [(name, "")]
    return plan


@dataclass
class _UnitState:
    """What the driver knows of one (dataset, method, seed) while its tasks run."""

    unit: Unit
    key: str
    base: dict[str, Any]
    tag: str
    label: str
    inputs_fp: str
    cells_left: int
    seq_aucs: list[float] = field(default_factory=list)
    match_seconds: float = 0.0
    matched_queries: int = 0
    from_cache: list[str] = field(default_factory=list)
    ms_per_image: float = float("nan")
    n_conditions: int = 0
    stage: int = 0  # 0: waiting for the fit, 1: for the describe, 2: for cells
    arrived: list = field(default_factory=list)  # results not yet handled (their inputs' are not)
    done: bool = False


class _Driver:
    """Submits the grid's tasks to an executor and writes each result to the run folder as it
    arrives (the same writes, in the same order per unit, as the one-process runner made)."""

    def __init__(self, cfg: RunConfig, datasets: list["Dataset"], plan: list[tuple[str, str]], folder: RunFolder,
                 record: dict[str, Any], summary: RunSummary, inputs: dict[str, Any], timings: RunTimings) -> None:
        self.cfg, self.datasets, self.plan, self.folder = cfg, {d.name: d for d in datasets}, plan, folder
        self.record, self.summary, self.inputs, self.timings = record, summary, inputs, timings
        self.shown: dict[str, set[str]] = {d.name: set() for d in datasets}
        self.units: dict[Unit, _UnitState] = {}
        self.order = [(d.name, n, s) for d in datasets for n, s in plan]  # run order of (dataset, method, seed)
        self.prior_rows, self.prior_methods = len(folder.metrics), list(folder.methods)
        self.clock = time.perf_counter()
        specs = dict(zip((d.name for d in datasets), cfg.datasets))
        self.refs = {d.name: DatasetRef(specs[d.name], dict(cfg.dataset_config.get(specs[d.name], {})), d.name,
                                        cfg.metrics.over_for(d)) for d in datasets}

    def write_record(self) -> None:  # total_seconds adds up every segment of a resumed run
        with stage("writing"):
            now = time.perf_counter()
            self.record["timings"]["total_seconds"] = self.record["timings"].get("total_seconds", 0.0) + now - self.clock
            self.clock = now
            self.timings.write_into(self.record["timings"])
            self.folder.write_record(self.record)

    # --------------------------------------------------------------------------- submission
    def drive(self, executor) -> None:
        for ds in self.datasets.values():
            for line in describe_conditions(ds, self.cfg) + dataset_notes(ds, self.shown[ds.name]):
                say(line)
            needs = []
            for name, seed in self.plan:
                with kept_process_state(f"method {name!r} (config)"):  # its label, config_dict, fingerprint
                    needs += self._submit(executor, ds, name, seed)
            if hasattr(ds, "plan_frames"):  # each frame decoded (or rendered) once for all the sizes the run wants
                ds.plan_frames(needs)
            if hasattr(executor, "plan_frames"):
                executor.plan_frames(ds.name, needs)
        for handle, result in executor.completed():
            state = self.units[handle.unit]
            state.arrived.append((handle, result))
            self._handle_ready(executor, state)

    def _handle_ready(self, executor, state: "_UnitState") -> None:
        """Handle a unit's arrived results in dependency order (fit, describe, then its cells):
        a remote executor may hand a cell back before the describe summary it came from."""
        rank = {"fit": 0, "describe": 1, "score": 2}
        while not state.done:
            ready = [(h, r) for h, r in state.arrived if rank[h.kind] <= state.stage]
            if not ready:
                return
            handle, result = ready[0]
            state.arrived.remove((handle, result))
            if isinstance(result, TaskFailure):
                self._problem(state, result)
                executor.release(handle.unit)
                return
            self.timings.add(state.key, result.stages, concurrent=getattr(result, "concurrent", False))
            self.timings.add(state.key, getattr(result, "local_stages", {}))
            with stage("writing"):  # the result's files in the run folder
                getattr(self, f"_on_{handle.kind}")(state, result, handle)
            state.stage = max(state.stage, rank[handle.kind] + 1 if handle.kind != "score" else 2)
            if handle.kind != "fit" and not state.cells_left:
                with stage("writing"):
                    self._finish(state)
                executor.release(handle.unit)
                self.write_record()
            elif handle.kind != "score":
                self.write_record()

    def _submit(self, executor, ds: "Dataset", name: str, seed: str) -> list:
        """Submit one unit's tasks; returns the frames it will read (:func:`frame_needs`)."""
        key = method_key(ds.name, name, seed)
        pairs = ds.condition_pairs(self.cfg.ordered_pairs)
        done = self.folder.done_cells()
        prior = self.folder.method_row(ds.name, name, seed)
        todo = [(r, q) for r, q in pairs if (ds.name, name, seed, r, q) not in done]
        if prior and prior.get("status") == "ok" and not todo:
            return []
        method = make_method(name, self.cfg, int(seed) if seed else None)
        label = method_label(name, method)
        base = {"dataset": ds.name, "method": name, "method_label": label, "seed": seed, "learned": method.learned}
        tag = f"{name} (seed {seed})" if seed and len(self.cfg.run_seeds()) > 1 else name
        self.record["methods"][key] = {"status": "running", "reason": None, "label": label, "learned": method.learned,
                                       "config": method.config_dict(), "fingerprint": method.fingerprint(),
                                       "metric": method.metric, "source": method_source(name)}
        if getattr(method, "choices", None):  # what chose the method's defaults (validation scores)
            self.record["methods"][key]["choices"] = dict(method.choices)
        unit = Unit(self.refs[ds.name], name, seed)
        self.units[unit] = _UnitState(unit, key, base, tag, label, inputs_fingerprint(self.inputs[key]), len(todo))
        fit = executor.fit(unit)
        described = executor.describe(unit, fit)
        skip = ds.unavailable_matchers()
        for ref, query in todo:
            executor.score(unit, described, ref, query, method.metric, self._ground_truth(ds, ref, query), skip)
        return frame_needs(method, ds)

    def _ground_truth(self, ds: "Dataset", ref: str, query: str):
        """The cell's ground truth as its metrics and predictions use it (``GTsoft`` joined to the
        hard ground truth under ``metrics.soft_ground_truth = "hard"``)."""
        return scored_ground_truth(ds.ground_truth(ref, query), self.cfg.metrics.soft_ground_truth)

    # ------------------------------------------------------------------------------ results
    def _on_fit(self, state: _UnitState, fit: FitResult, handle) -> None:
        ds_name, name, seed = state.unit.dataset.name, state.unit.method, state.unit.seed
        if fit.checkpoint is not None:
            say(f"[{ds_name}] {state.tag}: {'loaded' if fit.from_cache else 'trained'} checkpoint {fit.checkpoint}")
        if fit.provenance:
            self.record["methods"][state.key]["checkpoint"] = {"path": fit.checkpoint, "from_cache": fit.from_cache,
                                                               **fit.provenance}
        self.folder.write_training_log(ds_name, name, fit.log, seed)
        self.folder.write_diagnostics(ds_name, name, fit.diagnostics, seed)
        if fit.diagnostics:  # what the validation slice of the training frames said (no test frame used)
            self.record["methods"][state.key]["diagnostics"] = {k: v for k, v in fit.diagnostics.items()
                                                                if not k.endswith("_image")}

    def _on_describe(self, state: _UnitState, described: DescribeResult, handle) -> None:
        for w in described.warnings:
            say(f"[{state.unit.dataset.name}] {state.tag}: WARNING — {w}")
        self.folder.set_method_row({**state.base, "status": "ok", "reason": "", **described.row})
        self.record["methods"][state.key]["warnings"] = described.warnings
        self.record["timings"][state.key] = described.timing
        state.from_cache, state.ms_per_image = described.from_cache, described.ms_per_image
        state.n_conditions = described.n_conditions

    def _on_score(self, state: _UnitState, cell: CellResult, handle) -> None:
        ds = self.datasets[state.unit.dataset.name]
        name, seed = state.unit.method, state.unit.seed
        labels = pair_labels(ds.conditions, ds.condition_pairs(self.cfg.ordered_pairs))
        row = {**state.base, "ref_condition": cell.ref, "query_condition": cell.query,
               "pair": labels[(cell.ref, cell.query)], "inputs_fingerprint": state.inputs_fp}
        gt = self._ground_truth(ds, cell.ref, cell.query)
        self.folder.write_predictions(ds.name, name, cell.ref, cell.query, cell.predictions, gt, seed)  # before the cell counts as done
        self.folder.add_cell([{**row, "matcher": m, **vals} for m, vals in cell.rows.items()], cell.curves, ds.name,
                             name, cell.ref, cell.query, seed)
        for note in cell.notes:
            say(f"[{ds.name}] {state.tag} {labels[(cell.ref, cell.query)]}: {note}")
        for m, vals in cell.rows.items():
            if vals["status"] != "ok":
                say(f"[{ds.name}] {state.tag} {labels[(cell.ref, cell.query)]} {m}: n/a — {vals['reason']}")
        state.seq_aucs.append(cell.rows["seqslam"]["auc"])
        state.match_seconds += cell.seconds
        state.matched_queries += cell.n_queries
        state.cells_left -= 1

    def _finish(self, state: _UnitState) -> None:
        ds_name, name, seed = state.unit.dataset.name, state.unit.method, state.unit.seed
        if state.matched_queries:  # cells computed in this segment of the run (a resumed run: the new ones)
            row = {**self.folder.method_row(ds_name, name, seed),
                   "match_ms_per_query": 1000.0 * state.match_seconds / state.matched_queries}
            self.folder.set_method_row(row)
            self.record["timings"][state.key]["match_ms_per_query"] = row["match_ms_per_query"]
        self.record["methods"][state.key]["status"] = "ok"
        finite = [a for a in state.seq_aucs if np.isfinite(a)]
        mean = f"mean sequence AUC {np.mean(finite):.3f} over {len(finite)} pairs, " if finite else ""
        cached = " (descriptors from cache; describe timed on a sample)" if state.from_cache and \
            len(state.from_cache) == state.n_conditions else ""
        if self.record["timings"].get(state.key, {}).get("described_ahead"):
            cached = " (described in a second process while learned methods trained; describe timed here on a sample)"
        say(f"[{ds_name}] {state.label}{f' (seed {seed})' if state.tag != name else ''}: {mean}"
            f"{state.ms_per_image:.2f} ms/image{cached}")
        state.done = True
        self._notes(ds_name)

    def _problem(self, state: _UnitState, failure: TaskFailure) -> None:
        if failure.status == "fatal":
            raise OutputError(failure.reason)  # an output that cannot be written stops the run
        state.done = True
        _record_problem(self.folder, self.record, state.base, state.key, failure.status, failure.reason)
        ds_name = state.unit.dataset.name
        if failure.status == "skipped":
            self.summary.skipped.append(f"{state.key}: {failure.reason}")
            say(f"[{ds_name}] {state.tag}: skipped — {failure.reason}")
        else:
            if failure.trace:
                with open(self.folder.path / ERRORS_LOG, "a") as fh:
                    fh.write(f"--- {state.key}\n{failure.trace}\n")
            self.summary.failed.append(f"{state.key}: {failure.reason}")
            say(f"[{ds_name}] {state.tag}: FAILED — {failure.reason}")
        self.write_record()
        self._notes(ds_name)

    def _notes(self, ds_name: str) -> None:
        for line in dataset_notes(self.datasets[ds_name], self.shown[ds_name]):  # e.g. mixed image sizes
            say(line)

    def restore_order(self) -> None:
        """Rows written in this segment of the run, in the order the local executor writes them
        (run order of units, then condition pairs, then matchers); earlier rows keep their place."""
        unit_rank = {k: i for i, k in enumerate(self.order)}
        pair_rank = {name: {p: i for i, p in enumerate(ds.condition_pairs(self.cfg.ordered_pairs))}
                     for name, ds in self.datasets.items()}
        matcher_rank = {spec.name: i for i, spec in enumerate(matcher_specs(self.cfg.matchers or None))}

        def cell_rank(r: dict[str, Any]) -> tuple:
            return (unit_rank.get((r["dataset"], r["method"], str(r.get("seed", ""))), len(unit_rank)),
                    pair_rank.get(r["dataset"], {}).get((r["ref_condition"], r["query_condition"]), 0),
                    matcher_rank.get(r["matcher"], len(matcher_rank)))

        rows = self.folder.metrics
        rows[self.prior_rows:] = sorted(rows[self.prior_rows:], key=cell_rank)
        prior = set(self.prior_methods)
        new = sorted((k for k in self.folder.methods if k not in prior), key=lambda k: unit_rank.get(k, len(unit_rank)))
        self.folder.methods = {k: self.folder.methods[k] for k in [*self.prior_methods, *new]}
        self.folder.write_tables()


def _record_problem(folder: RunFolder, record: dict[str, Any], base: dict[str, Any], key: str, status: str, reason: str) -> None:
    folder.set_method_row({**base, "status": status, "reason": reason, "extra": {}})
    record["methods"][key]["status"] = status
    record["methods"][key]["reason"] = reason
