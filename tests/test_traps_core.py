"""Traps that turned bad input into a plausible-looking wrong table (issue 8): config, matcher,
metrics, runner and report. Each test names the trap it guards; each failed on the code before
the fix (see the issue's closing note). Dataset-layout traps are in test_traps_datasets.py."""
import json
import re
import subprocess
import sys
import tomllib

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

import vprbench.engine.runner as runner_mod
import vprbench.scoring.cell_scoring as cell_scoring
from vprbench import Method, register_method
from vprbench.plugins import method_registry as registry
from vprbench.cli import main
from vprbench.engine.config import build_config
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.errors import ConfigError, DatasetError, MethodError
from vprbench.scoring.matching import SeqSLAMConfig, seqslam
from vprbench.scoring.metrics import auc, pr_curve
from vprbench.report.cli import main as report_main
from vprbench.store.run_reader import load_runs
from vprbench.report.tables import all_tables, mean_auc_table, pair_auc_table, retrieval_table

from doc_blocks import command_lines, toml_blocks
from seqslam_oracle import oracle_seqslam

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def temp_methods(registries):
    return lambda name, cls: register_method(name)(cls)


def run_cfg(route, methods, overrides=(), **kw):
    return build_config(None, ["dataset.tolerance=1", *overrides], methods=methods, datasets=[str(route)], **kw)


def report_args(run, tmp_path, *extra):
    import argparse

    from vprbench.report.cli import add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args([str(run), "--results", str(run.parent), "--out", str(tmp_path / "report"), *extra])


# ------------------------------------------------------------------------- 1. pair labels
def test_pair_labels_are_unique_and_keep_the_paper_form_where_unique():
    from vprbench.scoring.pairs import pair_labels

    conds = ["day_left", "day_right", "night_right"]
    labels = pair_labels(conds, [("day_left", "day_right"), ("day_left", "night_right"), ("day_right", "night_right")])
    assert len(set(labels.values())) == 3
    assert pair_labels(["spring", "summer", "fall", "winter"])[("spring", "summer")] == "spr-sum"


def test_colliding_condition_names_keep_every_pair_in_the_report(tmp_path):
    route = make_route(tmp_path / "route", conditions=("day_left", "day_right", "night_right"), n=30)
    summary = runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    m = pd.read_csv(summary.path / "metrics.csv")
    assert m[m.matcher == "seqslam"]["pair"].nunique() == 3
    rs = load_runs([str(summary.path)], summary.path.parent)
    table = pair_auc_table(rs, "route")
    assert len(table.display.columns) == 3
    # Table 1's mean is the mean of exactly the three per-pair values the pair table shows.
    seq = m[m.matcher == "seqslam"]
    t1 = mean_auc_table(rs)
    assert t1.display.iloc[0, 0].split(" [")[0] == f"{seq['auc'].mean():.3f}"  # then its bootstrap interval


def test_report_relabels_old_runs_whose_labels_collide(tmp_path):
    route = make_route(tmp_path / "route", conditions=("day_left", "day_right", "night_right"), n=30)
    summary = runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    m = pd.read_csv(summary.path / "metrics.csv")
    m["pair"] = [f"{r[:3]}-{q[:3]}" for r, q in zip(m.ref_condition, m.query_condition)]  # the old labels
    m.to_csv(summary.path / "metrics.csv", index=False)
    rs = load_runs([str(summary.path)], summary.path.parent)
    assert len(pair_auc_table(rs, "route").display.columns) == 3


# ------------------------------------------------------------- 3. cells without a scorable query
def test_test_split_too_short_for_the_sequence_fails_before_work(tmp_path):
    route = make_route(tmp_path / "route", n=10)
    with pytest.raises(ConfigError, match=r"ds=10.*matcher\.ds"):
        runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    with pytest.raises(ConfigError, match="needs at least 1001"):
        runner_mod.run(run_cfg(tmp_path / "route", ["seqslam-sad"], ["matcher.ds=1000"]), tmp_path / "out")


def test_a_cell_without_true_matches_is_na_not_zero(tmp_path, temp_methods):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    from vprbench.datasets.base import Dataset

    real_gt = Dataset.ground_truth

    def no_match(self, ref, query):
        gt = real_gt(self, ref, query)
        return GroundTruth([np.zeros(0, np.int64)] * gt.n_query, gt.n_ref)

    mp = pytest.MonkeyPatch()
    mp.setattr(Dataset, "ground_truth", no_match)
    try:
        summary = runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    finally:
        mp.undo()
    m = pd.read_csv(summary.path / "metrics.csv", keep_default_na=False)
    assert (m["status"] == "n/a").all() and (m["auc"] == "").all()
    assert "none of the 30 queries has a true match" in m.loc[0, "reason"]
    rs = load_runs([str(summary.path)], summary.path.parent)
    t1 = mean_auc_table(rs)
    assert t1.display.iloc[0, 0] == "n/a" and any("true match" in n for n in t1.notes)


def test_evaluate_cell_marks_a_matcher_that_scored_nothing():
    from vprbench.scoring.cell_scoring import evaluate_cell
    from vprbench.scoring.settings import CellSettings

    D = np.random.default_rng(0).random((12, 12)).astype(np.float32)
    gt = GroundTruth.aligned(12, 12, 1)
    rows, _ = evaluate_cell(D, gt, CellSettings(SeqSLAMConfig(ds=10), "ratio"))
    assert rows["seqslam"]["status"] == "ok"  # queries 5 and 6 are scored (12 > ds)
    rows, _ = evaluate_cell(D[:, :10], GroundTruth.aligned(12, 10, 1), CellSettings(SeqSLAMConfig(ds=10), "ratio"))
    assert rows["seqslam"]["status"] == "n/a" and np.isnan(rows["seqslam"]["auc"])
    assert "matcher.ds" in rows["seqslam"]["reason"] and rows["single"]["status"] == "ok"


# ------------------------------------------------------------------ 4. degenerate descriptors
def test_constant_descriptors_are_warned_about_in_the_log_and_the_report(tmp_path, temp_methods):
    class Constant(Method):
        def describe(self, frames):
            return np.ones((len(frames), 8), np.float32)

    temp_methods("test-constant", Constant)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["test-constant"]), tmp_path / "out")
    assert "identical" in (summary.path / "run.log").read_text()
    rec = json.loads((summary.path / "run.json").read_text())
    assert "identical" in rec["methods"]["route/test-constant"]["warnings"][0]
    rs = load_runs([str(summary.path)], summary.path.parent)
    assert any("WARNING" in n and "identical" in n for n in mean_auc_table(rs).notes)


def test_varied_descriptors_get_no_warning():
    from vprbench.engine.describing import degenerate_warnings

    rng = np.random.default_rng(0)
    assert degenerate_warnings({"a": rng.random((5, 4)), "b": rng.random((5, 4))}, "l2") == []
    assert degenerate_warnings({"a": rng.random((5, 4)), "b": np.ones((5, 4))}, "l2")  # one condition constant
    zeros = np.vstack([rng.random((4, 4)), np.zeros((1, 4))])
    assert "all zeros" in degenerate_warnings({"a": zeros}, "cosine")[0]


# ------------------------------------------------------------------ 5. train --datasets
def test_train_takes_the_run_spelling_and_rejects_others(tmp_path, capsys):
    route = make_route(tmp_path / "route", n=30)
    with pytest.raises(SystemExit):
        main(["train", "mdfl", "--dataset", str(route)])  # abbreviations/old spelling are not silently taken
    assert main(["train", "mdfl", "--datasets", f"{route},synthetic-seasons"]) == 2
    assert "takes one dataset" in capsys.readouterr().err
    assert main(["train", "seqslam-sad", "--datasets", str(route)]) == 2  # it did read the folder


def test_abbreviated_options_are_not_accepted():
    with pytest.raises(SystemExit):
        main(["run", "--method", "seqslam-sad"])


# ------------------------------------------------------------------ 7. timings are measured
def test_timings_are_measured_in_each_run_with_their_context(tmp_path, temp_methods):
    import time

    delay = {"s": 0.0}

    class Slow(Method):
        def describe(self, frames):
            time.sleep(delay["s"] * len(frames))
            return frames.reshape(len(frames), -1)[:, :16].astype(np.float32)

    temp_methods("test-slow", Slow)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    first = runner_mod.run(run_cfg(route, ["test-slow"]), tmp_path / "a")
    delay["s"] = 0.01  # the "machine" is now slower: the second run must say so
    second = runner_mod.run(run_cfg(route, ["test-slow"]), tmp_path / "b")
    m1 = pd.read_csv(first.path / "methods.csv").iloc[0]
    m2 = pd.read_csv(second.path / "methods.csv").iloc[0]
    assert m1.ms_per_image < 5 and m2.ms_per_image >= 9
    assert m2.device == "cpu" and m2.threads >= 1 and m2.batch_size == 64 and m2.timed_frames == 30


def test_descriptor_cache_is_keyed_by_device():
    from vprbench.engine.describing import descriptor_dir
    from vprbench.plugins.method_registry import create_method

    class DS:
        name = "x"

        def fingerprint(self):
            return "f"

    cpu = descriptor_dir(create_method("mdfl", device="cpu"), DS())
    gpu = descriptor_dir(create_method("mdfl", device="cuda:1"), DS())
    assert cpu != gpu
    sad = {descriptor_dir(create_method("seqslam-sad", device=d), DS()) for d in ("cpu", "cuda")}
    assert len(sad) == 1  # NumPy-only method: device cannot change its bytes


# ------------------------------------------------------------ 8. one matcher per table
def test_sequence_table_has_no_single_image_column(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    m = pd.read_csv(summary.path / "metrics.csv")
    assert m[m.matcher == "seqslam"]["r_at_5"].isna().all()
    assert m[m.matcher == "single"]["r_at_5"].notna().all()
    rs = load_runs([str(summary.path)], summary.path.parent)
    seq = retrieval_table(rs, "seqslam")
    assert not any("R@5" in c for c in seq.display.columns)
    assert any("R@5" in c for c in retrieval_table(rs, "single").display.columns)


# ------------------------------------------------- 9. config examples of README.md and docs/
def test_docs_have_config_examples():
    assert toml_blocks() and len(command_lines()) >= 5


@pytest.mark.parametrize("page,text", toml_blocks(), ids=lambda v: v if v.endswith(".md") else "")
def test_doc_toml_examples_configure_a_valid_run(page, text, tmp_path, monkeypatch, real_data_or_none, registries):
    if "../shared/data" in text and real_data_or_none is None:
        pytest.skip("the example reads ../shared/data; VPRBENCH_REAL_DATA is unset")
    f = tmp_path / "run.toml"
    f.write_text(text.replace("../shared/data", str(real_data_or_none or "../shared/data")))
    tomllib.loads(f.read_text())
    cfg = build_config(str(f))
    runner_mod.prepare(cfg)  # every check a run does before work: methods, datasets, matcher


@pytest.mark.parametrize("page,command", command_lines(), ids=lambda v: v if v.endswith(".md") else v[:60])
def test_doc_command_lines_configure_a_valid_run(page, command, tmp_path, real_data_or_none, monkeypatch, registries):
    import shlex

    from vprbench.cli import build_parser

    if "$" in command or "RUN-ID" in command:
        pytest.skip("example fills in a shell variable or the user's run id; the line is a template")
    argv = shlex.split(command)[1:]
    if real_data_or_none is not None:
        argv = [a.replace("../shared/data", str(real_data_or_none)) for a in argv]
    args = build_parser().parse_args(argv)
    if args.command == "train":
        cfg = build_config(args.config, args.overrides, datasets=args.datasets, plugins=args.plugins,
                           device=args.device, seed=args.seed, data_root=args.data_root)
    else:
        cfg = build_config(args.config, args.overrides, methods=args.methods, datasets=args.datasets,
                           plugins=args.plugins, device=args.device, seed=args.seed, data_root=args.data_root)
    needs_gpu = cfg.device.startswith("cuda")
    needs_data = any(d in ("nordland", "gtav") or ("shared/data" in d and real_data_or_none is None)
                     or (("/" in d or d.startswith(".")) and not Path(d).exists()) for d in cfg.datasets)
    plugin_missing = any(not Path(p).exists() and p.endswith(".py") for p in cfg.plugins)
    if needs_gpu or needs_data or plugin_missing or args.config:
        pytest.skip("example needs a GPU, user data or a file of the user's; its options parsed and typed")
    try:
        runner_mod.prepare(cfg)
    except (ConfigError, DatasetError) as exc:
        if "not downloaded" in str(exc) or "vprbench datasets download" in str(exc):
            pytest.skip(f"example needs a downloaded dataset: {exc}")
        raise


@pytest.mark.parametrize("page,command", command_lines(r"vprbench (report|export|list|datasets)\b"),
                         ids=lambda v: v if v.endswith(".md") else v[:60])
def test_doc_other_command_lines_parse(page, command):
    """Every report/export/list/datasets line of the docs is accepted by the CLI's parser."""
    import shlex

    from vprbench.cli import build_parser

    build_parser().parse_args(shlex.split(command)[1:])


@pytest.fixture
def real_data_or_none():
    import os

    root = os.environ.get("VPRBENCH_REAL_DATA")
    return Path(root) if root else None


# ----------------------------------------------------------- 10. SeqSLAM speed set (OpenSeqSLAM)
def test_speed_set_is_every_integer_move_like_openseqslam():
    assert list(SeqSLAMConfig(ds=20).moves()) == list(range(16, 25))
    assert list(SeqSLAMConfig(ds=10).moves()) == [8, 9, 10, 11, 12]
    stepped = SeqSLAMConfig(ds=12, v_step=1 / 12, speeds="stepped").moves()
    assert stepped.max() <= 1.2 * 12 + 1e-9  # no speed above v_max
    assert list(SeqSLAMConfig(ds=20, speeds="stepped").moves()) == [16, 18, 20, 22, 24]


def test_seqslam_with_ds_20_matches_the_oracle():
    rng = np.random.default_rng(3)
    n = 45
    D = rng.random((n, n)).astype(np.float32) + 2.0 * (1 - np.eye(n, dtype=np.float32))
    res = seqslam(D, SeqSLAMConfig(ds=20))
    best, conf = oracle_seqslam(D, ds=20)
    np.testing.assert_array_equal(res.best_ref, best)
    np.testing.assert_allclose(res.confidence, conf, atol=1e-5, equal_nan=True)


# --------------------------------------------------------------------- 11. infinite confidences
def test_infinite_confidence_is_scored_not_dropped():
    gt = GroundTruth.aligned(4, 4, 0)
    curve = pr_curve(np.array([0, 1, 2, 3]), np.array([np.inf, 0.5, -np.inf, np.nan]), gt)
    assert curve.thresholds[0] == np.inf and len(curve.thresholds) == 3
    assert curve.recall[-1] == pytest.approx(3 / 4)
    tied = pr_curve(np.array([0, 1, 3, 2]), np.array([np.inf, np.inf, 0.1, 0.0]), gt)
    assert tied.thresholds.tolist() == [np.inf, 0.1, 0.0]  # equal infinities are one threshold
    np.testing.assert_allclose(tied.precision, [1.0, 2 / 3, 0.5])
    assert auc(tied) == pytest.approx(0.5)  # recall 0.5 at precision 1, then only false positives


# ------------------------------------------------------------------------------ 13. logs
def test_piped_run_draws_no_progress_bars_and_writes_run_log(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("VPRBENCH_PROGRESS", "TQDM_MININTERVAL")}
    proc = subprocess.run([sys.executable, "-m", "vprbench.cli", "run", "--methods", "seqslam-sad",
                           "--datasets", str(route), "--set", "dataset.tolerance=1", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stdout + proc.stderr and "it/s" not in proc.stderr
    (folder,) = (tmp_path / "out").iterdir()
    log = (folder / "run.log").read_text()
    assert "seqslam-sad: mean sequence AUC" in log and "reference a, query b" in log


# --------------------------------------------------------------------- 14. version and device
def test_version_flag(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("vprbench ")


@pytest.mark.parametrize("device,ok", [("auto", True), ("cpu", True), ("cuda:7", False), ("tpu", False)])
def test_device_choices(device, ok, tmp_path):
    import torch

    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    cfg_call = lambda: runner_mod.prepare(run_cfg(route, ["seqslam-sad"], device=device))  # noqa: E731
    if ok:
        cfg = run_cfg(route, ["seqslam-sad"], device=device)
        runner_mod.prepare(cfg)
        assert cfg.device == ("cuda" if torch.cuda.is_available() else "cpu") or device == "cpu"
    else:
        with pytest.raises(ConfigError, match="device"):
            cfg_call()


# ------------------------------------------------------------------- 15. out-of-range values
@pytest.mark.parametrize("override,match", [
    ("matcher.ds=0", "ds=0 must be >= 1"), ("matcher.ds=-4", "must be >= 1"),
    ("matcher.v_min=1.5", "v_max=1.2 is below matcher.v_min=1.5"), ("matcher.v_step=0", "v_step=0.0 must be > 0"),
    ("matcher.block_size=0", "block_size=0 must be >= 1"),
    ("matcher.contrast_window=0", "contrast_window=0 must be >= 1"), ("matcher.r_window=-1", "r_window=-1 must be >= 0"), ("matcher.speeds=fast", "matcher.speeds='fast' is not 'integer' or 'stepped'"),
])
def test_matcher_values_are_checked_when_the_config_is_built(override, match):
    extra = ["matcher.speeds=stepped"] if "v_step" in override else []
    with pytest.raises(ConfigError, match=re.escape(match)):
        build_config(None, [*extra, override])


def test_bad_matcher_fails_before_any_method_describes(tmp_path, temp_methods):
    calls = []

    class Counting(Method):
        def describe(self, frames):
            calls.append(1)
            return frames.reshape(len(frames), -1)[:, :8].astype(np.float32)

    temp_methods("test-count", Counting)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    assert main(["run", "--methods", "test-count", "--datasets", str(route), "--set", "matcher.ds=1000",
                 "--out", str(tmp_path / "o")]) == 2
    assert calls == []


# --------------------------------------------------------------------- 16. tracebacks on config
@pytest.mark.parametrize("text,match", [
    ("methods = 5\n", "methods must be a name or a list"), ('matcher = "fast"\n', "matcher must be a table"),
    ('seed = "abc"\n', "seed='abc' is not an integer"), ("datasets = [1, 2]\n", "datasets must be a name or a list"),
    ("seed = true\n", "seed=True is not an integer"), ("[method]\nmdfl = 3\n", "method.mdfl must be a table"),
    ('device = "gpu"\n', "unknown device"), ('single_confidence = "max"\n', "single_confidence='max' is not 'ratio' or 'distance'"),
    ("methods = []\n", "methods is empty"),
])
def test_bad_toml_is_one_line(tmp_path, text, match, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        build_config(str(f))
    assert main(["run", "--config", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1


def test_set_seed_abc_is_one_line(capsys, tmp_path):
    assert main(["run", "--set", "seed=abc", "--out", str(tmp_path / "o")]) == 2
    assert "seed='abc' is not an integer" in capsys.readouterr().err


def test_parameters_of_unselected_methods_are_checked(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    with pytest.raises(ConfigError, match="mdfl"):
        runner_mod.prepare(run_cfg(route, ["seqslam-sad"], ["mdfl.epochs=abc"]))


def test_config_errors_do_not_wait_for_torch():
    code = ("import sys\nfrom vprbench.cli import main\nrc = main(['run', '--set', 'matcher.ds=0'])\n"
            "assert rc == 2, rc\nassert 'torch' not in sys.modules, 'torch was imported'\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------- 19. impossible descriptors
def test_empty_descriptors_fail_the_method(tmp_path, temp_methods):
    class Empty(Method):
        def describe(self, frames):
            return np.zeros((len(frames), 0), np.float32)

    temp_methods("test-empty", Empty)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["test-empty"]), tmp_path / "out")
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).iloc[0]
    assert meth.status == "failed" and "D = 0" in meth.reason


def test_unknown_colour_mode_is_refused(temp_methods):
    class BGR(Method):
        color = "bgr"

        def describe(self, frames):
            return frames.reshape(len(frames), -1).astype(np.float32)

    temp_methods("test-bgr", BGR)
    with pytest.raises(MethodError, match="color = 'bgr' is not supported"):
        registry.create_method("test-bgr")


# ------------------------------------------------------------------ further traps (the hunt)
def test_nan_distances_fail_the_method_with_one_line(tmp_path, temp_methods, monkeypatch):
    class Fine(Method):
        def describe(self, frames):
            return frames.reshape(len(frames), -1)[:, :8].astype(np.float32)

    temp_methods("test-fine", Fine)
    real = cell_scoring.pairwise_distances

    def nan_distances(*a, **k):
        D = real(*a, **k)
        D[0, 0] = np.nan
        return D

    monkeypatch.setattr(cell_scoring, "pairwise_distances", nan_distances)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["test-fine"]), tmp_path / "out")
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).iloc[0]
    assert meth.status == "failed" and "NaN/inf" in meth.reason


def test_report_keeps_a_condition_called_NA(tmp_path):
    route = make_route(tmp_path / "route", conditions=("NA", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["seqslam-sad"]), tmp_path / "out")
    rs = load_runs([str(summary.path)], summary.path.parent)
    assert set(rs.metrics["query_condition"]) == {"NA"}  # not NaN, not "nan"
    assert set(rs.metrics["pair"]) == {"b-NA"}
    assert all_tables(rs)
    assert report_main(report_args(summary.path, tmp_path, "--no-figures")) == 0


@pytest.mark.parametrize("override,match", [("seed=-1", "seed=-1 must be >= 0"), ("seed=4294967296", "must be < 4294967296")])
def test_seed_out_of_range_is_one_line(override, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        build_config(None, [override])


def test_parameters_for_a_dataset_the_run_does_not_use_are_refused(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    # A typo in the section name would leave the dataset silently at its defaults.
    with pytest.raises(ConfigError, match="rout, which this run does not use"):
        runner_mod.prepare(run_cfg(route, ["seqslam-sad"], ["dataset.rout.test_frames=20"]))
    runner_mod.prepare(run_cfg(route, ["seqslam-sad"], ["dataset.route.test_frames=20"]))


def test_ground_truth_wide_enough_to_match_everything_is_refused(tmp_path):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    with pytest.raises(ConfigError, match="near-perfectly"):
        runner_mod.prepare(run_cfg(route, ["seqslam-sad"], ["dataset.tolerance=20"]))


def test_descriptors_that_overflow_float32_fail_the_method(tmp_path, temp_methods):
    class Huge(Method):
        def describe(self, frames):
            return np.full((len(frames), 4), 1e300)  # float64: finite; float32: inf

    temp_methods("test-huge", Huge)
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    summary = runner_mod.run(run_cfg(route, ["test-huge"]), tmp_path / "out")
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).iloc[0]
    assert meth.status == "failed" and "as float32" in meth.reason


def test_run_log_names_queries_without_a_true_match_and_late_dataset_notes(tmp_path):
    import cv2

    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    img = cv2.imread(str(route / "a" / "0003.png"))
    cv2.imwrite(str(route / "a" / "0003.png"), cv2.resize(img, (64, 16)))  # one image of another size
    with open(route / "a" / "positions.csv", "w") as fh:
        fh.write("x,y\n" + "".join(f"{i * 10.0},0\n" for i in range(30)))
    with open(route / "b" / "positions.csv", "w") as fh:  # the last 5 query places are far off the route
        fh.write("x,y\n" + "".join(f"{i * 10.0 if i < 25 else 1e4 + i},0\n" for i in range(30)))
    summary = runner_mod.run(build_config(None, ["dataset.radius=5"], methods=["seqslam-sad"],
                                          datasets=[str(route)]), tmp_path / "out")
    log = (summary.path / "run.log").read_text()
    assert "5 of 30 queries have no true match" in log
    assert "2 different sizes" in log
