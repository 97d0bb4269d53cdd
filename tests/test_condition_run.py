"""The condition probe and remove_condition in runs: every method's probe on training descriptors in
run.json and the report (column and figure), the reason where none can be made, and INLP applied
by the engine to any method, recorded and keyed."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from test_runner import make_route, temp_methods  # noqa: F401 - a fixture

import vprbench
import vprbench.engine.runner as runner_mod
from vprbench.engine.condition_stage import PROBE_FRAMES
from vprbench.engine.config import build_config
from vprbench.engine.describing import descriptor_dir
from vprbench.engine.export import export_run
from vprbench.engine.preflight import method_label, prepare
from vprbench.errors import ConfigError
from vprbench.plugins.method import Method
from vprbench.engine.training_descriptors import training_descriptors
from vprbench.plugins.condition import condition_probe
from vprbench.report.cli import generate
from vprbench.store import run_format as fmt
from vprbench.store.descriptor_files import open_descriptors

SPLIT = ["dataset.test_frames=60", "dataset.train_frames=140"]


@pytest.fixture(scope="module")
def route(tmp_path_factory):
    return make_route(tmp_path_factory.mktemp("cond") / "route", n=200)


def record(path):
    return json.loads((path / fmt.RUN_JSON).read_text())


def test_every_method_gets_its_probe_in_run_json_and_the_report(route, tmp_path):
    summary = runner_mod.run(build_config(None, SPLIT, methods=["seqslam-sad"], datasets=[str(route)]), tmp_path / "out",
                             run_id="r")
    diag = record(summary.path)["methods"]["route/seqslam-sad"]["diagnostics"]
    ds = vprbench.get_dataset(str(route), test_frames=60, train_frames=140)
    train = training_descriptors(vprbench.create_method("seqslam-sad"), ds, max_frames=PROBE_FRAMES)
    accuracy, chance = condition_probe(*train.stacked())
    assert diag == {"condition_probe": round(accuracy, 4), "condition_probe_chance": 0.3333,
                    "condition_probe_frames": 3 * PROBE_FRAMES}
    _, tables, _ = generate([str(summary.path)], out=tmp_path / "report", formats=("md",), examples=0)
    cost = next(t for t in tables if t.name == "cost")
    assert cost.display.loc["seqslam-sad — route", "condition probe (chance)"] == f"{accuracy:.3f} (0.333)"
    page = (tmp_path / "report" / "report.md").read_text()
    assert "condition probe (chance)" in page and "figures/condition_probe_vs_auc.png" in page
    assert (tmp_path / "report" / "figures" / "condition_probe_vs_auc.png").is_file()


def test_a_dataset_without_training_frames_records_why_there_is_no_probe(route, tmp_path):
    summary = runner_mod.run(build_config(None, [], methods=["seqslam-sad"], datasets=[str(route)]), tmp_path / "out",
                             run_id="r")
    diag = record(summary.path)["methods"]["route/seqslam-sad"]["diagnostics"]
    assert diag == {"condition_probe": None, "condition_probe_chance": None,
                    "condition_probe_reason": "dataset 'route' has no training frames"}
    _, tables, _ = generate([str(summary.path)], out=tmp_path / "report", formats=("md",), figures=False, examples=0)
    cost = next(t for t in tables if t.name == "cost")
    assert cost.display.loc["seqslam-sad — route", "condition probe (chance)"] == "n/a"
    assert "condition probe of seqslam-sad on route: n/a — dataset 'route' has no training frames" in cost.notes


class Pixels(Method):
    """Raw grey pixels: the route's conditions (brightness) are linearly readable from them."""

    metric = "l2"
    color = "gray"
    device_dependent = False

    @property
    def input_size(self):
        return (16, 8)

    def describe(self, frames):
        return frames.reshape(len(frames), -1).astype(np.float32)


def test_inlp_on_any_method_is_applied_by_the_engine_recorded_and_keyed_apart(route, tmp_path, temp_methods):
    temp_methods("pixels-t", Pixels)
    names = ["pixels-t", "pixels-t[remove_condition=inlp]", "seqslam-sad[remove_condition=inlp]"]
    summary = runner_mod.run(build_config(None, SPLIT, methods=names, datasets=[str(route)]), tmp_path / "out", run_id="r")
    methods = record(summary.path)["methods"]
    plain, removed = methods["route/pixels-t"], methods["route/pixels-t[remove_condition=inlp]"]
    assert plain["diagnostics"]["condition_probe"] > 0.9 and "inlp" not in plain["diagnostics"]
    inlp = removed["diagnostics"]["inlp"]
    assert inlp["rank_removed"] >= 1 and inlp["iterations"] >= 1 and len(inlp["probe_history"]) >= 2
    assert inlp["probe_history"][0] > 0.9 and abs(inlp["probe_after"] - inlp["chance"]) <= 0.05
    assert inlp["frames"] == 3 * 140  # every training frame, no test frame
    # cross-fitted: every third block of 10 places (of 14) held out of the fit, its probe the stopping rule's
    assert inlp["held_out_blocks"] == [0, 3, 6, 9, 12] and inlp["frames_held_out"] == 3 * 50
    assert inlp["frames_fitted"] == 3 * 90
    after = removed["diagnostics"]
    assert after["condition_probe"] <= after["condition_probe_chance"] + 0.05  # a fresh probe, its own frames
    assert removed["label"] == "pixels-t [remove_condition=inlp]" and removed["fingerprint"] != plain["fingerprint"]
    sad = methods["route/seqslam-sad[remove_condition=inlp]"]["diagnostics"]["inlp"]
    assert set(sad) == {"rank_removed", "iterations", "probe_history", "chance", "probe_after", "at_chance",
                        "frames", "fit_seconds", "held_out_blocks", "frames_fitted", "frames_held_out", "span_rank"}
    assert inlp["probe_after"] == inlp["probe_history"][inlp["iterations"]] and inlp["at_chance"] is True
    rows = pd.read_csv(summary.path / fmt.METRICS_CSV)
    assert set(rows["method"]) == set(names) and rows["auc"].notna().all()
    # the cache: an inlp entry of its own, beside (never instead of) the method's own descriptors
    ds = vprbench.get_dataset(str(route), test_frames=60, train_frames=140)
    none_m, inlp_m = vprbench.create_method("pixels-t"), vprbench.create_method("pixels-t")
    inlp_m.remove_condition = "inlp"
    assert descriptor_dir(inlp_m, ds) != descriptor_dir(none_m, ds) == descriptor_dir(inlp_m, ds, raw=True)
    assert inlp_m.fingerprint() != none_m.fingerprint() and inlp_m.training_fingerprint() == none_m.training_fingerprint()
    raw, projected = (np.load(descriptor_dir(m, ds) / "dawn.npy") for m in (none_m, inlp_m))
    np.testing.assert_array_equal(raw, none_m.describe(ds.frames("dawn", "test", (16, 8), "gray").copy()))
    basis = np.load(descriptor_dir(inlp_m, ds) / "inlp" / "basis.npy")
    assert basis.shape == (inlp["rank_removed"], 128) and not np.allclose(raw, projected)
    mean, scale = (np.load(descriptor_dir(inlp_m, ds) / "inlp" / f"{k}.npy") for k in ("mean", "scale"))
    z = (raw - mean) / scale
    np.testing.assert_allclose(projected, (z - z @ basis.T @ basis) * scale + mean, rtol=1e-4, atol=1e-3)
    # vprbench export writes what was scored, the projected descriptors, even with them gone from the cache
    for c in ds.conditions:
        (descriptor_dir(inlp_m, ds) / f"{c}.npy").unlink()
    exported = export_run(summary.path, tmp_path / "export")
    path = next(p for p in exported.descriptor_files if "remove_condition" in p.name)
    np.testing.assert_array_equal(open_descriptors(path).rows(np.arange(60)), projected)
    np.testing.assert_array_equal(np.load(descriptor_dir(none_m, ds) / "dawn.npy"), raw)  # its own entry untouched


def test_remove_condition_by_set_is_typed_recorded_and_named(tmp_path):
    cfg = build_config(None, ["seqslam-sad.remove_condition=inlp", "dataset.test_frames=100"], methods=["seqslam-sad"])
    prep = prepare(cfg)
    method = prep.methods.get("seqslam-sad")
    assert method.remove_condition == "inlp" and cfg.method_config == {"seqslam-sad": {"remove_condition": "inlp"}}
    assert method_label("seqslam-sad", method) == "seqslam-sad [remove_condition=inlp]"
    assert prepare(build_config(None, [], methods=["seqslam-sad"])).methods.get("seqslam-sad").remove_condition == "none"


def test_a_variant_with_its_own_label_still_says_the_condition_is_removed():
    """mdfl's label names its weights (``mdfl (+30·L_Place)``); with ``remove_condition=inlp`` too,
    it was the same label as without, and the report's tables (indexed by label) crashed."""
    names = ["mdfl[w_place=30]", "mdfl[w_place=30,remove_condition=inlp]"]
    prep = prepare(build_config(None, ["dataset.test_frames=100"], methods=names))
    labels = [method_label(n, prep.methods.get(n)) for n in names]
    assert labels == ["mdfl (+30·L_Place)", "mdfl (+30·L_Place) [remove_condition=inlp]"]


@pytest.mark.parametrize("given, message", [
    (["seqslam-sad[remove_condition=pca]"], "seqslam-sad.remove_condition='pca' is not 'none' or 'inlp'; "
                                            "e.g. --set seqslam-sad.remove_condition=none"),
    (["seqslam-sad[remove_condition=inlp]"], "method 'seqslam-sad[remove_condition=inlp]': remove_condition=inlp is "
                                             "fitted on the training frames of two or more conditions, and dataset "
                                             "'route' has no training frames; give it a training split (e.g. --set "
                                             "dataset.test_frames=1000) or leave remove_condition at none"),
])
def test_bad_remove_condition_is_one_line_before_work(route, given, message):
    with pytest.raises(ConfigError) as err:
        prepare(build_config(None, [], methods=given, datasets=[str(route)]))
    assert str(err.value) == message
