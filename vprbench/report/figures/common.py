"""What every report figure shares: the :class:`Figure` record, one colour per method across the
whole report (:func:`method_colors`), panel layout and saving as PNG and PDF.
"""
from __future__ import annotations


import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure as MplFigure

from vprbench.report.figures.layout import skip_idle_placement
from vprbench.store.atomic import atomic_write
from vprbench.store.run_reader import RunSet


#: Fixed colours for the paper's methods (so they read the same in every report); others get
#: the remaining tab10/tab20 colours in order of appearance.
KNOWN_COLORS = {"mdfl": "#d62728", "seqslam-sad": "#1f77b4", "vgg16": "#2ca02c",
                "bigan": "#9467bd", "effnet-lite0": "#ff7f0e"}


PALETTE = ["#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#aec7e8", "#ffbb78",
           "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5"]


LINESTYLES = ["-", "--", ":", "-."]


DPI = 110


@dataclass
class Figure:
    """One saved figure: ``paths`` holds its PNG (first) and PDF."""

    name: str
    title: str
    caption: str
    paths: list[Path] = field(default_factory=list)

    @property
    def png(self) -> Path:
        return next(p for p in self.paths if p.suffix == ".png")


def method_colors(rs: RunSet) -> dict[str, str]:
    """One colour per shown method name, stable across every figure of a report."""
    base_of = dict(zip(rs.methods["method"], rs.methods["base_method"]))
    base_of.update(zip(rs.metrics["method"], rs.metrics["base_method"]))
    colors, used = {}, set()
    for method in rs.method_order:
        known = KNOWN_COLORS.get(base_of.get(method, method))
        if known and known not in used:
            colors[method] = known
            used.add(known)
    spare = [c for c in [*PALETTE, *KNOWN_COLORS.values()] if c not in used]
    for i, method in enumerate(m for m in rs.method_order if m not in colors):
        colors[method] = spare[i % len(spare)]
    return colors


def save_figure(fig: MplFigure, out: Path, name: str, formats: tuple[str, ...]) -> list[Path]:
    folder = out / "figures"
    paths = []
    skip_idle_placement(fig)  # once, with the figure complete: what every format's draw would redo in vain
    for fmt in formats:
        path = folder / f"{name}.{fmt}"
        # PNG at zlib level 1: plots are mostly flat colour, so the file is barely larger and the
        # encoding (a third of a plot's saving time at the default level 6) much faster.
        # PDF without its creation date: the same figure is the same bytes, whenever and by whichever process drawn.
        options = {"png": {"pil_kwargs": {"compress_level": 1}}, "pdf": {"metadata": {"CreationDate": None}}}
        with atomic_write(path) as fh:  # a page never links half a figure
            fig.savefig(fh, format=fmt, dpi=DPI, **options.get(fmt, {}))
        paths.append(path)
    return paths


def panels(nrows: int, ncols: int, *, panel: tuple[float, float], left: float = 0.6,
            right: float = 0.15, top: float = 0.55, bottom: float = 0.5, gap: float = 0.35,
            title: str = "", **subplot_kw) -> tuple[MplFigure, np.ndarray]:
    """A figure of ``nrows × ncols`` panels of ``panel`` = (width, height) inches, with fixed
    margins in inches (no layout engine, no tight bbox: each of those costs a full extra draw).
    The side margins grow where the figure would be narrower than ``title`` (at 10 pt).
    """
    gap_h = gap + 0.25  # room for a panel title
    width = left + right + ncols * panel[0] + (ncols - 1) * gap
    if (short := 0.3 + text_width(title, 10) - width) > 0:
        left, right, width = left + short / 2, right + short / 2, width + short
    height = top + bottom + nrows * panel[1] + (nrows - 1) * gap_h
    fig = MplFigure(figsize=(width, height))
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                        top=1 - top / height, wspace=gap / panel[0], hspace=gap_h / panel[1])
    return fig, fig.subplots(nrows, ncols, squeeze=False, **subplot_kw).ravel()


def text_width(text: str, fontsize: float) -> float:
    """Approximate inches ``text`` takes in DejaVu Sans at ``fontsize`` points."""
    return 0.6 * fontsize / 72 * len(text)


def label_width(labels: list[str], fontsize: float = 8) -> float:
    """Approximate inches a legend of ``labels`` needs (line sample + text)."""
    return 0.55 + max((text_width(s, fontsize) for s in labels), default=0)


def grid_shape(n: int) -> tuple[int, int]:
    cols = min(n, 3)
    return math.ceil(n / cols), cols
