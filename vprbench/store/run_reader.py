"""Read, validate and merge run folders (``docs/results-format.md``) for the report.

The report only reads files a run wrote: ``run.json``, ``metrics.csv``, ``methods.csv``, the PR
curves under ``pr/`` and the training logs under ``training/``. Nothing is recomputed.

Several runs merge into one :class:`RunSet`: their rows are concatenated with a ``run_id`` column,
so a method that appears in several runs (two seeds, two machines) is aggregated to mean ± std
over runs by :mod:`vprbench.report.tables`. With ``separate=True`` each run's methods are kept
apart as ``method@run_id`` instead.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from vprbench.errors import RunFolderError
from vprbench.progress import say
from vprbench.scoring.pairs import pair_labels
from vprbench.store import run_format as fmt
from vprbench.store.consistency import (check_auc_against_predictions, repeated_cells, soft_mode_differences,
                                        soft_notes, without_cells)
from vprbench.store.protocol import protocol_differences
from vprbench.store.run_tables import recall_over_differences
from vprbench.store.run_format import LATER_COLUMNS, METHOD_COLUMNS, METRIC_COLUMNS, REQUIRED_FILES
from vprbench.store.run_record import parse_run_record
from vprbench.store.run_tables import read_table

STATUSES = ("ok", "skipped", "failed")


@dataclass
class Run:
    """One run folder, read and validated.

    Attributes:
        run_id: ``run.json``'s ``run_id`` (falls back to the folder name).
        path: the folder.
        record: the parsed ``run.json``.
        metrics: ``metrics.csv`` rows (one per dataset × method × pair × matcher).
        methods: ``methods.csv`` rows (one per dataset × method).
        notes: what the report must say about the folder (e.g. rows it could not check).
        matchers, metric_specs: what the run scored with (``run.json`` ``scoring``; the built-ins
            for older folders), whatever is registered in the reading process.
    """

    run_id: str
    path: Path
    record: dict
    metrics: pd.DataFrame
    methods: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    matchers: tuple[fmt.MatcherSpec, ...] = fmt.MATCHERS
    metric_specs: tuple[fmt.MetricSpec, ...] = fmt.METRICS

    def matcher_title(self, name: str) -> str:
        """A matcher's title, as the run recorded it (else its name)."""
        return next((m.title for m in self.matchers if m.name == name), fmt.MATCHER_TITLES.get(name, name))

    def pr_path(self, dataset: str, method: str, ref: str, query: str, matcher: str, seed: str = "") -> Path:
        """Path of one PR curve CSV (``threshold, precision, recall``)."""
        return fmt.pr_path(self.path, dataset, method, ref, query, matcher, seed)

    def predictions_path(self, dataset: str, method: str, ref: str, query: str, seed: str = "") -> Path:
        """Path of one cell's per-query predictions CSV (absent in runs written before it existed)."""
        return fmt.predictions_path(self.path, dataset, method, ref, query, seed)

    def training_path(self, dataset: str, method: str, seed: str = "") -> Path:
        """Path of a learned method's per-epoch training log."""
        return fmt.training_path(self.path, dataset, method, seed)

    def diagnostics_path(self, dataset: str, method: str, seed: str = "") -> Path:
        """Path of a learned method's end-of-training diagnostics (JSON)."""
        return fmt.diagnostics_path(self.path, dataset, method, seed)


@dataclass
class RunSet:
    """One or more runs merged for one report.

    ``metrics`` and ``methods`` hold every run's rows plus ``run_id`` and ``base_method`` (the
    registry name, used to find files and paper values); ``method`` is the name a row is
    grouped and shown under (``base_method``, or ``base_method@run_id`` when runs are kept
    separate). ``method_order``/``dataset_order`` follow first appearance in ``methods.csv``.
    """

    runs: list[Run]
    metrics: pd.DataFrame
    methods: pd.DataFrame
    method_order: list[str] = field(default_factory=list)
    dataset_order: list[str] = field(default_factory=list)
    labels: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    separate: bool = False
    #: Values derived from the rows once per report (e.g. bootstrap draws), by key.
    derived: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def merged(self) -> bool:
        """True if several runs share method names (cells aggregate over runs)."""
        return len(self.runs) > 1 and not self.separate

    def merged_on(self, dataset: str) -> bool:
        """True if several merged runs hold ``dataset`` (its cells may aggregate over runs)."""
        return self.merged and sum(dataset in (r.record.get("datasets") or {}) for r in self.runs) > 1

    def run(self, run_id: str) -> Run:
        return next(r for r in self.runs if r.run_id == run_id)

    @property
    def run_ids(self) -> list[str]:
        return [r.run_id for r in self.runs]

    @property
    def matchers(self) -> list[fmt.MatcherSpec]:
        """The matchers the runs scored with (``run.json`` ``scoring``), first appearance first."""
        return list({m.name: m for r in reversed(self.runs) for m in reversed(r.matchers)}.values())[::-1]

    @property
    def metric_specs(self) -> list[fmt.MetricSpec]:
        """The metric columns the runs scored (``run.json`` ``scoring``), first appearance first."""
        return list({m.column: m for r in reversed(self.runs) for m in reversed(r.metric_specs)}.values())[::-1]

    def matcher_title(self, name: str) -> str:
        """A matcher's title in tables and figures, from the run folders (else its name)."""
        return next((m.title for m in self.matchers if m.name == name), fmt.MATCHER_TITLES.get(name, name))

    def metric_label(self, column: str) -> str:
        """A metric column's label in tables, from the run folders (``R@<N>`` for recall@N columns)."""
        return next((m.label for m in self.metric_specs if m.column == column), None) or fmt.metric_label(column)


def load_run(path: str | Path, *, allow_partial: bool = False) -> Run:
    """Read and validate one run folder.

    Raises:
        RunFolderError: the folder or one of ``run.json``/``metrics.csv``/``methods.csv`` is
            missing or malformed, or the run is ``partial`` and ``allow_partial`` is false.
    """
    path = Path(path)
    if not path.is_dir():
        raise RunFolderError(f"run folder {path} does not exist; pass a folder written by "
                             "`vprbench run` or a run id under --results")
    missing = [name for name in REQUIRED_FILES if not (path / name).is_file()]
    if missing == [fmt.METRICS_CSV] and _no_method_ok(path):
        missing = []  # every method was skipped or failed: no cell was scored, none is missing
    if missing:
        raise RunFolderError(f"run folder {path} is incomplete: {', '.join(missing)} missing; "
                             "finish it with `vprbench run --run-id <id>` (it resumes)")
    record = parse_run_record(path / fmt.RUN_JSON)
    if record.get("status") != "complete" and not allow_partial:
        raise RunFolderError(f"run {path} has status {record.get('status')!r}, not 'complete': "
                             "resume it with `vprbench run --run-id <id>`, or pass "
                             "--allow-partial to report what it has")
    matchers, metric_specs = fmt.run_scoring(record, path / fmt.RUN_JSON)
    plugin_metrics = tuple(m.column for m in metric_specs if not m.builtin)
    methods = read_table(path / fmt.METHODS_CSV, tuple(METHOD_COLUMNS), LATER_COLUMNS["methods"])
    if (path / fmt.METRICS_CSV).is_file():
        metrics = read_table(path / fmt.METRICS_CSV, tuple(METRIC_COLUMNS), LATER_COLUMNS["metrics"], plugin_metrics)
    else:
        metrics = pd.DataFrame(columns=list(METRIC_COLUMNS))
    bad = sorted(set(methods["status"].dropna()) - set(STATUSES))
    if bad or methods["status"].isna().any():
        raise RunFolderError(f"{path / fmt.METHODS_CSV}: status must be one of {STATUSES}, "
                             f"found {bad or 'an empty status'}")
    for frame in (metrics, methods):
        for col in ("dataset", "method", "method_label"):
            frame[col] = frame[col].astype(str)
        frame["seed"] = frame["seed"].fillna("").astype(str).replace("nan", "")
    metrics["pair"] = metrics["pair"].astype(str)
    metrics["status"] = metrics["status"].replace("", "ok").fillna("ok").astype(str)
    metrics["reason"] = metrics["reason"].fillna("").astype(str)
    methods["warnings"] = methods["warnings"].fillna("").astype(str)
    methods["reason"] = methods["reason"].astype(object).where(methods["reason"].notna(), None)
    _check_rows(path, record, metrics, methods, len(matchers))
    run_id = str(record.get("run_id") or path.name)
    unchecked = check_auc_against_predictions(path, metrics)  # an edited metrics.csv is refused, not believed
    notes = [f"run {run_id}: {len(unchecked)} scored row(s) have no per-query file under predictions/ (first: "
             f"{unchecked[0]}), so their AUC was not checked against one and they have no bootstrap interval; the run "
             "was written before those files existed or they were removed — rerun it into a new folder to check them"
             ] if unchecked else []
    return Run(run_id, path, record, metrics, methods, notes, matchers, metric_specs)


def _check_rows(path: Path, record: dict, metrics: pd.DataFrame, methods: pd.DataFrame, n_matchers: int) -> None:
    """Every finished (dataset, method) has one row per pair and matcher (``n_matchers``: those the
    run recorded), each with its values.

    A ``metrics.csv`` cut short (a copy interrupted, a disk that filled outside vprbench) would
    otherwise give a mean over the pairs that happen to remain.
    """
    incomplete = metrics[(metrics["status"] == "ok") & metrics["auc"].isna()]
    if not incomplete.empty:
        raise RunFolderError(f"{path / fmt.METRICS_CSV}: row {int(incomplete.index[0]) + 2} has status ok but no AUC "
                             "(the file is cut short or edited); rerun the run into a new folder")
    if record.get("status") != "complete":
        return
    datasets = record.get("datasets") or {}
    for r in methods[methods["status"] == "ok"].itertuples():
        pairs = (datasets.get(r.dataset) or {}).get("pairs")
        if pairs is None:  # runs written before pairs were recorded
            continue
        have = int(((metrics["dataset"] == r.dataset) & (metrics["method"] == r.method)
                    & (metrics["seed"] == r.seed)).sum())
        want = len(pairs) * n_matchers
        if have != want:
            raise RunFolderError(f"{path / fmt.METRICS_CSV} has {have} rows for {fmt.method_key(r.dataset, r.method, r.seed)}, run.json "
                                 f"expects {want} ({len(pairs)} pairs × {n_matchers} matchers): the file is "
                                 "cut short or edited; rerun the run into a new folder")


def _no_method_ok(path: Path) -> bool:
    """True if ``methods.csv`` exists and no method in it has status ``ok``."""
    try:
        statuses = pd.read_csv(path / fmt.METHODS_CSV, usecols=["status"])["status"]
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return False
    return not (statuses == "ok").any()


def newest_run(results: Path) -> Path:
    """The newest run folder under ``results`` (by ``run.json`` ``created``, then mtime).

    A folder whose ``run.json`` cannot be read (:func:`~vprbench.store.run_record.parse_run_record`)
    cannot be ordered: it is skipped with one warning line naming it, so that one damaged folder
    does not stop the report of every other run.
    """
    if not results.is_dir():
        raise RunFolderError(f"results folder {results} does not exist; run `vprbench run` "
                             "first or pass --results DIR")
    candidates, skipped = [], 0
    for p in fmt.run_folders(results):
        try:
            created = str(parse_run_record(p / fmt.RUN_JSON).get("created") or "")
            candidates.append(((created, (p / fmt.RUN_JSON).stat().st_mtime), p))
        except (RunFolderError, OSError) as exc:
            skipped += 1
            say(f"warning: skipped the run folder {p} while looking for the newest run: {exc}")
    if not candidates:
        what = "a readable run.json" if skipped else "run.json"
        raise RunFolderError(f"no run folder (with {what}) under {results}; run `vprbench run` first or pass a run folder")
    return max(candidates)[1]


def resolve_run_paths(runs: list[str], results: str | Path) -> list[Path]:
    """Turn CLI arguments (folders or run ids under ``results``) into run folders.

    No argument means the newest run under ``results``.
    """
    results = Path(results)
    if not runs:
        return [newest_run(results)]
    paths = []
    for arg in runs:
        direct, under = Path(arg), results / arg
        if direct.is_dir():
            paths.append(direct)
        elif under.is_dir():
            paths.append(under)
        else:
            raise RunFolderError(f"run {arg!r} not found: neither {direct} nor {under} is a "
                                 "folder; list runs with `ls " + str(results) + "`")
    resolved = [p.resolve() for p in paths]
    if len(set(resolved)) != len(resolved):
        raise RunFolderError("the same run folder was given twice; pass each run once")
    return paths


#: Settings that change what a cell's number means: runs that differ in them are never averaged.
SCORING_KEYS = ("matcher", "single_confidence", "ordered_pairs")


def _scoring_differences(runs: list[Run]) -> list[str]:
    """``key: run=value, …`` for every scoring setting on which runs sharing a dataset disagree."""
    out = []
    for key in SCORING_KEYS:
        values = {r.run_id: json.dumps((r.record.get("config") or {}).get(key), sort_keys=True) for r in runs}
        shared = [r for r in runs if set(r.record.get("datasets") or {}) & set().union(
            *[set(o.record.get("datasets") or {}) for o in runs if o is not r])]
        if len({values[r.run_id] for r in shared}) > 1:
            out.append(f"{key}: " + ", ".join(f"{r.run_id}={values[r.run_id]}" for r in shared))
    return out


def merge_runs(runs: list[Run], *, separate: bool = False) -> RunSet:
    """Concatenate runs into a :class:`RunSet` (see its docstring for the columns added).

    Raises:
        RunFolderError: runs that share a dataset were scored with different matcher or metric
            settings, divide its recall@N differently (``recall_over``), treat its soft ground
            truth differently (``soft_ground_truth``) or differ in its protocol (ground truth, tolerance,
            splits: :mod:`vprbench.store.protocol`), unless ``separate``: then each run is shown apart.

    A (dataset, method, seed) that a later run computed from inputs identical to an earlier run's
    (the same command run twice, a copied folder) keeps the earlier run's rows only, with a note:
    it is one measurement, not two replicates (:func:`vprbench.store.consistency.repeated_cells`).
    """
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise RunFolderError(f"runs share a run_id ({', '.join(ids)}); merge distinct runs")
    differing = [] if separate else [*_scoring_differences(runs), *recall_over_differences(runs),
                                     *soft_mode_differences(runs), *protocol_differences(runs)]
    if differing:
        raise RunFolderError("these runs were scored with different settings, so their numbers cannot be averaged "
                             f"({'; '.join(differing)}); pass --separate-runs to show each run apart")
    repeated, repeat_notes = repeated_cells(runs) if not separate else ({}, [])
    metrics, methods = [], []
    for run in runs:
        for frame, out in ((without_cells(run.metrics, repeated.get(run.run_id)), metrics), (run.methods, methods)):
            frame = frame.copy()
            frame["run_id"] = run.run_id
            frame["base_method"] = frame["method"]
            if separate and len(runs) > 1:
                frame["method"] = frame["method"] + "@" + run.run_id
                frame["method_label"] = frame["method_label"] + " [" + run.run_id + "]"
            out.append(frame)
    all_metrics = _unique_pair_labels(pd.concat(metrics, ignore_index=True))
    all_methods = pd.concat(methods, ignore_index=True)
    labels = dict(zip(all_metrics["method"], all_metrics["method_label"]))
    labels.update(zip(all_methods["method"], all_methods["method_label"]))
    return RunSet(
        runs=list(runs), metrics=all_metrics, methods=all_methods,
        method_order=list(dict.fromkeys([*all_methods["method"], *all_metrics["method"]])),
        dataset_order=list(dict.fromkeys([*all_methods["dataset"], *all_metrics["dataset"]])),
        labels=labels, notes=[*(n for r in runs for n in r.notes), *soft_notes(runs), *repeat_notes,
                              *(_merge_notes(runs) if not separate else [])],
        separate=separate,
    )


def _unique_pair_labels(metrics: pd.DataFrame) -> pd.DataFrame:
    """Make ``pair`` name exactly one (reference, query) per dataset, so that no table or figure
    can merge two cells by label. Stored labels are kept where they already do; otherwise (runs
    written before labels were made unique, or runs that disagree) they are rebuilt from the
    condition names with :func:`vprbench.scoring.pairs.pair_labels`."""
    if metrics.empty:
        return metrics
    metrics = metrics.copy()
    for dataset, rows in metrics.groupby("dataset", sort=False):
        keys = rows[["ref_condition", "query_condition", "pair"]].drop_duplicates()
        per_pair = keys.groupby(["ref_condition", "query_condition"])["pair"].nunique()
        per_label = keys.groupby("pair")[["ref_condition", "query_condition"]].apply(len)
        if (per_pair == 1).all() and (per_label == 1).all():
            continue
        conditions = list(dict.fromkeys([*rows["ref_condition"], *rows["query_condition"]]))
        pairs = list(dict.fromkeys(zip(rows["ref_condition"], rows["query_condition"])))
        labels = pair_labels(conditions, pairs)
        sel = metrics["dataset"] == dataset
        metrics.loc[sel, "pair"] = [labels[(r, q)] for r, q in
                                    zip(metrics.loc[sel, "ref_condition"], metrics.loc[sel, "query_condition"])]
    return metrics


def _fingerprints(runs: list[Run], section: str) -> dict[str, dict[str, str]]:
    """``{key: {run_id: fingerprint}}`` from each ``run.json``'s ``datasets``/``methods``."""
    seen: dict[str, dict[str, str]] = {}
    for run in runs:
        for key, entry in (run.record.get(section) or {}).items():
            if isinstance(entry, dict) and entry.get("fingerprint"):
                seen.setdefault(key, {})[run.run_id] = str(entry["fingerprint"])
    return {k: v for k, v in seen.items() if len(set(v.values())) > 1}


def _merge_notes(runs: list[Run]) -> list[str]:
    """Warn where merged runs differ in a dataset's frames or a method's configuration."""
    if len(runs) < 2:
        return []
    notes = [f"dataset {name}: the merged runs used different data (fingerprints "
             f"{', '.join(f'{rid}={fp}' for rid, fp in prints.items())}), so their values "
             "are not measurements of the same thing; pass --separate-runs to show each run "
             "apart" for name, prints in _fingerprints(runs, "datasets").items()]
    differing: dict[str, list[str]] = {}
    for key in _fingerprints(runs, "methods"):
        dataset, _, method = key.rpartition("/")
        method = method.partition("@seed")[0]
        differing.setdefault(method, []).append(dataset)
    return notes + [f"{method}: the merged runs used different configurations or seeds (on "
                    f"{', '.join(datasets)}); values are mean ± std over them — pass "
                    "--separate-runs to show each run apart"
                    for method, datasets in differing.items()]


def load_runs(args_runs: list[str], results: str | Path, *, allow_partial: bool = False,
              separate: bool = False) -> RunSet:
    """Resolve, read, validate and merge the runs named on the command line."""
    paths = resolve_run_paths(list(args_runs), results)
    return merge_runs([load_run(p, allow_partial=allow_partial) for p in paths], separate=separate)
