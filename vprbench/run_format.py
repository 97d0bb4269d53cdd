"""The run-folder format, defined once (``docs/results-format.md`` is checked against it).

The writer (:mod:`vprbench.results`) and the reader (:mod:`vprbench.report.load`) both take the
file names, paths and columns from here, and the matchers and metrics are each listed once: adding
a metric is one entry in :data:`METRICS` plus its function in :mod:`vprbench.metrics`; adding a
matcher is one entry in :data:`MATCHERS` plus its function.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

RUN_JSON = "run.json"
METRICS_CSV = "metrics.csv"
METHODS_CSV = "methods.csv"
RUN_LOG = "run.log"
ERRORS_LOG = "errors.log"
REQUIRED_FILES = (RUN_JSON, METRICS_CSV, METHODS_CSV)


@dataclass(frozen=True)
class MetricSpec:
    """One value column of ``metrics.csv``: its label in tables and which matchers define it."""

    column: str
    label: str
    matchers: tuple[str, ...] | None = None  # None: every matcher


@dataclass(frozen=True)
class MatcherSpec:
    """One matcher: its ``matcher`` value in ``metrics.csv`` and its title in tables and figures."""

    name: str
    title: str


#: Metrics, in table order (the functions are in :mod:`vprbench.metrics`, wired in :mod:`vprbench.evaluate`).
METRICS = (
    MetricSpec("auc", "AUC"),
    MetricSpec("r_at_1", "R@1"),
    MetricSpec("r_at_5", "R@5", matchers=("single",)),  # one match per query: no R@5 for SeqSLAM
    MetricSpec("r_at_100p", "R@100P"),
    MetricSpec("extended_precision", "EP"),
)
#: Matchers, in table order (the functions are in :mod:`vprbench.matching`, wired in :mod:`vprbench.evaluate`).
MATCHERS = (
    MatcherSpec("seqslam", "sequence matching (SeqSLAM)"),
    MatcherSpec("single", "single-image matching"),
)
METRIC_LABELS = {m.column: m.label for m in METRICS}
MATCHER_TITLES = {m.name: m.title for m in MATCHERS}

COUNT_COLUMNS = ("n_queries", "n_queries_with_match", "n_unscored")
METRIC_COLUMNS = [
    "dataset", "method", "method_label", "ref_condition", "query_condition", "pair", "matcher",
    *(m.column for m in METRICS), *COUNT_COLUMNS, "status", "reason", "inputs_fingerprint",
]
METHOD_COLUMNS = [
    "dataset", "method", "method_label", "status", "reason", "learned", "ms_per_image", "fit_seconds",
    "bytes_per_descriptor", "descriptor_dim", "descriptor_dtype", "n_described", "extra",
    "timed_frames", "device", "threads", "batch_size", "warnings",
]
#: Columns added after the first release: run folders written before them lack them, and
#: readers fill in these defaults (an old row is an ordinary ``ok`` row without a timing context).
LATER_COLUMNS = {
    "metrics": {"status": "ok", "reason": "", "inputs_fingerprint": ""},
    "methods": {"timed_frames": None, "device": None, "threads": None, "batch_size": None, "warnings": ""},
}
NUMERIC_COLUMNS = {*(m.column for m in METRICS), *COUNT_COLUMNS, "ms_per_image", "fit_seconds",
                   "bytes_per_descriptor", "descriptor_dim", "n_described", "timed_frames", "threads", "batch_size"}
CURVE_COLUMNS = ["threshold", "precision", "recall"]
#: ``predictions/…csv``: one row per matcher × query of a cell (``best_ref`` -1 and ``confidence``
#: empty where the matcher did not score the query; ``correct``, ``has_match``, ``soft`` as 0/1
#: from the cell's ground truth, so the report needs no ground truth of its own).
PREDICTION_COLUMNS = ["matcher", "query", "best_ref", "confidence", "correct", "has_match", "soft"]


def safe_name(name: str) -> str:
    """A file-system-safe version of a dataset/method/condition name."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def pr_path(run: Path, dataset: str, method: str, ref: str, query: str, matcher: str) -> Path:
    """``pr/<dataset>/<method>/<ref>__<query>__<matcher>.csv`` (columns :data:`CURVE_COLUMNS`)."""
    return Path(run) / "pr" / safe_name(dataset) / safe_name(method) / f"{safe_name(ref)}__{safe_name(query)}__{matcher}.csv"


def predictions_path(run: Path, dataset: str, method: str, ref: str, query: str) -> Path:
    """``predictions/<dataset>/<method>/<ref>__<query>.csv`` (columns :data:`PREDICTION_COLUMNS`)."""
    return Path(run) / "predictions" / safe_name(dataset) / safe_name(method) / f"{safe_name(ref)}__{safe_name(query)}.csv"


def training_path(run: Path, dataset: str, method: str) -> Path:
    """``training/<dataset>/<method>.csv``: one row per epoch of a learned method."""
    return Path(run) / "training" / safe_name(dataset) / f"{safe_name(method)}.csv"
