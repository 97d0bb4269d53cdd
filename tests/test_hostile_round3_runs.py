"""Issue 24, items 5 and 13 (and their families): run folders edited or damaged after the run.

One real run (seqslam-sad on a small route) is made once; each test edits a copy of it the way the
issue describes and asserts the one-line refusal (file, row, column, fix), the note, or the warning
that names a damaged sibling while the other runs are reported or resumed.
"""
import json
import shutil

import pandas as pd
import pytest
from test_runner import make_route

from vprbench.cli import main


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    root = tmp_path_factory.mktemp("made")
    route = make_route(root / "route", n=20)
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(root / "results"),
                 "--run-id", "a", "--set", "matcher.ds=4"]) == 0
    return route, root / "results" / "a"


@pytest.fixture
def results(made, tmp_path):
    """A copy of the made run as ``<tmp>/results/a``."""
    shutil.copytree(made[1], tmp_path / "results" / "a")
    return tmp_path / "results"


def edit_csv(path, row, column, value):
    rows = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows.loc[row, column] = value
    rows.to_csv(path, index=False)


def report(results, *runs):
    return main(["report", *runs, "--results", str(results), "--no-figures", "--examples", "0"])


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# ------------------------------------------------------------ 5. metrics outside their range
@pytest.mark.parametrize("column, value, why", [
    ("r_at_1", "7", "outside [0, 1]"),
    ("r_at_100p", "-0.1", "outside [0, 1]"),
    ("extended_precision", "inf", "outside [0, 1]"),
    ("n_queries", "-3", "not a whole number of 0 or more"),
    ("n_unscored", "2.5", "not a whole number of 0 or more"),
    ("n_queries_with_match", "21", "more than the row's n_queries"),
])
def test_a_metric_outside_its_range_is_refused_naming_file_row_and_column(results, capsys, column, value, why):
    edit_csv(results / "a" / "metrics.csv", 1, column, value)
    assert report(results, "a") == 2
    err = one_line(capsys)
    assert f"metrics.csv: row 3, column {column} holds {value!r}, {why}" in err
    assert "rerun the run into a new folder" in err


def test_an_auc_of_5_without_predictions_is_refused(results, capsys):
    edit_csv(results / "a" / "metrics.csv", 0, "auc", "5")
    shutil.rmtree(results / "a" / "predictions")
    assert report(results, "a") == 2
    assert "metrics.csv: row 2, column auc holds '5', outside [0, 1]" in one_line(capsys)


def test_a_value_in_an_n_a_row_or_an_unknown_status_is_refused(results, capsys):
    metrics = results / "a" / "metrics.csv"
    edit_csv(metrics, 0, "status", "n/a")  # its values stay: they would be scored as if ok
    assert report(results, "a") == 2
    assert "row 2, column auc holds '0.8', but the row's status is n/a" in one_line(capsys)
    edit_csv(metrics, 0, "status", "great")
    assert report(results, "a") == 2
    assert "row 2, column status holds 'great', not one of ok, n/a" in one_line(capsys)


@pytest.mark.parametrize("column, value", [("ms_per_image", "-1"), ("fit_seconds", "inf"),
                                           ("descriptor_dim", "12.5"), ("bytes_per_descriptor", "-8")])
def test_a_methods_csv_value_outside_its_range_is_refused(results, capsys, column, value):
    edit_csv(results / "a" / "methods.csv", 0, column, value)
    assert report(results, "a") == 2
    assert f"methods.csv: row 2, column {column} holds {value!r}" in one_line(capsys)


def test_missing_predictions_are_said_in_the_terminal_report_and_table(results, capsys):
    shutil.rmtree(results / "a" / "predictions")
    assert report(results, "a") == 0
    printed = capsys.readouterr().out
    said = "6 scored row(s) have no per-query file under predictions/"
    assert f"note: run a: {said}" in printed and "AUC was not checked" in printed
    assert said in (results / "a" / "report.md").read_text()
    table = (results / "a" / "tables" / "table1_auc_seqslam.md").read_text()
    assert "Interval unavailable for seqslam-sad on route" in table and "dawn__dusk.csv is missing" in table
    assert "[0." not in table  # no interval shown


@pytest.mark.parametrize("edit, said", [
    (lambda p: edit_csv(p, 3, "correct", "2"), "row 5, column correct holds '2', not a whole number from 0 to 1"),
    (lambda p: edit_csv(p, 0, "confidence", "high"), "row 2, column confidence holds 'high', not a number"),
    (lambda p: p.write_bytes(b"matcher,query\n\xff\xfe,1\n"), "cannot read"),
    (lambda p: p.write_text("matcher,query,best_ref\nseqslam,0,1\n"), "lacks column(s) confidence, correct, has_match"),
])
def test_a_damaged_predictions_file_is_one_line_naming_it(results, capsys, edit, said):
    path = results / "a" / "predictions" / "route" / "seqslam-sad" / "dawn__dusk.csv"
    edit(path)
    assert report(results, "a") == 2
    err = one_line(capsys)
    assert str(path) in err and said in err


# ------------------------------------------------------------------- 13. damaged run.json
@pytest.mark.parametrize("content, said", [
    (b'{"run_id": "a", "status": "compl\xe9te"}', "is not UTF-8 text (byte 32"),
    (b"[" * 100000 + b"]" * 100000, "nests objects or lists deeper than 32 levels"),
    (b'{"a": ' + b"[" * 40 + b"]" * 40 + b"}", "nests objects or lists deeper than 32 levels"),
    (b"[1, 2]", "holds a list, not an object"),
    (b'{"status": "complete", "datasets": ["route"]}', "datasets is a list, not an object"),
    (b'{"status": "complete", "datasets": {"route": {"pairs": [["dawn", 3]]}}}',
     "datasets.route.pairs[0][1] is an integer, not a string"),
    (b'{"status": "complete", "created": 2026}', "created is an integer, not a string"),
    (b'{"status": "complete", "timings": {"stages": {"run": {"frames": "slow"}}}}',
     "timings.stages.run.frames is a string, not a number"),
    (b'{"status": "complete", "run_id": "../elsewhere"}', "run_id '../elsewhere' is not a folder name"),
    (b'{"status": "complete", "datasets": {"route": {"frames": 5}}}', "datasets.route.frames is an integer, not an object"),
    (b'{"status": "complete", "datasets": {"route": {"frames": {"dawn": "many"}}}}',
     "datasets.route.frames.dawn is a string, not an integer"),
    (b'{"status": "complete", "datasets": {"route": {"split": {"test_frames": "all"}}}}',
     "datasets.route.split.test_frames is a string, not an integer"),
    (b'{"status": "complete", "protocol": []}', "protocol is a list, not an object"),
    (b'{"status": "complete", "protocol": {"route": "aligned"}}', "protocol.route is a string, not an object"),
])
def test_a_damaged_run_json_is_one_line_naming_it(results, capsys, content, said):
    (results / "a" / "run.json").write_bytes(content)
    assert report(results, "a") == 2
    err = one_line(capsys)
    assert str(results / "a" / "run.json") in err and said in err


def damage_siblings(results):
    """``b``: a newer copy of ``a``; ``c`` and ``d``: copies whose run.json is not UTF-8 (and says it
    is newer) or a JSON list."""
    shutil.copytree(results / "a", results / "b")
    record = json.loads((results / "b" / "run.json").read_text())
    record.update(run_id="b", created="2099-01-01T00:00:00+00:00")
    (results / "b" / "run.json").write_text(json.dumps(record))
    for name, content in (("c", b'{"created": "2100-01-01\xff"}'), ("d", b"[1]")):
        shutil.copytree(results / "a", results / name)
        (results / name / "run.json").write_bytes(content)


def test_damaged_siblings_do_not_stop_the_report_of_the_newest_good_run(results, capsys):
    damage_siblings(results)
    assert report(results) == 0
    captured = capsys.readouterr()
    warnings = [line for line in captured.out.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 2
    assert f"skipped the run folder {results / 'c'}" in warnings[0] and "not UTF-8" in warnings[0]
    assert f"skipped the run folder {results / 'd'}" in warnings[1] and "holds a list" in warnings[1]
    assert (results / "b" / "report.md").is_file() and not (results / "a" / "report.md").exists()
    assert report(results, "c") == 2  # named explicitly: the error itself
    assert "c/run.json is not UTF-8 text" in one_line(capsys)


def test_only_damaged_run_folders_is_one_line(results, capsys):
    shutil.rmtree(results / "a")
    (results / "x").mkdir()
    (results / "x" / "run.json").write_bytes(b"\xff")
    assert report(results) == 2
    assert "no run folder (with a readable run.json) under" in one_line(capsys)


def test_damaged_siblings_do_not_stop_a_run_into_the_same_folder(made, results, capsys):
    route, _ = made
    damage_siblings(results)
    partial = results / "p"  # a partial run of the same configuration, whose metrics.csv was damaged
    shutil.copytree(results / "a", partial)
    record = json.loads((partial / "run.json").read_text())
    record.update(run_id="p", status="partial")
    (partial / "run.json").write_text(json.dumps(record))
    (partial / "metrics.csv").write_text("dataset,method\nroute\n")
    capsys.readouterr()
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(results),
                 "--set", "matcher.ds=4"]) == 0
    printed = capsys.readouterr().out
    for name, said in (("p", "metrics.csv lacks column(s)"), ("c", "not UTF-8"), ("d", "holds a list")):
        line = next(x for x in printed.splitlines() if x.startswith(f"warning: skipped the run folder {results / name}"))
        assert said in line
    new = [p for p in results.iterdir() if p.name not in ("a", "b", "c", "d", "p")]
    assert len(new) == 1 and (new[0] / "metrics.csv").is_file()
    assert (partial / "metrics.csv").read_text() == "dataset,method\nroute\n"  # left as it was
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(results),
                 "--run-id", "d", "--set", "matcher.ds=4"]) == 2  # named explicitly: refused in one line
    assert "d/run.json holds a list, not an object" in one_line(capsys)


# ------------------------------------- the same family: PR curves, training logs, diagnostics
def test_a_damaged_pr_curve_is_one_line_naming_it(results, capsys):
    path = results / "a" / "pr" / "route" / "seqslam-sad" / "dawn__dusk__seqslam.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join([*lines[:2], "0.5,1.7,0.3", *lines[3:]]) + "\n")
    assert main(["report", "a", "--results", str(results), "--examples", "0", "--figure-format", "png"]) == 2
    err = one_line(capsys)
    assert str(path) in err and "row 3, column precision holds 1.7, outside [0, 1]" in err
    path.write_bytes(b"\xff\xfe")
    assert main(["report", "a", "--results", str(results), "--examples", "0", "--figure-format", "png"]) == 2
    assert f"cannot read {path} (UnicodeDecodeError" in one_line(capsys)


@pytest.mark.parametrize("what, content, said", [
    ("log", b"epoch,loss_total\n1,0.5\n2,lots\n", "row 3, column loss_total holds 'lots', not a number"),
    ("log", b"epoch,loss_total\n", "holds no epoch"),
    ("diagnostics", b"[1]", "holds a list, not an object"),
    ("diagnostics", b'{"validation": [0.5]}', "validation is a list, not an object"),
])
def test_a_damaged_training_log_or_diagnostics_file_is_one_line_naming_it(tmp_path, capsys, what, content, said):
    from report_fixtures import write_fake_run

    run = write_fake_run(tmp_path / "results", "fake")
    path = run / "training" / "gtav" / ("mdfl.csv" if what == "log" else "mdfl.json")
    path.write_bytes(content)
    assert report(tmp_path / "results", "fake") == 2
    err = one_line(capsys)
    assert str(path) in err and said in err
