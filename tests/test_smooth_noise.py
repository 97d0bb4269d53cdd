"""The synthetic routes' camera-path noise is SciPy's ``gaussian_filter1d(mode="wrap")`` to the
byte, computed without importing SciPy (the report opens a route for its positions and frames)."""
import subprocess
import sys

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

import vprbench.datasets.synthetic.trajectory as trajectory
from vprbench.datasets import get_dataset


def test_the_filter_is_scipys_byte_for_byte():
    rng = np.random.default_rng(7)
    for _ in range(500):
        n, scale = int(rng.integers(3, 2000)), float(rng.uniform(0.3, 120))  # radius above n too
        x = rng.standard_normal(n)
        assert np.array_equal(trajectory.gaussian_filter_wrap(x, scale / 2), gaussian_filter1d(x, scale / 2, mode="wrap"))


@pytest.mark.parametrize("name", ["synthetic-seasons", "synthetic-weather"])
def test_the_default_routes_camera_paths_are_unchanged(name, monkeypatch):
    ours = get_dataset(name)
    monkeypatch.setattr(trajectory, "gaussian_filter_wrap", lambda x, sigma: gaussian_filter1d(x, sigma, mode="wrap"))
    scipys = get_dataset(name)
    for c in ours.conditions:
        a, b = ours.traversal(c), scipys.traversal(c)
        for field in ("s", "lateral", "yaw", "pitch", "cars", "clouds"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (c, field)


def test_opening_a_route_imports_no_scipy():
    code = ("import sys; from vprbench.datasets import get_dataset; ds = get_dataset('synthetic-seasons'); "
            "ds.positions('spring'); print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')[:3])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
