"""The run folder (``results/<run-id>/``): writing it as a run goes, reading it back to resume.

Format: ``docs/results-format.md``. A finished cell's curves and predictions are written atomically,
then its rows are appended to ``metrics.csv`` in one write (the whole file is rewritten only
when a row brings a column the header lacks), so an interrupted run keeps everything it finished
and a rerun picks up where it stopped; a last line cut short by a kill is not a row.
"""
from __future__ import annotations

import json
import os
import secrets
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from vprbench.errors import RunFolderError
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.metrics import PRCurve
from vprbench.store.atomic import OutputError, atomic_write, write_error
from vprbench.store.atomic import atomic_write_text as _atomic_write_text
from vprbench.store.run_record import read_run_record
from vprbench.store.run_tables import read_text, require
from vprbench.store.run_format import (CURVE_COLUMNS, LATER_COLUMNS, METHOD_COLUMNS, METHODS_CSV, METRIC_COLUMNS, METRICS_CSV,
                                       PREDICTION_COLUMNS, RUN_JSON, diagnostics_path, positions_path, pr_path,
                                       predictions_path, thumbnail_path, training_path, written_metric_columns)
from vprbench.store.positions import write_positions
from vprbench.store.thumbnails import example_frames, write_thumbnails


def _json_number(value: Any) -> Any:
    """NumPy scalars and arrays in JSON (``json`` knows neither)."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def _write_csv(path: Path, frame: pd.DataFrame) -> None:
    """``frame`` as ``path`` (atomically), floats ``%.6g``."""
    _atomic_write_text(path, frame.to_csv(index=False, float_format="%.6g"))


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + "-" + secrets.token_hex(3)


def as_text(row: dict[str, Any]) -> dict[str, str]:
    """A row as the strings the CSV holds (floats ``%.6g``, NaN/None empty), so rows read back on
    resume and rows computed now are written byte for byte alike."""
    out = {}
    for k, v in row.items():
        if v is None or (isinstance(v, float) and v != v):
            out[k] = ""
        elif isinstance(v, (float, np.floating)):
            out[k] = f"{float(v):.6g}"
        else:
            out[k] = str(v)
    return out


class RunFolder:
    """One run's output folder."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.metrics: list[dict[str, Any]] = self._read(METRICS_CSV, METRIC_COLUMNS)
        self._header: list[str] | None = None  # metrics.csv's columns as this object last wrote them
        self.methods: dict[tuple[str, str, str], dict[str, Any]] = {
            (row["dataset"], row["method"], row.get("seed", "")): as_text(row) for row in self._read(METHODS_CSV, METHOD_COLUMNS)}

    def _read(self, name: str, columns: list[str]) -> list[dict[str, Any]]:
        """Rows of one of the folder's CSVs as strings (``[]`` if absent).

        Raises:
            RunFolderError: the file is unreadable or lacks columns (it was not written by this
                version of vprbench, or was damaged outside it).
        """
        path = self.path / name
        if not path.is_file():
            return []
        fix = "this run folder cannot be resumed: start a new run (another --run-id, or no --run-id)"
        try:
            text = path.read_bytes()
            if text and not text.endswith(b"\n"):  # an append cut short (kill -9): that row never counted
                with open(path, "r+b") as fh:
                    fh.truncate(text.rfind(b"\n") + 1)
        except OSError as exc:
            raise RunFolderError(f"cannot read {path} ({type(exc).__name__}); {fix}") from None
        frame = read_text(path, fix)
        later = LATER_COLUMNS["metrics" if name == METRICS_CSV else "methods"]
        require(path, frame, [c for c in columns if c not in later], fix)
        for col, default in later.items():  # an older folder: its rows read with the defaults
            if col not in frame.columns:
                frame[col] = "" if default is None else str(default)
        return frame.to_dict("records")

    @property
    def run_id(self) -> str:
        return self.path.name

    def _own(self, path: Path, folder: str) -> Path:
        """``path`` if it lies inside the run folder's ``folder`` (``pr``, ``predictions``,
        ``training``): docs/architecture.md invariant 8. The names were checked before the run started
        (:func:`vprbench.engine.preflight.check_file_names`); this guards a caller that skipped it."""
        if (self.path / folder).resolve() not in Path(path).resolve().parents:
            raise OutputError(f"refusing to write {path}: it lies outside {self.path / folder}; a dataset, method "
                              "or condition name is not a safe file name (rename it)")
        return path

    # ------------------------------------------------------------------------------- run.json
    def read_record(self) -> dict[str, Any]:
        """``run.json``, checked (:func:`~vprbench.store.run_record.read_run_record`; ``{}`` if absent)."""
        return read_run_record(self.path / RUN_JSON)

    def write_record(self, record: dict[str, Any]) -> None:
        _atomic_write_text(self.path / RUN_JSON, json.dumps(record, indent=2, default=str) + "\n")

    # ------------------------------------------------------------------------------- metrics
    def done_cells(self) -> set[tuple[str, str, str, str, str]]:
        """(dataset, method, seed, ref, query) cells whose rows are already written (seed ``""``
        for methods that learn nothing)."""
        return {(r["dataset"], r["method"], str(r.get("seed", "")), r["ref_condition"], r["query_condition"])
                for r in self.metrics}

    def add_cell(self, rows: Iterable[dict[str, Any]], curves: dict[str, PRCurve], dataset: str, method: str,
                 ref: str, query: str, seed: str = "") -> None:
        """Store one cell: its metric rows (one per matcher) and PR curves, then rewrite
        metrics.csv (last, so a cell counts as done only once all its files are there)."""
        for matcher, curve in curves.items():
            self.write_curve(dataset, method, ref, query, matcher, curve, seed)
        new = [as_text(r) for r in rows]
        self.metrics.extend(new)
        columns = written_metric_columns(self.metrics)
        path = self.path / METRICS_CSV
        if columns != self._header or not path.is_file():
            self._header = columns
            _write_csv(path, pd.DataFrame(self.metrics, columns=columns))
            return
        data = pd.DataFrame(new, columns=columns).to_csv(index=False, header=False, float_format="%.6g").encode()
        size = path.stat().st_size
        try:
            with open(path, "ab") as fh:  # one write: the cell's rows appear together
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:  # e.g. the disk filled up mid-row: the file goes back to its finished cells
            with open(path, "r+b") as fh:
                fh.truncate(size)
            raise write_error(path, exc) from None

    def write_curve(self, dataset: str, method: str, ref: str, query: str, matcher: str, curve: PRCurve,
                    seed: str = "") -> Path:
        path = self._own(pr_path(self.path, dataset, method, ref, query, matcher, seed), "pr")
        _write_csv(path, pd.DataFrame(dict(zip(CURVE_COLUMNS, (curve.thresholds, curve.precision, curve.recall)))))
        return path

    def write_predictions(self, dataset: str, method: str, ref: str, query: str, results: dict[str, Any],
                          gt: GroundTruth, seed: str = "") -> Path:
        """Per-query best reference and confidence of every matcher in ``results`` (name →
        :class:`~vprbench.scoring.matching.MatchResult`), with correctness from ``gt`` (for the report's
        example figures, and the bootstrap intervals: ``confidence`` at full precision, so ties are
        those of the PR curve — ``%.6g`` could merge or split them)."""
        parts = []
        for matcher, res in results.items():
            best = np.asarray(res.best_ref, dtype=np.int64)
            parts.append(pd.DataFrame({
                "matcher": matcher, "query": np.arange(len(best)), "best_ref": best,
                "confidence": np.asarray(res.confidence, dtype=np.float64),
                "correct": gt.is_correct(best).astype(int), "has_match": gt.has_match.astype(int),
                "soft": gt.is_soft(best).astype(int)}, columns=PREDICTION_COLUMNS))
        frame = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=PREDICTION_COLUMNS)
        path = self._own(predictions_path(self.path, dataset, method, ref, query, seed), "predictions")
        _atomic_write_text(path, frame.to_csv(index=False))
        return path

    def write_examples(self, dataset: str, method: str, ref: str, query: str, frames_at: Any, seed: str = "") -> int:
        """The thumbnails the report's example figure of this cell shows, read off its predictions file
        (:func:`~vprbench.store.thumbnails.example_frames`); ``frames_at(condition, indices, size)``
        gives frames the folder lacks (:func:`~vprbench.store.thumbnails.write_thumbnails`)."""
        pred = pd.read_csv(predictions_path(self.path, dataset, method, ref, query, seed))
        written = 0
        for condition, indices in example_frames(pred, ref, query).items():
            self._own(thumbnail_path(self.path, dataset, condition, 0), "examples")
            written += write_thumbnails(self.path, dataset, condition, indices, frames_at)
        return written

    def write_positions(self, dataset: str, condition: str, positions: np.ndarray) -> Path | None:
        """``positions/<dataset>/<condition>.npy`` (:func:`~vprbench.store.positions.write_positions`:
        the test frames' positions, ``(N_test, D)`` metres), unless the folder already has it
        (a resumed run); returns the path written, or ``None``."""
        path = self._own(positions_path(self.path, dataset, condition), "positions")
        return None if path.is_file() else write_positions(self.path, dataset, condition, positions)

    # ------------------------------------------------------------------------------- methods
    def method_row(self, dataset: str, method: str, seed: str = "") -> dict[str, Any] | None:
        return self.methods.get((dataset, method, str(seed)))

    def set_method_row(self, row: dict[str, Any]) -> None:
        if isinstance(row.get("extra"), dict):
            row = {**row, "extra": json.dumps(row["extra"], sort_keys=True)}
        self.methods[(row["dataset"], row["method"], str(row.get("seed", "")))] = as_text(row)
        _write_csv(self.path / METHODS_CSV, pd.DataFrame(list(self.methods.values()), columns=METHOD_COLUMNS))

    def write_diagnostics(self, dataset: str, method: str, diagnostics: dict[str, Any], seed: str = "") -> Path | None:
        """End-of-training diagnostics of a learned method as JSON (nothing written if empty)."""
        if not diagnostics:
            return None
        path = self._own(diagnostics_path(self.path, dataset, method, seed), "training")
        images = {k: v for k, v in diagnostics.items() if k.endswith("_image") and isinstance(v, np.ndarray)}
        values = {k: v for k, v in diagnostics.items() if k not in images}
        for key, image in images.items():
            from matplotlib.image import imsave  # no pyplot: no display backend needed

            target = path.with_name(f"{path.stem}_{key.removesuffix('_image')}.png")
            with atomic_write(target) as fh:
                imsave(fh, np.ascontiguousarray(image), format="png")
            values[key] = target.name
        _atomic_write_text(path, json.dumps(values, indent=2, default=_json_number) + "\n")
        return path

    def write_training_log(self, dataset: str, method: str, log: list[dict[str, float]], seed: str = "") -> Path | None:
        if not log:
            return None
        path = self._own(training_path(self.path, dataset, method, seed), "training")
        frame = pd.DataFrame(log)
        cols = ["epoch"] + [c for c in frame.columns if c not in ("epoch", "seconds")] + (["seconds"] if "seconds" in frame else [])
        _write_csv(path, frame[cols])
        return path
