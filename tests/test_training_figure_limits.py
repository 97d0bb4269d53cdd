"""The training figure's panels share their epochs without matplotlib's shared axes (whose every
panel measures its siblings' tick labels on each draw): the limits are those shared axes gave."""
import pandas as pd
import pytest
from matplotlib.figure import Figure

from vprbench.report.figures.training import _epoch_limits


@pytest.mark.parametrize("lengths", [(12,), (12, 5), (1,), (3, 40)])
def test_epoch_limits_are_those_of_shared_x_axes(lengths):
    logs = [(f"run {k}", pd.DataFrame({"epoch": range(1, n + 1), "loss": [1.0 / (e + 1) for e in range(n)]}))
            for k, n in enumerate(lengths)]
    shared = Figure().subplots(2, 2, sharex=True).ravel()
    for ax in shared:
        for _, log in logs:
            ax.plot(log["epoch"], log["loss"], marker="o")
        ax.xaxis.get_major_locator().set_params(integer=True, nbins=5)
    alone = Figure().subplots(2, 2).ravel()
    for ax in alone:
        ax.xaxis.get_major_locator().set_params(integer=True, nbins=5)
    limits = _epoch_limits(alone[0], logs)
    assert tuple(limits) == pytest.approx(shared[-1].get_xlim(), abs=0, rel=0)
    assert [ax.get_xlim() for ax in shared] == [shared[0].get_xlim()] * 4
