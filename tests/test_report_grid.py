"""The method × matcher grid (issue 26 item 3): ``tables/grid.csv``, the two grid tables and the
``grid_auc`` / ``grid_r_at_1`` heat maps, checked against ``metrics.csv`` computed here
independently, on real small runs (their ``predictions/`` feed the intervals)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

from vprbench.cli import main
from vprbench.plugins import method_registry as registry
from vprbench.report.cli import generate
from vprbench.report.intervals import bootstrap_for
from vprbench.store.run_reader import load_runs

TESTS = Path(__file__).resolve().parent
TOY = str(TESTS / "toy_learned.py")
MY_MATCHER = str(TESTS.parent / "examples" / "extending" / "my_matcher.py")
MATCHERS = "seqslam,single,delta,smooth"


def _run(root: Path, run_id: str, *extra: str) -> Path:
    saved = registry.snapshot()
    try:
        route = make_route(root / "route", conditions=("a", "b", "c"), n=40) if not (root / "route").exists() \
            else root / "route"
        assert main(["run", "--methods", "seqslam-sad,toy-learned", "--plugin", TOY, "--seeds", "0,1",
                     "--datasets", str(route), "--out", str(root / "out"), "--run-id", run_id,
                     "--set", "dataset.train_frames=20", "--set", "dataset.test_frames=20",
                     "--set", "dataset.tolerance=1", "--set", "matcher.ds=4", *extra]) == 0
    finally:
        registry.restore(saved)
    return root / "out" / run_id


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    """Two methods (one learned, seeds 0 and 1) × five matchers, one of them a plugin's."""
    root = tmp_path_factory.mktemp("grid")
    folder = _run(root, "g", "--matchers", MATCHERS + ",nn-distance", "--plugin", MY_MATCHER,
                  "--set", "delta.window=4", "--set", "smooth.window=4")
    _, tables, written = generate([str(folder)], results=root / "out", examples=0)
    return folder, tables, written


def _grid(folder: Path) -> pd.DataFrame:
    return pd.read_csv(folder / "tables" / "grid.csv", keep_default_na=False, na_values=[""])


def test_grid_cells_are_the_mean_of_the_metrics_rows(grid_run):
    folder, _, _ = grid_run
    grid = _grid(folder)
    metrics = pd.read_csv(folder / "metrics.csv")
    assert set(grid["matcher"]) == {"seqslam", "single", "delta", "smooth", "nn-distance"}  # the plugin's too
    assert set(grid["method"]) == {"seqslam-sad", "toy-learned"} and set(grid["measure"]) == {"auc", "r_at_1"}
    assert len(grid) == 2 * 5 * 2  # methods × matchers × measures
    for measure in ("auc", "r_at_1"):
        # balanced rows (every seed has every pair): the mean over pairs then seeds is the mean of the rows
        expected = metrics.groupby(["method", "matcher"])[measure].mean()
        got = grid[grid["measure"] == measure].set_index(["method", "matcher"])["mean"]
        assert got.sort_index().to_numpy() == pytest.approx(expected.sort_index().to_numpy(), abs=1e-12)
    toy = grid[(grid["method"] == "toy-learned")]
    assert (toy["n"] == 2).all() and (grid[grid["method"] == "seqslam-sad"]["n"] == 1).all()


def test_paired_difference_is_the_mean_of_per_row_differences(grid_run):
    folder, _, _ = grid_run
    grid = _grid(folder)
    metrics = pd.read_csv(folder / "metrics.csv", dtype={"seed": str}, keep_default_na=False, na_values=[""])
    on = ["method", "seed", "ref_condition", "query_condition"]
    ref = metrics[metrics["matcher"] == "seqslam"].set_index(on)
    for measure in ("auc", "r_at_1"):
        for (method, matcher), rows in metrics[metrics["matcher"] != "seqslam"].groupby(["method", "matcher"]):
            diffs = rows.set_index(on)[measure] - ref.loc[rows.set_index(on).index, measure]
            cell = grid[(grid["measure"] == measure) & (grid["method"] == method) & (grid["matcher"] == matcher)].iloc[0]
            assert cell["difference"] == pytest.approx(diffs.mean(), abs=1e-12), (measure, method, matcher)
            assert cell["against"] == "seqslam"
            assert cell["diff_low"] <= cell["difference"] <= cell["diff_high"]
            assert cell["verdict"] == ("within noise" if cell["diff_low"] <= 0 <= cell["diff_high"]
                                       else "better" if cell["diff_low"] > 0 else "worse")
    seqslam = grid[grid["matcher"] == "seqslam"]
    assert seqslam["difference"].isna().all() and (seqslam["against"].fillna("") == "").all()


def test_intervals_contain_the_mean_and_the_auc_one_is_the_method_tables(grid_run):
    folder, _, _ = grid_run
    grid = _grid(folder)
    assert (grid["ci_low"] <= grid["mean"]).all() and (grid["mean"] <= grid["ci_high"]).all()
    assert (grid["ci_high"] - grid["ci_low"] > 0).any()
    table1 = pd.read_csv(folder / "tables" / "table1_auc_delta.csv")  # the method table of one matcher
    ours = grid[(grid["measure"] == "auc") & (grid["matcher"] == "delta")].set_index("method")
    for r in table1.itertuples():
        assert (ours.at[r.method, "ci_low"], ours.at[r.method, "ci_high"]) == (r.ci_low, r.ci_high)


def test_paired_interval_pairs_the_seeds_of_one_method():
    """A matcher's difference with SeqSLAM resamples each replicate's own difference: where one
    matcher is SeqSLAM plus a constant per replicate, every draw of the difference is that mean."""
    from vprbench.report.intervals import matcher_difference

    class Boot:
        def __init__(self, draws):
            self.draws, self.replicates = draws, {("d", "m"): [("r", "0"), ("r", "1"), ("r", "2")]}

        def replicate_draws(self, dataset, method, measure="auc"):
            return self.draws

        from vprbench.report.intervals import Bootstrap
        _resample_replicates = Bootstrap._resample_replicates

    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 0.8, (3, 1000))  # replicates differ a lot, queries too
    shift = np.array([[0.1], [0.1], [0.1]])

    class RS:
        derived = {("bootstrap", "seqslam"): Boot(base), ("bootstrap", "delta"): Boot(base + shift)}

    diff = matcher_difference(RS(), "d", "m", "delta", "seqslam", 0.1)
    assert diff.low == pytest.approx(0.1) and diff.high == pytest.approx(0.1) and diff.replicates == 3


def test_grid_comes_first_with_its_heat_maps(grid_run):
    """The protocol card, then the grid and its heat maps, then Table 1 (issue 26 item 6)."""
    folder, tables, written = grid_run
    assert [t.name for t in tables[:3]] == ["protocol", "grid", "grid_r_at_1"]
    for name in ("grid_auc", "grid_r_at_1"):
        assert folder / "figures" / f"{name}.png" in written and (folder / "figures" / f"{name}.png").stat().st_size > 0
    page = (folder / "report.html").read_text()
    assert 'id="grid_auc"' in page and 'id="grid_r_at_1"' in page
    assert page.index('<h2>Protocol</h2>') < page.index('id="grid"') < page.index('id="grid_auc"') < page.index('id="table1_auc_seqslam"')
    assert "<th>nn-distance</th>" in page  # the plugin matcher is a column
    md = (folder / "report.md").read_text()
    assert md.index("Method × matcher grid — mean AUC") < md.index("![Method × matcher grid — mean AUC]") \
        < md.index("Mean AUC over condition pairs — ")
    grid = next(t for t in tables if t.name == "grid")
    assert list(grid.display.columns) == ["seqslam", "single", "delta", "smooth", "nn-distance"]
    cell = grid.display.iloc[0]["delta"]
    first = grid.data[(grid.data["measure"] == "auc") & (grid.data["matcher"] == "delta")]["mean"].iloc[0]
    assert cell.startswith(f"{first:.3f} [")
    assert "; Δ " in cell and "Δ" not in grid.display.iloc[0]["seqslam"]
    assert " (n=2) [" in grid.display.loc["toy-learned", "seqslam"] and "(n=" not in cell  # seeds counted


def test_a_run_with_the_default_matchers_gets_a_two_column_grid(tmp_path):
    folder = _run(tmp_path, "d")
    _, tables, _ = generate([str(folder)], results=tmp_path / "out", examples=0, formats=("csv",), figures=False)
    grid = next(t for t in tables if t.name == "grid")
    assert list(grid.display.columns) == ["seqslam", "single"]
    assert set(_grid(folder)["matcher"]) == {"seqslam", "single"}


def test_several_datasets_get_their_own_rows_and_best_per_dataset(tmp_path):
    a = _run(tmp_path / "one", "a")
    saved = registry.snapshot()
    try:
        route = make_route(tmp_path / "other", conditions=("x", "y"), n=40, seed=3)
        assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(tmp_path / "one" / "out"),
                     "--run-id", "b", "--set", "dataset.train_frames=20", "--set", "dataset.test_frames=20",
                     "--set", "dataset.tolerance=1", "--set", "matcher.ds=4"]) == 0
    finally:
        registry.restore(saved)
    rs = load_runs([str(a), str(tmp_path / "one" / "out" / "b")], tmp_path / "one" / "out")
    from vprbench.report.tables.grid import grid_table

    table = grid_table(rs, "auc")
    assert [s.split(": ")[0] for s in table.display.index] == ["route", "route", "other"]
    assert table.best.loc["other: seqslam-sad"].sum() == 0  # one method on that dataset: nothing to beat
    assert bootstrap_for(rs, "seqslam").replicates[("other", "seqslam-sad")] == [("b", "")]


def test_recall_bootstrap_with_unit_weights_is_the_stored_r_at_1(grid_run):
    """Every cell of every matcher: R@1 under counts of 1 from its predictions/ rows is metrics.csv's."""
    from vprbench.scoring.metrics import bootstrap_recall_at_1
    from vprbench.store.consistency import outcome_of
    from vprbench.store.run_format import predictions_path

    folder, _, _ = grid_run
    metrics = pd.read_csv(folder / "metrics.csv", dtype={"seed": str}).fillna({"seed": ""})
    for r in metrics.itertuples():
        outcome = outcome_of(predictions_path(folder, r.dataset, r.method, r.ref_condition, r.query_condition, r.seed),
                             r.matcher)
        for over in ("matchable", "all"):
            got = bootstrap_recall_at_1(outcome, np.ones((2, len(outcome.best_ref))), over)
            hits, has = outcome.correct & outcome.has_match, outcome.has_match
            assert got.tolist() == [hits.sum() / (has.sum() if over == "matchable" else len(has))] * 2
        stored = bootstrap_recall_at_1(outcome, np.ones((1, len(outcome.best_ref))))  # the run's default: matchable
        assert stored[0] == pytest.approx(r.r_at_1, abs=1e-12), (r.method, r.matcher)
    with pytest.raises(ValueError, match="recall over 'some'"):
        bootstrap_recall_at_1(outcome, np.ones((1, len(outcome.best_ref))), "some")
