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

from vprbench.store.run_reader import RunSet
from vprbench.report.figures.bars import auc_bars_figure, probe_auc_figure, speed_size_figure
from vprbench.report.figures.common import DPI, KNOWN_COLORS, Figure, method_colors
from vprbench.report.figures.curves import pr_figure, recall_figure
from vprbench.report.figures.grid import grid_figures
from vprbench.report.figures.training import diagnostic_image_figures, training_figure


def all_figures(rs: RunSet, out: Path, matchers: list[str], formats: tuple[str, ...] = ("png", "pdf"),
                diagnostic_formats: tuple[str, ...] | None = None) -> list[Figure]:
    """Every figure of the report, in page order; ``formats`` (``png`` first) for the plots,
    ``diagnostic_formats`` (default: ``formats``) for the training logs and images."""
    diagnostic_formats = diagnostic_formats or formats
    colors = method_colors(rs)
    made = grid_figures(rs, out, formats)  # the method × matcher grid first
    for dataset in rs.dataset_order:
        for matcher in matchers:
            made.append(pr_figure(rs, dataset, matcher, out, colors, formats))
            made.append(auc_bars_figure(rs, dataset, matcher, out, colors, formats))
        if "single" in matchers:
            made.append(recall_figure(rs, dataset, out, colors, formats))
    made.append(speed_size_figure(rs, out, colors, formats))
    made.append(probe_auc_figure(rs, matchers[0] if matchers else "seqslam", out, colors, formats))
    learned = rs.methods[rs.methods["learned"].astype(str).str.lower().isin(["true", "1"])]
    for method in dict.fromkeys(learned["method"]):
        made.append(training_figure(rs, method, out, colors, diagnostic_formats))
    made += diagnostic_image_figures(rs, out, diagnostic_formats)
    return [f for f in made if f is not None]


__all__ = ["DPI", "KNOWN_COLORS", "Figure", "all_figures", "auc_bars_figure", "diagnostic_image_figures", "method_colors",
           "pr_figure", "probe_auc_figure", "recall_figure", "speed_size_figure", "training_figure"]
