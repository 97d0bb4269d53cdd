"""What every report table shares: the :class:`Table` record, number formatting, the aggregation over
replicates (runs × seeds) and the notes that say why a cell has no value.

Where several runs or seeds hold the same method × dataset (× pair), values are the mean over those
replicates and cells read ``mean ± std (n=k)`` (sample std, ``ddof=1``). Means over condition pairs
are taken per replicate (run × seed) first, then over replicates, so ``n`` counts runs × seeds.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from vprbench.store.run_format import METRIC_LABELS
from vprbench.store.run_reader import RunSet

MEASURES = METRIC_LABELS


@dataclass
class Table:
    """One report table (see module docstring)."""

    name: str  # file stem, e.g. ``table1_auc_seqslam``
    title: str
    display: pd.DataFrame  # strings; index = row labels
    best: pd.DataFrame  # same shape, True where the cell is the best of its column
    data: pd.DataFrame  # tidy numbers for CSV
    notes: list[str] = field(default_factory=list)


def fmt_cell(mean: float, std: float, n: int, merged: bool, digits: int = 3) -> str:
    """``0.790``; ``0.790 ± 0.012 (n=2)`` over runs; ``0.790 (n=1)`` in a merged report;
    ``n/a`` where the value is undefined (see the table's notes)."""
    if mean is None or not np.isfinite(mean):
        return "n/a"
    if n > 1:
        return f"{mean:.{digits}f} ± {std:.{digits}f} (n={n})"
    return f"{mean:.{digits}f} (n=1)" if merged else f"{mean:.{digits}f}"


def fmt_quantity(value: float) -> str:
    """Compact number for times and sizes: ``0.0512``, ``3.41``, ``27.5``, ``1,024``."""
    if value is None or not np.isfinite(value):
        return "n/a"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if 0 < abs(value) < 0.001:  # e.g. the fit time of a method that learns nothing
        return "< 0.001"
    return f"{value:.3g}"


def mean_or_nan(values: pd.Series) -> float:
    """Mean that is NaN as soon as one value is: an undefined cell never drops out of a mean."""
    return float(values.mean()) if values.notna().all() else float("nan")


def aggregate(frame: pd.DataFrame, keys: list[str], value: str) -> pd.DataFrame:
    """Mean, std (ddof=1, 0 for one run) and n over runs of ``value`` per ``keys``
    (the mean is NaN if any run's value is)."""
    grouped = frame.groupby(keys, sort=False)[value]
    out = grouped.agg(mean=mean_or_nan, std="std", n="size").reset_index()
    out["std"] = out["std"].fillna(0.0)
    return out


def undefined_notes(rs: RunSet, matcher: str, datasets: list[str]) -> list[str]:
    """One note per reason why cells of ``matcher`` read n/a (e.g. SeqSLAM scored no query)."""
    rows = rs.metrics[(rs.metrics["matcher"] == matcher) & rs.metrics["dataset"].isin(datasets)
                      & (rs.metrics["status"] != "ok")]
    notes = []
    for (dataset, reason), sub in rows.groupby(["dataset", "reason"], sort=False):
        cells = ", ".join(dict.fromkeys(f"{rs.labels.get(m, m)} {p}" for m, p in zip(sub["method"], sub["pair"])))
        notes.append(f"n/a on {dataset} ({cells}): {reason or 'no value recorded'}")
    return notes


def warning_notes(rs: RunSet, datasets: list[str] | None = None) -> list[str]:
    """The run's warnings about methods, e.g. descriptors that are the same for every frame."""
    rows = rs.methods[rs.methods["warnings"].astype(str).str.len() > 0]
    if datasets is not None:
        rows = rows[rows["dataset"].isin(datasets)]
    return [f"WARNING {rs.labels.get(r.method, r.method)} on {r.dataset}: {r.warnings}"
            for r in rows.drop_duplicates(["dataset", "method", "warnings"]).itertuples()]


def status_notes(rs: RunSet) -> tuple[dict[tuple[str, str], str], dict[tuple[str, str], str]]:
    """Per (dataset, method): the cell text for methods without values, and a note.

    A method with no ``ok`` run reads ``skipped``/``failed`` and gets no note: tables show what
    ran (:func:`methods_in`), and the report lists what did not once, at its end
    (:mod:`.not_run`). A method ``ok`` in some runs but not others keeps its values and gets a
    note giving each run's reason. Computed once per report (``rs.derived``; every method table asks).
    """
    if "status_notes" not in rs.derived:
        rs.derived["status_notes"] = _status_notes(rs)
    cells, notes = rs.derived["status_notes"]
    return dict(cells), dict(notes)


def _status_notes(rs: RunSet) -> tuple[dict[tuple[str, str], str], dict[tuple[str, str], str]]:
    cells, notes = {}, {}
    for (dataset, method), rows in rs.methods.groupby(["dataset", "method"], sort=False):
        bad = rows[rows["status"] != "ok"]
        if bad.empty:
            continue
        by_reason: dict[tuple[str, str], list[str]] = {}
        for r in bad.itertuples():
            by_reason.setdefault((r.status, r.reason or "no reason recorded"), []).append(r.run_id)
        many = len(rs.runs) > 1
        reasons = "; ".join(
            f"{status}{' in run(s) ' + ', '.join(ids) if many else ''}: {reason}"
            for (status, reason), ids in by_reason.items())
        if len(bad) == len(rows):
            cells[(dataset, method)] = "/".join(dict.fromkeys(bad["status"]))
        else:
            notes[(dataset, method)] = f"{method} on {dataset} — {reasons}"
    return cells, notes


def methods_in(rs: RunSet, datasets: list[str]) -> list[str]:
    """The methods that ran on ``datasets`` (an ``ok`` row in ``methods.csv`` or rows in ``metrics.csv``),
    in run order; those that were skipped or failed everywhere are listed once, at the report's end."""
    rows = rs.methods[rs.methods["dataset"].isin(datasets)]
    present = set(rows.loc[rows["status"] == "ok", "method"])
    present |= set(rs.metrics.loc[rs.metrics["dataset"].isin(datasets), "method"])
    return [m for m in rs.method_order if m in present]


def best_mask(display: pd.DataFrame, values: pd.DataFrame, columns: list) -> pd.DataFrame:
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    for col in columns:
        series = pd.to_numeric(values[col], errors="coerce")
        if series.notna().sum() >= 2:
            best.loc[series == series.max(), col] = True
    return best


def fill_missing(display: pd.DataFrame, rs: RunSet, datasets_of: dict, matcher: str,
                  cells: dict) -> None:
    """Put ``skipped``/``failed``/``not run``/``no <matcher> rows`` where a method has no
    value; ``datasets_of`` maps each display column to its dataset."""
    ran = set(zip(rs.methods["dataset"], rs.methods["method"]))
    for method in display.index:
        for col in display.columns:
            if display.at[method, col] == "":
                key = (datasets_of[col], method)
                display.at[method, col] = cells.get(
                    key, f"no {matcher} rows" if key in ran else "not run")
