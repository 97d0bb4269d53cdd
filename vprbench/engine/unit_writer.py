"""What the runner writes for each unit's stage results: ``run.json``, ``methods.csv``, the
cells' rows, curves, predictions and example thumbnails, the test frames' positions (``positions/``,
once per dataset before its first cell), the training log, and the run-log lines.

The runner (:mod:`vprbench.engine.runner`) hands each result here in run order; nothing here
computes a number. A cell's predictions are written before its rows, and its rows are appended
to ``metrics.csv`` last, so a cell counts as done only once all its files are there.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vprbench.engine.preflight import Prepared, dataset_notes, method_label
from vprbench.engine.tasks import CellResult, DescribeResult, TaskFailure, Unit
from vprbench.engine.timings import RunTimings
from vprbench.plugins.method_registry import method_source
from vprbench.progress import say
from vprbench.scoring.pairs import pair_labels
from vprbench.stages import stage
from vprbench.store.atomic import OutputError
from vprbench.store.cache import fingerprint
from vprbench.store.positions import POSITION_KINDS
from vprbench.store.run_format import ERRORS_LOG, method_key
from vprbench.store.run_writer import RunFolder

if TYPE_CHECKING:
    from vprbench.datasets.base import Dataset
    from vprbench.engine.fitting import FitOutcome
    from vprbench.plugins.method import Method


@dataclass
class UnitState:
    """One (dataset, method, seed) with work left: what its results are written with."""

    ds: "Dataset"
    unit: Unit
    method: "Method"
    key: str
    base: dict[str, Any]
    tag: str
    label: str
    inputs_fp: str
    todo: list[tuple[str, str]]
    skip: dict[str, str]
    seq_aucs: list[float] = field(default_factory=list)
    match_seconds: float = 0.0
    matched_queries: int = 0
    described: DescribeResult | None = None


class Writer:
    """Writes each stage result of the run into its run folder and ``run.json`` record."""

    def __init__(self, prep: Prepared, folder: RunFolder, record: dict[str, Any], summary: Any,
                 timings: RunTimings, inputs: dict[str, Any]) -> None:
        self.prep, self.folder, self.record, self.summary = prep, folder, record, summary
        self.timings, self.inputs = timings, inputs
        self.shown: dict[str, set[str]] = {d.name: set() for d in prep.datasets}
        self.clock = time.perf_counter()
        self.placed: set[str] = set()  # datasets whose positions/ this segment of the run has seen to
        self.labels = {d.name: pair_labels(d.conditions, prep.pairs[d.name]) for d in prep.datasets}

    def truth(self, ds: "Dataset", ref: str, query: str):
        """The cell's ground truth as its metrics and predictions use it (made once per pair)."""
        return self.prep.scored[ds.name][(ref, query)]

    def write_record(self) -> None:  # total_seconds adds up every segment of a resumed run
        with stage("writing"):
            now = time.perf_counter()
            self.record["timings"]["total_seconds"] = self.record["timings"].get("total_seconds", 0.0) + now - self.clock
            self.clock = now
            self.timings.write_into(self.record["timings"])
            self.folder.write_record(self.record)

    def dataset_lines(self, ds: "Dataset") -> None:
        for line in self.prep.lines[ds.name] + dataset_notes(ds, self.shown[ds.name]):
            say(line)

    def open_unit(self, ds: "Dataset", name: str, seed: str) -> UnitState | None:
        """The unit's state with the cells it has left (``None``: all done), registered in ``run.json``."""
        key = method_key(ds.name, name, seed)
        done = self.folder.done_cells()
        prior = self.folder.method_row(ds.name, name, seed)
        todo = [(r, q) for r, q in self.prep.pairs[ds.name] if (ds.name, name, seed, r, q) not in done]
        if prior and prior.get("status") == "ok" and not todo:
            return None
        method = self.prep.methods.get(name, seed, ds.name)
        label = method_label(name, method)
        base = {"dataset": ds.name, "method": name, "method_label": label, "seed": seed, "learned": method.learned}
        tag = f"{name} (seed {seed})" if seed and len(self.prep.seeds) > 1 else name
        self.record["methods"][key] = {"status": "running", "reason": None, "label": label, "learned": method.learned,
                                       "config": method.config_dict(), "fingerprint": method.fingerprint(),
                                       "metric": method.metric, "source": method_source(name)}
        if getattr(method, "choices", None):  # what chose the method's defaults (validation scores)
            self.record["methods"][key]["choices"] = dict(method.choices)
        unit = dataclasses.replace(self.prep.units[ds.name], method=name, seed=seed)
        return UnitState(ds, unit, method, key, base, tag, label,
                         fingerprint(self.inputs[key]), todo, ds.unavailable_matchers())

    def fitted(self, u: UnitState, fit: "FitOutcome", concurrent: bool) -> None:
        """The fit of the describe stage: its checkpoint, training log and diagnostics."""
        self.timings.add(u.key, fit.stages, concurrent=concurrent)
        with stage("writing"):
            if fit.checkpoint is not None:
                say(f"[{u.ds.name}] {u.tag}: {'loaded' if fit.from_cache else 'trained'} checkpoint {fit.checkpoint}")
            entry = self.record["methods"][u.key]
            if fit.provenance:
                entry["checkpoint"] = {"path": fit.checkpoint and str(fit.checkpoint), "from_cache": fit.from_cache,
                                       **fit.provenance}
            self.folder.write_training_log(u.ds.name, u.unit.method, fit.log, u.unit.seed)
            self.folder.write_diagnostics(u.ds.name, u.unit.method, fit.diagnostics, u.unit.seed)
            if fit.diagnostics:  # what the validation slice of the training frames said (no test frame used)
                entry["diagnostics"] = {k: v for k, v in fit.diagnostics.items() if not k.endswith("_image")}

    def described(self, u: UnitState, described: DescribeResult) -> None:
        """The describe stage's result: the fit, then the method row."""
        self.fitted(u, described.fit, described.concurrent)
        self.timings.add(u.key, described.stages, concurrent=described.concurrent)
        with stage("writing"):
            entry = self.record["methods"][u.key]
            for w in described.warnings:
                say(f"[{u.ds.name}] {u.tag}: WARNING — {w}")
            self.folder.set_method_row({**u.base, "status": "ok", "reason": "", **described.row})
            entry["warnings"] = described.warnings
            if described.learned_record:  # --matchers seqnet…: each learned matcher's chosen epoch and history
                entry["matcher_fits"] = described.learned_record
            if described.condition:  # the condition probe on training frames (docs/results-format.md)
                entry.setdefault("diagnostics", {}).update(described.condition)
            self.record["timings"][u.key] = described.timing
            u.described = described
        self.write_record()

    def cell(self, u: UnitState, cell: CellResult) -> None:
        """One scored cell: predictions, curves, then its rows appended to ``metrics.csv``."""
        self.timings.add(u.key, cell.stages, concurrent=cell.concurrent)
        with stage("writing"):
            ds, name, seed = u.ds, u.unit.method, u.unit.seed
            label = self.labels[ds.name][(cell.ref, cell.query)]
            row = {**u.base, "ref_condition": cell.ref, "query_condition": cell.query, "pair": label,
                   "inputs_fingerprint": u.inputs_fp}
            gt = self.truth(ds, cell.ref, cell.query)
            self.write_positions(ds)
            self.folder.write_predictions(ds.name, name, cell.ref, cell.query, cell.predictions, gt, seed)
            self.folder.write_examples(ds.name, name, cell.ref, cell.query, ds.test_frames_at, seed)
            self.folder.add_cell([{**row, "matcher": m, **vals} for m, vals in cell.rows.items()], cell.curves,
                                 ds.name, name, cell.ref, cell.query, seed)
            for note in cell.notes:
                say(f"[{ds.name}] {u.tag} {label}: {note}")
            for m, vals in cell.rows.items():
                if vals["status"] != "ok":
                    say(f"[{ds.name}] {u.tag} {label} {m}: n/a — {vals['reason']}")
            u.seq_aucs.append(cell.rows.get("seqslam", {}).get("auc", float("nan")))  # --matchers may leave SeqSLAM out
            u.match_seconds += cell.seconds
            u.matched_queries += cell.n_queries

    def write_positions(self, ds: "Dataset") -> None:
        """``positions/<dataset>/<condition>.npy`` of every condition with positions, for a dataset
        whose ground truth is a distance (``positions``/``utm``): the report's tolerance curves read
        them instead of the dataset (docs/architecture.md invariant 6). Once per dataset, before its
        first cell is appended; aligned ground truth needs none."""
        if ds.name in self.placed:
            return
        self.placed.add(ds.name)
        kind = ((self.record.get("datasets") or {}).get(ds.name) or {}).get("ground_truth", {}).get("kind")
        if kind not in POSITION_KINDS:
            return
        for c in ds.conditions:
            if (positions := ds.positions(c)) is not None:
                self.folder.write_positions(ds.name, c, np.asarray(positions, dtype=np.float64)[ds.indices(c, "test")])

    def finish(self, u: UnitState) -> None:
        """Every cell of the unit is written: its summary line and ``match_ms_per_query``."""
        with stage("writing"):
            ds_name, name, seed = u.ds.name, u.unit.method, u.unit.seed
            if u.matched_queries:  # cells computed in this segment of the run (a resumed run: the new ones)
                row = {**self.folder.method_row(ds_name, name, seed),
                       "match_ms_per_query": 1000.0 * u.match_seconds / u.matched_queries}
                self.folder.set_method_row(row)
                self.record["timings"][u.key]["match_ms_per_query"] = row["match_ms_per_query"]
            self.record["methods"][u.key]["status"] = "ok"
            finite = [a for a in u.seq_aucs if np.isfinite(a)]
            mean = f"mean sequence AUC {np.mean(finite):.3f} over {len(finite)} pairs, " if finite else ""
            timing = u.described.timing
            cached = " (descriptors from cache; describe timed on a sample)" if \
                len(timing["descriptors_from_cache"]) == len(u.ds.conditions) else ""
            say(f"[{ds_name}] {u.label}{f' (seed {seed})' if u.tag != name else ''}: {mean}"
                f"{timing['ms_per_image']:.2f} ms/image{cached}")
            self._notes(ds_name)
        self.write_record()

    def problem(self, u: UnitState, failure: TaskFailure) -> None:
        """A stage call that failed: the unit is recorded ``skipped`` or ``failed`` and ends."""
        if failure.status == "fatal":
            raise OutputError(failure.reason)  # an output that cannot be written stops the run
        if failure.fit is not None:  # the fit succeeded, the describe did not: the fit's files still count
            self.fitted(u, failure.fit, False)
        self.folder.set_method_row({**u.base, "status": failure.status, "reason": failure.reason, "extra": {}})
        self.record["methods"][u.key]["status"] = failure.status
        self.record["methods"][u.key]["reason"] = failure.reason
        ds_name = u.ds.name
        if failure.status == "skipped":
            self.summary.skipped.append(f"{u.key}: {failure.reason}")
            say(f"[{ds_name}] {u.tag}: skipped — {failure.reason}")
        else:
            if failure.trace:
                with open(self.folder.path / ERRORS_LOG, "a") as fh:
                    fh.write(f"--- {u.key}\n{failure.trace}\n")
            self.summary.failed.append(f"{u.key}: {failure.reason}")
            say(f"[{ds_name}] {u.tag}: FAILED — {failure.reason}")
        self.write_record()
        self._notes(ds_name)

    def _notes(self, ds_name: str) -> None:
        ds = next(d for d in self.prep.datasets if d.name == ds_name)
        for line in dataset_notes(ds, self.shown[ds_name]):  # e.g. mixed image sizes
            say(line)
