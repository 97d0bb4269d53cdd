"""``tolerance_<dataset>``: AUC and R@1 against the ground-truth tolerance, one line per method, one
row of two panels (AUC, R@1) per matcher — mean over condition pairs of ``tables/tolerance.csv``
(:mod:`vprbench.report.tables.tolerance`, which says what each value is)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from vprbench.report.figures.common import Figure, label_width, panels, save_figure
from vprbench.store.path_names import safe_name
from vprbench.store.run_reader import RunSet


def tolerance_figures(rs: RunSet, data: pd.DataFrame, out: Path, colors: dict[str, str],
                      formats: tuple[str, ...]) -> list[Figure]:
    """One figure per dataset of ``data`` (the tolerance table's rows); none where it is empty."""
    figures = []
    for dataset, rows in data.groupby("dataset", sort=False):
        matchers = list(dict.fromkeys(rows["matcher"]))
        unit = str(rows["tolerance_unit"].iloc[0])
        title = f"AUC and R@1 against the tolerance — {dataset}"
        labels = [rs.labels.get(m, m) for m in dict.fromkeys(rows["method"])]
        fig, axes = panels(len(matchers), 2, panel=(3.4, 2.4), right=0.3 + label_width(labels), title=title)
        mean = rows.groupby(["matcher", "method", "tolerance"], sort=False)[["auc", "r_at_1"]].mean().reset_index()
        for i, matcher in enumerate(matchers):
            for j, (column, name) in enumerate((("auc", "AUC"), ("r_at_1", "R@1"))):
                ax = axes[2 * i + j]
                for method, line in mean[mean["matcher"] == matcher].groupby("method", sort=False):
                    ax.plot(line["tolerance"], line[column], marker=".", color=colors.get(method),
                            label=rs.labels.get(method, method))
                ax.set_title(f"{name} — {rs.matcher_title(matcher)}", fontsize=9)
                ax.set_xlabel(f"tolerance ({unit})", fontsize=8)
                ax.set_ylim(0, 1.02)
                ax.tick_params(labelsize=7)
        axes[1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
        fig.suptitle(title, fontsize=10)
        name = f"tolerance_{safe_name(dataset)}"
        caption = ("AUC and R@1 of each method (mean over condition pairs) at every tolerance from 0 to the run's own "
                   "(the right end, where the values are metrics.csv's), from the stored predictions; R@1 keeps the "
                   "run's own denominator, so it never falls as the tolerance grows (tables/tolerance.csv).")
        figures.append(Figure(name, title, caption, save_figure(fig, out, name, formats)))
    return figures
