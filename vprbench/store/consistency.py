"""What the report checks before it believes a run folder's numbers (docs/architecture.md invariant 3).

* **Each cell's AUC agrees with its per-query file.** ``metrics.csv`` is a summary a person can
  edit; ``predictions/…csv`` holds every query's best reference, confidence and correctness, from
  which the PR curve and its AUC follow exactly (:func:`vprbench.scoring.metrics.bootstrap_auc`
  with unit weights equals ``auc(pr_curve(…))``). A cell whose two disagree beyond the CSV's
  rounding is refused in one line (:func:`check_auc_against_predictions`); a per-query file that is
  damaged (columns, values) is refused in one line too (:func:`read_predictions`), and a cell without
  one is listed, so the report says which numbers it could not check (runs written before the files
  existed, or files removed).
* **A replicate is a different measurement.** Two runs of the identical command, or a copy of a
  run under another ``run_id``, computed their cells from the same data, configuration, code and
  seed: averaged as two replicates they would read ``± 0.000 (n=2)``. :func:`repeated_cells`
  finds, per (dataset, method, seed), the runs after the first whose inputs are the same, so the
  merge counts each measurement once and says so.
* **Soft ground truth is scored one way per dataset.** :func:`soft_mode` reads how a run treated a
  dataset's ``GTsoft`` (``metrics.soft_ground_truth``; ``skip`` in runs written before the
  setting); runs that disagree are not averaged (:func:`soft_mode_differences`), and the report
  says how each such dataset was scored (:func:`soft_notes`).
"""
from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vprbench.errors import RunFolderError
from vprbench.scoring.metrics import QueryOutcome, bootstrap_auc
from vprbench.store.run_format import METRICS_CSV, PREDICTION_COLUMNS, method_key, predictions_path
from vprbench.store.run_tables import FIX, numbers, read_text, require

#: ``metrics.csv`` writes ``%.6g``: an AUC in [0, 1] read back differs from its file's by < 5e-7.
AUC_TOLERANCE = 1e-6
#: ``predictions/`` columns holding 0 or 1 (``soft`` is absent in runs written before it existed).
FLAG_COLUMNS = ("correct", "has_match", "soft")


#: Checked ``predictions/`` files :func:`read_predictions` keeps for the next caller (the report reads
#: each cell's file for the AUC check and once per matcher for its intervals).
KEPT_FILES = 32


def read_predictions(path: Path) -> pd.DataFrame:
    """One cell's ``predictions/…csv``, checked: the columns of :data:`PREDICTION_COLUMNS` (``soft``
    may be absent), ``query`` a whole number ≥ 0, ``best_ref`` a whole number ≥ -1 (-1: unscored),
    ``confidence`` a number or empty, the flags 0 or 1.

    A file read before, unchanged since (the same path, size and modification time), is not
    parsed and checked again: the caller gets a copy of the frame read then (the last
    :data:`KEPT_FILES` files read are kept).

    Raises:
        RunFolderError: the file cannot be read or a value is wrong (naming the file, row and column).
    """
    try:
        st = Path(path).stat()
    except OSError:
        return _read_checked(Path(path))  # refused: it cannot be read
    return _read_unchanged(str(Path(path).absolute()), st.st_mtime_ns, st.st_size).copy()


@functools.lru_cache(maxsize=KEPT_FILES)
def _read_unchanged(path: str, mtime_ns: int, size: int) -> pd.DataFrame:
    return _read_checked(Path(path))


def _read_checked(path: Path) -> pd.DataFrame:
    frame = read_text(path)
    require(path, frame, [c for c in PREDICTION_COLUMNS if c != "soft"])
    rules = {"query": (0, None), "best_ref": (-1, None), **{c: (0, 1) for c in FLAG_COLUMNS}}
    for col, (low, high) in rules.items():
        if col not in frame:
            continue
        text = frame[col].str.strip()
        values = pd.to_numeric(text, errors="coerce")
        bad = values.isna() | (values < low) | (values != values.round()) | ((values > high) if high is not None else False)
        if bad.any():
            row = int(bad.idxmax())
            raise RunFolderError(f"{path}: row {row + 2}, column {col} holds {text[row]!r}, not a whole number "
                                 f"{f'from {low} to {high}' if high is not None else f'of {low} or more'}; {FIX}")
        frame[col] = values.astype(np.int64)
    confidence, row = numbers(frame["confidence"])
    if row is not None:
        raise RunFolderError(f"{path}: row {row + 2}, column confidence holds {frame['confidence'][row].strip()!r}, "
                             f"not a number; {FIX}")
    frame["confidence"] = confidence.astype(np.float64)
    return frame


def outcome_of(path: Path | pd.DataFrame, matcher: str) -> QueryOutcome | None:
    """One matcher's per-query outcome from a cell's ``predictions/`` file, or its rows already
    read (``None``: no file or no rows). A query matched to a soft ("don't care") reference is
    left out of the sweep."""
    if isinstance(path, pd.DataFrame):
        f = path
    elif not path.is_file():
        return None
    else:
        f = read_predictions(path)
    f = f[f["matcher"] == matcher].sort_values("query")
    if f.empty:
        return None
    soft = f["soft"].to_numpy().astype(bool) if "soft" in f else np.zeros(len(f), bool)
    best = np.where(soft, -1, f["best_ref"].to_numpy(dtype=np.int64))
    conf = pd.to_numeric(f["confidence"], errors="coerce").to_numpy(dtype=np.float64)
    return QueryOutcome(best, np.where(soft, np.nan, conf), f["correct"].to_numpy().astype(bool) & ~soft,
                        f["has_match"].to_numpy().astype(bool))


def check_auc_against_predictions(path: Path, metrics: pd.DataFrame) -> list[str]:
    """Refuse a run whose ``metrics.csv`` AUC of some ``ok`` cell differs from the AUC of that
    cell's ``predictions/`` file; return the rows that could not be checked, as
    ``"<dataset>, <method>, <pair>, <matcher>"`` (no file, or no rows of that matcher in it: runs
    written before those files existed, or files removed).

    Raises:
        RunFolderError: naming the row, both values and the fix; or a damaged per-query file
            (:func:`read_predictions`).
    """
    rows = metrics[(metrics["status"] == "ok") & metrics["auc"].notna()]
    read: dict[Path, pd.DataFrame | None] = {}  # each cell's file once, for both matchers' rows
    unchecked = []
    for index, r in zip(rows.index, rows.itertuples()):
        file = predictions_path(path, r.dataset, r.method, r.ref_condition, r.query_condition, r.seed)
        if file not in read:
            read = {file: read_predictions(file) if file.is_file() else None}
        outcome = outcome_of(read[file], r.matcher) if read[file] is not None else None
        if outcome is None:
            unchecked.append(f"{r.dataset}, {r.method}{f' (seed {r.seed})' if r.seed != '' else ''}, {r.pair}, "
                             f"{r.matcher}")
            continue
        computed = float(bootstrap_auc(outcome, np.ones((1, len(outcome.best_ref))))[0])
        if not np.isfinite(computed) or abs(computed - float(r.auc)) > AUC_TOLERANCE * (1 + abs(computed)):
            raise RunFolderError(
                f"{path / METRICS_CSV}: row {int(index) + 2} ({r.dataset}, {r.method}, {r.pair}, {r.matcher}) says AUC "
                f"{float(r.auc):.6g}, but its per-query file gives {computed:.6g}: one of the two was edited or "
                "damaged — rerun the run into a new folder")
    return unchecked


def replicate_identity(record: dict[str, Any], dataset: str, method: str, seed: str) -> str | None:
    """What one (dataset, method, seed) of a run was computed from — the dataset's content and the
    method's configuration, code and seed (not where it ran) — or ``None`` if the run does not
    record it (runs written before ``inputs`` existed)."""
    key = method_key(dataset, method, seed)
    inputs = (record.get("inputs") or {}).get(key) or {}
    entry = (record.get("methods") or {}).get(key) or {}
    data = inputs.get("dataset") or ((record.get("datasets") or {}).get(dataset) or {}).get("fingerprint")
    if not data:
        return None
    if seed == "" and entry.get("learned") is False:
        # A method that learns nothing gives the same descriptors whatever the run's seed.
        made = json.dumps({"config": entry.get("config"), "source": entry.get("source"),
                           "code": (record.get("versions") or {}).get("vprbench")}, sort_keys=True, default=str)
    else:
        made = inputs.get("method") or entry.get("fingerprint")
    if not made:
        return None
    scoring = json.dumps({k: (record.get("config") or {}).get(k) for k in ("matcher", "metrics", "single_confidence")},
                         sort_keys=True, default=str)
    return json.dumps([data, made, scoring])


def repeated_cells(runs: list[Any]) -> tuple[dict[str, set[tuple[str, str, str]]], list[str]]:
    """Per run id, the (dataset, method, seed) whose inputs equal those of an earlier run's, and a
    note for each: the merge keeps the first run's rows of such a measurement only."""
    seen: dict[tuple[str, str, str, str], str] = {}
    drop: dict[str, set[tuple[str, str, str]]] = {}
    notes: list[str] = []
    for run in runs:
        cells = run.metrics[["dataset", "method", "seed"]].drop_duplicates().itertuples(index=False)
        for dataset, method, seed in cells:
            identity = replicate_identity(run.record, dataset, method, str(seed))
            if identity is None:
                continue
            first = seen.setdefault((dataset, method, str(seed), identity), run.run_id)
            if first != run.run_id:
                drop.setdefault(run.run_id, set()).add((dataset, method, str(seed)))
                who = method + (f" (seed {seed})" if seed != "" else "")
                notes.append(f"{who} on {dataset}: runs {first} and {run.run_id} computed it from identical inputs "
                             "(same data, configuration, code and seed), so it counts once, not as two replicates")
    return drop, notes


def without_cells(metrics: pd.DataFrame, cells: set[tuple[str, str, str]] | None) -> pd.DataFrame:
    """``metrics`` less the rows of ``cells`` ((dataset, method, seed) measured by an earlier run)."""
    if not cells:
        return metrics
    keys = list(zip(metrics["dataset"], metrics["method"], metrics["seed"].astype(str)))
    return metrics[[k not in cells for k in keys]]


#: How each ``metrics.soft_ground_truth`` value scores a best match on a soft-only reference.
SOFT_MEANING = {
    "mask": "soft-only references are no candidates for a query's best match (VPR_Tutorial's createPR rule)",
    "hard": "GTsoft is the ground truth: a best match anywhere in it is correct (VPR_Tutorial's current advice)",
    "skip": "a query whose best match is soft-only leaves the PR sweep (vprbench up to 0.1)",
}


def soft_mode(record: dict[str, Any], dataset: str) -> str | None:
    """How a run scored the soft ground truth of ``dataset`` (``None``: it has none). Runs written
    before the setting existed used ``skip``."""
    info = (record.get("datasets") or {}).get(dataset) or {}
    if "soft_ground_truth" in info:
        return str(info["soft_ground_truth"])
    return "skip" if (info.get("ground_truth") or {}).get("soft") else None


def soft_mode_differences(runs: list[Any]) -> list[str]:
    """``soft_ground_truth on D: A=mask, B=skip`` for every dataset whose runs scored GTsoft differently."""
    out = []
    names = dict.fromkeys(n for r in runs for n in (r.record.get("datasets") or {}))
    for name in names:
        modes = {r.run_id: soft_mode(r.record, name) for r in runs if name in (r.record.get("datasets") or {})}
        if len({m for m in modes.values() if m is not None}) > 1:
            out.append(f"soft_ground_truth on {name}: " + ", ".join(f"{k}={v}" for k, v in modes.items()))
    return out


def soft_notes(runs: list[Any]) -> list[str]:
    """One note per dataset with soft ground truth: how its numbers treat it."""
    seen: dict[str, str] = {}
    for run in runs:
        for name in run.record.get("datasets") or {}:
            mode = soft_mode(run.record, name)
            if mode is not None:
                seen.setdefault(name, mode)
    return [f"{name}: its ground truth has soft references (GTsoft); metrics.soft_ground_truth={mode}: "
            f"{SOFT_MEANING.get(mode, mode)}" for name, mode in seen.items()]
