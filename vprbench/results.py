"""The run folder (``results/<run-id>/``): writing it as a run goes, reading it back to resume.

Format: ``docs/results-format.md``. Every file is rewritten atomically after each finished cell,
so an interrupted run keeps everything it finished and a rerun picks up where it stopped.
"""
from __future__ import annotations

import json
import os
import secrets
import time
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

from .metrics import PRCurve

METRIC_COLUMNS = [
    "dataset", "method", "method_label", "ref_condition", "query_condition", "pair", "matcher",
    "auc", "r_at_1", "r_at_5", "r_at_100p", "extended_precision",
    "n_queries", "n_queries_with_match", "n_unscored", "status", "reason",
]
METHOD_COLUMNS = [
    "dataset", "method", "method_label", "status", "reason", "learned", "ms_per_image", "fit_seconds",
    "bytes_per_descriptor", "descriptor_dim", "descriptor_dtype", "n_described", "extra",
    "timed_frames", "device", "threads", "batch_size", "warnings",
]

#: Columns added after the first release: run folders written before them lack them, and
#: readers fill in these defaults (an old row is an ordinary ``ok`` row without a timing context).
LATER_COLUMNS = {
    "metrics": {"status": "ok", "reason": ""},
    "methods": {"timed_frames": None, "device": None, "threads": None, "batch_size": None, "warnings": ""},
}


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + "-" + secrets.token_hex(3)


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def safe_name(name: str) -> str:
    """A file-system-safe version of a dataset/method/condition name."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


class RunFolder:
    """One run's output folder."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.metrics: list[dict[str, Any]] = []
        self.methods: dict[tuple[str, str], dict[str, Any]] = {}
        if (self.path / "metrics.csv").is_file():
            self.metrics = pd.read_csv(self.path / "metrics.csv", keep_default_na=False).to_dict("records")
        if (self.path / "methods.csv").is_file():
            for row in pd.read_csv(self.path / "methods.csv", keep_default_na=False).to_dict("records"):
                self.methods[(row["dataset"], row["method"])] = row

    @property
    def run_id(self) -> str:
        return self.path.name

    # ------------------------------------------------------------------------------- run.json
    def read_record(self) -> dict[str, Any]:
        p = self.path / "run.json"
        return json.loads(p.read_text()) if p.is_file() else {}

    def write_record(self, record: dict[str, Any]) -> None:
        _atomic_write_text(self.path / "run.json", json.dumps(record, indent=2, default=str) + "\n")

    # ------------------------------------------------------------------------------- metrics
    def done_cells(self) -> set[tuple[str, str, str, str]]:
        """(dataset, method, ref, query) cells whose rows are already written."""
        return {(r["dataset"], r["method"], r["ref_condition"], r["query_condition"]) for r in self.metrics}

    def add_cell(self, rows: Iterable[dict[str, Any]], curves: dict[str, PRCurve], dataset: str, method: str,
                 ref: str, query: str) -> None:
        """Store one cell: its metric rows (one per matcher) and PR curves, then rewrite metrics.csv."""
        for matcher, curve in curves.items():
            self.write_curve(dataset, method, ref, query, matcher, curve)
        self.metrics.extend(rows)
        frame = pd.DataFrame(self.metrics, columns=METRIC_COLUMNS)
        _atomic_write_text(self.path / "metrics.csv", frame.to_csv(index=False, float_format="%.6g"))

    def write_curve(self, dataset: str, method: str, ref: str, query: str, matcher: str, curve: PRCurve) -> Path:
        path = self.path / "pr" / safe_name(dataset) / safe_name(method) / f"{safe_name(ref)}__{safe_name(query)}__{matcher}.csv"
        frame = pd.DataFrame({"threshold": curve.thresholds, "precision": curve.precision, "recall": curve.recall})
        _atomic_write_text(path, frame.to_csv(index=False, float_format="%.6g"))
        return path

    # ------------------------------------------------------------------------------- methods
    def method_row(self, dataset: str, method: str) -> dict[str, Any] | None:
        return self.methods.get((dataset, method))

    def set_method_row(self, row: dict[str, Any]) -> None:
        if isinstance(row.get("extra"), dict):
            row = {**row, "extra": json.dumps(row["extra"], sort_keys=True)}
        self.methods[(row["dataset"], row["method"])] = row
        frame = pd.DataFrame(list(self.methods.values()), columns=METHOD_COLUMNS)
        _atomic_write_text(self.path / "methods.csv", frame.to_csv(index=False, float_format="%.6g"))

    def write_training_log(self, dataset: str, method: str, log: list[dict[str, float]]) -> Path | None:
        if not log:
            return None
        path = self.path / "training" / safe_name(dataset) / f"{safe_name(method)}.csv"
        frame = pd.DataFrame(log)
        cols = ["epoch"] + [c for c in frame.columns if c not in ("epoch", "seconds")] + (["seconds"] if "seconds" in frame else [])
        _atomic_write_text(path, frame[cols].to_csv(index=False, float_format="%.6g"))
        return path


def find_resumable(out_dir: Path, config_fingerprint: str) -> Path | None:
    """Newest run folder under ``out_dir`` that is ``partial`` and has the same config fingerprint."""
    if not out_dir.is_dir():
        return None
    candidates = sorted((p for p in out_dir.iterdir() if (p / "run.json").is_file()), reverse=True)
    for p in candidates:
        try:
            rec = json.loads((p / "run.json").read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if rec.get("status") == "partial" and rec.get("config_fingerprint") == config_fingerprint:
            return p
    return None
