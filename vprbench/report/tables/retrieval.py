"""The retrieval table: every metric of one matcher (R@1, R@N, R@100P, EP …), mean over pairs.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.report import recall_labels
from vprbench.report.tables.common import (Table, aggregate, best_mask, fill_missing, fmt_cell, mean_or_nan,
                                           methods_in, status_notes, undefined_notes)
from vprbench.store.run_format import recall_n
from vprbench.store.run_reader import RunSet


def retrieval_table(rs: RunSet, matcher: str = "seqslam") -> Table:
    """R@1, R@5, R@100P and EP (means over pairs, then over runs) per method × dataset.

    Every column comes from ``matcher``: sequence matching yields one match per query, so its
    table has R@1 (that match is correct) and no R@5.
    """
    measures = [m.column for m in rs.metric_specs if m.column != "auc" and m.column in rs.metrics.columns
                and (m.matchers is None or matcher in m.matchers)]  # the runs' own (run.json scoring)
    if matcher == "single":  # the run's extra recall@N columns (metrics.recall_at), after R@5
        extra = sorted((c for c in rs.metrics.columns if recall_n(c) is not None and c not in measures), key=recall_n)
        at = measures.index("r_at_5") + 1 if "r_at_5" in measures else len(measures)
        measures[at:at] = extra
    rows = rs.metrics[rs.metrics["matcher"] == matcher]
    rows = rows.assign(recall_over=recall_labels.filled(rows))
    keys = ["dataset", "recall_over", "method"]  # recall@N's denominator keys the columns (never averaged across)
    per_run = rows.groupby(["run_id", "seed", *keys], sort=False)[measures].agg(mean_or_nan).reset_index()
    methods = methods_in(rs, rs.dataset_order)
    cells, notes = status_notes(rs)
    groups = [(d, o) for d in rs.dataset_order for o in recall_labels.values_of(rows[rows["dataset"] == d])]
    several = {d for d, _ in groups if sum(g == d for g, _ in groups) > 1}
    columns = [(d, o, m) for d, o in groups for m in measures]
    labels = [f"{d} {rs.metric_label(m)} [{o}]" if d in several else f"{d} {recall_labels.heading(rs.metric_label(m), m, o)}"
              for d, o, m in columns]
    label_of = dict(zip(columns, labels))
    display = pd.DataFrame("", index=methods, columns=labels, dtype=object)
    values = pd.DataFrame(np.nan, index=methods, columns=labels)
    tidy = []
    for measure in measures:
        agg = aggregate(per_run, keys, measure)
        tidy.append(agg.assign(measure=measure))
        for r in agg.itertuples():
            col = label_of[(r.dataset, r.recall_over, measure)]
            display.at[r.method, col] = fmt_cell(r.mean, r.std, r.n, rs.merged_on(r.dataset))
            values.at[r.method, col] = r.mean
    fill_missing(display, rs, {lab: d for lab, (d, _, _) in zip(labels, columns)}, matcher, cells)
    best = best_mask(display, values, labels)
    display.index = best.index = [rs.labels.get(m, m) for m in methods]
    data = pd.concat(tidy, ignore_index=True).assign(matcher=matcher)
    data["method_label"] = data["method"].map(rs.labels)
    table_notes = ["Means over condition pairs. " + (
        "R@1: fraction of the queries whose SeqSLAM match is correct (queries it cannot score count as "
        "misses); R@K for K > 1 is not defined for sequence matching, which returns one match per query — "
        "see the single-image table for R@5."
        if matcher == "seqslam" else
        "R@N: fraction of the queries that have a true match among their N nearest references "
        "(more N: --set metrics.recall_at=1,5,10,20).")]
    table_notes.append(recall_labels.note(o for _, o in groups))
    table_notes += [notes[k] for k in notes if k[1] in methods]
    table_notes += undefined_notes(rs, matcher, rs.dataset_order)
    title = f"Retrieval measures — {rs.matcher_title(matcher)}"
    return Table(f"retrieval_{matcher}", title, display, best, data, table_notes)
