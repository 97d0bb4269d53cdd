"""Curves: PR curves per condition pair (paper Fig. 7) and recall@N against N.
"""
from __future__ import annotations


import math
from pathlib import Path

import numpy as np
import pandas as pd

from vprbench.store.run_format import recall_n, safe_name
from vprbench.store.run_reader import RunSet
from vprbench.store.run_tables import read_curve
from vprbench.report import recall_labels
from vprbench.report.figures.common import LINESTYLES, Figure, grid_shape, label_width, panels, save_figure


def pr_figure(rs: RunSet, dataset: str, matcher: str, out: Path, colors: dict[str, str],
              formats: tuple[str, ...]) -> Figure | None:
    """PR curves of one dataset: a panel per condition pair, a curve per method × run."""
    rows = rs.metrics[(rs.metrics["dataset"] == dataset) & (rs.metrics["matcher"] == matcher)]
    if rows.empty:
        return None
    pairs = list(dict.fromkeys(rows["pair"]))
    methods = [m for m in rs.method_order if m in set(rows["method"])]
    nrows, ncols = grid_shape(len(pairs))
    run_style = {rid: LINESTYLES[i % len(LINESTYLES)] for i, rid in enumerate(rs.run_ids)}
    n_entries = len(methods) + (len(rs.runs) if len(rs.runs) > 1 else 0)
    legend_cols = max(1, min(n_entries, 3 * ncols // 2))
    legend_rows = math.ceil(n_entries / legend_cols)
    title = f"Precision–recall curves — {dataset}, {rs.matcher_title(matcher)}"
    fig, axes = panels(nrows, ncols, panel=(2.6, 2.3), bottom=0.55 + 0.2 * legend_rows,
                        title=title, sharex=True, sharey=True)
    missing = []
    for ax, pair in zip(axes, pairs):
        sub = rows[rows["pair"] == pair]
        ref, query = sub.iloc[0]["ref_condition"], sub.iloc[0]["query_condition"]
        for r in sub.itertuples():
            path = rs.run(r.run_id).pr_path(dataset, r.base_method, r.ref_condition,
                                            r.query_condition, matcher, r.seed)
            if not path.is_file():
                missing.append(str(path))
                continue
            curve = read_curve(path)
            recall = np.concatenate([[0.0], curve["recall"].to_numpy()])
            precision = np.concatenate([[1.0], curve["precision"].to_numpy()])
            ax.plot(recall, precision, color=colors[r.method], lw=1.4,
                    ls=run_style[r.run_id] if len(rs.runs) > 1 else "-")
        ax.set_title(f"{pair}  ({ref} → {query})", fontsize=9)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.set_xticks([0, 0.25, 0.5, 0.75, 1], ["0", "0.25", "0.5", "0.75", "1"])
        ax.set_yticks([0, 0.25, 0.5, 0.75, 1], ["0", "0.25", "0.5", "0.75", "1"])
        ax.grid(alpha=0.3)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    for ax in axes[(nrows - 1) * ncols:]:
        ax.set_xlabel("recall")
    for ax in axes[::ncols]:
        ax.set_ylabel("precision")
    handles = [axes[0].plot([], [], color=colors[m], lw=2, label=rs.labels.get(m, m))[0]
               for m in methods]
    if len(rs.runs) > 1:
        handles += [axes[0].plot([], [], color="black", ls=run_style[rid], label=f"run {rid}")[0]
                    for rid in rs.run_ids]
    fig.legend(handles=handles, loc="lower center", ncols=legend_cols, fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(title, fontsize=10)
    name = f"pr_{safe_name(dataset)}_{matcher}"
    caption = ("One panel per condition pair (reference → query), one curve per method"
               + (" and run (line style = run)" if len(rs.runs) > 1 else "") + "."
               + (f" Missing curve files: {', '.join(missing)}." if missing else ""))
    return Figure(name, title, caption, save_figure(fig, out, name, formats))


def recall_figure(rs: RunSet, dataset: str, out: Path, colors: dict[str, str],
                  formats: tuple[str, ...]) -> Figure | None:
    """Recall@N (y) against N (x) of single-image matching on one dataset: a line per method,
    each point the mean over condition pairs (per run, then over runs, as the tables do)."""
    columns = sorted((c for c in rs.metrics.columns if recall_n(c) is not None), key=recall_n)
    rows = rs.metrics[(rs.metrics["dataset"] == dataset) & (rs.metrics["matcher"] == "single")]
    if rows.empty or len(columns) < 2:
        return None
    per_run = rows.groupby(["run_id", "method"], sort=False)[columns].mean()
    means = per_run.groupby(level="method", sort=False).mean()
    methods = [m for m in rs.method_order if m in means.index]
    labels = [rs.labels.get(m, m) for m in methods]
    title = f"Recall@N — {dataset}, {rs.matcher_title('single')}"
    fig, (ax,) = panels(1, 1, panel=(4.2, 2.8), right=label_width(labels), top=0.35, bottom=0.55, title=title)
    for m in methods:
        vals = means.loc[m, columns]
        keep = vals.notna().to_numpy()  # a run without an N (merged runs) leaves that point out
        ns = np.array([recall_n(c) for c in columns])[keep]
        ax.plot(ns, vals.to_numpy()[keep], marker="o", ms=4, lw=1.4, color=colors[m], label=rs.labels.get(m, m))
    ns_all = [recall_n(c) for c in columns]
    ax.set_xticks(ns_all, [str(n) for n in ns_all])
    ax.set_xlim(0.5, max(ns_all) + 0.5)
    ax.set_ylim(0, 1.0)
    ax.set_xlabel("N (nearest references)")
    ax.set_ylabel(recall_labels.axis_label(recall_labels.values_of(rows)))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False)
    ax.set_title(title, fontsize=10)
    name = f"recall_at_n_{safe_name(dataset)}"
    caption = ("Share of the queries (" + "; ".join(f"[{o}] {recall_labels.MEANING[o]}" for o in recall_labels.values_of(rows))
               + ") that have a true match among their N nearest references "
               "(single-image matching), mean over condition pairs; one point per N of the run's "
               "metrics.recall_at (add more with --set metrics.recall_at=1,5,10,20). SeqSLAM returns one match "
               "per query, so it has R@1 only (see the tables).")
    return Figure(name, title, caption, save_figure(fig, out, name, formats))
