"""vprbench report: reading run folders, tables, the paper's Table 1, Markdown/LaTeX/CSV.

All run folders here come from ``tests/report_fixtures.py`` (made-up values).
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from report_fixtures import FakeMethod, write_fake_run
from vprbench.errors import VprbenchError
from vprbench.store.run_reader import RunFolderError, load_run, load_runs, merge_runs, newest_run
from vprbench.report.paper import load_paper
from vprbench.report.render import to_latex, to_markdown, write_table
from vprbench.report.tables import all_tables, cost_table, mean_auc_table, pair_auc_table

PAPER_DATASETS = {"gtav": ["sunny", "rainy", "foggy"],
                  "nordland": ["spring", "summer", "fall", "winter"],
                  "synthetic-seasons": ["spring", "summer", "fall", "winter"]}


@pytest.fixture
def run(tmp_path):
    return write_fake_run(tmp_path)


def _cell(table, method_label, column):
    return table.display.at[method_label, column]


# ------------------------------------------------------------------------------ loading
def test_missing_folder_names_the_path(tmp_path):
    with pytest.raises(RunFolderError, match="does not exist"):
        load_run(tmp_path / "nope")
    assert issubclass(RunFolderError, VprbenchError)


@pytest.mark.parametrize("name", ["run.json", "metrics.csv", "methods.csv"])
def test_incomplete_folder_names_the_missing_file(run, name):
    (run / name).unlink()
    with pytest.raises(RunFolderError, match=name.replace(".", r"\.")):
        load_run(run)


def test_missing_column_is_named(run):
    frame = pd.read_csv(run / "metrics.csv").drop(columns=["auc"])
    frame.to_csv(run / "metrics.csv", index=False)
    with pytest.raises(RunFolderError, match="auc"):
        load_run(run)


def test_partial_run_needs_allow_partial(tmp_path):
    path = write_fake_run(tmp_path, status="partial")
    with pytest.raises(RunFolderError, match="--allow-partial"):
        load_run(path)
    assert load_run(path, allow_partial=True).record["status"] == "partial"


def test_bad_status_is_rejected(run):
    frame = pd.read_csv(run / "methods.csv")
    frame.loc[0, "status"] = "weird"
    frame.to_csv(run / "methods.csv", index=False)
    with pytest.raises(RunFolderError, match="weird"):
        load_run(run)


def test_newest_run_by_created(tmp_path):
    old = write_fake_run(tmp_path, "zzz-old")
    new = write_fake_run(tmp_path, "aaa-new")
    for path, created in ((old, "2026-01-01T00:00:00+00:00"), (new, "2026-06-01T00:00:00+00:00")):
        record = json.loads((path / "run.json").read_text())
        record["created"] = created
        (path / "run.json").write_text(json.dumps(record))
    assert newest_run(tmp_path) == new
    assert load_runs([], tmp_path).run_ids == ["aaa-new"]


def test_run_given_twice_or_unknown(tmp_path):
    write_fake_run(tmp_path, "a")
    with pytest.raises(RunFolderError, match="twice"):
        load_runs(["a", str(tmp_path / "a")], tmp_path)
    with pytest.raises(RunFolderError, match="'b' not found"):
        load_runs(["b"], tmp_path)
    with pytest.raises(RunFolderError, match="no run folder"):
        load_runs([], tmp_path / "a" / "pr")


# ------------------------------------------------------------------------------ tables
def test_mean_auc_is_the_mean_over_pairs(run):
    rs = load_runs([str(run)], run.parent)
    table = mean_auc_table(rs, "seqslam")
    metrics = pd.read_csv(run / "metrics.csv")
    expected = metrics[metrics["matcher"] == "seqslam"].groupby(["dataset", "method"])["auc"].mean()
    for (dataset, method), value in expected.items():
        label = rs.labels[method]
        assert _cell(table, label, dataset) == f"{value:.3f}"
    # the best value per dataset (and only it) is bold
    for dataset in expected.index.get_level_values(0).unique():
        best_method = expected[dataset].idxmax()
        assert table.best[dataset].sum() == 1
        assert table.best.at[rs.labels[best_method], dataset]
    assert list(table.display.index) == ["mdfl", "seqslam-sad", "bigan",  # vgg16 was skipped: not a row
                                         "effnet-lite0 (ImageNet)"]


def test_skipped_and_failed_methods_are_not_rows_of_the_tables(tmp_path):
    """Tables show what ran; the skipped and failed methods and their reasons are said once, at the
    end of the report (tests/test_report_protocol.py counts them there)."""
    methods = (FakeMethod("seqslam-sad"), FakeMethod("mdfl", learned=True),
               FakeMethod("vgg16", status="skipped", reason="weights missing: see README"),
               FakeMethod("bigan", status="failed", reason="RuntimeError: NaN descriptors"))
    run = write_fake_run(tmp_path, methods=methods)
    rs = load_runs([str(run)], tmp_path)
    for table in all_tables(rs):
        text = to_markdown(table)
        assert "weights missing: see README" not in text and "NaN descriptors" not in text, table.name
    table = mean_auc_table(rs)
    assert list(table.display.index) == ["seqslam-sad", "mdfl"]
    from vprbench.report.tables.not_run import not_run_lines

    assert not_run_lines(rs) == ["vgg16 — skipped: weights missing: see README",
                                 "bigan — failed: RuntimeError: NaN descriptors"]


def test_pair_table_uses_pair_labels(run):
    rs = load_runs([str(run)], run.parent)
    table = pair_auc_table(rs, "synthetic-seasons", "seqslam")
    assert list(table.display.columns) == ["spr-sum", "spr-fal", "spr-win", "sum-fal",
                                           "sum-win", "fal-win"]
    metrics = pd.read_csv(run / "metrics.csv")
    row = metrics[(metrics["method"] == "mdfl") & (metrics["pair"] == "sum-win")
                  & (metrics["matcher"] == "seqslam") & (metrics["dataset"] == "synthetic-seasons")]
    assert _cell(table, "mdfl", "sum-win") == f"{row['auc'].item():.3f}"
    assert any("spr-sum = spring → summer" in n for n in table.notes)


def test_merged_runs_show_mean_std_n(tmp_path):
    a = write_fake_run(tmp_path, "seed0", seed=0)
    b = write_fake_run(tmp_path, "seed1", seed=1)
    rs = load_runs(["seed0", "seed1"], tmp_path)
    table = mean_auc_table(rs)
    values = []
    for path in (a, b):
        m = pd.read_csv(path / "metrics.csv")
        values.append(m[(m["matcher"] == "seqslam") & (m["method"] == "mdfl")
                        & (m["dataset"] == "gtav")]["auc"].mean())
    expected = f"{np.mean(values):.3f} ± {np.std(values, ddof=1):.3f} (n=2)"
    assert _cell(table, "mdfl", "gtav") == expected
    assert any("mdfl" in n and "--separate-runs" in n for n in rs.notes)
    separate = mean_auc_table(load_runs(["seed0", "seed1"], tmp_path, separate=True))
    assert "mdfl [seed0]" in separate.display.index and "mdfl [seed1]" in separate.display.index
    assert _cell(separate, "mdfl [seed0]", "gtav") == f"{values[0]:.3f}"


def test_merge_rejects_duplicate_run_ids(tmp_path):
    run = load_run(write_fake_run(tmp_path, "x"))
    with pytest.raises(RunFolderError, match="run_id"):
        merge_runs([run, run])


def test_cost_table_units_and_values(run):
    rs = load_runs([str(run)], run.parent)
    table = cost_table(rs)
    assert list(table.display.columns) == ["ms / image", "match ms / query", "bytes / descriptor", "dim × dtype",
                                           "fit (s)", "timed on"]
    methods = pd.read_csv(run / "methods.csv").set_index(["dataset", "method"])
    ms = methods.at[("gtav", "mdfl"), "ms_per_image"]
    assert table.display.at["mdfl — gtav", "ms / image"] == f"{ms:.3g}"
    assert "vgg16 — gtav" not in table.display.index  # skipped: listed once at the report's end
    assert table.display.at["mdfl — gtav", "match ms / query"] == "n/a"  # fake run: written without it


# ------------------------------------------------------------------------------ paper
def test_paper_csv_is_table1_of_the_paper():
    paper = load_paper()
    expected = {("gtav", "mdfl"): 0.790, ("gtav", "seqslam-sad"): 0.518, ("gtav", "vgg16"): 0.715,
                ("gtav", "bigan"): 0.627, ("nordland", "mdfl"): 0.912,
                ("nordland", "seqslam-sad"): 0.876, ("nordland", "vgg16"): 0.804,
                ("nordland", "bigan"): 0.345}
    assert len(paper.rows) == len(expected)
    for (dataset, method), value in expected.items():
        assert paper.value(dataset, method) == pytest.approx(value)
        assert "Table 1" in paper.source(dataset, method)
    assert set(paper.rows["paper_method"]) == {"Caps", "SeqSLAM", "VGG16", "BiGAN"}


def test_paper_columns_only_for_published_datasets(tmp_path):
    run = write_fake_run(tmp_path, datasets=PAPER_DATASETS)
    rs = load_runs([str(run)], tmp_path)
    paper = load_paper()
    table = mean_auc_table(rs, "seqslam", paper)
    assert "gtav paper" in table.display.columns and "nordland Δ" in table.display.columns
    assert not any(str(c).startswith("synthetic-seasons ") for c in table.display.columns)
    assert any(n.startswith("synthetic-seasons: no paper column") for n in table.notes)
    ours = float(_cell(table, "mdfl", "nordland"))
    assert _cell(table, "mdfl", "nordland paper") == "0.912"
    assert float(_cell(table, "mdfl", "nordland Δ")) == pytest.approx(ours - 0.912, abs=2e-3)
    # a method the paper did not run is never given a paper value
    assert _cell(table, "effnet-lite0 (ImageNet)", "gtav paper") == "not in paper"
    # skipped here, published there: not a row (tables show what ran; the end of the report says why)
    assert "vgg16" not in table.display.index
    # the paper column is not a candidate for bold
    assert not table.best["gtav paper"].any()
    data = table.data.set_index(["dataset", "method"])
    assert np.isnan(data.at[("synthetic-seasons", "mdfl"), "paper_auc"])
    assert data.at[("gtav", "bigan"), "paper_auc"] == pytest.approx(0.627)
    # single-image matching: the paper has no values, so no columns, and a note says so
    single = mean_auc_table(rs, "single", paper)
    assert list(single.display.columns) == list(PAPER_DATASETS)
    assert any("no paper values" in n for n in single.notes)


def test_paper_mapping_by_name_only(tmp_path):
    """A dataset merely resembling the paper's (e.g. nordland-dev) gets no paper values."""
    run = write_fake_run(tmp_path, datasets={"nordland-dev": ["summer", "winter"]})
    table = mean_auc_table(load_runs([str(run)], tmp_path), "seqslam", load_paper())
    assert list(table.display.columns) == ["nordland-dev"]


# ------------------------------------------------------------------------------ render
def test_markdown_layout(run):
    rs = load_runs([str(run)], run.parent)
    table = mean_auc_table(rs)
    lines = to_markdown(table).splitlines()
    assert lines[0].startswith("### Mean AUC")
    assert lines[2] == "| method | synthetic-seasons | gtav |"
    assert lines[3] == "|:---|---:|---:|"
    rows = lines[4:4 + len(table.display)]
    assert all(r.count("|") == 4 for r in rows)
    assert sum(r.count("**") for r in rows) == 2 * 2  # one bold cell per dataset


def test_latex_is_booktabs_with_bold_best(run):
    rs = load_runs([str(run)], run.parent)
    table = mean_auc_table(rs, "seqslam", load_paper())
    tex = to_latex(table)
    for rule in (r"\toprule", r"\midrule", r"\bottomrule", r"\begin{tabular}{lrrrr}"):
        assert rule in tex
    assert tex.count(r"\textbf{") == 2
    body = tex[tex.index(r"\begin{tabular}"):]
    assert "Δ" not in body and "±" not in body and r"$\Delta$" in body
    assert "synthetic-seasons" in tex


def test_write_table_csv_round_trips_numbers(run, tmp_path):
    rs = load_runs([str(run)], run.parent)
    table = mean_auc_table(rs)
    paths = write_table(table, tmp_path / "out")
    assert sorted(p.suffix for p in paths) == [".csv", ".md", ".tex"]
    back = pd.read_csv(tmp_path / "out" / "tables" / "table1_auc_seqslam.csv")
    assert list(back.columns[:5]) == ["dataset", "method", "method_label", "matcher", "measure"]
    ok = back[back["status"] == "ok"].set_index(["dataset", "method"])
    assert ok.at[("gtav", "mdfl"), "mean"] == pytest.approx(
        table.data.set_index(["dataset", "method"]).at[("gtav", "mdfl"), "mean"])


def test_run_where_every_method_was_skipped(tmp_path):
    """No cell was scored, so the runner wrote no metrics.csv: still a report, with reasons."""
    run = write_fake_run(tmp_path, methods=(FakeMethod("vgg16", status="skipped", reason="no weights"),))
    (run / "metrics.csv").unlink()
    rs = load_runs([str(run)], tmp_path)
    assert mean_auc_table(rs).display.empty
    from vprbench.report.tables.not_run import not_run_lines

    assert not_run_lines(rs) == ["vgg16 — skipped: no weights"]


def test_names_are_made_file_safe_like_the_runner(tmp_path):
    run = write_fake_run(tmp_path, datasets={"my data/x": ["a b", "c"]},
                         methods=(FakeMethod("seqslam-sad"),))
    rs = load_runs([str(run)], tmp_path)
    assert rs.run(rs.run_ids[0]).pr_path("my data/x", "seqslam-sad", "a b", "c", "seqslam").is_file()
    assert pair_auc_table(rs, "my data/x").name == "auc_pairs_my_data_x_seqslam"


def test_method_absent_from_a_dataset_reads_not_run(tmp_path):
    write_fake_run(tmp_path, "a", datasets={"gtav": ["sunny", "rainy"]},
                   methods=(FakeMethod("seqslam-sad"),))
    write_fake_run(tmp_path, "b", datasets={"nordland": ["summer", "winter"]},
                   methods=(FakeMethod("seqslam-sad"), FakeMethod("mdfl")))
    table = mean_auc_table(load_runs(["a", "b"], tmp_path))
    assert table.display.at["mdfl", "gtav"] == "not run"
    assert table.display.at["mdfl", "nordland"] != "not run"


def test_merging_runs_on_different_data_is_flagged(tmp_path):
    write_fake_run(tmp_path, "a")
    b = write_fake_run(tmp_path, "b")
    assert not any(n.startswith("dataset ") for n in load_runs(["a", "b"], tmp_path).notes)
    record = json.loads((b / "run.json").read_text())
    record["datasets"]["gtav"]["fingerprint"] = "f" * 12
    (b / "run.json").write_text(json.dumps(record))
    notes = load_runs(["a", "b"], tmp_path).notes
    assert any(n.startswith("dataset gtav: the merged runs used different data") for n in notes)
    assert not any(n.startswith("dataset synthetic-seasons") for n in notes)


def test_merging_runs_of_different_datasets_adds_no_run_counts(tmp_path):
    write_fake_run(tmp_path, "a", datasets={"gtav": ["sunny", "rainy", "foggy"]})
    write_fake_run(tmp_path, "b", datasets={"nordland": ["spring", "summer", "fall", "winter"]}, seed=1)
    table = mean_auc_table(load_runs(["a", "b"], tmp_path))
    cells = [str(v) for v in table.display.to_numpy().ravel() if str(v)]
    assert cells and not any("(n=" in c for c in cells)
