"""``skip_idle_placement`` (vprbench/report/figures/layout.py) switches off only placement that cannot
move a pixel: every figure below is drawn twice, with and without it, and the PNG pixels and the PDF
bytes must be the same — including the cases where matplotlib does move a title (an offset text
such as ``1e-7`` above the y axis, tick labels on top), which it must leave automatic."""
from __future__ import annotations

import io

import numpy as np
import pytest

from vprbench.report.figures.common import DPI, panels
from vprbench.report.figures.layout import skip_idle_placement


def _small_multiples(scale: float = 1.0, offset: float = 0.0, top: bool = False, share: bool = False):
    fig, axes = panels(2, 3, panel=(2.4, 1.7), left=0.7, top=0.7, gap=0.75, title="t",
                       **({"sharex": True} if share else {}))
    rng = np.random.default_rng(0)
    for i, ax in enumerate(axes[:5]):
        ax.plot(np.arange(1, 13), offset + scale * rng.random(12), marker="o", ms=3)
        ax.set_title(f"term {i} with a long name, wide", fontsize=9)  # as wide as the panel: meets the offset text
        ax.grid(alpha=0.3)
        if top:
            ax.xaxis.tick_top()
    axes[5].set_visible(False)
    axes[3].set_xlabel("epoch")
    axes[0].set_ylabel("value")
    fig.suptitle("Training log", fontsize=10)
    return fig


def _pixels(fig) -> tuple[bytes, bytes]:
    raw, pdf = io.BytesIO(), io.BytesIO()
    fig.savefig(raw, format="raw", dpi=DPI)
    fig.savefig(pdf, format="pdf", dpi=DPI, metadata={"CreationDate": None})
    return raw.getvalue(), pdf.getvalue()


CASES = {"plain": {}, "offset text 1e-7": {"scale": 1e-7}, "offset 1e6 + x": {"offset": 1e6, "scale": 0.5},
         "ticks on top": {"top": True}, "shared x": {"share": True}}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_same_pixels_and_pdf(case):
    before = _pixels(_small_multiples(**CASES[case]))
    fig = _small_multiples(**CASES[case])
    skip_idle_placement(fig)
    assert _pixels(fig) == before


def test_fixes_only_what_cannot_move():
    plain = _small_multiples()
    skip_idle_placement(plain)
    titled = [ax for ax in plain.axes if ax.get_title()]
    assert len(titled) == 5 and all(ax._autotitlepos is False for ax in titled)
    assert not plain.axes[0].yaxis._autolabelpos is False  # "value" is placed beside its tick labels
    assert plain.axes[0].xaxis._autolabelpos is False and plain.axes[1].yaxis._autolabelpos is False
    for case in ("offset text 1e-7", "offset 1e6 + x", "ticks on top"):
        fig = _small_multiples(**CASES[case])
        skip_idle_placement(fig)
        assert not any(ax._autotitlepos is False for ax in fig.axes if ax.get_title()), case
