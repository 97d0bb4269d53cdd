"""recall@N's denominator as the run folders record it, and the rule that keeps merges honest.

A run records per ``metrics.csv`` row which denominator its recall@N values have (``recall_over``:
``matchable``, the queries with a true match; ``all``, every query — absent in runs that kept the
default, read as ``matchable``). Runs whose rows of one dataset divide by different denominators are
never averaged (docs/architecture.md invariant 3): :func:`recall_over_differences` names them for
:func:`~vprbench.store.run_reader.merge_runs` to refuse. The report's labels are in
:mod:`vprbench.report.recall_labels`.
"""
from __future__ import annotations

import pandas as pd

from vprbench.store.run_format import OPTIONAL_METRIC_COLUMNS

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
