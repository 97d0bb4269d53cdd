"""Dataset layouts people already have on disk: VPR-datasets-downloader (UTM names) and VPR_Tutorial
(GThard/GTsoft matrices), from small generated fixtures, down to `vprbench run` and `vprbench report`."""
import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from layout_fixtures import EAST0, NORTH0, gt_matrix_layout, utm_layout, utm_name
from vprbench.cli import main
from vprbench.datasets import get_dataset
from vprbench.errors import DatasetError

TOY = str(Path(__file__).with_name("toy_learned.py"))


# ------------------------------------------------------------------------ VPR-datasets-downloader
def test_utm_ground_truth_matches_hand_computed_distances(tmp_path):
    # Database every 10 m on the line north = NORTH0; queries 4 m north at east offsets 23 and 47 m.
    ds = get_dataset(str(utm_layout(tmp_path / "p", n_db=10, query_at=[23.0, 47.0], train=False)))
    assert ds.conditions == ["database", "queries"]
    # Query at 23 m: |dx| = 23, 13, 3, 7, 17, 27 to databases 0..5 → √(dx² + 4²) = 23.3, 13.6, 5.0,
    # 8.1, 17.5, 27.3 m: within 25 m are 0..4. Query at 47 m: databases 3..7 (dx 17, 7, 3, 13, 23);
    # database 2 (dx 27: 27.3 m) and 8 (dx 33) are out.
    dist = lambda dx: math.hypot(dx, 4.0)  # noqa: E731
    assert dist(23) < 25 < dist(27)
    gt = ds.ground_truth("database", "queries")
    assert [m.tolist() for m in gt.matches] == [[0, 1, 2, 3, 4], [3, 4, 5, 6, 7]]
    # radius is configurable: at 20 m the 23.3 m database 0 and 23 m-off database 7 drop out
    narrow = get_dataset(str(tmp_path / "p"), radius=20.0).ground_truth("database", "queries")
    assert [m.tolist() for m in narrow.matches] == [[1, 2, 3, 4], [3, 4, 5, 6]]
    assert ds.info()["ground_truth"] == {"kind": "utm", "radius_m": 25.0}


def test_utm_layout_is_retrieval_unless_declared_ordered(tmp_path):
    root = utm_layout(tmp_path / "p", train=False)
    ds = get_dataset(str(root))
    assert "seqslam" in ds.unavailable_matchers() and "ordered=true" in ds.unavailable_matchers()["seqslam"]
    assert get_dataset(str(root), ordered=True).unavailable_matchers() == {}


def test_utm_layout_trains_on_images_train_only_when_present(tmp_path):
    with_train = get_dataset(str(utm_layout(tmp_path / "a")))
    assert with_train.has_train()
    train = with_train.train_set((16, 8))
    assert train.condition_names == ["database", "queries"] and len(train.frames) == 24
    assert train.places is None
    without = get_dataset(str(utm_layout(tmp_path / "b", train=False)))
    assert not without.has_train()
    with pytest.raises(DatasetError, match="no training frames"):
        without.train_set((16, 8))


def test_svox_style_gallery_and_several_query_folders(tmp_path):
    root = utm_layout(tmp_path / "svox", train=False, query_folders=("queries_night", "queries_rain"))
    (root / "images" / "test" / "database").rename(root / "images" / "test" / "gallery")
    ds = get_dataset(str(root))
    assert ds.conditions == ["gallery", "queries_night", "queries_rain"]
    assert ds.condition_pairs() == [("gallery", "queries_night"), ("gallery", "queries_rain")]


def test_utm_layout_bad_names_and_folders_are_one_line_errors(tmp_path):
    root = utm_layout(tmp_path / "p", train=False)
    bad = root / "images" / "test" / "queries" / "frame_0001.png"
    shutil.copy(next((root / "images" / "test" / "queries").iterdir()), bad)
    with pytest.raises(DatasetError, match=r"frame_0001.png: the file name does not start with @UTM_east@UTM_north@"):
        get_dataset(str(root))
    with pytest.raises(DatasetError, match=r"no images/val/ folder"):
        get_dataset(str(root), split="val")
    with pytest.raises(DatasetError, match="radius"):
        get_dataset(str(root), radius=-1)


def test_utm_name_fields_follow_the_downloader_format():
    fields = utm_name(EAST0 + 1.5, NORTH0, 3).split("@")
    assert len(fields) == 16  # '' + 14 fields + extension
    assert (float(fields[1]), float(fields[2]), fields[3], fields[4]) == (EAST0 + 1.5, NORTH0, "17", "T")


# -------------------------------------------------------------------------------- VPR_Tutorial
@pytest.mark.parametrize("as_npz", [True, False])
def test_gt_matrix_layout_reads_hard_and_soft(tmp_path, as_npz):
    ds = get_dataset(str(gt_matrix_layout(tmp_path / "stl", n=10, as_npz=as_npz)))
    assert type(ds).__name__ == "GtMatrixDataset"
    assert ds.conditions == ["100909_0845", "180809_1545"]  # the tutorial's database sorts first
    gt = ds.ground_truth(*ds.conditions)
    assert [m.tolist() for m in gt.matches[:2]] == [[0], [1]]
    assert [m.tolist() for m in gt.soft[:2]] == [[1, 2], [0, 2, 3]]
    assert ds.unavailable_matchers() == {} and not ds.has_train()


def test_gt_matrix_without_soft_and_with_reference(tmp_path):
    root = gt_matrix_layout(tmp_path / "g", n=8, soft=False, folders=("day_right", "night_right"))
    ds = get_dataset(str(root), reference="night_right")
    assert ds.conditions == ["night_right", "day_right"] and ds.ground_truth(*ds.conditions).soft is None


def test_gt_matrix_shape_errors_name_the_fix(tmp_path):
    root = gt_matrix_layout(tmp_path / "g", n=8)
    (root / "180809_1545" / "image007.png").unlink()  # 8 database images, 7 queries
    with pytest.raises(DatasetError, match=r"GThard has shape \(8, 8\).*must be \(8, 7\)"):
        get_dataset(str(root))
    np.savez(root / "GT.npz", GThard=np.zeros((7, 8), bool))
    with pytest.raises(DatasetError, match="looks transposed"):
        get_dataset(str(root))
    np.savez(root / "GT.npz", other=np.zeros((8, 7), bool))
    with pytest.raises(DatasetError, match="no array GThard"):
        get_dataset(str(root))


def test_list_shows_every_kind_with_its_layout(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for kind in ("vpr-datasets-downloader", "vpr-tutorial", "vpr-bench", "folder", "nordland", "synthetic-seasons"):
        line = next(l for l in out.splitlines() if l.startswith("  ") and kind in l)  # noqa: E741
        assert "layout" in line, line


# ------------------------------------------------------------------------ the built-in layouts
BUILTIN_ORDER = [("vpr-bench", 100), ("vpr-datasets-downloader", 200), ("vpr-tutorial", 300), ("folder", 1000)]


def test_built_in_layouts_declare_themselves_in_their_own_modules_in_the_same_order():
    """Each built-in layout's module holds its recogniser, its opener and its ``@register_layout``; the
    registry holds none of them, and the order folders are recognised in is what it was."""
    import ast
    import inspect

    from vprbench.plugins import dataset_registry

    builtin = [lay for lay in dataset_registry.layouts() if lay.kind.factory.__module__.startswith("vprbench.datasets.")]
    assert [(lay.kind.name, lay.priority) for lay in builtin] == BUILTIN_ORDER
    for lay in builtin:
        assert callable(lay.recognise) and lay.recognise.__module__ == lay.kind.factory.__module__
        assert dataclasses.is_dataclass(lay.kind.config)
    declared = dataset_registry.declared_builtin_layouts()  # what `vprbench list` reads without importing them
    assert sorted((d["name"], d["priority"]) for d in declared) == sorted(BUILTIN_ORDER)
    assert {d["name"]: d["doc"] for d in declared} == {lay.kind.name: lay.kind.doc for lay in builtin}
    tree = ast.parse(inspect.getsource(dataset_registry))
    calls = [n for n in tree.body if isinstance(n, ast.Expr) and isinstance(n.value, ast.Call)]
    assert calls == []  # the registry registers nothing itself: only the mechanism
    assert "open_vpr_bench" not in inspect.getsource(dataset_registry)


def test_every_built_in_layout_opens_its_fixture(tmp_path):
    from test_hostile_security import vpr_bench_folder
    from test_runner import make_route
    from vprbench.plugins.dataset_registry import dataset_kind

    folders = {"vpr-bench": vpr_bench_folder(tmp_path / "vprb"), "vpr-datasets-downloader": utm_layout(tmp_path / "utm"),
               "vpr-tutorial": gt_matrix_layout(tmp_path / "tut"), "folder": make_route(tmp_path / "route", n=12) or tmp_path / "route"}
    opened = {}
    for name, folder in folders.items():
        assert dataset_kind(str(folder)).name == name
        ds = get_dataset(str(folder))
        opened[name] = (type(ds).__name__, ds.conditions, ds.n_frames(ds.conditions[0]))
    assert opened == {"vpr-bench": ("VprBenchDataset", ["ref", "query"], 24),
                      "vpr-datasets-downloader": ("UtmLayoutDataset", ["database", "queries"], 20),
                      "vpr-tutorial": ("GtMatrixDataset", ["100909_0845", "180809_1545"], 24),
                      "folder": ("FolderDataset", ["dawn", "dusk", "noon"], 12)}


# -------------------------------------------------------------------------- end to end: run + report
def test_both_layouts_run_and_report_end_to_end(tmp_path, registries, capsys):
    utm = utm_layout(tmp_path / "pitts")
    tut = gt_matrix_layout(tmp_path / "stlucia")
    out = tmp_path / "results"
    args = ["run", "--plugin", TOY, "--methods", "seqslam-sad,toy-learned", "--datasets", f"{utm},{tut}",
            "--out", str(out), "--run-id", "r", "--set", "matcher.ds=4"]
    assert main(args) == 0
    run = out / "r"
    metrics = pd.read_csv(run / "metrics.csv", keep_default_na=False)
    seq = metrics[(metrics["dataset"] == "pitts") & (metrics["matcher"] == "seqslam")]
    assert set(seq["status"]) == {"n/a"} and seq["reason"].str.contains("no route order").all()
    single = metrics[(metrics["dataset"] == "pitts") & (metrics["matcher"] == "single")]
    assert set(single["status"]) == {"ok"} and set(single["method"]) == {"seqslam-sad", "toy-learned"}
    assert set(metrics[metrics["dataset"] == "stlucia"]["status"]) == {"ok"}
    methods = pd.read_csv(run / "methods.csv", keep_default_na=False).set_index(["dataset", "method"])
    assert methods.loc[("pitts", "toy-learned"), "status"] == "ok"  # trained on images/train/
    assert methods.loc[("stlucia", "toy-learned"), "status"] == "skipped"
    assert "no training frames" in methods.loc[("stlucia", "toy-learned"), "reason"]

    # predictions agree with the metrics: R@1 of single-image matching = correct share of Q+
    pred = pd.read_csv(run / "predictions" / "pitts" / "seqslam-sad" / "database__queries.csv")
    assert list(pred.columns) == ["matcher", "query", "best_ref", "confidence", "correct", "has_match", "soft"]
    assert set(pred["matcher"]) == {"single"}  # SeqSLAM did not run on unordered images
    r1 = float(single.set_index("method").loc["seqslam-sad", "r_at_1"])
    assert pred.loc[pred["has_match"] == 1, "correct"].mean() == pytest.approx(r1, abs=1e-6)
    tut_pred = pd.read_csv(run / "predictions" / "stlucia" / "seqslam-sad" / "100909_0845__180809_1545.csv")
    assert set(tut_pred["matcher"]) == {"seqslam", "single"}

    assert main(["report", "r", "--results", str(out), "--figure-format", "png"]) == 0
    figures = {p.name for p in (run / "figures").iterdir()}
    assert {"examples_pitts.png", "examples_stlucia.png"} <= figures  # one figure per dataset, every cell in it
    assert "Examples: pitts" in (run / "report.md").read_text()

    # the dataset moved away: the report reads the run's thumbnails, so the examples are still drawn, the same
    drawn = (run / "figures" / "examples_stlucia.png").read_bytes()
    shutil.move(str(tut), str(tmp_path / "elsewhere"))
    capsys.readouterr()
    assert main(["report", "r", "--results", str(out), "--figure-format", "png"]) == 0
    printed = capsys.readouterr().out
    assert "example figures" not in printed
    assert (run / "figures" / "examples_stlucia.png").read_bytes() == drawn
    assert "examples_pitts.png" in {p.name for p in (run / "figures").iterdir()}


# ------------------------------------------------------------------------------------ real data
def _tutorial_copy(real_data, root, soft):
    """The real Nordland clip as a VPR_Tutorial folder (symlinks): GThard ±2 frames, GTsoft ±5."""
    clip = real_data / "nordland_640x360_clip"
    root.mkdir()
    for c in ("summer", "winter"):
        (root / c).symlink_to(clip / c, target_is_directory=True)
    n = len(list((clip / "summer").iterdir()))
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    np.savez(root / "GT.npz", GThard=gap <= 2, **({"GTsoft": gap <= 5} if soft else {}))
    return root


def test_real_clip_gt_matrices_agree_with_the_aligned_folder_and_soft_only_removes_false_positives(real_data,
                                                                                                    tmp_path):
    import vprbench.engine.runner as runner_mod
    from vprbench.engine.config import build_config

    def values(spec, sets=()):
        cfg = build_config(None, ["matcher.ds=4", *sets], methods=["seqslam-sad"], datasets=[str(spec)])
        run = runner_mod.run(cfg, tmp_path / "out")
        return pd.read_csv(run.path / "metrics.csv").set_index("matcher")[["auc", "r_at_1", "r_at_100p"]]

    folder = values(real_data / "nordland_640x360_clip", ["dataset.tolerance=2"])
    hard = values(_tutorial_copy(real_data, tmp_path / "hard", soft=False))
    soft = values(_tutorial_copy(real_data, tmp_path / "soft", soft=True))
    pd.testing.assert_frame_equal(hard, folder)  # GThard = aligned ±2: the very same numbers
    # metrics.soft_ground_truth=mask (VPR_Tutorial's createPR/recallAtK): a soft-only neighbour can no
    # longer take the top place, so R@1 and AUC can only rise; a true top match keeps its place
    assert (soft["r_at_1"] >= hard["r_at_1"]).all()
    assert (soft["auc"] >= hard["auc"] - 1e-9).all()
    # single-image matching picks neighbours 3-5 frames off for some queries: no longer false positives
    # (measured: AUC 0.216 hard-only, 0.235 with GTsoft; SeqSLAM 0.645 both)
    assert soft.loc["single", "auc"] > hard.loc["single", "auc"]


def test_sequence_length_is_not_checked_where_seqslam_does_not_run(tmp_path):
    import vprbench.engine.runner as runner_mod
    from vprbench.engine.config import build_config
    from vprbench.errors import ConfigError

    root = utm_layout(tmp_path / "p", train=False)  # 10 queries: too few for SeqSLAM's default ds=10
    runner_mod.prepare(build_config(None, [], methods=["seqslam-sad"], datasets=[str(root)]))
    with pytest.raises(ConfigError, match="needs at least 11"):
        runner_mod.prepare(build_config(None, ["dataset.ordered=true"], methods=["seqslam-sad"],
                                            datasets=[str(root)]))
