"""Extending vprbench (docs/extending.md): a method, a metric, a matcher and a layout, each one file
under examples/extending/, run here through ``vprbench run --plugin FILE.py``; the metric and
matcher registries' refusals; the entry-point groups."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from vprbench.cli import main
from vprbench.errors import ConfigError, DatasetError, MethodError
from vprbench.plugins import extensions
from vprbench.plugins import method_registry as registry

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "extending"


def make_route(root: Path, conditions=("dawn", "noon", "dusk"), n=30, seed=0) -> Path:
    """n places, each a random texture; each condition darkens and adds noise."""
    rng = np.random.default_rng(seed)
    places = rng.integers(0, 255, (n, 16, 32), dtype=np.uint8)
    for k, c in enumerate(conditions):
        (root / c).mkdir(parents=True)
        for i in range(n):
            img = np.clip(places[i] * (1 - 0.2 * k) + rng.normal(0, 20, (16, 32)), 0, 255).astype(np.uint8)
            cv2.imwrite(str(root / c / f"{i:04d}.png"), np.repeat(img[:, :, None], 3, axis=2))
    return root


def run(tmp_path: Path, out: str, *extra: str) -> Path:
    assert main(["run", "--methods", "seqslam-sad", "--set", "matcher.ds=6", "--out", str(tmp_path / out),
                 *extra]) == 0
    (folder,) = (tmp_path / out).iterdir()
    return folder


def test_a_plugin_metric_and_matcher_are_columns_and_rows_of_metrics_csv(tmp_path, registries):
    route = make_route(tmp_path / "route")
    folder = run(tmp_path, "out", "--plugin", str(EXAMPLES / "my_metric.py"), "--plugin",
                 str(EXAMPLES / "my_matcher.py"), "--datasets", str(route))
    m = pd.read_csv(folder / "metrics.csv")
    columns = list(m.columns)
    assert columns.index("extended_precision") + 1 == columns.index("coverage") == columns.index("n_queries") - 1
    assert list(m["matcher"]) == ["seqslam", "single", "nn-distance"] * 3  # 3 pairs, built-ins first
    # coverage: the share of scored queries, which the counts say independently
    np.testing.assert_allclose(m["coverage"], (m["n_queries"] - m["n_unscored"]) / m["n_queries"])
    assert (m.loc[m.matcher == "seqslam", "coverage"] < 1).all() and (m.loc[m.matcher != "seqslam", "coverage"] == 1).all()
    nn, single = m[m.matcher == "nn-distance"].reset_index(), m[m.matcher == "single"].reset_index()
    np.testing.assert_array_equal(nn["r_at_1"], single["r_at_1"])  # the same nearest reference
    assert nn["r_at_5"].isna().all()  # R@5 is the single-image ranking's only
    # its AUC is single-image matching's under single_confidence=distance (same match, same confidence)
    registry.restore(_SAVED_BEFORE_PLUGINS)  # the plugins' registrations forgotten: a run without them
    plain = pd.read_csv(run(tmp_path, "plain", "--set", "single_confidence=distance", "--datasets", str(route))
                        / "metrics.csv")
    np.testing.assert_allclose(nn["auc"], plain[plain.matcher == "single"]["auc"], rtol=1e-6)
    assert "coverage" not in plain.columns and set(plain["matcher"]) == {"seqslam", "single"}
    assert (folder / "pr" / "route" / "seqslam-sad" / "dawn__noon__nn-distance.csv").is_file()
    pred = pd.read_csv(folder / "predictions" / "route" / "seqslam-sad" / "dawn__noon.csv")
    assert set(pred["matcher"]) == {"seqslam", "single", "nn-distance"}
    scoring = json.loads((folder / "run.json").read_text())["scoring"]
    assert scoring["matchers"][-1] == {"name": "nn-distance", "title": "nearest neighbour, distance confidence"}
    assert scoring["metrics"][-1] == {"column": "coverage", "label": "Coverage", "matchers": None}

    # The report reads labels and row counts from the run folder, not from what is registered here.
    from vprbench.report.cli import generate
    from vprbench.scoring.registry import matcher_specs

    assert "nn-distance" not in {s.name for s in matcher_specs()}
    rs, _, written = generate([str(folder)], results=tmp_path, out=tmp_path / "report", figures=False, formats=("md",))
    assert rs.matcher_title("nn-distance") == "nearest neighbour, distance confidence"
    assert rs.metric_label("coverage") == "Coverage"
    text = "\n".join(p.read_text() for p in written if p.suffix == ".md")
    assert "Retrieval measures — nearest neighbour, distance confidence" in text and "Coverage" in text


_SAVED_BEFORE_PLUGINS: dict = {}


@pytest.fixture(autouse=True)
def _before_plugins():
    _SAVED_BEFORE_PLUGINS.clear()
    _SAVED_BEFORE_PLUGINS.update(registry.snapshot())


def test_a_plugin_layout_opens_its_folders(tmp_path, registries):
    root = tmp_path / "listed"
    make_route(root / "images", conditions=("summer", "winter", "autumn"))
    (root / "conditions.txt").write_text("winter\nsummer\n")  # the reference first; autumn left out
    from vprbench.plugins.dataset_registry import dataset_kind, get_dataset

    assert dataset_kind(str(root)).name == "folder"  # without the plugin: the generic layout
    folder = run(tmp_path, "out", "--plugin", str(EXAMPLES / "my_layout.py"), "--datasets", str(root),
                 "--set", "dataset.tolerance=2")
    assert dataset_kind(str(root)).name == "listed-conditions"
    ds = get_dataset(str(root), tolerance=2)
    assert ds.conditions == ["winter", "summer"]
    m = pd.read_csv(folder / "metrics.csv")
    assert set(zip(m.ref_condition, m.query_condition)) == {("winter", "summer")}
    assert (m.loc[m.matcher == "single", "auc"] > 0.5).all()
    with pytest.raises(DatasetError, match=r"dataset listed.tolerance=-1 must be >= 0; e.g. --set dataset.tolerance=1"):
        get_dataset(str(root), tolerance=-1)


def test_a_plugin_method_runs(tmp_path, registries):
    route = make_route(tmp_path / "route", conditions=("a", "b"))
    assert main(["run", "--plugin", str(EXAMPLES / "my_method.py"), "--methods", "tiny-thumb", "--datasets",
                 str(route), "--set", "matcher.ds=6", "--out", str(tmp_path / "out")]) == 0
    (folder,) = (tmp_path / "out").iterdir()
    m = pd.read_csv(folder / "metrics.csv")
    assert set(m["method"]) == {"tiny-thumb"} and (m.loc[m.matcher == "single", "r_at_1"] > 0.5).all()


def test_a_plugin_that_registers_nothing_says_what_it_may_register(tmp_path, registries):
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(MethodError, match="registered nothing; .*@register_metric.*@register_matcher.*register_layout"):
        registry.load_plugin(str(empty))


@pytest.mark.parametrize("source, message", [
    ("@vprbench.register_metric('auc', label='A')\ndef f(cell): return 0.0\n",
     "metric column 'auc' is registered twice: by vprbench.scoring.metrics.auc_metric and by vprbench_plugin_bad.f"),
    ("@vprbench.register_metric('r_at_10', label='R')\ndef f(cell): return 0.0\n",
     "metric column 'r_at_10' cannot be used; .*metrics.recall_at"),
    ("@vprbench.register_metric('status', label='S')\ndef f(cell): return 0.0\n", "metric column 'status' cannot be used"),
    ("@vprbench.register_matcher('../up', title='t')\ndef f(D, config): pass\n", "matcher name '../up' cannot be used"),
    ("@vprbench.register_matcher('single', title='t')\ndef f(D, config): pass\n", "matcher 'single' is registered twice"),
    ("vprbench.register_layout('folder', recognise=bool, open=print, config=vprbench.SeqSLAMConfig)\n",
     "layout 'folder' is registered twice"),
])
def test_a_bad_registration_is_one_line_naming_the_plugin(tmp_path, registries, source, message):
    bad = tmp_path / "bad.py"
    bad.write_text("import vprbench\n" + source)
    with pytest.raises(MethodError, match=message) as info:
        registry.load_plugin(str(bad))
    assert str(info.value).startswith("plugin ") and "\n" not in str(info.value)


def test_a_plugin_metric_or_matcher_with_bad_output_is_refused_by_name(registries):
    import vprbench
    from vprbench.scoring.cell_scoring import evaluate_cell
    from vprbench.scoring.ground_truth import GroundTruth

    D = np.random.default_rng(0).random((8, 8)).astype(np.float32)
    gt = GroundTruth.aligned(8, 8, 0)
    vprbench.register_metric("words", label="W")(lambda cell: "many")
    with pytest.raises(ConfigError, match="metric 'words' .* returned 'many' for matcher 'seqslam', not a number"):
        evaluate_cell(D, gt)
    registry.restore(_SAVED_BEFORE_PLUGINS)
    vprbench.register_matcher("short", title="S")(lambda D, config: vprbench.MatchResult(np.zeros(3, int), np.zeros(3)))
    with pytest.raises(ConfigError, match=r"matcher 'short' .* best_ref \(8,\) integers in -1..7"):
        evaluate_cell(D, gt)


def test_a_plugin_matcher_is_refused_on_a_cell_too_large_for_a_dense_matrix(registries, monkeypatch):
    import vprbench
    from vprbench.scoring import cell_scoring as cell_mod
    from vprbench.scoring.ground_truth import GroundTruth

    vprbench.register_matcher("nn", title="nn")(lambda D, config: vprbench.MatchResult(D.argmin(0), -D.min(0)))
    monkeypatch.setattr(cell_mod, "TILED_CELLS", 10)
    x = np.random.default_rng(0).random((12, 4)).astype(np.float32)
    rows, _ = cell_mod.evaluate_cell_from_descriptors(x, x, "l2", GroundTruth.aligned(12, 12, 0))
    assert rows["nn"]["status"] == "n/a" and "needs a dense difference matrix, and this cell has 12×12" in rows["nn"]["reason"]
    assert rows["single"]["status"] == "ok" and rows["single"]["r_at_1"] == 1.0


def test_soft_ground_truth_masks_a_plugin_matcher_as_single_image_matching(registries):
    """Under metrics.soft_ground_truth=mask a plugin matcher sees D with soft-only references at
    +inf, like single-image matching: its output equals single-image matching's."""
    import vprbench
    from vprbench.scoring.cell_scoring import evaluate_cell
    from vprbench.scoring.ground_truth import GroundTruth
    from vprbench.scoring.settings import CellSettings

    sys.path.insert(0, str(EXAMPLES))
    try:
        import my_matcher  # noqa: F401 (registers nn-distance)
    finally:
        sys.path.remove(str(EXAMPLES))
        sys.modules.pop("my_matcher", None)
    rng = np.random.default_rng(1)
    D = rng.random((20, 20)).astype(np.float32)
    hard = np.eye(20, dtype=bool)
    soft = hard | np.eye(20, k=1, dtype=bool) | np.eye(20, k=-1, dtype=bool)
    D[np.eye(20, k=1, dtype=bool)] = 0.0  # every best match lies on a soft-only reference
    gt = GroundTruth.from_matrices(hard, soft)
    preds: dict = {}
    rows, _ = evaluate_cell(D, gt, CellSettings(single_confidence="distance"), predictions=preds)
    assert preds["nn-distance"].best_ref.tolist() == preds["single"].best_ref.tolist()
    assert not gt.is_soft(preds["nn-distance"].best_ref).any()
    assert rows["nn-distance"]["auc"] == rows["single"]["auc"]


def test_entry_point_groups_load_metrics_and_matchers_and_report_a_broken_one(tmp_path, registries, monkeypatch):
    (tmp_path / "vprbench_ext_good.py").write_text(
        "import vprbench\n@vprbench.register_metric('ep_metric', label='EP metric')\ndef m(cell): return 0.5\n")
    info = tmp_path / "vprbench_ext-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: vprbench_ext\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[vprbench.metrics]\nep_metric = vprbench_ext_good:m\n"
                                           "[vprbench.matchers]\nbroken = vprbench_ext_nowhere:f\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    extensions.rescan()
    from vprbench.scoring.registry import plugin_metric_columns

    assert plugin_metric_columns() == ("ep_metric",)
    errors = registry.plugin_errors()
    assert any("vprbench.matchers entry point 'broken'" in k and "vprbench_ext_nowhere" in v for k, v in errors.items())
