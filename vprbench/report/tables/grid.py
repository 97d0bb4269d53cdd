"""The method × matcher grid (issue 26 item 3): mean AUC and mean R@1 of every method with every
matcher of the runs, each with its 95 % interval, and each matcher's paired difference against
SeqSLAM on the same descriptors.

One tidy frame, :func:`grid_frame`, holds every number (``tables/grid.csv``, columns in
docs/results-format.md); :func:`grid_tables` shows it as two tables, AUC and R@1, rows = methods
(per dataset), columns = matchers; :mod:`vprbench.report.figures.grid` draws the same frame as heat
maps. The matchers are whatever ``metrics.csv`` holds (a plugin's included), in the run's order.

Definitions, the same as the method table's (:mod:`vprbench.report.tables.common`):

* a cell's value is the mean over replicates (run × seed) of the mean over condition pairs; it is
  NaN where some pair's value is undefined (``n/a`` rows);
* its interval is :func:`~vprbench.report.intervals.measure_interval` (queries and replicates
  resampled, the method table's interval for AUC);
* the difference ``matcher − seqslam`` is the mean, over replicates, of the mean over pairs of the
  per-row differences (rows matched on run, seed, dataset, method and condition pair), with the
  paired interval of :func:`~vprbench.report.intervals.matcher_difference`.

Everything but the intervals is grouped arithmetic on the rows (no loop over rows); the intervals
loop over cells and reuse the bootstrap draws the method tables already made.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.report.intervals import LEVEL, matcher_difference, measure_interval
from vprbench.report.tables.common import Table, methods_in, status_notes
from vprbench.store.run_reader import RunSet

#: The grid's measures (``metrics.csv`` columns) and their labels.
GRID_MEASURES = {"auc": "AUC", "r_at_1": "R@1"}
#: The matcher every other one is paired with.
REFERENCE = "seqslam"
#: Names of the grid's tables and figures (the pages put them first).
GRID_TABLES = ("grid", "grid_r_at_1")
GRID_FIGURES = ("grid_auc", "grid_r_at_1")
_REPLICATE = ["run_id", "seed"]
_CELL = ["dataset", "method", "matcher"]


def grid_matchers(rs: RunSet) -> list[str]:
    """The matchers with rows in the runs: in the runs' order, then any other by name."""
    present = set(rs.metrics["matcher"])
    order = [m.name for m in rs.matchers if m.name in present]
    return order + sorted(present - set(order))


def _over_replicates(rows: pd.DataFrame, keys: list[str], value: str) -> pd.DataFrame:
    """Mean over pairs per replicate, then mean / std / n over replicates, per ``keys``; a mean is
    NaN as soon as one of its values is (an undefined pair never drops out of a mean)."""
    groups = [rows[k] for k in keys + _REPLICATE]
    per_rep = rows[value].groupby(groups, sort=False).mean()
    per_rep[rows[value].isna().groupby(groups, sort=False).any()] = np.nan
    levels = list(range(len(keys)))
    by_cell = per_rep.groupby(level=levels, sort=False)
    out = pd.DataFrame({"mean": by_cell.mean(), "std": by_cell.std().fillna(0.0), "n": by_cell.size()})
    out.loc[per_rep.isna().groupby(level=levels, sort=False).any(), "mean"] = np.nan
    return out.reset_index()


def _differences(metrics: pd.DataFrame, value: str) -> pd.DataFrame:
    """Per (dataset, method, matcher ≠ seqslam): the mean of the per-row ``value`` differences
    against the SeqSLAM row of the same run, seed, dataset, method and condition pair."""
    on = ["run_id", "seed", "dataset", "method", "ref_condition", "query_condition"]
    ref = metrics.loc[metrics["matcher"] == REFERENCE, on + [value]]
    rows = metrics.loc[metrics["matcher"] != REFERENCE, on + ["matcher", value]]
    both = rows.merge(ref, on=on, suffixes=("", "_ref"))
    both["difference"] = both[value] - both[f"{value}_ref"]
    return _over_replicates(both, _CELL, "difference").rename(columns={"mean": "difference"})[_CELL + ["difference"]]


def grid_frame(rs: RunSet) -> pd.DataFrame:
    """The grid as a tidy frame: one row per dataset × method × matcher × measure (``auc``,
    ``r_at_1``) with ``mean, std, n, ci_low, ci_high`` and, for matchers other than SeqSLAM,
    ``difference, diff_low, diff_high, verdict`` (columns in docs/results-format.md). Computed once
    per report (``rs.derived``)."""
    if "grid" in rs.derived:
        return rs.derived["grid"]
    metrics = rs.metrics
    parts = []
    for measure in GRID_MEASURES:
        cells = _over_replicates(metrics, _CELL, measure)
        cells = cells.merge(_differences(metrics, measure), on=_CELL, how="left")
        cells.insert(3, "measure", measure)
        parts.append(cells)
    frame = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    lows, highs, dlows, dhighs, verdicts = [], [], [], [], []
    for r in frame.itertuples():  # one per cell (not per row): the bootstrap draws are cached per matcher
        ci = measure_interval(rs, r.dataset, r.method, r.matcher, r.mean, r.measure) if np.isfinite(r.mean) else None
        diff = (matcher_difference(rs, r.dataset, r.method, r.matcher, REFERENCE, r.difference, r.measure)
                if np.isfinite(r.difference) else None)
        lows.append(ci.low if ci else np.nan)
        highs.append(ci.high if ci else np.nan)
        dlows.append(diff.low if diff else np.nan)
        dhighs.append(diff.high if diff else np.nan)
        verdicts.append("" if diff is None else "within noise" if diff.contains_zero
                        else "better" if diff.low > 0 else "worse")
    frame = frame.assign(ci_low=lows, ci_high=highs, against=np.where(frame["difference"].notna(), REFERENCE, ""),
                         diff_low=dlows, diff_high=dhighs, verdict=verdicts)
    frame["method_label"] = frame["method"].map(lambda m: rs.labels.get(m, m))
    order = {m: i for i, m in enumerate(rs.method_order)}
    morder = {m: i for i, m in enumerate(grid_matchers(rs))}
    frame = frame.assign(_d=frame["dataset"].map({d: i for i, d in enumerate(rs.dataset_order)}),
                         _m=frame["method"].map(order), _k=frame["matcher"].map(morder))
    frame = frame.sort_values(["measure", "_d", "_m", "_k"], kind="stable").drop(columns=["_d", "_m", "_k"])
    frame = frame.reset_index(drop=True)
    rs.derived["grid"] = frame
    return frame


def grid_rows(rs: RunSet, measure: str) -> tuple[pd.DataFrame, list[str], list[str]] | None:
    """One measure's rows of :func:`grid_frame`, the grid's matchers (columns) and its datasets in
    the run's order — what the table and the heat map are drawn from; ``None`` without rows."""
    rows = grid_frame(rs)
    rows = rows[rows["measure"] == measure]
    if rows.empty:
        return None
    return rows, grid_matchers(rs), [d for d in rs.dataset_order if d in set(rows["dataset"])]


def _cell_text(r) -> str:
    if not np.isfinite(r.mean):
        return "n/a"
    text = f"{r.mean:.3f}" + (f" (n={r.n})" if r.n > 1 else "")  # n: seeds × runs
    text += f" [{r.ci_low:.3f}, {r.ci_high:.3f}]" if np.isfinite(r.ci_low) else ""
    if np.isfinite(r.difference):
        text += f"; Δ {r.difference:+.3f}"
        if np.isfinite(r.diff_low):
            text += f" [{r.diff_low:+.3f}, {r.diff_high:+.3f}]" + (f" {r.verdict}" if r.verdict != "within noise" else "")
    return text


def grid_table(rs: RunSet, measure: str = "auc") -> Table | None:
    """One measure's grid: rows = methods (``dataset: method`` with several datasets), columns =
    matchers, cells ``mean (n=k) [a, b]; Δ d [a, b]`` (``n``: seeds × runs, where more than one) (Δ against SeqSLAM; ``better``/``worse`` where the
    paired interval excludes 0); bold = best matcher-column value within each dataset."""
    picked = grid_rows(rs, measure)
    if picked is None:
        return None
    rows, matchers, datasets = picked
    several = len(datasets) > 1
    cells, status = status_notes(rs)  # skipped / failed methods: a row with their status, the reason in a note
    keys = [(d, m) for d in datasets for m in methods_in(rs, [d])]
    index = pd.MultiIndex.from_tuples(keys, names=["dataset", "method"])
    display = pd.DataFrame([[cells.get(k, "not run")] * len(matchers) for k in keys], index=index,
                           columns=matchers, dtype=object)
    values = pd.DataFrame(np.nan, index=index, columns=matchers)
    for r in rows.itertuples():  # one per cell
        display.at[(r.dataset, r.method), r.matcher] = _cell_text(r)
        values.at[(r.dataset, r.method), r.matcher] = r.mean
    best = pd.DataFrame(False, index=index, columns=matchers)
    for d in datasets:
        block = values.xs(d, level="dataset", drop_level=False)
        counted = block.notna().sum()
        best.loc[block.index] = (block == block.max()) & (counted >= 2)
    labels = [f"{d}: {rs.labels.get(m, m)}" if several else rs.labels.get(m, m) for d, m in keys]
    display.index = best.index = labels
    label = GRID_MEASURES[measure]
    notes = [status[k] for k in keys if k in status]
    notes += [f"Mean {label} over condition pairs (then over seeds/runs) of every method with every matcher of the run; "
             f"[a, b]: the {LEVEL:.0%} bootstrap interval over queries (places, resampled jointly across the condition "
             "pairs) and seeds/runs, as in the method table.",
             f"Δ: the paired difference against SeqSLAM on the same descriptors (same method, seed, run, dataset and "
             f"condition pair), with its {LEVEL:.0%} paired interval (the same query draws and replicates for both "
             "matchers); 'better'/'worse' where the interval excludes 0, nothing where it is within noise."]
    no_ref = [d for d in datasets if not ((rows["dataset"] == d) & (rows["matcher"] == REFERENCE)).any()]
    if no_ref:
        notes.append(f"No SeqSLAM rows on {', '.join(no_ref)} (not among the run's matchers, or the frames are not a "
                     "sequence): no Δ there.")
    lacking = rows[rows["mean"].notna() & rows["ci_low"].isna()]
    if not lacking.empty:
        first = lacking.iloc[0]
        notes.append(f"No interval for {len(lacking)} cell(s), e.g. {rs.labels.get(first.method, first.method)} / "
                     f"{first.matcher} on {first.dataset}: a per-query file under predictions/ is missing or incomplete.")
    if (display == "n/a").any().any():
        notes.append("n/a: at least one condition pair has no defined value (see the method tables' notes).")
    data = grid_frame(rs) if measure == "auc" else rows  # tables/grid.csv holds both measures
    name = "grid" if measure == "auc" else f"grid_{measure}"
    title = f"Method × matcher grid — mean {label} over condition pairs"
    return Table(name, title, display, best, data.reset_index(drop=True), notes)


def grid_tables(rs: RunSet) -> list[Table]:
    """The AUC grid (``tables/grid.*``, its CSV with both measures) and the R@1 grid."""
    if rs.metrics.empty:
        return []
    return [t for t in (grid_table(rs, m) for m in GRID_MEASURES) if t is not None]
