"""Plugins: a ``--plugin FILE.py``, a ``module:Class``, entry points (fake dist-info and the real one).

The registry is module-global state; the ``registries`` fixture gives every test private
copies of it, so plugins loaded here never leak into other tests.
"""
from __future__ import annotations

import sys
import textwrap
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from vprbench.plugins import method_registry as registry
from vprbench.errors import ConfigError, MethodError
from vprbench.plugins.method import Method, check_descriptors

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
HOG_SRC = EXAMPLES / "plugin_example" / "src"


def write_dist_info(root: Path, dist: str, entries: dict[str, str]) -> None:
    """A minimal installed distribution that ``importlib.metadata`` finds on ``sys.path`` (no pip)."""
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    lines = "".join(f"{name} = {value}\n" for name, value in entries.items())
    (info / "entry_points.txt").write_text(f"[{registry.ENTRY_POINT_GROUP}]\n{lines}")


def rgb(n: int, w: int, h: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


# ------------------------------------------------------------------------------- --plugin FILE
def test_file_plugin_registers_its_method(registries):
    assert "hsv-hist" not in registry.list_methods()
    added = registry.load_plugin(str(EXAMPLES / "my_method.py"))
    assert added == ["hsv-hist"]
    assert registry.method_source("hsv-hist").startswith("plugin ") and "my_method.py" in registry.method_source("hsv-hist")
    m = registry.create_method("hsv-hist", {"grid": "2"})  # --set values arrive as strings
    d = check_descriptors(m.describe(rgb(3, *m.input_size)), 3, m.name)
    assert d.shape == (3, 2 * 2 * 8 * 4) and m.metric == "l1"
    np.testing.assert_allclose(d.reshape(3, 4, -1).sum(-1), 1.0, rtol=1e-5)


def test_hsv_hist_puts_pure_red_in_the_first_hue_bin(registries):
    registry.load_plugin(str(EXAMPLES / "my_method.py"))
    m = registry.create_method("hsv-hist", {"grid": 1})
    red = np.zeros((1, 64, 128, 3), np.uint8)
    red[..., 0] = 255
    hist = m.describe(red).reshape(8, 4)  # hue × saturation bins
    assert hist[0, 3] == pytest.approx(1.0)


def test_relative_file_plugin_path(registries, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert registry.load_plugin("examples/my_method.py") == ["hsv-hist"]


def test_broken_file_plugin_names_the_plugin_and_hides_nothing(registries, tmp_path):
    bad = tmp_path / "broken_plugin.py"
    bad.write_text("import numpy\nraise RuntimeError('boom at import')\n")
    with pytest.raises(MethodError) as info:
        registry.load_plugin(str(bad))
    assert "broken_plugin.py" in str(info.value) and "boom at import" in str(info.value)
    assert {"vgg16", "effnet-lite0"} <= set(registry.list_methods())
    with pytest.raises(MethodError, match="no such file"):
        registry.load_plugin(str(tmp_path / "missing_plugin.py"))


# -------------------------------------------------------------------------- --plugin module:Class
def test_module_class_plugin(registries, monkeypatch):
    monkeypatch.syspath_prepend(str(HOG_SRC))
    from vprbench_hog import HOG

    had_hog = "hog" in registry.list_methods()  # e.g. the example package is pip-installed
    added = registry.load_plugin("vprbench_hog:HOG")
    assert added == ([] if had_hog else ["hog"])
    assert registry.method_class("hog") is HOG
    m = registry.create_method("hog", {"cell": "8"})
    frames = rgb(2, 160, 96)[..., :1]  # gray frames are (N, H, W, 1)
    d = check_descriptors(m.describe(frames), 2, "hog")
    assert d.shape == (2, m.descriptor_size) == (2, 11 * 19 * 36)
    # L2-Hys: every block has unit norm and no value above the 0.2 clip (after renormalising).
    np.testing.assert_allclose((d.reshape(2, -1, 36) ** 2).sum(-1), 1.0, rtol=1e-4)
    with pytest.raises(ConfigError, match="multiples of cell"):
        HOG({"cell": 7})


def test_hog_orientation_bins(registries, monkeypatch):
    monkeypatch.syspath_prepend(str(HOG_SRC))
    from vprbench_hog import hog_descriptors

    stripes = np.zeros((2, 32, 32), np.float32)
    stripes[0, :, ::4] = 255  # vertical stripes: horizontal gradients, 0°
    stripes[1, ::4, :] = 255  # horizontal stripes: vertical gradients, 90°
    h = hog_descriptors(stripes, cell=16, nbins=9).reshape(2, -1, 9).sum(1)
    assert np.count_nonzero(h[0]) == 2 and h[0, 0] == pytest.approx(h[0, 8])  # 0° sits between bins 8 and 0
    assert h[1, 4] / h[1].sum() == pytest.approx(1.0, abs=1e-5)  # 90° is the centre of bin 4 (80-100°)


def test_module_class_plugin_that_is_not_a_method(registries, tmp_path, monkeypatch):
    (tmp_path / "vprbench_demo_notmethod.py").write_text("class Thing:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(MethodError, match="Thing.*not a vprbench.Method"):
        registry.load_plugin("vprbench_demo_notmethod:Thing")


# ---------------------------------------------------------------------------------- entry points
DEMO_MODULE = """
import numpy as np
from vprbench import Method


class Tiny(Method):
    metric = "l2"
    color = "gray"

    @property
    def input_size(self):
        return (8, 8)

    def describe(self, frames):
        return frames.reshape(len(frames), -1).astype(np.float32)


def helper():
    return 1
"""


def test_entry_point_without_pip(registries, tmp_path, monkeypatch):
    (tmp_path / "vprbench_demo_ep.py").write_text(textwrap.dedent(DEMO_MODULE))
    write_dist_info(
        tmp_path,
        "vprbench_demo",
        {
            "demo-tiny": "vprbench_demo_ep:Tiny",
            "demo-missing": "vprbench_demo_nowhere:Nope",
            "demo-notmethod": "vprbench_demo_ep:helper",
        },
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.rescan_entry_points()

    names = registry.list_methods()
    assert "demo-tiny" in names
    assert registry.method_source("demo-tiny") == "entry point (vprbench_demo)"
    m = registry.create_method("demo-tiny")
    assert m.name == "demo-tiny" and m.describe(np.zeros((2, 8, 8, 1), np.uint8)).shape == (2, 64)
    # The broken ones are reported by name with their error, and hide nothing else.
    errors = registry.plugin_errors()
    missing = [k for k in errors if "demo-missing" in k]
    notmethod = [k for k in errors if "demo-notmethod" in k]
    assert missing and "vprbench_demo_nowhere" in errors[missing[0]]
    assert notmethod and "Method" in errors[notmethod[0]]
    assert {"demo-tiny", "effnet-lite0", "vgg16", "seqslam-sad"} <= set(names)
    with pytest.raises(MethodError, match="demo-missing"):
        registry.create_method("demo-missing")  # unknown; the hint lists the failed plugins


def test_effnet_lite0_comes_from_the_projects_own_entry_point(registries):
    from vprbench.methods.effnet_lite0 import EffNetLite0

    eps = {ep.name: ep.value for ep in entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert eps.get("effnet-lite0") == "vprbench.methods.effnet_lite0:EffNetLite0"
    assert registry.method_class("effnet-lite0") is EffNetLite0
    assert registry.method_source("effnet-lite0") == "entry point (vprbench)"
    assert not any("effnet" in k for k in registry.plugin_errors())
    assert registry.create_method("effnet-lite0").name == "effnet-lite0"


def test_snapshot_and_restore_forget_methods_registered_in_between():
    saved = registry.snapshot()

    @registry.register_method("snapshot-probe")
    class Probe(Method):
        def describe(self, frames):
            return np.zeros((len(frames), 1), np.float32)

    assert "snapshot-probe" in registry.list_methods()
    registry.restore(saved)
    assert "snapshot-probe" not in registry.list_methods()
    assert "seqslam-sad" in registry.list_methods()


def test_the_example_plugin_runs_its_own_contract_test():
    """examples/plugin_example/tests uses vprbench.testing.check_method, as a plugin author would."""
    import subprocess
    import sys

    env = {**__import__("os").environ, "PYTHONPATH": str(HOG_SRC)}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=HOG_SRC.parent, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout
