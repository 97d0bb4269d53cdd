"""The report's figures (matplotlib, Agg, no pyplot state), each saved as PNG and PDF.

- ``grid_auc``, ``grid_r_at_1``: the method × matcher grid as heat maps (one panel per dataset).
- ``pr_<dataset>_<matcher>``: PR curves, one panel per condition pair, one curve per method and
  run (paper Fig. 7).
- ``auc_pairs_<dataset>_<matcher>``: AUC per condition pair, grouped bars per method, error bars
  = std over runs (paper Fig. 8).
- ``recall_at_n_<dataset>``: recall@N against N (single-image matching), one line per method,
  mean over condition pairs; one point per N in the run's ``metrics.recall_at`` (gmberton's
  benchmark plots).
- ``speed_size``: ms per image against bytes per descriptor, one point per method.
- ``condition_probe_vs_auc``: condition probe accuracy against mean AUC, one point per method × seed ×
  dataset, chance marked.
- ``training_<dataset>_<method>``: every logged training term per epoch (learned methods).

A method keeps one colour in every figure (:func:`method_colors`). One family per module:
:mod:`.grid`, :mod:`.curves`, :mod:`.bars`, :mod:`.training`; the shared parts in :mod:`.common`.
"""
from __future__ import annotations


from pathlib import Path
from typing import TYPE_CHECKING

from vprbench.report.figures.bars import auc_bars_figure, probe_auc_figure, speed_size_figure
from vprbench.report.figures.common import DPI, KNOWN_COLORS, Figure, method_colors
from vprbench.report.figures.curves import pr_figure, recall_figure
from vprbench.report.figures.grid import grid_figures
from vprbench.report.figures.training import diagnostic_image_figures, training_figure

if TYPE_CHECKING:
    from vprbench.report.figure_pool import FigurePool


def submit_figures(pool: "FigurePool", out: Path, matchers: list[str], formats: tuple[str, ...] = ("png", "pdf"),
                   diagnostic_formats: tuple[str, ...] | None = None) -> None:
    """Every figure of the report, in page order, to ``pool`` (:class:`~vprbench.report.figure_pool.FigurePool`:
    each call returns a :class:`Figure`, ``None`` or a list of them); ``formats`` (``png`` first)
    for the plots, ``diagnostic_formats`` (default: ``formats``) for the training logs and images."""
    rs = pool.rs
    diagnostic_formats = diagnostic_formats or formats
    colors = method_colors(rs)
    pool.submit(grid_figures, out, formats, here=True)  # the grid first; its intervals are the grid table's
    for dataset in rs.dataset_order:
        for matcher in matchers:
            pool.submit(pr_figure, dataset, matcher, out, colors, formats)
            pool.submit(auc_bars_figure, dataset, matcher, out, colors, formats)
        if "single" in matchers:
            pool.submit(recall_figure, dataset, out, colors, formats)
    pool.submit(speed_size_figure, out, colors, formats)
    pool.submit(probe_auc_figure, matchers[0] if matchers else "seqslam", out, colors, formats)
    learned = rs.methods[rs.methods["learned"].astype(str).str.lower().isin(["true", "1"])]
    for method in dict.fromkeys(learned["method"]):
        pool.submit(training_figure, method, out, colors, diagnostic_formats)
    pool.submit(diagnostic_image_figures, out, diagnostic_formats)


__all__ = ["DPI", "KNOWN_COLORS", "Figure", "auc_bars_figure", "diagnostic_image_figures", "method_colors",
           "pr_figure", "probe_auc_figure", "recall_figure", "speed_size_figure", "submit_figures", "training_figure"]
