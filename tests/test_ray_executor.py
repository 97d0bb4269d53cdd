"""``--executor ray`` on a local Ray instance (``num_cpus=2``): the same run folder as the local
executor, a worker killed mid-task retried into a complete and identical run, a method's own
failure recorded as the local executor records it. Skipped where Ray is not installed."""
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

import vprbench.engine.runner as runner_mod
from vprbench.engine.config import build_config
from vprbench.errors import ConfigError
from vprbench.engine.executors import make_executor
from vprbench.engine.ray_executor import _check_node, node_needs
from vprbench.engine.tasks import TaskContext

from test_runner import make_route

TOY = str(Path(__file__).with_name("toy_learned.py"))
TIMING = ["ms_per_image", "fit_seconds", "match_ms_per_query", "timed_frames"]

#: A test plugin: every ``describe`` call appends its process id to ``<pid_dir>/pids`` and waits
#: while ``<pid_dir>/hold`` exists (so the test can kill that worker mid-task), then returns a
#: coarse thumbnail; ``fail=true`` raises, as a broken method would.
HOLD_PLUGIN = '''
import os, time
from dataclasses import dataclass
import numpy as np
from vprbench import Method, register_method

@dataclass
class HoldConfig:
    pid_dir: str = ""
    fail: bool = False

@register_method("toy-hold")
class ToyHold(Method):
    """Thumbnail descriptor that can be held mid-describe (test plugin)."""
    metric = "l2"
    device_dependent = False
    config_class = HoldConfig
    input_size = (8, 4)

    def describe(self, frames):
        if self.config.fail:
            raise ValueError("toy-hold was told to fail")
        with open(os.path.join(self.config.pid_dir, "pids"), "a") as fh:
            fh.write(f"{os.getpid()}\\n")
        deadline = time.time() + 900  # a loaded machine starts workers slowly
        while os.path.exists(os.path.join(self.config.pid_dir, "hold")) and time.time() < deadline:
            time.sleep(0.05)
        return frames.reshape(len(frames), -1).astype(np.float32)
'''


@pytest.fixture
def ray_mod():
    return pytest.importorskip("ray", reason="the Ray executor tests need Ray: pip install 'vprbench[ray]'")


@pytest.fixture
def caches(tmp_path, monkeypatch):
    """Separate caches for the local and the Ray run, so the Ray run fits and describes itself."""
    local, remote = tmp_path / "cache-local", tmp_path / "cache-ray"
    monkeypatch.setenv("VPRBENCH_CACHE", str(local))
    return local, remote


@pytest.fixture
def ray_instance(ray_mod, caches, monkeypatch):
    """A small local Ray instance whose workers use the Ray run's cache."""
    _, remote = caches
    ray_mod.init(num_cpus=2, include_dashboard=False, object_store_memory=80 * 1024 * 1024, log_to_driver=False,
                 runtime_env={"env_vars": {"VPRBENCH_CACHE": str(remote), "OMP_NUM_THREADS": "1"}})
    yield ray_mod
    ray_mod.shutdown()


def grid(route, executor, plugins=(TOY,), methods=("seqslam-sad", "toy-learned"), extra=()):
    toy = ["toy-learned.epochs=3"] if "toy-learned" in methods else []
    return build_config(None, ["dataset.tolerance=1", "dataset.train_frames=15", "dataset.test_frames=25", *toy,
                               *extra], methods=list(methods), datasets=[str(route)],
                        seeds="0,1", plugins=list(plugins), executor=executor)


def run_local_then_ray(tmp_path, caches, monkeypatch, cfg_fn):
    local = runner_mod.run(cfg_fn("local"), tmp_path / "local")
    monkeypatch.setenv("VPRBENCH_CACHE", str(caches[1]))
    remote = runner_mod.run(cfg_fn("ray"), tmp_path / "ray")
    return local.path, remote.path


def assert_same_folders(a: Path, b: Path) -> None:
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    ma, mb = (pd.read_csv(p / "methods.csv", dtype=str, keep_default_na=False) for p in (a, b))
    assert list(ma.columns) == list(mb.columns)
    pd.testing.assert_frame_equal(ma.drop(columns=TIMING), mb.drop(columns=TIMING))
    for sub in ("pr", "predictions"):
        files = sorted(p.relative_to(a) for p in (a / sub).rglob("*.csv"))
        assert files and files == sorted(p.relative_to(b) for p in (b / sub).rglob("*.csv"))
        assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def test_ray_run_equals_the_local_run(tmp_path, caches, ray_instance, monkeypatch):
    route = make_route(tmp_path / "route", n=40)
    local, remote = run_local_then_ray(tmp_path, caches, monkeypatch, lambda ex: grid(route, ex))
    assert_same_folders(local, remote)
    m = pd.read_csv(remote / "metrics.csv")
    assert set(m.method) == {"seqslam-sad", "toy-learned"} and len(m) == 3 * 2 * 3  # (1 + 2 seeds) × 3 pairs × 2
    rec = pd.read_json(remote / "run.json", typ="series")
    assert rec["status"] == "complete" and rec["executor"] == {"executor": "ray", "ray_address": None, "jobs": None}
    # The learned method was trained by a Ray worker into the Ray run's cache, once per seed.
    assert len(list((caches[1] / "checkpoints").rglob("toy-learned-*.pt"))) == 2
    assert (remote / "training" / "route" / "toy-learned@seed1.csv").is_file()


def test_resume_works_across_executors(tmp_path, caches, ray_instance, monkeypatch):
    """A run folder's key does not include the executor: a local run resumes a Ray run's folder."""
    route = make_route(tmp_path / "route", n=40)
    monkeypatch.setenv("VPRBENCH_CACHE", str(caches[1]))
    first = runner_mod.run(grid(route, "ray", methods=("seqslam-sad",)), tmp_path / "out", run_id="r")
    again = runner_mod.run(grid(route, "local", methods=("seqslam-sad",)), tmp_path / "out", run_id="r")
    assert again.resumed and again.path == first.path
    assert len(pd.read_csv(first.path / "metrics.csv")) == 3 * 2  # nothing computed twice


def test_killed_worker_is_retried_into_a_complete_identical_run(tmp_path, caches, ray_instance, monkeypatch):
    route = make_route(tmp_path / "route", n=40)
    plugin = tmp_path / "toy_hold.py"
    plugin.write_text(HOLD_PLUGIN)
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    cfg = lambda ex: grid(route, ex, plugins=(str(plugin),), methods=("toy-hold",),  # noqa: E731
                          extra=(f"toy-hold.pid_dir={pid_dir}",))
    local = runner_mod.run(cfg("local"), tmp_path / "local").path
    (pid_dir / "pids").unlink()
    (pid_dir / "hold").touch()
    killed: list[int] = []

    def kill_first_worker() -> None:  # the first describe's worker, mid-task, by its PID
        deadline = time.time() + 900
        while time.time() < deadline:
            if (pid_dir / "pids").is_file() and (pid_dir / "pids").read_text().strip():
                pid = int((pid_dir / "pids").read_text().split()[0])
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                (pid_dir / "hold").unlink()
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_first_worker)
    killer.start()
    monkeypatch.setenv("VPRBENCH_CACHE", str(caches[1]))
    summary = runner_mod.run(cfg("ray"), tmp_path / "ray")
    killer.join()
    pids = [int(p) for p in (pid_dir / "pids").read_text().split()]
    # Killed while describing its first condition; the retry, in another worker, described all three
    # test conditions, then the three conditions' training frames for the condition probe.
    assert killed and pids[0] == killed[0] and len(pids) == 1 + 3 + 3 and killed[0] not in pids[1:]
    assert len(set(pids[1:])) == 1  # one retried task, one worker
    assert not summary.failed and pd.read_json(summary.path / "run.json", typ="series")["status"] == "complete"
    assert_same_folders(local, summary.path)


def test_a_methods_own_failure_is_recorded_as_locally(tmp_path, caches, ray_instance, monkeypatch):
    route = make_route(tmp_path / "route", n=40)
    plugin = tmp_path / "toy_hold.py"
    plugin.write_text(HOLD_PLUGIN)
    cfg = lambda ex: grid(route, ex, plugins=(TOY, str(plugin)), methods=("toy-hold", "seqslam-sad"),  # noqa: E731
                          extra=(f"toy-hold.pid_dir={tmp_path}", "toy-hold.fail=true"))
    local, remote = run_local_then_ray(tmp_path, caches, monkeypatch, cfg)
    assert_same_folders(local, remote)
    row = pd.read_csv(remote / "methods.csv", keep_default_na=False).set_index("method").loc["toy-hold"]
    assert row.status == "failed" and row.reason == "ValueError: toy-hold was told to fail"
    assert "toy-hold was told to fail" in (remote / "errors.log").read_text()  # the traceback, as locally


# ------------------------------------------------------------------ without a Ray instance
def test_missing_ray_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails as where it is not installed
    with pytest.raises(ConfigError, match=r"vprbench\[ray\]"):
        make_executor("ray")


def test_address_without_ray_executor_is_refused():
    with pytest.raises(ConfigError, match="--executor ray"):
        make_executor("local", "head:6379")


def test_every_node_is_checked_for_the_run_s_paths(tmp_path):
    route = make_route(tmp_path / "route", n=4)
    plugin = tmp_path / "p.py"
    plugin.write_text("")
    cfg = build_config(None, [], methods=["seqslam-sad"], datasets=[str(route), "synthetic-seasons"],
                       plugins=[str(plugin), "some.module:Class"])
    needs = node_needs(TaskContext(cfg, 1))
    assert needs == [str(route.resolve()), str(plugin.resolve())]  # folders and plugin files, not names/modules
    plugin.unlink()
    assert _check_node(needs)["missing"] == [str(plugin.resolve())]
