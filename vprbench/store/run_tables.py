"""Reading a run folder's ``metrics.csv`` and ``methods.csv`` (``docs/results-format.md``) with
every value checked where it enters.

:func:`read_table` parses a file (names stay text, numbers become numbers) and refuses, in one line
naming the file, the row, the column and the fix, a value that is not a number or lies outside
what the column can hold (:func:`check_values`):

* metrics (AUC, recall@N, R@100P, extended precision): in [0, 1] where the row's ``status`` is
  ``ok``, empty (NaN) where it is ``n/a`` — a number in an ``n/a`` row would be scored silently;
  a plugin metric's column (``run.json`` ``scoring.metrics``): a number (any range) where ``ok``,
  empty where ``n/a``;
* query counts (``n_queries``, ``n_queries_with_match``, ``n_unscored``): whole numbers ≥ 0, the
  latter two at most ``n_queries``;
* ``methods.csv`` times (``ms_per_image``, ``fit_seconds``, ``match_ms_per_query``): finite, ≥ 0;
  sizes and counts (``bytes_per_descriptor``, ``descriptor_dim``, ``n_described``, ``timed_frames``,
  ``threads``, ``batch_size``): whole numbers ≥ 0.

And recall@N's recorded denominator: per ``metrics.csv`` row, ``recall_over`` (``matchable``, the
queries with a true match; ``all``, every query — absent in runs that kept the default, read as
``matchable``: :func:`filled`). Runs whose rows of one dataset divide by different denominators are
never averaged (docs/architecture.md invariant 3): :func:`recall_over_differences` names them for
:func:`~vprbench.store.run_reader.merge_runs` to refuse; the report's labels are in
:mod:`vprbench.report.recall_labels`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from vprbench.errors import RunFolderError
from vprbench.store.run_record import FIX
from vprbench.store.run_format import (COUNT_COLUMNS, CURVE_COLUMNS, METRICS, NUMERIC_COLUMNS, OPTIONAL_METRIC_COLUMNS,
                                       recall_n)

#: Metric columns of ``metrics.csv`` (``r_at_<N>`` columns are found by name).
UNIT_COLUMNS = {m.column for m in METRICS}
METRIC_STATUSES = ("ok", "n/a")
TIME_COLUMNS = ("ms_per_image", "fit_seconds", "match_ms_per_query")
WHOLE_COLUMNS = (*COUNT_COLUMNS, "bytes_per_descriptor", "descriptor_dim", "n_described", "timed_frames", "threads",
                 "batch_size")


def is_metric_column(column: str) -> bool:
    """True for a column holding a fraction in [0, 1] (AUC, recall@N, R@100P, EP)."""
    return column in UNIT_COLUMNS or recall_n(column) is not None


def read_table(path: Path, columns: tuple[str, ...], later: dict[str, object],
               plugin_metrics: tuple[str, ...] = ()) -> pd.DataFrame:
    """Read one run CSV; ``later`` columns may be absent (older runs) and get their defaults;
    ``plugin_metrics``: the columns of the run's plugin metrics (numbers, any range).

    Raises:
        RunFolderError: the file is empty, unreadable, lacks a column, or holds a value that is
            not a number or out of its range (:func:`check_values`).
    """
    frame = read_text(path, "it is not a CSV written by `vprbench run` — rerun the run into a new folder",
                      empty=f"{path} is empty: the run did not finish writing it; "
                            "re-run `vprbench run` with the same --run-id to resume")
    require(path, frame, [c for c in columns if c not in later], "was it written by `vprbench run`?")
    for col, default in later.items():
        if col not in frame.columns:
            frame[col] = default
    raw = frame.copy()
    for col in frame.columns:
        if col in NUMERIC_COLUMNS or recall_n(col) is not None or col in plugin_metrics:  # r_at_<N>: metrics.recall_at
            frame[col], row = numbers(frame[col])
            if row is not None:
                raise RunFolderError(f"{path}: column {col} holds {raw[col][row].strip()!r} in row {row + 2}, "
                                     f"not a number; {FIX}")
        elif col == "learned":
            frame[col] = frame[col].map({"True": True, "False": False, "true": True, "false": False})
    check_values(path, frame, raw, plugin_metrics)
    return frame


def read_text(path: Path, fix: str = FIX, *, empty: str | None = None) -> pd.DataFrame:
    """A run CSV with every cell as text (a condition folder may be called ``NA`` or ``2019``).

    Raises:
        RunFolderError: the file cannot be read or parsed, naming it and ``fix`` (``empty``: the
            message for a file with nothing in it, where it differs).
    """
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, ValueError, pd.errors.ParserError) as exc:  # UnicodeDecodeError and EmptyDataError too
        if empty is not None and isinstance(exc, pd.errors.EmptyDataError):
            raise RunFolderError(empty) from None
        raise RunFolderError(f"cannot read {path} ({type(exc).__name__}: {str(exc).splitlines()[0][:120]}); "
                             f"{fix}") from None


def require(path: Path, frame: pd.DataFrame, columns, fix: str = FIX) -> None:
    """Refuse ``frame`` (read from ``path``) if it lacks one of ``columns``."""
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise RunFolderError(f"{path} lacks column(s) {', '.join(missing)} (see docs/results-format.md); {fix}")


def numbers(text: pd.Series) -> tuple[pd.Series, int | None]:
    """``text`` as numbers (empty: NaN; ``nan``/``inf`` as written) and the first row that holds no
    number (``None``: none does)."""
    text = text.fillna("").astype(str).str.strip()
    values = pd.to_numeric(text.where(text != "", None), errors="coerce")
    bad = (text != "") & values.isna() & ~text.str.lower().isin(("nan", "inf", "-inf"))
    return values, (int(bad.idxmax()) if bad.any() else None)


def check_values(path: Path, frame: pd.DataFrame, raw: pd.DataFrame | None = None,
                 plugin_metrics: tuple[str, ...] = ()) -> None:
    """Refuse the first value of ``frame`` (rows of ``path``) outside its column's range (see the
    module docstring); columns the frame lacks are not checked.

    Raises:
        RunFolderError: naming the file, the row (as a spreadsheet counts it: header = 1), the column,
            the value as the file holds it (``raw``, the text read; default: ``frame``'s) and the fix.
    """
    shown = frame if raw is None else raw

    def refuse(col: str, bad: pd.Series, why: str) -> None:
        if bad.any():
            row = bad.idxmax()
            raise RunFolderError(f"{path}: row {int(row) + 2}, column {col} holds {str(shown.at[row, col]).strip()!r}, "
                                 f"{why}; {FIX}")

    rows_ok = None
    if "status" in frame and any(is_metric_column(c) for c in frame.columns):  # metrics.csv
        status = frame["status"].fillna("").astype(str).replace("", "ok")
        refuse("status", ~status.isin(METRIC_STATUSES), f"not one of {', '.join(METRIC_STATUSES)}")
        rows_ok = status == "ok"
    for col in frame.columns:
        if not pd.api.types.is_numeric_dtype(frame[col]) or frame[col].dtype == bool:
            continue
        values = frame[col].astype(np.float64)
        given = values.notna()
        if is_metric_column(col):
            refuse(col, given & ~values.between(0.0, 1.0), "outside [0, 1]")
            if rows_ok is not None:
                refuse(col, given & ~rows_ok, "but the row's status is n/a (its values must be empty)")
        elif col in plugin_metrics and rows_ok is not None:
            refuse(col, given & ~rows_ok, "but the row's status is n/a (its values must be empty)")
        elif col in WHOLE_COLUMNS:
            refuse(col, given & ~(np.isfinite(values) & (values >= 0) & (values == np.round(values))),
                   "not a whole number of 0 or more")
        elif col in TIME_COLUMNS:
            refuse(col, given & ~(np.isfinite(values) & (values >= 0)), "not a finite time of 0 or more")
    if "n_queries" in frame:
        for col in COUNT_COLUMNS[1:]:
            if col in frame:
                refuse(col, frame[col] > frame["n_queries"], "more than the row's n_queries")


def _numbers(path: Path, columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """A run CSV whose every column (``columns`` among them) is numeric, read and checked."""
    frame = read_text(path)
    require(path, frame, columns)
    for col in frame.columns:
        values, row = numbers(frame[col])
        if row is not None:
            raise RunFolderError(f"{path}: row {row + 2}, column {col} holds {frame[col][row].strip()!r}, "
                                 f"not a number; {FIX}")
        frame[col] = values.astype(np.float64)
    return frame


def read_curve(path: Path) -> pd.DataFrame:
    """One ``pr/…csv`` (columns :data:`~vprbench.store.run_format.CURVE_COLUMNS`), precision and
    recall checked to lie in [0, 1].

    Raises:
        RunFolderError: the file cannot be read, lacks a column or holds a value out of range.
    """
    curve = _numbers(path, tuple(CURVE_COLUMNS))
    for col in ("precision", "recall"):
        bad = ~curve[col].between(0.0, 1.0)
        if bad.any():
            row = int(bad.idxmax())
            raise RunFolderError(f"{path}: row {row + 2}, column {col} holds {curve.at[row, col]:g}, outside [0, 1]; "
                                 f"{FIX}")
    return curve


def read_training_log(path: Path) -> pd.DataFrame:
    """One ``training/…csv`` (``epoch``, the logged terms, ``seconds``): every value a number.

    Raises:
        RunFolderError: the file cannot be read, has no ``epoch`` column or no row, or holds text.
    """
    log = _numbers(path, ("epoch",))
    if log.empty:
        raise RunFolderError(f"{path} holds no epoch; {FIX}")
    return log


# ------------------------------------------------------------------ recall@N's denominator
DEFAULT = OPTIONAL_METRIC_COLUMNS["recall_over"]


def filled(rows: pd.DataFrame) -> pd.Series:
    """``rows``' ``recall_over``, the default where a row (or the whole frame) records none."""
    if "recall_over" not in rows.columns:
        return pd.Series(DEFAULT, index=rows.index, dtype=object)
    return rows["recall_over"].replace("", DEFAULT).fillna(DEFAULT).astype(str)


def values_of(rows: pd.DataFrame) -> list[str]:
    """The denominators of ``rows`` in order of first appearance (``[default]`` for no rows, so a
    dataset whose methods all failed still gets its columns)."""
    return list(dict.fromkeys(filled(rows))) or [DEFAULT]


def recall_over_differences(runs) -> list[str]:
    """``recall_over on <dataset>: <run>=<value>, …`` for every dataset whose rows divide recall@N
    differently in different runs (``runs``: :class:`~vprbench.store.run_reader.Run` objects)."""
    per: dict[str, dict[str, list[str]]] = {}
    for run in runs:
        if run.metrics.empty:
            continue
        for dataset, rows in run.metrics.groupby("dataset", sort=False):
            per.setdefault(dataset, {})[run.run_id] = values_of(rows)
    out = []
    for dataset, by_run in per.items():
        if len({v for values in by_run.values() for v in values}) > 1:
            out.append(f"recall_over on {dataset}: " + ", ".join(f"{rid}={'/'.join(v)}" for rid, v in by_run.items()))
    return out
