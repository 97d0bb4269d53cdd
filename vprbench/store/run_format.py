"""The run-folder format, defined once (``docs/results-format.md`` is checked against it).

The writer (:mod:`vprbench.store.run_writer`) and the reader (:mod:`vprbench.store.run_reader`) both take the
file names, paths and columns from here. The matchers and metrics are those registered
(:mod:`vprbench.scoring.registry`): a run's ``metrics.csv`` gets a column per registered metric and a
row per registered matcher, and ``run.json`` records which (``scoring``, :func:`scoring_record`), so
a report reads them from the run folder (:func:`run_scoring`), whatever is registered where it runs;
a folder without that record was scored with the built-ins (:data:`METRICS`, :data:`MATCHERS`).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from vprbench.errors import RunFolderError
from vprbench.scoring.registry import matcher_specs, metric_specs, plugin_metric_columns
from vprbench.stages import STAGES
from vprbench.store.run_record import FIX
from vprbench.store.path_names import safe_name  # noqa: F401 (re-exported: the file-name form of a name)
from vprbench.scoring.metric_columns import (DEFAULT_RECALL_AT, MATCHER_TITLES, MATCHERS, METRIC_LABELS,  # noqa: F401 (re-exported)
                                       METRICS, MatcherSpec, MetricSpec, metric_label, recall_column, recall_n,
                                       recall_ns)

RUN_JSON = "run.json"
METRICS_CSV = "metrics.csv"
METHODS_CSV = "methods.csv"
RUN_LOG = "run.log"
ERRORS_LOG = "errors.log"
REQUIRED_FILES = (RUN_JSON, METRICS_CSV, METHODS_CSV)

COUNT_COLUMNS = ("n_queries", "n_queries_with_match", "n_unscored")
METRIC_COLUMNS = [
    "dataset", "method", "method_label", "seed", "ref_condition", "query_condition", "pair", "matcher",
    *(m.column for m in METRICS), *COUNT_COLUMNS, "status", "reason", "inputs_fingerprint",
]
METHOD_COLUMNS = [
    "dataset", "method", "method_label", "seed", "status", "reason", "learned", "ms_per_image", "fit_seconds",
    "bytes_per_descriptor", "descriptor_dim", "descriptor_dtype", "n_described", "extra",
    "timed_frames", "device", "threads", "batch_size", "warnings", "match_ms_per_query",
]
#: ``metrics.csv`` columns written only where some row differs from the default given here, so that
#: the files of runs that keep the default are byte for byte what they were before the column
#: existed. ``recall_over``: recall@N's denominator (``matchable``: the queries with a true match;
#: ``all``: every query, as VPR-methods-evaluation and VPR-Bench divide), right after the counts.
OPTIONAL_METRIC_COLUMNS = {"recall_over": "matchable"}
#: Columns added after the first release: run folders written before them lack them, and
#: readers fill in these defaults (an old row is an ordinary ``ok`` row without a timing context).
LATER_COLUMNS = {
    "metrics": {"status": "ok", "reason": "", "inputs_fingerprint": "", "seed": "", **OPTIONAL_METRIC_COLUMNS},
    "methods": {"timed_frames": None, "device": None, "threads": None, "batch_size": None, "warnings": "",
                "seed": "", "match_ms_per_query": None},
}
NUMERIC_COLUMNS = {*(m.column for m in METRICS), *COUNT_COLUMNS, "ms_per_image", "fit_seconds",
                   "bytes_per_descriptor", "descriptor_dim", "n_described", "timed_frames", "threads", "batch_size",
                   "match_ms_per_query"}
CURVE_COLUMNS = ["threshold", "precision", "recall"]
#: ``predictions/…csv``: one row per matcher × query of a cell (``best_ref`` -1 and ``confidence``
#: empty where the matcher did not score the query; ``correct``, ``has_match``, ``soft`` as 0/1
#: from the cell's ground truth, so the report needs no ground truth of its own).
PREDICTION_COLUMNS = ["matcher", "query", "best_ref", "confidence", "correct", "has_match", "soft"]

#: ``run.json`` ``timings`` keys of the stage table (:mod:`vprbench.engine.timings`): wall and CPU
#: seconds per stage per ``<dataset>/<method>`` (and ``run``), and their totals per stage.
STAGE_TIMING_KEYS = ("stages", "stages_cpu", "stage_totals", "stage_totals_cpu")
#: The stages, in table order (defined with what each covers in :data:`vprbench.stages.STAGES`).
STAGE_NAMES = tuple(STAGES)


def metric_columns(recall_at=DEFAULT_RECALL_AT, plugin_columns: tuple[str, ...] = ()) -> list[str]:
    """``metrics.csv`` columns of a run with these recall@N values: :data:`METRIC_COLUMNS` with
    every extra ``r_at_<N>`` after ``r_at_5``, ascending (the default list gives exactly
    :data:`METRIC_COLUMNS`). ``recall_at`` may also be column names (those of rows read back);
    an :data:`OPTIONAL_METRIC_COLUMNS` name among them is placed after the query counts, and a
    plugin metric's column (registered here, or named in ``plugin_columns``: those a run folder
    records) after the built-in metrics."""
    items = list(recall_at)
    ns = {n for n in (recall_n(c) if isinstance(c, str) else int(c) for c in items) if n is not None}
    extra = [recall_column(n) for n in sorted(ns - set(DEFAULT_RECALL_AT))]
    at = METRIC_COLUMNS.index(recall_column(DEFAULT_RECALL_AT[-1])) + 1
    columns = [*METRIC_COLUMNS[:at], *extra, *METRIC_COLUMNS[at:]]
    plugin = [c for c in (*plugin_metric_columns(), *plugin_columns) if c in items or c in plugin_columns]
    if plugin:  # a plugin's metrics: after the built-in ones, before the query counts
        first = columns.index(COUNT_COLUMNS[0])
        columns[first:first] = list(dict.fromkeys(plugin))
    optional = [c for c in OPTIONAL_METRIC_COLUMNS if c in items]
    after = columns.index(COUNT_COLUMNS[-1]) + 1
    return [*columns[:after], *optional, *columns[after:]]


def written_metric_columns(rows: list[dict]) -> list[str]:
    """The columns ``metrics.csv`` gets for ``rows``: :func:`metric_columns` of their keys, less each
    :data:`OPTIONAL_METRIC_COLUMNS` column that holds its default in every row."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    kept = [k for k in keys if k not in OPTIONAL_METRIC_COLUMNS or
            any(str(r.get(k, OPTIONAL_METRIC_COLUMNS[k])) != OPTIONAL_METRIC_COLUMNS[k] for r in rows)]
    return metric_columns(kept)


def scoring_record(matchers: list[str] | tuple[str, ...] | None = None) -> dict[str, Any]:
    """``run.json`` ``scoring``: the matchers (``name``, ``title``) a run scores its cells with (those
    named, or the registered defaults) and the metric columns (``column``, ``label``, ``matchers``)."""
    return {"matchers": [m.record() for m in matcher_specs(matchers)], "metrics": [m.record() for m in metric_specs()]}


def run_scoring(record: dict[str, Any], where: Path | str = RUN_JSON) -> tuple[tuple[MatcherSpec, ...],
                                                                                tuple[MetricSpec, ...]]:
    """The matchers and metrics a run was scored with: its ``run.json`` ``scoring`` record
    (:func:`scoring_record`), or the built-ins for a run written before that record existed.
    A read-back spec has no function (``fn`` None); a metric is ``builtin`` if it is one of
    :data:`METRICS` (its values are fractions in [0, 1]).

    Raises:
        RunFolderError: the record names a matcher that is not a file-name word, a metric column
            that is not an identifier, or lacks a title or label (``where`` names the file).
    """

    scoring = record.get("scoring")  # its JSON types checked where run.json is read (vprbench.store.run_record)
    if not scoring:
        return MATCHERS, METRICS
    name_ok, column_ok = re.compile(r"^[a-z0-9][a-z0-9_-]{0,39}$"), re.compile(r"^[a-z][a-z0-9_]{0,39}$")
    matchers, metrics = [], []
    for item in scoring.get("matchers") or []:
        if not (item and name_ok.match(item.get("name") or "") and item.get("title") is not None):
            raise RunFolderError(f"{where}: scoring.matchers holds {item!r}, not a matcher (name: a lower-case word, "
                                 f"title: text); {FIX}")
        matchers.append(MatcherSpec(item["name"], item["title"], builtin=item["name"] in MATCHER_TITLES))
    builtin = {m.column for m in METRICS}
    for item in scoring.get("metrics") or []:
        names = (item or {}).get("matchers")
        if not (item and column_ok.match(item.get("column") or "") and item.get("label") is not None
                and None not in (names or ())):
            raise RunFolderError(f"{where}: scoring.metrics holds {item!r}, not a metric (column: an identifier, "
                                 f"label: text, matchers: names or null); {FIX}")
        metrics.append(MetricSpec(item["column"], item["label"], None if names is None else tuple(names),
                                  builtin=item["column"] in builtin))
    return tuple(matchers) or MATCHERS, tuple(metrics) or METRICS


def run_folders(parent: Path) -> list[Path]:
    """The folders under ``parent`` that hold a ``run.json``, by name (one this user may not enter
    is no run of theirs)."""
    found = []
    for path in sorted(Path(parent).iterdir()):
        try:
            if path.is_dir() and (path / RUN_JSON).is_file():
                found.append(path)
        except OSError:
            continue
    return found


def _seed_suffix(seed: str | int | None) -> str:
    """``@seed<k>`` for a learned method trained with seed ``k``; ``""`` for one that learns nothing."""
    return "" if seed is None or str(seed) == "" else f"@seed{seed}"


def method_folder(method: str, seed: str | int | None = "") -> str:
    """``<method>[@seed<k>]``: the name a method's files are stored under."""
    return safe_name(method) + _seed_suffix(seed)


def method_key(dataset: str, method: str, seed: str | int | None = "") -> str:
    """``<dataset>/<method>[@seed<k>]``: the key of one trained-and-scored method in ``run.json``."""
    return f"{dataset}/{method}" + _seed_suffix(seed)


def pr_path(run: Path, dataset: str, method: str, ref: str, query: str, matcher: str, seed: str | int | None = "") -> Path:
    """``pr/<dataset>/<method>[@seed<k>]/<ref>__<query>__<matcher>.csv`` (columns :data:`CURVE_COLUMNS`)."""
    return (Path(run) / "pr" / safe_name(dataset) / method_folder(method, seed)
            / f"{safe_name(ref)}__{safe_name(query)}__{matcher}.csv")


def predictions_path(run: Path, dataset: str, method: str, ref: str, query: str, seed: str | int | None = "") -> Path:
    """``predictions/<dataset>/<method>[@seed<k>]/<ref>__<query>.csv`` (columns :data:`PREDICTION_COLUMNS`)."""
    return (Path(run) / "predictions" / safe_name(dataset) / method_folder(method, seed)
            / f"{safe_name(ref)}__{safe_name(query)}.csv")


def thumbnail_path(run: Path, dataset: str, condition: str, index: int) -> Path:
    """``examples/<dataset>/<condition>/<index>.png``: one test frame as the report's example figures
    show it (:mod:`vprbench.store.thumbnails`)."""
    return Path(run) / "examples" / safe_name(dataset) / safe_name(condition) / f"{int(index)}.png"


def positions_path(run: Path, dataset: str, condition: str) -> Path:
    """``positions/<dataset>/<condition>.npy``: the test frames' positions of one condition, ``(N_test, D)``
    float64 metres, for a dataset whose ground truth is ``positions``/``utm`` (:mod:`vprbench.store.positions`)."""
    return Path(run) / "positions" / safe_name(dataset) / f"{safe_name(condition)}.npy"


def pair_file_names(ref: str, query: str) -> list[str]:
    """The files one (reference, query) cell writes in its method's folders: a PR curve per
    matcher under ``pr/`` and its predictions under ``predictions/`` (the two folders' names are
    distinct, so one list serves the uniqueness check of :mod:`vprbench.store.path_names`)."""
    stem = f"{safe_name(ref)}__{safe_name(query)}"
    return [*(f"pr/{stem}__{m.name}.csv" for m in matcher_specs()), f"predictions/{stem}.csv"]


def training_path(run: Path, dataset: str, method: str, seed: str | int | None = "") -> Path:
    """``training/<dataset>/<method>[@seed<k>].csv``: one row per epoch of a learned method."""
    return Path(run) / "training" / safe_name(dataset) / f"{method_folder(method, seed)}.csv"


def diagnostics_path(run: Path, dataset: str, method: str, seed: str | int | None = "") -> Path:
    """``training/<dataset>/<method>[@seed<k>].json``: end-of-training diagnostics of a learned
    method (linear probes, retrieval on training frames, validation scores)."""
    return Path(run) / "training" / safe_name(dataset) / f"{method_folder(method, seed)}.json"

