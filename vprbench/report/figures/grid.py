"""The method × matcher grid as heat maps: ``grid_auc`` and ``grid_r_at_1``, one panel per dataset,
rows = methods, columns = matchers, each cell coloured by its mean and annotated with the mean, its
95 % interval and the paired difference against SeqSLAM (the numbers of
:func:`vprbench.report.tables.grid.grid_frame`, nothing recomputed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps

from vprbench.report.figures.common import Figure, panels, save_figure, text_width
from vprbench.report.intervals import LEVEL
from vprbench.report.tables.grid import GRID_MEASURES, REFERENCE, grid_rows
from vprbench.store.run_reader import RunSet

#: Inches per cell: wide enough for ``[0.888, 0.925]`` at 6.5 pt, tall enough for three lines.
CELL = (1.15, 0.52)
#: Colour of a cell's mean (0 … 1); grey where a method did not run with a matcher.
CMAP = colormaps["viridis"].with_extremes(bad="#dddddd")


def _annotation(r) -> str:
    if not np.isfinite(r.mean):
        return "n/a"
    lines = [f"{r.mean:.3f}"]
    if np.isfinite(r.ci_low):
        lines.append(f"[{r.ci_low:.3f}, {r.ci_high:.3f}]")
    if np.isfinite(r.difference):
        mark = {"better": " ▲", "worse": " ▼"}.get(r.verdict, "")
        lines.append(f"Δ {r.difference:+.3f}{mark}")
    return "\n".join(lines)


def grid_figure(rs: RunSet, measure: str, out: Path, formats: tuple[str, ...]) -> Figure | None:
    """One measure's heat map (``measure``: ``auc`` or ``r_at_1``); ``None`` without rows."""
    picked = grid_rows(rs, measure)
    if picked is None:
        return None
    rows, matchers, datasets = picked
    methods = [m for m in rs.method_order if m in set(rows["method"])]
    labels = [rs.labels.get(m, m) for m in methods]
    label = GRID_MEASURES[measure]
    title = f"Method × matcher grid — mean {label}"
    left = 0.25 + max(text_width(s, 8) for s in labels)
    fig, axes = panels(len(datasets), 1, panel=(CELL[0] * len(matchers), CELL[1] * len(methods)), left=left,
                       right=1.0, top=0.9, bottom=0.2, gap=0.6, title=title)
    for ax, dataset in zip(axes, datasets):
        sub = rows[rows["dataset"] == dataset]
        values = np.full((len(methods), len(matchers)), np.nan)
        text = np.full(values.shape, "not run", dtype=object)
        row_of, col_of = {m: i for i, m in enumerate(methods)}, {k: j for j, k in enumerate(matchers)}
        for r in sub.itertuples():  # one per cell
            i, j = row_of[r.method], col_of[r.matcher]
            values[i, j], text[i, j] = r.mean, _annotation(r)
        image = ax.imshow(np.ma.masked_invalid(values), cmap=CMAP, vmin=0.0, vmax=1.0, aspect="auto")
        for (i, j), s in np.ndenumerate(text):
            dark = np.isfinite(values[i, j]) and values[i, j] < 0.6
            ax.text(j, i, s, ha="center", va="center", fontsize=6.5, linespacing=1.15,
                    color="white" if dark else "black")
        ax.set_xticks(range(len(matchers)), [rs.matcher_title(k) if len(matchers) <= 2 else k for k in matchers],
                      fontsize=8)
        ax.xaxis.tick_top()
        ax.set_yticks(range(len(methods)), labels, fontsize=8)
        ax.tick_params(length=0)
        ax.set_title(dataset, fontsize=9, pad=18)
        fig.colorbar(image, ax=ax, fraction=0.05, pad=0.02, label=label)
    fig.suptitle(title, fontsize=10)
    name = f"grid_{measure}"
    caption = (f"Colour and first line: mean {label} over condition pairs (then seeds/runs) of each method (row) with "
               f"each matcher (column); second line: its {LEVEL:.0%} bootstrap interval over queries and seeds; third: "
               f"the paired difference against {REFERENCE} on the same descriptors, ▲/▼ where its {LEVEL:.0%} "
               "interval excludes 0 (tables/grid.csv holds every number).")
    return Figure(name, title, caption, save_figure(fig, out, name, formats))


def grid_figures(rs: RunSet, out: Path, formats: tuple[str, ...]) -> list[Figure]:
    """``grid_auc`` and ``grid_r_at_1`` (those that have rows)."""
    if rs.metrics.empty:
        return []
    return [f for f in (grid_figure(rs, m, out, formats) for m in GRID_MEASURES) if f is not None]
