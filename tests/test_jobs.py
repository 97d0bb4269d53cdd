"""``--jobs N`` (issue 28 item 1): independent stage calls on N worker processes, results taken in
run order — the run folder's numbers byte for byte those of one process; a method built once per
(method, seed) in a process (issue 25 item 1); a worker that dies costs only the parallelism."""
import json
from pathlib import Path

import pandas as pd
import pytest
from dead_pool import DeadPool
from test_runner import make_route

import vprbench.engine.executors as executors_mod
import vprbench.engine.runner as runner_mod
from vprbench.cli import main
from vprbench.engine.config import build_config

TOY = str(Path(__file__).with_name("toy_learned.py"))
FIXED = '''
import numpy as np
import torch
from vprbench import Method, register_method


@register_method("toy-fixed-torch")
class ToyFixedTorch(Method):
    """A fixed random convolution (a stand-in for an ImageNet CNN)."""

    metric = "cosine"
    device_dependent = True

    @property
    def input_size(self):
        return (24, 16)

    def describe(self, frames):
        from vprbench.progress import say

        say(f"toy-fixed-torch: describing {len(frames)} frames")  # a line of the method's own, for run.log
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            conv = torch.nn.Conv2d(3, 4, 3)
        x = torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2))).float() / 255
        with torch.no_grad():
            return conv(x).flatten(1).numpy().astype(np.float32)
'''
#: A plugin whose constructor counts itself in a file (one line per construction, with the pid).
COUNTED = '''
import os
import numpy as np
from vprbench import Method, register_method


@register_method("toy-counted")
class ToyCounted(Method):
    """Thumbnail descriptors; every construction appends its process id to $TOY_COUNT_FILE."""

    metric = "l2"
    device_dependent = False
    input_size = (8, 4)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        with open(os.environ["TOY_COUNT_FILE"], "a") as fh:
            fh.write(f"{os.getpid()}\\n")

    def describe(self, frames):
        with open(os.environ["TOY_COUNT_FILE"] + ".describe", "a") as fh:
            fh.write(f"{os.getpid()}-{id(self)}\\n")
        return frames.reshape(len(frames), -1).astype(np.float32)
'''
NUMBERS = ("metrics.csv", "pr", "predictions", "training")
TIMING = ["ms_per_image", "fit_seconds", "match_ms_per_query", "timed_frames"]


pytestmark = pytest.mark.usefixtures("registries")  # every registry put back after each test (tests/conftest.py)


@pytest.fixture
def setup(tmp_path):
    plugin = tmp_path / "fixed_torch.py"
    plugin.write_text(FIXED)
    route = make_route(tmp_path / "route", conditions=("a", "b", "c"), n=40)
    return route, [TOY, str(plugin)]


def run(route, plugins, out, *, jobs, cache, monkeypatch, seeds=None):
    monkeypatch.setenv("VPRBENCH_CACHE", str(cache))
    cfg = build_config(None, ["dataset.tolerance=1", "dataset.train_frames=15", "dataset.test_frames=25"],
                       methods=["toy-learned", "toy-fixed-torch", "seqslam-sad"], datasets=[str(route)],
                       plugins=plugins, jobs=jobs, seeds=seeds)
    return runner_mod.run(cfg, out, run_id="r").path


def files(folder: Path) -> dict[str, bytes]:
    """Every file of the run folder that holds numbers, by its path in the folder (a training
    log less its ``seconds`` column, a timing)."""
    out = {}
    for name in NUMBERS:
        path = folder / name
        for f in ([path] if path.is_file() else sorted(path.rglob("*")) if path.is_dir() else []):
            if f.is_file():
                data = f.read_bytes()
                if name == "training" and f.suffix == ".csv":
                    data = pd.read_csv(f, dtype=str).drop(columns=["seconds"]).to_csv(index=False).encode()
                out[str(f.relative_to(folder))] = data
    return out


def test_jobs_1_and_2_give_byte_identical_run_folders(setup, tmp_path, monkeypatch):
    route, plugins = setup
    one = run(route, plugins, tmp_path / "one", jobs=1, cache=tmp_path / "c1", monkeypatch=monkeypatch, seeds="0,1")
    two = run(route, plugins, tmp_path / "two", jobs=2, cache=tmp_path / "c2", monkeypatch=monkeypatch, seeds="0,1")
    a, b = files(one), files(two)
    assert "metrics.csv" in a and any(k.startswith("predictions") for k in a) and any(k.startswith("training") for k in a)
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    m1, m2 = (pd.read_csv(p / "methods.csv").drop(columns=TIMING) for p in (one, two))
    pd.testing.assert_frame_equal(m1, m2)
    assert (m2["status"] == "ok").all() and (pd.read_csv(two / "methods.csv")["ms_per_image"] > 0).all()
    said = [(p / "run.log").read_text().count("toy-fixed-torch: describing 25 frames") for p in (one, two)]
    assert said == [3, 3]  # a method's own lines reach run.log from a worker as from this process
    record = json.loads((two / "run.json").read_text())
    assert record["executor"]["jobs"] == 2 and record["status"] == "complete"
    assert set(record["timings"]["stages"]) == set(json.loads((one / "run.json").read_text())["timings"]["stages"])


def test_metrics_csv_is_the_same_for_every_number_of_jobs(setup, tmp_path, monkeypatch):
    route, plugins = setup
    base = (run(route, plugins, tmp_path / "one", jobs=1, cache=tmp_path / "c1", monkeypatch=monkeypatch)
            / "metrics.csv").read_bytes()
    for jobs in (3, 4):  # more workers than the machine's cores, and than the units of a stage
        out = run(route, plugins, tmp_path / f"j{jobs}", jobs=jobs, cache=tmp_path / f"c{jobs}", monkeypatch=monkeypatch)
        assert (out / "metrics.csv").read_bytes() == base


def test_the_workers_get_the_units_that_fit_first_and_the_folder_keeps_run_order(setup, tmp_path, monkeypatch):
    """A learned method last in --methods is still handed to a worker first (its fit is the long
    call: no worker idles at the end while another trains); the rows are in run order, the bytes
    those of --jobs 1."""
    route, plugins = setup
    handed = []
    real = executors_mod.LocalExecutor.submit

    def spy(self, kind, unit, *args):
        if kind == "describe":
            handed.append(unit.method)
        return real(self, kind, unit, *args)

    monkeypatch.setattr(executors_mod.LocalExecutor, "submit", spy)
    order = ["seqslam-sad", "toy-fixed-torch", "toy-learned"]
    folders = {}
    for jobs in (1, 2):
        handed.clear()
        monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / f"c{jobs}"))
        cfg = build_config(None, ["dataset.tolerance=1", "dataset.train_frames=15", "dataset.test_frames=25"],
                           methods=order, datasets=[str(route)], plugins=plugins, jobs=jobs)
        folders[jobs] = runner_mod.run(cfg, tmp_path / f"j{jobs}", run_id="r").path
        assert handed == ["toy-learned", "seqslam-sad", "toy-fixed-torch"], (jobs, handed)
    rows = pd.read_csv(folders[2] / "metrics.csv")
    assert list(dict.fromkeys(rows["method"])) == order
    assert files(folders[1]) == files(folders[2])


def test_a_worker_that_dies_costs_only_the_parallelism(setup, tmp_path, monkeypatch):
    route, plugins = setup
    together = run(route, plugins, tmp_path / "one", jobs=1, cache=tmp_path / "c1", monkeypatch=monkeypatch)
    monkeypatch.setattr(executors_mod, "ProcessPoolExecutor", DeadPool)
    survived = run(route, plugins, tmp_path / "two", jobs=2, cache=tmp_path / "c2", monkeypatch=monkeypatch)
    assert (survived / "metrics.csv").read_bytes() == (together / "metrics.csv").read_bytes()
    assert (pd.read_csv(survived / "methods.csv")["status"] == "ok").all()


def test_a_one_seed_run_builds_each_method_once_per_process(tmp_path, monkeypatch):
    plugin = tmp_path / "counted.py"
    plugin.write_text(COUNTED)
    count = tmp_path / "count"
    monkeypatch.setenv("TOY_COUNT_FILE", str(count))
    route = make_route(tmp_path / "route", conditions=("a", "b", "c"), n=30)
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    for jobs in (1, 2):
        count.write_text("")
        cfg = build_config(None, ["dataset.tolerance=1"], methods=["toy-counted", "seqslam-sad"],
                           datasets=[str(route)], plugins=[str(plugin)], jobs=jobs)
        runner_mod.run(cfg, tmp_path / f"out{jobs}")
        pids = count.read_text().split()
        assert len(pids) == len(set(pids)), (jobs, pids)  # never twice in one process
        assert len(pids) == jobs  # this process, and (jobs=2) the worker that described it
    count.write_text("")  # two datasets: the second fits an object of its own (a fitted method has one dataset)
    other = make_route(tmp_path / "other", conditions=("a", "b", "c"), n=30, seed=3)
    cfg = build_config(None, ["dataset.tolerance=1"], methods=["toy-counted"], datasets=[str(route), str(other)],
                       plugins=[str(plugin)], jobs=1)
    described = tmp_path / "count.describe"
    described.write_text("")
    runner_mod.run(cfg, tmp_path / "two-datasets")
    assert len(count.read_text().split()) == 2
    assert len(set(described.read_text().split())) == 2  # each dataset described by its own object


def test_jobs_is_checked_and_the_removed_overlap_is_refused_naming_jobs_1(tmp_path, capsys, monkeypatch):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    args = ["run", "--methods", "seqslam-sad", "--datasets", str(route), "--set", "dataset.tolerance=1"]
    assert main([*args, "--out", str(tmp_path / "bad"), "--jobs", "-1"]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "jobs" in err and "Traceback" not in err
    # overlap = false (--no-overlap) meant jobs = 1 since the describing-ahead process went; now
    # it is one line naming its replacement, before any folder is made, from the CLI and from TOML.
    toml = tmp_path / "old.toml"
    toml.write_text("overlap = false\n")
    for extra, where in ((["--no-overlap"], "command line"), (["--config", str(toml)], str(toml))):
        assert main([*args, "--out", str(tmp_path / "old"), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert f"error: {where}: overlap (--no-overlap) was removed" in err and "use jobs = 1 (--jobs 1)" in err
    assert not (tmp_path / "old").exists()


def test_a_pairs_ground_truth_is_made_once_per_run(tmp_path, monkeypatch):
    """Issue 25: the ground truth of a pair was built five times or more per run (checks, run log,
    run.json, each cell twice); now once, in the preflight, whatever the methods."""
    from vprbench.datasets.base import Dataset

    calls = []
    real = Dataset.ground_truth
    monkeypatch.setattr(Dataset, "ground_truth", lambda self, r, q: calls.append((r, q)) or real(self, r, q))
    route = make_route(tmp_path / "route", conditions=("a", "b", "c"), n=30)
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    cfg = build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad", "seqslam-sad[patch=4]"],
                       datasets=[str(route)], jobs=1)
    summary = runner_mod.run(cfg, tmp_path / "out")
    assert len(pd.read_csv(summary.path / "metrics.csv")) == 2 * 3 * 2
    assert sorted(calls) == [("a", "b"), ("a", "c"), ("b", "c")]


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_method_fitted_on_one_dataset_is_not_reused_on_the_next(tmp_path, monkeypatch, jobs):
    """Each (method, seed) is built once per process, but a second dataset fits an object of its own:
    its rows are those of a run on that dataset alone."""
    first = make_route(tmp_path / "first", conditions=("a", "b"), n=40, seed=1)
    second = make_route(tmp_path / "second", conditions=("a", "b"), n=40, seed=2)
    sets = ["dataset.tolerance=1", "dataset.train_frames=15", "dataset.test_frames=25", "toy-learned.epochs=2"]

    def rows(datasets, out):
        monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / f"cache-{out}"))
        cfg = build_config(None, sets, methods=["toy-learned"], datasets=[str(d) for d in datasets], plugins=[TOY],
                           jobs=jobs)
        m = pd.read_csv(runner_mod.run(cfg, tmp_path / out).path / "metrics.csv", dtype=str, keep_default_na=False)
        return m[m.dataset == "second"].drop(columns=["inputs_fingerprint"]).reset_index(drop=True)

    both, alone = rows([first, second], "both"), rows([second], "alone")
    assert len(both) == 2
    pd.testing.assert_frame_equal(both, alone)
