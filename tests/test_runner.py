"""End to end through the runner and the CLI on a small generated folder dataset."""
import json
import signal

import cv2
import numpy as np
import pandas as pd
import pytest

import vprbench.engine.runner as runner_mod
import vprbench.scoring.cell_scoring as cell_scoring
from vprbench import Method, MethodUnavailable, register_method
from vprbench.cli import main
from vprbench.engine.config import build_config
from vprbench.errors import MethodError


def make_route(root, conditions=("dawn", "noon", "dusk"), n=40, seed=0):
    """A route of n places: each place is a random texture; conditions change brightness and noise."""
    rng = np.random.default_rng(seed)
    places = rng.integers(0, 255, (n, 16, 32), dtype=np.uint8)
    for k, c in enumerate(conditions):
        (root / c).mkdir(parents=True)
        for i in range(n):
            img = np.clip(places[i].astype(int) * (1 - 0.2 * k) + rng.normal(0, 20, (16, 32)), 0, 255).astype(np.uint8)
            cv2.imwrite(str(root / c / f"{i:04d}.png"), np.repeat(img[:, :, None], 3, axis=2))
    return root


@pytest.fixture
def route(tmp_path):
    return make_route(tmp_path / "route")


@pytest.fixture
def temp_methods(registries):
    return lambda name, cls: register_method(name)(cls)


def config(route, methods, **kw):
    return build_config(None, ["dataset.tolerance=1"], methods=methods, datasets=[str(route)], **kw)


def test_run_writes_the_run_folder(route, tmp_path):
    summary = runner_mod.run(config(route, ["seqslam-sad"]), tmp_path / "out")
    m = pd.read_csv(summary.path / "metrics.csv")
    assert len(m) == 3 * 2  # 3 unordered pairs × 2 matchers
    assert set(m["pair"]) == {"daw-dus", "daw-noo", "dus-noo"}  # conditions sorted: dawn, dusk, noon
    seq, single = m[m.matcher == "seqslam"], m[m.matcher == "single"]
    # Easy route: single-image SAD is near perfect; SeqSLAM cannot score the 10 edge queries,
    # which stay in the recall denominator, so its AUC is capped at 30/40.
    assert (single.auc > 0.9).all(), single
    assert ((seq.auc > 0.7) & (seq.auc <= 0.75 + 1e-9)).all(), seq
    assert (m.n_queries == 40).all() and (seq.n_unscored == 10).all()
    rec = json.loads((summary.path / "run.json").read_text())
    assert rec["status"] == "complete" and rec["config"]["methods"] == ["seqslam-sad"]
    assert rec["versions"]["torch"].startswith("2.14.1") and rec["seed"] == 0
    assert rec["datasets"]["route"]["ground_truth"] == {"kind": "aligned", "tolerance_frames": 1}
    meth = pd.read_csv(summary.path / "methods.csv")
    assert meth.loc[0, "status"] == "ok" and meth.loc[0, "bytes_per_descriptor"] == 64 * 32 * 4
    assert (summary.path / "pr" / "route" / "seqslam-sad" / "dawn__dusk__seqslam.csv").is_file()
    assert (summary.path / "predictions" / "route" / "seqslam-sad" / "dawn__dusk.csv").is_file()


def test_ordered_pairs(route, tmp_path):
    summary = runner_mod.run(config(route, ["seqslam-sad"], ordered_pairs=True), tmp_path / "out")
    assert len(pd.read_csv(summary.path / "metrics.csv")) == 6 * 2


def test_interrupted_run_resumes_without_recomputing(route, tmp_path, monkeypatch):
    real = cell_scoring.evaluate_cell
    calls = []

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)  # a real Ctrl-C (a KeyboardInterrupt raised by a method fails only it)
        return real(*a, **k)

    monkeypatch.setattr(cell_scoring, "evaluate_cell", flaky)
    with pytest.raises(KeyboardInterrupt):
        runner_mod.run(config(route, ["seqslam-sad"]), tmp_path / "out")
    (folder,) = (tmp_path / "out").iterdir()
    assert json.loads((folder / "run.json").read_text())["status"] == "partial"
    assert len(pd.read_csv(folder / "metrics.csv")) == 2  # the first cell survived
    summary = runner_mod.run(config(route, ["seqslam-sad"]), tmp_path / "out")
    assert summary.path == folder and summary.resumed
    assert len(calls) == 2 + 2  # only the two missing cells were computed
    assert len(pd.read_csv(folder / "metrics.csv")) == 6


def test_failed_and_unavailable_methods_do_not_hide_the_others(route, tmp_path, temp_methods):
    class NaNMethod(Method):
        def describe(self, frames):
            out = np.zeros((len(frames), 4), np.float32)
            out[2] = np.nan
            return out

    described = []

    class Offline(Method):
        def prepare(self):
            raise MethodUnavailable("weights file /x/w.pth is missing; put it there")

        def describe(self, frames):
            described.append(len(frames))
            return np.zeros((len(frames), 2), np.float32)

    temp_methods("test-nan", NaNMethod)
    temp_methods("test-offline", Offline)
    summary = runner_mod.run(config(route, ["test-nan", "test-offline", "seqslam-sad"]), tmp_path / "out")
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).set_index("method")
    assert meth.loc["test-nan", "status"] == "failed"
    assert "NaN or inf in 1 of 40 descriptors" in meth.loc["test-nan", "reason"]
    assert meth.loc["test-offline", "status"] == "skipped" and "w.pth" in meth.loc["test-offline", "reason"]
    assert described == []  # skipped before any frame was loaded or described
    assert meth.loc["seqslam-sad", "status"] == "ok"
    assert summary.failed and summary.skipped
    assert set(pd.read_csv(summary.path / "metrics.csv")["method"]) == {"seqslam-sad"}


def test_the_end_of_a_run_names_the_skipped_methods_once(route, tmp_path, temp_methods, capsys):
    """Each skip's reason is printed once, as it happens; the end of the run names the skipped
    methods in one line and says where the reasons are (issue 26 item 6: every reason was repeated)."""
    from vprbench.cli import main

    class Offline(Method):
        def prepare(self):
            raise MethodUnavailable("weights file /x/offline-weights.pth is missing; put it there")

        def describe(self, frames):
            return np.zeros((len(frames), 2), np.float32)

    temp_methods("test-offline", Offline)
    temp_methods("test-offline2", Offline)
    assert main(["run", "--methods", "test-offline,seqslam-sad,test-offline2", "--datasets", str(route),
                 "--out", str(tmp_path / "out"), "--set", "dataset.tolerance=1", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert out.count("offline-weights.pth") == 2  # once per skipped method, as it happened
    assert f"skipped (2): {route.name}/test-offline, {route.name}/test-offline2 — why: the lines above, run.log" in out


def test_run_json_records_what_chose_a_methods_defaults(route, tmp_path, temp_methods):
    class Chosen(Method):
        choices = {"picked": {"pooling": "none"}, "chosen_by": "experiments/effnet-pooling/README.md#picked"}

        def describe(self, frames):
            return frames.reshape(len(frames), -1)[:, :8].astype(np.float32)

    temp_methods("test-chosen", Chosen)
    summary = runner_mod.run(config(route, ["test-chosen", "seqslam-sad"]), tmp_path / "out")
    methods = json.loads((summary.path / "run.json").read_text())["methods"]
    chosen = [v for k, v in methods.items() if "test-chosen" in k]
    assert chosen and chosen[0]["choices"] == Chosen.choices
    assert all("choices" not in v for k, v in methods.items() if "seqslam-sad" in k)


def test_descriptor_cache_is_reused(route, tmp_path, temp_methods):
    counts = []

    class Counting(Method):
        def describe(self, frames):
            counts.append(len(frames))
            return frames.reshape(len(frames), -1)[:, :16].astype(np.float32)

    temp_methods("test-count", Counting)
    runner_mod.run(config(route, ["test-count"]), tmp_path / "a")
    runner_mod.run(config(route, ["test-count"]), tmp_path / "b")
    # Three conditions described once, then read from the cache; the second run times describe()
    # on a sample (here all 40 frames of the first condition) instead of reusing a cached timing.
    assert counts == [40, 40, 40, 40]


def test_unknown_method_fails_before_any_work(route, tmp_path):
    with pytest.raises(MethodError, match="unknown method 'nope'.*seqslam-sad"):
        runner_mod.run(config(route, ["nope"]), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_errors_are_one_line(route, tmp_path, capsys):
    assert main(["run", "--methods", "nope", "--datasets", str(route), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown method 'nope'") and "Traceback" not in err and err.count("\n") == 1
    assert main(["run", "--datasets", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    broken = tmp_path / "broken_plugin.py"
    broken.write_text("import not_a_real_module_xyz\n")
    assert main(["run", "--plugin", str(broken), "--datasets", str(route), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "broken_plugin.py" in err and "not_a_real_module_xyz" in err
    assert main(["run", "--set", "seqslam-sad.nope=1", "--datasets", str(route), "--out", str(tmp_path)]) == 2
    assert "unknown parameter(s) nope" in capsys.readouterr().err


def test_cli_run_with_toml_and_list(route, tmp_path, capsys):
    toml = tmp_path / "run.toml"
    toml.write_text(f'methods = ["seqslam-sad"]\ndatasets = ["{route}"]\n[matcher]\nds = 6\n[dataset]\ntolerance = 2\n')
    assert main(["run", "--config", str(toml), "--out", str(tmp_path / "out")]) == 0
    (folder,) = (tmp_path / "out").iterdir()
    rec = json.loads((folder / "run.json").read_text())
    assert rec["config"]["matcher"]["ds"] == 6 and rec["config"]["dataset_config"][str(route)]["tolerance"] == 2
    assert (pd.read_csv(folder / "metrics.csv").query("matcher == 'seqslam'").n_unscored == 6).all()
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "seqslam-sad" in out and "synthetic-seasons" in out and "nordland" in out


def test_cli_train_caches_a_checkpoint_that_run_reuses(route, tmp_path, capsys, temp_methods):
    fits = []

    class MeanCentred(Method):
        """Learns the mean training frame and subtracts it (a tiny learned method)."""

        learned = True
        metric = "l2"

        @property
        def input_size(self):
            return (16, 8)

        def fit(self, train):
            fits.append(len(train))
            self.mean = train.frames.reshape(len(train), -1).mean(axis=0)
            self.training_log = [{"epoch": 1, "loss": 0.5}]

        def describe(self, frames):
            return (frames.reshape(len(frames), -1) - self.mean).astype(np.float32)

        def state_dict(self):
            return {"mean": self.mean, "training_log": self.training_log}

        def load_state_dict(self, state):
            self.mean, self.training_log = state["mean"], state["training_log"]

    temp_methods("test-mean", MeanCentred)
    args = ["--datasets", str(route), "--set", "dataset.train_frames=20", "--set", "dataset.test_frames=20"]
    assert main(["train", "test-mean", *args]) == 0
    out = capsys.readouterr().out
    assert "trained in" in out and ".pt" in out and fits == [60]  # 3 conditions × 20 training frames
    assert main(["train", "test-mean", *args]) == 0
    assert "already trained; reused" in capsys.readouterr().out and fits == [60]
    cfg = build_config(None, ["dataset.train_frames=20", "dataset.test_frames=20"], methods=["test-mean"],
                       datasets=[str(route)])
    summary = runner_mod.run(cfg, tmp_path / "out")
    assert fits == [60]  # the run loaded the checkpoint instead of fitting again
    log = pd.read_csv(summary.path / "training" / "route" / "test-mean@seed0.csv")
    assert log.to_dict("records") == [{"epoch": 1, "loss": 0.5}]
    assert main(["train", "seqslam-sad", "--datasets", str(route)]) == 2
    assert "learns nothing" in capsys.readouterr().err
