"""The plugin's own test: vprbench's method contract (run `pytest` inside this folder)."""
from vprbench.testing import check_method
from vprbench_hog import HOG


def test_hog_meets_the_vprbench_method_contract():
    c = HOG().config
    report = check_method(HOG)
    assert report["shape"][1] == (c.height // c.cell - 1) * (c.width // c.cell - 1) * 4 * c.nbins
