"""Placement that matplotlib would compute on every draw and that cannot move a pixel: switched off.

On each draw (each format saved), matplotlib places

* every axis label beside its tick labels: it measures the tick labels of the axis again
  (``Axis._update_label_position``), though an axis without a label has nothing to place;
* every panel title above whatever sits on top of the panel: it measures the whole y axis (every
  tick label, ``Axes._update_title_position``) to see whether an offset text such as ``1e-5``
  overlaps the title, and the x axis where its ticks are on top. A panel with its x ticks below
  and no y offset text keeps its title where the title already is (``y = 1.0``, 6 pt of pad
  above the frame: more than a title's descent), so the measuring changes nothing.

Together these were about a third of drawing a panel of small multiples (the training logs).
:func:`skip_idle_placement` switches both off where they cannot change the picture, the same
switches ``Axis.set_label_coords`` and ``Axes.set_title(..., y=1.0)`` set;
``tests/test_report_figure_layout.py`` draws figures with and without it and compares the pixels.
"""
from __future__ import annotations

from matplotlib.figure import Figure as MplFigure
from matplotlib.ticker import NullLocator

#: Titles up to this size (points) have a descent (under a quarter of the size in DejaVu Sans)
#: smaller than a pad of :data:`TITLE_PAD_POINTS` (``axes.titlepad``, 6 pt by default).
MAX_TITLE_POINTS = 20
TITLE_PAD_POINTS = 6.0


def skip_idle_placement(fig: MplFigure) -> None:
    """Fix the position of every empty axis label and of every panel title that matplotlib would
    leave at ``y = 1.0`` anyway (see the module docstring); everything else stays automatic."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if not axis.label.get_text():
                axis._autolabelpos = False  # what set_label_coords sets; an empty label is never seen
        if _title_stays(ax):
            ax._autotitlepos = False  # what set_title(..., y=1.0) sets


def _title_stays(ax) -> bool:
    titles = (ax.title, ax._left_title, ax._right_title)
    if not any(t.get_text() for t in titles) or ax._autotitlepos is False:
        return False
    if ax.child_axes or len(ax._twinned_axes.get_siblings(ax)) > 1:
        return False  # a child or twin may reach above the frame
    if ax.get_figure(root=False)._align_label_groups["title"].get_siblings(ax) != [ax]:
        return False  # titles aligned across panels (Figure.align_titles)
    if _x_reaches_above(ax.xaxis):
        return False
    if any(t.get_text() and t.get_fontsize() > MAX_TITLE_POINTS for t in titles):
        return False
    if any(t.get_position()[1] != 1.0 for t in titles if t.get_text()):
        return False
    if ax.titleOffsetTrans._t[1] * 72 < TITLE_PAD_POINTS:
        return False  # a title set with a smaller pad may dip into what is on top of the frame
    if not ax.yaxis.offsetText.get_visible():
        return True
    formatter = ax.yaxis.get_major_formatter()  # the offset text the draw would show (e.g. "1e-5")
    formatter.format_ticks(ax.yaxis.get_majorticklocs())
    return not formatter.get_offset()


def _x_reaches_above(axis) -> bool:
    """Whether the x axis puts tick labels, its label or its offset text above the frame."""
    if axis.get_label_position() == "top" or axis.offsetText.get_verticalalignment() != "top":
        return True
    ticks = [axis.majorTicks[0]]  # the tick every other one copies (matplotlib's own test)
    if not isinstance(axis.get_minor_locator(), NullLocator):
        ticks.append(axis.minorTicks[0])
    return any(t.label2.get_visible() for t in ticks)
