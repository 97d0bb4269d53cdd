"""Delta and smoothed descriptors equal the authors' definition (tests/delta_authors.py) on the same
input, for even and odd windows, and keep the frame alignment."""
import numpy as np
import pytest
from delta_authors import authors_delta, authors_smooth

from vprbench.scoring.sequence_descriptors import DEFAULT_WINDOW, delta_descriptors, smooth_descriptors


@pytest.mark.parametrize("window", [2, 3, 7, 16, 17])
def test_smooth_is_the_authors_moving_average(window):
    X = np.random.default_rng(window).normal(size=(60, 9)).astype(np.float32)
    np.testing.assert_allclose(smooth_descriptors(X, window), authors_smooth(X, window), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("window", [2, 4, 7, 16, 17])
def test_delta_is_the_authors_windowed_difference(window):
    X = np.random.default_rng(100 + window).normal(size=(60, 9)).astype(np.float32)
    np.testing.assert_allclose(delta_descriptors(X, window), authors_delta(X, window), rtol=1e-6, atol=1e-6)


def test_zero_sum_rows_keep_the_raw_descriptor():
    """A constant stretch has zero delta: the authors keep the raw descriptor there, and so do we."""
    X = np.ones((40, 3), dtype=np.float32)
    X[30:] = 2.0
    ours, theirs = delta_descriptors(X, 8), authors_delta(X, 8)
    np.testing.assert_allclose(ours, theirs, rtol=1e-6)
    assert (ours[10:20] == 1.0).all()  # inside the constant stretch: raw


def test_delta_of_a_ramp_is_its_slope_times_half_the_window():
    """Mean of the next L/2 frames minus mean of the previous L/2 on x = t: L/2 at every interior frame."""
    X = np.arange(50, dtype=np.float64)[:, None].astype(np.float32)
    d = delta_descriptors(X, DEFAULT_WINDOW)[DEFAULT_WINDOW:-DEFAULT_WINDOW, 0]
    np.testing.assert_allclose(d, DEFAULT_WINDOW / 2, rtol=1e-6)


@pytest.mark.parametrize("bad,window", [(np.zeros(10), 4), (np.zeros((5, 2)), 8), (np.zeros((10, 2)), 1)])
def test_bad_input_is_named(bad, window):
    with pytest.raises(ValueError):
        delta_descriptors(bad, window)
