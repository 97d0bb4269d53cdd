"""The test frames' positions a run stores (``positions/<dataset>/<condition>.npy``) and the tolerance
curves that read them (issues 25/26 item 4: the report reads run files only, docs/architecture.md
invariant 6). One real run: seqslam-sad on a VPR-datasets-downloader (UTM) layout of
tests/layout_fixtures.py, copied for each test that changes it."""
import os
import shutil

import numpy as np
import pandas as pd
import pytest
from layout_fixtures import utm_layout

from vprbench.report.cli import generate
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.metrics import auc, pr_curve
from vprbench.store.positions import MISSING, read_positions, write_positions
from vprbench.store.run_format import positions_path

NOTE = ("no tolerance curve on p (run r): the run folder lacks positions/ (runs store them since 2026-12: "
        "rerun to get them)")


@pytest.fixture(scope="module")
def utm_run(tmp_path_factory):
    """``(data, results)``: the UTM layout and the results folder of run ``r`` on it (reported once)."""
    from vprbench.cli import main

    root = tmp_path_factory.mktemp("pos")
    data = utm_layout(root / "p", n_db=20, train=False, query_folders=("queries", "queries_night"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VPRBENCH_CACHE", str(root / "cache"))
        assert main(["run", "--methods", "seqslam-sad", "--datasets", str(data), "--out", str(root / "results"),
                     "--run-id", "r"]) == 0
    generate([str(root / "results" / "r")], results=root / "results", examples=0)
    return data, root / "results"


def _copy(utm_run, tmp_path):
    moved = tmp_path / "results"
    shutil.copytree(utm_run[1], moved)
    shutil.rmtree(moved / "r" / "tables")
    return moved / "r"


def _truth(data):
    from vprbench.datasets import get_dataset

    ds = get_dataset(str(data))
    return ds, {c: np.asarray(ds.positions(c), np.float64)[ds.indices(c, "test")] for c in ds.conditions}


def test_the_run_stores_each_conditions_test_positions(utm_run):
    data, results = utm_run
    ds, truth = _truth(data)
    assert positions_path(results / "r", "p", "queries_night") == results / "r" / "positions" / "p" / "queries_night.npy"
    for c in ds.conditions:
        stored = np.load(positions_path(results / "r", "p", c), allow_pickle=False)
        assert stored.dtype == np.float64 and stored.shape == (len(ds.indices(c, "test")), 2)
        assert np.array_equal(stored, truth[c])
        assert np.array_equal(read_positions(results / "r", "p", c)[0], truth[c])


def test_the_curves_are_the_ground_truth_builders_and_survive_the_dataset(utm_run, tmp_path, monkeypatch):
    """Every tolerance's AUC and R@1 equal the metrics' own under ``GroundTruth.from_positions`` at that
    radius; then the folder, moved elsewhere with the dataset deleted, draws the same curves."""
    data, results = utm_run
    ds, truth = _truth(data)
    curves = pd.read_csv(results / "r" / "tables" / "tolerance.csv")
    assert set(curves["matcher"]) == {"single"} and len(curves.groupby(["ref_condition", "query_condition"])) == 2
    for (ref, query), rows in curves.groupby(["ref_condition", "query_condition"]):
        pred = pd.read_csv(results / "r" / "predictions" / "p" / "seqslam-sad" / f"{ref}__{query}.csv")
        pred = pred[pred["matcher"] == "single"].sort_values("query")
        best, confidence = pred["best_ref"].to_numpy(), pred["confidence"].to_numpy()
        own = GroundTruth.from_positions(truth[ref], truth[query], 25.0)
        assert len(rows) > 5 and rows["tolerance"].max() == 25.0
        for row in rows.itertuples():
            gt = GroundTruth.from_positions(truth[ref], truth[query], row.tolerance)
            assert row.n_queries_with_match == gt.has_match.sum()
            if gt.has_match.any():
                assert row.auc == pytest.approx(auc(pr_curve(best, confidence, gt)), abs=1e-12)
            assert row.r_at_1 == pytest.approx(gt.is_correct(best)[own.has_match].sum() / own.has_match.sum(), abs=1e-12)

    moved = _copy(utm_run, tmp_path)
    away = tmp_path / "away"
    data.rename(away)  # the dataset is gone from where run.json says it was (put back after)
    try:
        monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "no-cache"))
        generate([str(moved)], results=moved.parent, examples=0)
    finally:
        away.rename(data)
    pd.testing.assert_frame_equal(pd.read_csv(moved / "tables" / "tolerance.csv"), curves)
    assert "no tolerance curve" not in (moved / "report.md").read_text()


def test_a_folder_without_positions_gets_one_note(utm_run, tmp_path):
    moved = _copy(utm_run, tmp_path)
    shutil.rmtree(moved / "positions")
    assert read_positions(moved, "p", "queries") == (None, MISSING)
    generate([str(moved)], results=moved.parent, examples=0)
    md = (moved / "report.md").read_text()
    assert md.count(NOTE) == 1
    assert "figures/tolerance_p" not in md and not (moved / "figures" / "tolerance_p.png").exists()
    assert (moved / "tables" / "protocol.csv").is_file()  # the rest of the report is there


class _Runs:
    """Unpickling this runs ``os.mkdir(marker)``: a positions file that holds it must never be loaded as code."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.mkdir, (str(self.marker),)


@pytest.mark.parametrize("damage, why", [
    ("short", r"positions/p/queries\.npy holds 9 positions, but run\.json records 10 test frames"),
    ("3d", r"positions/p/queries\.npy holds a float64 array of shape \(10, 2, 1\), not \(N_test, D\) float64"),
    ("float32", r"positions/p/queries\.npy holds a float32 array of shape \(10, 2\), not \(N_test, D\) float64"),
    ("nan", r"positions/p/queries\.npy holds 1 NaN or infinite values"),
    ("pickle", r"positions/p/queries\.npy is not a plain \.npy array of numbers"),
    ("text", r"positions/p/queries\.npy is not a plain \.npy array of numbers"),
])
def test_a_damaged_positions_file_is_refused_with_a_note(utm_run, tmp_path, damage, why):
    moved = _copy(utm_run, tmp_path)
    path = positions_path(moved, "p", "queries")
    good = np.load(path)
    marker = tmp_path / "unpickled"
    if damage == "pickle":
        np.save(path, np.array([_Runs(marker)] * 10, dtype=object), allow_pickle=True)
    elif damage == "text":
        path.write_text("10,2\n")
    else:
        bad = {"short": good[1:], "3d": good[..., None], "float32": good.astype(np.float32),
               "nan": np.where(np.arange(20).reshape(10, 2) == 7, np.nan, good)}[damage]
        np.save(path, bad, allow_pickle=False)
    arr, reason = read_positions(moved, "p", "queries")
    assert arr is None and pd.Series([reason]).str.contains(why).all(), reason
    assert reason.endswith("rerun to write it again")
    if damage in ("pickle", "nan"):  # through the report: one note naming the file, the other pairs still drawn
        generate([str(moved)], results=moved.parent, examples=0)
        md = (moved / "report.md").read_text()
        assert md.count(f"no tolerance curve on p (run r): {reason}") == 1
        curves = pd.read_csv(moved / "tables" / "tolerance.csv")
        assert set(zip(curves["ref_condition"], curves["query_condition"])) == {("database", "queries_night")}
    assert not marker.exists()  # the pickle was never run


def test_write_positions_stores_a_route_as_one_column(tmp_path):
    path = write_positions(tmp_path, "d", "summer", np.arange(4))
    assert path == tmp_path / "positions" / "d" / "summer.npy"
    stored = np.load(path, allow_pickle=False)
    assert stored.dtype == np.float64 and stored.shape == (4, 1) and list(stored[:, 0]) == [0, 1, 2, 3]
    assert not list(path.parent.glob(".*tmp"))  # written atomically: no temporary file left


def test_an_interrupted_run_has_its_positions_and_its_resume_writes_what_it_lacks(tmp_path, monkeypatch):
    """Positions are written before a dataset's first cell is appended: a run stopped after one cell
    has them, and its resume writes one the folder lost (and leaves the others as they were)."""
    import signal

    import vprbench.engine.runner as runner_mod
    import vprbench.scoring.cell_scoring as cell_scoring
    from vprbench.engine.config import build_config

    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    data = utm_layout(tmp_path / "p", n_db=20, train=False, query_folders=("queries", "queries_night"))
    cfg = build_config(None, [], methods=["seqslam-sad"], datasets=[str(data)])
    real, calls = cell_scoring.evaluate_cell, []

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)
        return real(*a, **k)

    monkeypatch.setattr(cell_scoring, "evaluate_cell", flaky)
    with pytest.raises(KeyboardInterrupt):
        runner_mod.run(cfg, tmp_path / "out")
    (folder,) = (tmp_path / "out").iterdir()
    assert len(pd.read_csv(folder / "metrics.csv")["query_condition"].unique()) == 1  # one cell survived
    _, truth = _truth(data)
    assert np.array_equal(read_positions(folder, "p", "queries_night")[0], truth["queries_night"])
    positions_path(folder, "p", "database").unlink()
    kept = positions_path(folder, "p", "queries").stat().st_mtime_ns
    summary = runner_mod.run(cfg, tmp_path / "out")
    assert summary.path == folder and summary.resumed and len(calls) == 3
    assert np.array_equal(read_positions(folder, "p", "database")[0], truth["database"])
    assert positions_path(folder, "p", "queries").stat().st_mtime_ns == kept
