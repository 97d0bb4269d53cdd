"""Issue 17, items 6–15: no silent wrong numbers, no lost files.

Each test builds the small dataset, plugin or run folder the issue describes and asserts the
behaviour that the code before the fix lacked (a refusal before work, a note, a failed method, a
refused report).
"""
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

from vprbench import Method, register_method
from vprbench.cli import main


@pytest.fixture
def temp_methods(registries):
    return lambda name, cls: register_method(name)(cls)


def run(route, out, *extra, methods="seqslam-sad", run_id="r"):
    return main(["run", "--methods", methods, "--datasets", str(route), "--out", str(out), "--run-id", run_id,
                 "--set", "matcher.ds=4", *extra])


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# --------------------------------------------------------------- 6. one file name, two pairs
@pytest.mark.parametrize("conditions", [("n 1", "n_1", "z"), ("a", "a__b", "b__c", "c")])
def test_conditions_whose_files_would_collide_are_refused_before_work(tmp_path, capsys, conditions):
    route = make_route(tmp_path / "route", conditions=conditions, n=16)
    out = tmp_path / "results"
    assert run(route, out) == 2
    err = one_line(capsys)
    assert "would write one file" in err and "rename" in err
    assert not (out / "r").exists()  # refused before any work


# ------------------------------------------------------------------- 7. a dataset named ..
@pytest.mark.parametrize("how", ["name", "path"])
def test_a_dataset_named_dotdot_is_refused(tmp_path, capsys, how):
    route = make_route(tmp_path / "route", n=16)
    (route / "a").mkdir()
    spec = str(route / "a" / "..") if how == "path" else str(route)
    extra = ["--set", "dataset.name=.."] if how == "name" else []
    out = tmp_path / "results"
    assert main(["run", "--methods", "seqslam-sad", "--datasets", spec, "--out", str(out), "--run-id", "r",
                 "--set", "matcher.ds=4", *extra]) == 2
    assert "dataset name '..'" in one_line(capsys)
    assert not out.exists() or not any(out.rglob("*.csv"))


def test_names_that_are_safe_file_names_stay_accepted():
    """The rule refuses what could escape or collide, not names of other scripts or with spaces
    (their file-name form is safe): a guard for the rule itself."""
    from vprbench.store.path_names import cache_component, check_run_id, name_component

    for name in ("été", "夏", "day left", "GardensPoint", "a.b-c_d"):
        assert name_component(name, "condition", "rename it")
        assert cache_component(name) == name or " " in name
    assert check_run_id("2026-ablation_1.b") == "2026-ablation_1.b"


# ---------------------------------------------------- 8. a condition dropped without a word
def test_a_condition_folder_of_unread_images_is_refused_and_an_empty_one_is_named(tmp_path, capsys):
    route = make_route(tmp_path / "route", n=16)
    (route / "rainy").mkdir()
    for i in range(16):
        (route / "rainy" / f"{i:04d}.gif").write_bytes(b"GIF89a")
    assert run(route, tmp_path / "results") == 2
    err = one_line(capsys)
    assert "rainy" in err and ".gif" in err
    shutil.rmtree(route / "rainy")
    (route / "snowy").mkdir()  # empty: left out, with a line in the run log saying so
    assert run(route, tmp_path / "results") == 0
    log = (tmp_path / "results" / "r" / "run.log").read_text()
    assert "snowy" in log and "empty" in log


# ----------------------------------------------------------------------- 9. truncated JPEG
def test_a_truncated_jpeg_fails_the_method_naming_the_file(tmp_path):
    route = tmp_path / "route"
    make_route(route, n=16)
    for c in ("dawn", "noon", "dusk"):  # the same frames as JPEG
        for png in sorted((route / c).glob("*.png")):
            cv2.imwrite(str(png.with_suffix(".jpg")), cv2.imread(str(png)))
            png.unlink()
    bad = route / "noon" / "0007.jpg"
    data = bad.read_bytes()
    scan = data.rindex(b"\xff\xda")  # start of the image data: cut it in half, headers intact
    bad.write_bytes(data[: scan + (len(data) - scan) // 2])
    assert cv2.imread(str(bad)) is not None  # OpenCV decodes it, greying the rest: the trap
    assert run(route, tmp_path / "results") == 1
    methods = pd.read_csv(tmp_path / "results" / "r" / "methods.csv")
    assert methods["status"].tolist() == ["failed"]
    assert "0007.jpg" in methods["reason"][0] and "damaged" in methods["reason"][0]


# -------------------------------------------------------- 10. a plugin that edits its frames
def test_a_plugin_that_writes_into_its_frames_changes_nothing_for_the_next_method(tmp_path, temp_methods, monkeypatch):
    class Vandal(Method):
        """Sets every pixel it is given to 0, then describes the zeros."""

        def describe(self, frames):
            frames[...] = 0
            return np.zeros((len(frames), 4), np.float32) + np.arange(4, dtype=np.float32)

    class Raw(Method):
        """Raw pixels."""

        def describe(self, frames):
            return frames.reshape(len(frames), -1).astype(np.float32)

    temp_methods("vandal", Vandal)
    temp_methods("raw", Raw)
    route = make_route(tmp_path / "route", n=24)
    out = tmp_path / "results"

    def auc_of_raw(run_id, methods, cache):
        monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / cache))
        assert run(route, out, methods=methods, run_id=run_id) == 0
        m = pd.read_csv(out / run_id / "metrics.csv")
        return m[(m["method"] == "raw") & (m["matcher"] == "single")]["auc"].tolist()

    after = auc_of_raw("after", "vandal,raw", "shared")  # raw is described after vandal wrote its frames
    again = auc_of_raw("again", "raw", "shared")  # a later run on the same caches
    alone = auc_of_raw("alone", "raw", "clean")
    assert after == alone and again == alone and min(alone) > 0.5


# ------------------------------------------------------ 11. replacing a built-in or a plugin
def test_a_plugin_cannot_take_a_builtin_name_or_another_plugins(tmp_path, capsys, temp_methods):
    route = make_route(tmp_path / "route", n=16)
    body = ("import numpy as np\nfrom vprbench import Method, register_method\n"
            "@register_method({name!r})\nclass P(Method):\n    def describe(self, frames):\n"
            "        return np.ones((len(frames), 2), np.float32)\n")
    (tmp_path / "fake.py").write_text(body.format(name="seqslam-sad"))
    assert run(route, tmp_path / "results", "--plugin", str(tmp_path / "fake.py")) == 2
    err = one_line(capsys)
    assert "seqslam-sad" in err and "built-in" in err and "fake.py" in err
    (tmp_path / "one.py").write_text(body.format(name="mine"))
    (tmp_path / "two.py").write_text(body.format(name="mine").replace("class P", "class Q"))
    assert run(route, tmp_path / "results", "--plugin", str(tmp_path / "one.py"), "--plugin",
               str(tmp_path / "two.py"), methods="mine") == 2
    err = one_line(capsys)
    assert "one.py" in err and "two.py" in err and "'mine'" in err


# -------------------------------------------------------------------- 12. sys.exit in a plugin
def test_sys_exit_in_a_method_fails_that_method_and_the_others_run(tmp_path, temp_methods):
    class Quitter(Method):
        """Exits the process."""

        def describe(self, frames):
            raise SystemExit(3)

    temp_methods("quitter", Quitter)
    route = make_route(tmp_path / "route", n=16)
    assert run(route, tmp_path / "results", methods="quitter,seqslam-sad") == 1
    methods = pd.read_csv(tmp_path / "results" / "r" / "methods.csv").set_index("method")
    assert methods.loc["quitter", "status"] == "failed" and "sys.exit(3)" in methods.loc["quitter", "reason"]
    assert methods.loc["seqslam-sad", "status"] == "ok"


# ------------------------------------------------- 13. descriptors that cannot separate frames
def test_descriptors_whose_distances_are_all_equal_are_warned_about(tmp_path, temp_methods):
    class OneNumber(Method):
        """A positive 1-D descriptor: under cosine every distance is 0."""

        metric = "cosine"

        def describe(self, frames):
            return frames.reshape(len(frames), -1).mean(axis=1, keepdims=True).astype(np.float32) + 1.0

    temp_methods("one-number", OneNumber)
    route = make_route(tmp_path / "route", n=16)
    assert run(route, tmp_path / "results", methods="one-number") == 0
    warnings = pd.read_csv(tmp_path / "results" / "r" / "methods.csv", keep_default_na=False)["warnings"][0]
    assert "every cosine distance between two descriptors is 0" in warnings


# ---------------------------------------------- 14. an edited metrics.csv, repeated replicates
@pytest.fixture
def finished_run(tmp_path):
    route = make_route(tmp_path / "route", n=20)
    out = tmp_path / "results"
    assert run(route, out, run_id="a") == 0
    return route, out


def test_the_report_refuses_an_auc_its_predictions_contradict(finished_run, capsys):
    route, out = finished_run
    path = out / "a" / "metrics.csv"
    rows = pd.read_csv(path, dtype=str, keep_default_na=False)
    rows.loc[0, "auc"] = "0.95"
    rows.to_csv(path, index=False)
    assert main(["report", "a", "--results", str(out), "--no-figures"]) == 2
    err = one_line(capsys)
    assert "says AUC 0.95" in err and "per-query file gives" in err


def test_two_runs_of_one_command_or_a_copy_count_as_one_replicate(finished_run, tmp_path, capsys):
    route, out = finished_run
    assert run(route, out, run_id="b") == 0  # the identical command again
    shutil.copytree(out / "a", out / "c")  # a copy under another run id
    record = json.loads((out / "c" / "run.json").read_text())
    record["run_id"] = "c"
    (out / "c" / "run.json").write_text(json.dumps(record))
    assert main(["report", "a", "b", "c", "--results", str(out), "--out", str(tmp_path / "rep"), "--no-figures"]) == 0
    printed = capsys.readouterr().out
    table = (tmp_path / "rep" / "tables" / "table1_auc_seqslam.md").read_text()
    assert "(n=2)" not in table and "(n=3)" not in table and "± 0.000" not in table
    assert "identical inputs" in printed and "runs a and b" in printed and "runs a and c" in printed


# -------------------------------------------------------------------------------- 15. smaller
def test_a_very_long_dataset_name_is_one_line_before_work_and_never_breaks_the_cache(tmp_path, capsys):
    route = make_route(tmp_path / "route", n=16)
    assert run(route, tmp_path / "results", "--set", "dataset.name=" + "x" * 5000) == 2
    assert "has 5000 characters" in one_line(capsys)
    from vprbench.engine.describing import describe_dataset
    from vprbench.plugins.dataset_registry import get_dataset
    from vprbench.plugins.method_registry import create_method

    ds = get_dataset(str(route), name="y" * 5000)  # Python callers skip the CLI's checks: the cache copes
    got = describe_dataset(create_method("seqslam-sad"), ds)
    assert set(got.descriptors) == set(ds.conditions)


def test_config_given_a_folder_says_so(tmp_path, capsys):
    assert main(["run", "--config", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "is a folder" in one_line(capsys)


def test_a_toml_file_with_a_byte_order_mark_is_read(tmp_path, capsys):
    route = make_route(tmp_path / "route", n=16)
    toml = tmp_path / "run.toml"
    toml.write_bytes(b"\xef\xbb\xbf" + f'methods = ["seqslam-sad"]\ndatasets = ["{route}"]\n[matcher]\nds = 4\n'.encode())
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "results"), "--run-id", "r"]) == 0


def test_a_two_frame_test_split_offers_single_image_matching_not_ds_zero(tmp_path, capsys):
    route = make_route(tmp_path / "route", n=12)
    two = ["--set", "dataset.test_frames=2", "--set", "dataset.tolerance=0"]
    assert run(route, tmp_path / "results", *two) == 2
    err = one_line(capsys)
    assert "at most 0" not in err and "dataset.ordered=false" in err
    assert run(route, tmp_path / "results", *two, "--set", "dataset.ordered=false") == 0
    rows = pd.read_csv(tmp_path / "results" / "r" / "metrics.csv", keep_default_na=False)
    assert set(rows[rows["matcher"] == "seqslam"]["status"]) == {"n/a"}
    assert set(rows[rows["matcher"] == "single"]["status"]) == {"ok"}


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_the_report_writes_every_file_atomically(finished_run, monkeypatch, tmp_path, jobs):
    """Every file of the report is renamed into place (os.replace), none written in place — also by
    the figure workers (``--jobs 2``: they inherit the spy, which appends to a file all processes share)."""
    import os

    route, out = finished_run
    log, plain = tmp_path / "renamed.txt", []
    real_replace = os.replace

    def replace(src, dst):
        with open(log, "a") as fh:
            fh.write(Path(dst).name + "\n")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(Path, "write_text", lambda self, *a, **k: plain.append(self.name))
    assert main(["report", "a", "--results", str(out), "--examples", "0", "--jobs", jobs]) == 0
    renamed = set(log.read_text().split())
    assert {"report.md", "report.html", "table1_auc_seqslam.md", "table1_auc_seqslam.csv"} <= renamed
    assert any(n.endswith(".png") for n in renamed) and plain == []
