"""AUC tables: the paper's Table 1 (mean AUC over condition pairs, method × dataset, with the
paper's values beside ours) and the per-pair AUC table of one dataset.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.report.intervals import LEVEL, bootstrap_for
from vprbench.report.paper import PaperTable
from vprbench.report.tables.common import (Table, aggregate, best_mask, fill_missing, fmt_cell, mean_or_nan,
                                           methods_in, status_notes, undefined_notes, warning_notes)
from vprbench.store.run_format import safe_name
from vprbench.store.run_reader import RunSet


def mean_auc_table(rs: RunSet, matcher: str = "seqslam", paper: PaperTable | None = None) -> Table:
    """Table 1 of the paper: mean AUC over condition pairs, method × dataset.

    With ``paper``, datasets the paper reports get ``paper`` and ``Δ`` (ours − paper) columns
    (only for ``matcher == "seqslam"``, the matcher the paper used).
    """
    datasets = rs.dataset_order
    rows = rs.metrics[rs.metrics["matcher"] == matcher]
    per_run = rows.groupby(["run_id", "seed", "dataset", "method"], sort=False).agg(
        auc=("auc", mean_or_nan), n_pairs=("pair", "nunique")).reset_index()
    agg = aggregate(per_run, ["dataset", "method"], "auc")
    agg = agg.merge(per_run.groupby(["dataset", "method"])["n_pairs"].max().reset_index(),
                    on=["dataset", "method"])
    methods = methods_in(rs, datasets)
    cells, notes = status_notes(rs)
    use_paper = paper is not None and matcher == "seqslam"
    columns, datasets_of = [], {}
    for d in datasets:
        columns.append(d)
        datasets_of[d] = d
        if use_paper and paper.has_dataset(d):
            for extra in (f"{d} paper", f"{d} Δ"):
                columns.append(extra)
                datasets_of[extra] = d
    display = pd.DataFrame("", index=methods, columns=columns, dtype=object)
    values = pd.DataFrame(np.nan, index=methods, columns=columns)
    boot = bootstrap_for(rs, matcher)
    lows, highs = [], []
    for r in agg.itertuples():
        text = fmt_cell(r.mean, r.std, r.n, rs.merged_on(r.dataset) or r.n > 1)
        ci = boot.mean_auc_interval(r.dataset, r.method, r.mean) if np.isfinite(r.mean) else None
        lows.append(ci.low if ci else np.nan)
        highs.append(ci.high if ci else np.nan)
        display.at[r.method, r.dataset] = text + (f" [{ci.low:.3f}, {ci.high:.3f}]" if ci else "")
        values.at[r.method, r.dataset] = r.mean
    agg = agg.assign(ci_low=lows, ci_high=highs)
    data = agg.assign(matcher=matcher, measure="mean_auc_over_pairs")
    data["status"] = "ok"
    missing = [(d, m) for d in datasets for m in methods if pd.isna(values.at[m, d])]
    data = pd.concat([data, pd.DataFrame(
        [{"dataset": d, "method": m, "matcher": matcher, "measure": "mean_auc_over_pairs",
          "status": cells.get((d, m), "no rows")} for d, m in missing])], ignore_index=True)
    data["reason"] = [notes.get((d, m), "") for d, m in zip(data["dataset"], data["method"])]
    data["method_label"] = data["method"].map(rs.labels)
    table_notes = [notes[k] for k in notes if k[0] in datasets and k[1] in methods]
    table_notes += undefined_notes(rs, matcher, datasets) + warning_notes(rs, datasets)
    lacking = [(d, m, why) for (d, m), why in boot.unavailable.items() if d in datasets and m in methods]
    if lacking:
        where = ", ".join(f"{rs.labels.get(m, m)} on {d}" for d, m, _ in lacking)
        table_notes.append(f"Interval unavailable for {where}: a per-query file under predictions/ is missing or "
                           f"incomplete ({lacking[0][2]}{', …' if len(lacking) > 1 else ''}).")
    if np.isfinite(lows).any():
        table_notes.append(f"[a, b]: {LEVEL:.0%} bootstrap interval over queries (places, resampled jointly across "
                           "the condition pairs) and over seeds/runs; ± is the standard deviation over seeds/runs (n).")
    if any(display.at[m, d] == "n/a" for m in methods for d in datasets):
        table_notes.append("n/a: at least one condition pair has no defined AUC (reasons above), so the mean "
                           "over pairs is not given.")
    if use_paper:
        base = dict(zip(rs.methods["method"], rs.methods["base_method"]))
        base.update(zip(rs.metrics["method"], rs.metrics["base_method"]))
        data["paper_auc"] = [paper.value(d, base.get(m, m)) for d, m in
                             zip(data["dataset"], data["method"])]
        data["ours_minus_paper"] = data["mean"] - data["paper_auc"]
        data["paper_source"] = [paper.source(d, base.get(m, m)) for d, m in
                                zip(data["dataset"], data["method"])]
        for d in datasets:
            if not paper.has_dataset(d):
                continue
            for m in methods:
                published = paper.value(d, base.get(m, m))
                if published is None:
                    display.at[m, f"{d} paper"] = "not in paper"
                    display.at[m, f"{d} Δ"] = "—"
                    continue
                display.at[m, f"{d} paper"] = f"{published:.3f}"
                values.at[m, f"{d} paper"] = published
                ours = values.at[m, d]
                display.at[m, f"{d} Δ"] = f"{ours - published:+.3f}" if np.isfinite(ours) else "—"
        table_notes += paper.notes(datasets)
    elif paper is not None:
        table_notes.append("The paper publishes sequence-matched (SeqSLAM) AUC only; no paper "
                           f"values exist for {rs.matcher_title(matcher)}.")
    fill_missing(display, rs, datasets_of, matcher, cells)
    best = best_mask(display, values, datasets)
    display.index = [rs.labels.get(m, m) for m in methods]
    best.index = display.index
    title = f"Mean AUC over condition pairs — {rs.matcher_title(matcher)}"
    return Table(f"table1_auc_{matcher}", title, display, best, data, table_notes)


def pair_auc_table(rs: RunSet, dataset: str, matcher: str = "seqslam") -> Table:
    """AUC per condition pair (paper Fig. 8 as numbers): method × pair for one dataset."""
    rows = rs.metrics[(rs.metrics["dataset"] == dataset) & (rs.metrics["matcher"] == matcher)]
    agg = aggregate(rows, ["dataset", "method", "pair", "ref_condition", "query_condition"],
                     "auc")
    pairs = list(dict.fromkeys(rows["pair"]))
    methods = methods_in(rs, [dataset])
    cells, notes = status_notes(rs)
    display = pd.DataFrame("", index=methods, columns=pairs, dtype=object)
    values = pd.DataFrame(np.nan, index=methods, columns=pairs)
    for r in agg.itertuples():
        display.at[r.method, r.pair] = fmt_cell(r.mean, r.std, r.n, rs.merged_on(dataset))
        values.at[r.method, r.pair] = r.mean
    fill_missing(display, rs, {p: dataset for p in pairs}, matcher, cells)
    best = best_mask(display, values, pairs)
    display.index = best.index = [rs.labels.get(m, m) for m in methods]
    data = agg.assign(matcher=matcher, method_label=agg["method"].map(rs.labels))
    legend = ", ".join(f"{p} = {r} → {q}" for p, r, q in
                       rows[["pair", "ref_condition", "query_condition"]].drop_duplicates()
                       .itertuples(index=False))
    table_notes = [f"Pairs (reference → query): {legend}."] if legend else []
    table_notes += [notes[k] for k in notes if k[0] == dataset and k[1] in methods]
    table_notes += undefined_notes(rs, matcher, [dataset]) + warning_notes(rs, [dataset])
    title = f"AUC per condition pair — {dataset}, {rs.matcher_title(matcher)}"
    return Table(f"auc_pairs_{safe_name(dataset)}_{matcher}", title, display, best, data, table_notes)
