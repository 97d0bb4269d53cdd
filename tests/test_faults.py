"""Fault injection (issue 9): state on disk — run folders, frame and descriptor caches,
checkpoints — must never serve a result that no longer belongs to the inputs, and must heal.

Every probe ends either with the same numbers as a clean run or with one line naming the file and
the fix. Subprocess probes are bounded in time; the disk probes mount small tmpfs folders and are
skipped (with the reason) where mounting is not allowed.
"""
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

import vprbench.engine.runner as runner_mod
import vprbench.scoring.cell_scoring as cell_scoring
from vprbench.cli import main
from vprbench.engine.config import build_config
from vprbench.engine.preflight import load_datasets
from vprbench.errors import ConfigError
from vprbench.store.run_reader import RunFolderError
from vprbench.store.run_reader import load_runs

TESTS = Path(__file__).resolve().parent
TOY = str(TESTS / "toy_learned.py")
VALUE_COLUMNS = ["dataset", "method", "ref_condition", "query_condition", "matcher", "auc", "r_at_1",
                 "r_at_100p", "extended_precision"]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A private cache for this test (so 'fresh' really is fresh)."""
    path = tmp_path / "cache"
    monkeypatch.setenv("VPRBENCH_CACHE", str(path))
    return path


pytestmark = pytest.mark.usefixtures("registries")  # every registry put back after each test (tests/conftest.py)


def cfg(route, methods=("seqslam-sad",), overrides=(), plugins=()):
    return build_config(None, ["dataset.tolerance=1", *overrides], methods=list(methods), datasets=[str(route)],
                        plugins=list(plugins))


def values(run_path: Path) -> pd.DataFrame:
    m = pd.read_csv(Path(run_path) / "metrics.csv")
    return m[VALUE_COLUMNS].sort_values(VALUE_COLUMNS[:5]).reset_index(drop=True)


def fresh_values(route, tmp_path, monkeypatch, **kw) -> pd.DataFrame:
    """The numbers a run computes from nothing (an empty cache of its own)."""
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / f"fresh-cache-{time.monotonic_ns()}"))
    summary = runner_mod.run(cfg(route, **kw), tmp_path / f"fresh-{time.monotonic_ns()}")
    return values(summary.path)


def interrupt_after_first_cell(monkeypatch):
    real = cell_scoring.evaluate_cell
    calls = []

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)  # a real Ctrl-C (a KeyboardInterrupt raised by a method fails only it)
        return real(*a, **k)

    monkeypatch.setattr(cell_scoring, "evaluate_cell", flaky)
    return lambda: monkeypatch.setattr(cell_scoring, "evaluate_cell", real)


def swap_frames(folder: Path, seed: int = 99) -> None:
    """Replace every image with other pixels under the same name and the same byte size."""
    rng = np.random.default_rng(seed)
    for p in sorted(folder.glob("*.bmp")):
        img = cv2.imread(str(p))
        size = p.stat().st_size
        cv2.imwrite(str(p), rng.integers(0, 255, img.shape, dtype=np.uint8))
        assert p.stat().st_size == size


def bmp_route(root: Path, n: int = 30) -> Path:
    """A route of BMP frames (uncompressed: new pixels keep the byte size)."""
    route = make_route(root, conditions=("a", "b", "c"), n=n)
    for p in route.rglob("*.png"):
        cv2.imwrite(str(p.with_suffix(".bmp")), cv2.imread(str(p)))
        p.unlink()
    return route


# ------------------------------------------------------------------- 1–2. one folder, one config
def test_run_id_refuses_a_folder_of_another_config(tmp_path, cache):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    runner_mod.run(cfg(route), tmp_path / "out", run_id="RID")
    with pytest.raises(ConfigError, match=r"matcher\.ds 10 → 4.*new --run-id"):
        runner_mod.run(cfg(route, overrides=["matcher.ds=4"]), tmp_path / "out", run_id="RID")
    summary = runner_mod.run(cfg(route), tmp_path / "out", run_id="RID")  # same config: resumes
    assert summary.resumed
    with pytest.raises(ConfigError, match="already holds a run"):
        runner_mod.run(cfg(route), tmp_path / "out", run_id="RID", resume=False)


def test_resume_never_keeps_cells_of_changed_data(tmp_path, cache, monkeypatch):
    route = bmp_route(tmp_path / "route")
    restore = interrupt_after_first_cell(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        runner_mod.run(cfg(route), tmp_path / "out", run_id="RID")
    restore()
    swap_frames(route / "b")
    with pytest.raises(ConfigError, match="dataset's frames or ground truth changed"):
        runner_mod.run(cfg(route), tmp_path / "out", run_id="RID")
    summary = runner_mod.run(cfg(route), tmp_path / "out")  # automatic resume: a new run instead
    assert not summary.resumed and summary.path.name != "RID"
    pd.testing.assert_frame_equal(values(summary.path), fresh_values(route, tmp_path, monkeypatch))


# ------------------------------------------------------------------------- 3. cache keys
def test_frame_cache_follows_file_content_not_names_and_sizes(tmp_path, cache, monkeypatch):
    route = bmp_route(tmp_path / "route")
    first = values(runner_mod.run(cfg(route), tmp_path / "a").path)
    swap_frames(route / "b")
    second = values(runner_mod.run(cfg(route), tmp_path / "b").path)
    assert not second["auc"].equals(first["auc"])
    pd.testing.assert_frame_equal(second, fresh_values(route, tmp_path, monkeypatch))


def test_frame_cache_notices_a_copy_that_keeps_the_mtime(tmp_path, cache):
    route = bmp_route(tmp_path / "route")
    ds = load_datasets(cfg(route))[0]
    before = ds.fingerprint()
    target = route / "b" / "0003.bmp"
    st = target.stat()
    swap_frames(route / "b")
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))  # like cp -p / rsync -t
    assert load_datasets(cfg(route))[0].fingerprint() != before


def test_descriptor_cache_follows_the_plugin_code(tmp_path, cache, monkeypatch):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    plugin = tmp_path / "edited.py"
    source = ("import numpy as np\nfrom vprbench import Method, register_method\n\n"
              "@register_method('edited')\nclass Edited(Method):\n    def describe(self, frames):\n"
              "        return frames.reshape(len(frames), -1)[:, {cols}].astype(np.float32)\n")
    plugin.write_text(source.format(cols=":16"))
    first = values(runner_mod.run(cfg(route, ["edited"], plugins=[str(plugin)]), tmp_path / "a").path)
    plugin.write_text(source.format(cols="::7"))  # same config, other code
    second = values(runner_mod.run(cfg(route, ["edited"], plugins=[str(plugin)]), tmp_path / "b").path)
    assert not second["auc"].equals(first["auc"])
    fresh = fresh_values(route, tmp_path, monkeypatch, methods=["edited"], plugins=[str(plugin)])
    pd.testing.assert_frame_equal(second, fresh)


def test_checkpoints_are_keyed_by_torch_threads(tmp_path, cache):
    import torch

    route = make_route(tmp_path / "route", conditions=("a", "b"), n=40)
    over = ["dataset.train_frames=20", "dataset.test_frames=20"]
    threads = torch.get_num_threads()
    try:  # the configuration's thread count (default 1) is the one in effect, whatever torch had before
        torch.set_num_threads(2)
        one = runner_mod.run(cfg(route, ["toy-learned"], over, [TOY]), tmp_path / "one")
        two = runner_mod.run(cfg(route, ["toy-learned"], [*over, "threads=2"], [TOY]), tmp_path / "two")
    finally:
        torch.set_num_threads(threads)
    c1 = json.loads((one.path / "run.json").read_text())["methods"]["route/toy-learned@seed0"]["checkpoint"]
    c2 = json.loads((two.path / "run.json").read_text())["methods"]["route/toy-learned@seed0"]["checkpoint"]
    assert (c1["threads"], c2["threads"]) == (1, 2) and c1["path"] != c2["path"]
    assert c1["torch"] == torch.__version__ and c1["device"] == "cpu"


# ------------------------------------------------------------------- 4. concurrent runs
def _save_loop(path: str, n: int) -> str:
    return (f"import numpy as np\nfrom pathlib import Path\nfrom vprbench.store.cache import save_array\n"
            f"a = np.arange(20000, dtype=np.float32)\nfor i in range({n}):\n    save_array(Path({path!r}), a)\n")


def test_two_processes_saving_one_entry_never_collide(tmp_path, cache):
    target = str(cache / "race" / "entry.npy")
    procs = [subprocess.Popen([sys.executable, "-c", _save_loop(target, 300)], stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    assert np.load(target).shape == (20000,)
    assert not list((cache / "race").glob("*.tmp"))


def test_two_trainings_saving_one_partial_checkpoint_never_collide(tmp_path, cache):
    code = ("import torch\nfrom pathlib import Path\nfrom vprbench.plugins.epoch_loop import EpochLoop\n"
            "net = torch.nn.Linear(64, 64)\nopt = torch.optim.SGD(net.parameters(), lr=0.1)\n"
            f"loop = EpochLoop('race', modules={{'n': net}}, optimizers={{'o': opt}}, epochs=1, seed=0, "
            f"checkpoint_dir=Path({str(cache / 'ckpt')!r}), verbose=False)\n"
            "for i in range(300):\n    loop._save(i)\n")
    procs = [subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errors = [p.communicate(timeout=180)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    assert not list((cache / "ckpt").glob("*.tmp"))


def test_two_runs_on_one_cache_train_once_and_agree(tmp_path, cache):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=40)
    cmd = [sys.executable, "-m", "vprbench.cli", "run", "--plugin", TOY, "--methods", "toy-learned,seqslam-sad",
           "--datasets", str(route), "--set", "dataset.tolerance=1", "--set", "dataset.train_frames=20",
           "--set", "dataset.test_frames=20", "--set", "toy-learned.sleep=0.2"]
    procs = [subprocess.Popen([*cmd, "--out", str(tmp_path / f"out{i}")], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for i in range(2)]
    outs = [p.communicate(timeout=240)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    runs = [next((tmp_path / f"out{i}").iterdir()) for i in range(2)]
    pd.testing.assert_frame_equal(values(runs[0]), values(runs[1]))
    # One of them trained; the other waited for the lock and loaded that checkpoint.
    assert sorted("trained checkpoint" in o for o in outs) == [False, True], outs


# ------------------------------------------------------------------- 5. damaged entries heal
def _entries(cache: Path, kind: str, pattern: str) -> list[Path]:
    return sorted((cache / kind).rglob(pattern))


DAMAGE = {
    "empty descriptor file": ("descriptors", "*.npy", lambda p: p.write_bytes(b"")),
    "descriptor file with missing rows": ("descriptors", "*.npy", lambda p: np.save(p, np.load(p)[:-5])),
    "all-NaN descriptor file": ("descriptors", "*.npy", lambda p: np.save(p, np.full_like(np.load(p), np.nan))),
    "frames file with missing rows": ("frames", "*test*.npy", lambda p: np.save(p, np.load(p)[:-10])),
    "truncated checkpoint": ("checkpoints", "*.pt", lambda p: p.write_bytes(p.read_bytes()[:100])),
    "empty checkpoint": ("checkpoints", "*.pt", lambda p: p.write_bytes(b"")),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_cache_entry_is_named_deleted_and_recomputed(damage, tmp_path, cache):
    kind, pattern, hurt = DAMAGE[damage]
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=40)
    config = cfg(route, ["toy-learned", "seqslam-sad"], ["dataset.train_frames=20", "dataset.test_frames=20"], [TOY])
    clean = runner_mod.run(config, tmp_path / "clean")
    entries = _entries(cache, kind, pattern)
    assert entries, f"no {kind} entry to damage"
    for p in entries:
        hurt(p)
    config = cfg(route, ["toy-learned", "seqslam-sad"], ["dataset.train_frames=20", "dataset.test_frames=20"], [TOY])
    again = runner_mod.run(config, tmp_path / "again")
    pd.testing.assert_frame_equal(values(again.path), values(clean.path))
    log = (again.path / "run.log").read_text()
    assert f"cache entry {entries[0]} is damaged" in log
    assert json.loads((again.path / "run.json").read_text())["status"] == "complete"


# -------------------------------------------------------------------------- 6. output errors
@contextmanager
def tmpfs(path: Path, size: str, readonly: bool = False):
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if readonly else "")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or proc.returncode}); needs root and mount rights")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def test_out_that_is_a_file_is_one_line(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    (tmp_path / "file").write_text("x")
    assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--set", "dataset.tolerance=1",
                 "--out", str(tmp_path / "file")]) == 2
    err = capsys.readouterr().err
    assert "is a file, not a folder" in err and err.count("\n") == 1


def test_read_only_out_is_one_line_before_work(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    with tmpfs(tmp_path / "ro", "1m", readonly=True) as ro:
        assert main(["run", "--methods", "seqslam-sad", "--datasets", str(route), "--set", "dataset.tolerance=1",
                     "--out", str(ro / "results")]) == 2
    err = capsys.readouterr().err
    assert "cannot be written (the file system is read-only)" in err and "Traceback" not in err
    assert not (cache / "frames").exists()  # refused before any frame was decoded


def test_full_disk_stops_cleanly_and_resumes(tmp_path, monkeypatch, capsys):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=400)
    with tmpfs(tmp_path / "small", "300k") as small:
        monkeypatch.setenv("VPRBENCH_CACHE", str(small / "cache"))
        args = ["run", "--methods", "seqslam-sad", "--datasets", str(route), "--set", "dataset.tolerance=1",
                "--out", str(tmp_path / "out")]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert "the disk is full" in err and "rerun the same command" in err and "Traceback" not in err
        assert not [p for p in small.rglob("*") if p.name.endswith(".tmp")]  # no partial files left
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "big-cache"))
    assert main(args) == 0
    (run,) = (tmp_path / "out").iterdir()
    assert json.loads((run / "run.json").read_text())["status"] == "complete"


def test_read_only_cache_runs_uncached_with_one_warning(tmp_path, monkeypatch, capsys):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    with tmpfs(tmp_path / "rocache", "1m", readonly=True) as ro:
        monkeypatch.setenv("VPRBENCH_CACHE", str(ro))
        summary = runner_mod.run(cfg(route), tmp_path / "out")
    out = capsys.readouterr().out
    assert out.count("cannot be written; running without caching") == 1
    assert json.loads((summary.path / "run.json").read_text())["status"] == "complete"


# ------------------------------------------------------------------ 7. provenance after resume
def test_fit_and_total_seconds_add_up_over_resumed_segments(tmp_path, cache, monkeypatch):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=40)
    over = ["dataset.train_frames=20", "dataset.test_frames=20", "toy-learned.sleep=0.3", "toy-learned.epochs=4"]
    monkeypatch.setenv("TOY_INTERRUPT_AT", "2")  # Ctrl-C after two of four epochs
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        runner_mod.run(cfg(route, ["toy-learned"], over, [TOY]), tmp_path / "out")
    first = time.perf_counter() - t0
    monkeypatch.delenv("TOY_INTERRUPT_AT")
    summary = runner_mod.run(cfg(route, ["toy-learned"], over, [TOY]), tmp_path / "out")
    assert summary.resumed
    rec = json.loads((summary.path / "run.json").read_text())
    fit = rec["timings"]["route/toy-learned@seed0"]["fit_seconds"]
    assert fit >= 4 * 0.3  # all four epochs, not only the two of the last segment
    assert rec["timings"]["total_seconds"] >= 4 * 0.3 > first - 0.1  # both segments counted


# ---------------------------------------------------------------------- 8. the report's inputs
@pytest.fixture
def finished(tmp_path, cache):
    route = make_route(tmp_path / "route", conditions=("a", "b", "c"), n=30)
    return runner_mod.run(cfg(route), tmp_path / "out").path


def test_report_refuses_a_metrics_file_cut_mid_row(finished):
    text = (finished / "metrics.csv").read_text()
    (finished / "metrics.csv").write_text(text[: len(text) - 40])
    with pytest.raises(RunFolderError, match="cut short"):
        load_runs([str(finished)], finished.parent)


@pytest.mark.parametrize("garbage", [b"\x00\xff\xfe\x81binary\x00garbage", "auc=abc"])
def test_report_refuses_garbage(finished, garbage):
    path = finished / "metrics.csv"
    if garbage == "auc=abc":
        m = pd.read_csv(path, dtype=str, keep_default_na=False)
        m.loc[1, "auc"] = "abc"
        m.to_csv(path, index=False)
        match = "column auc holds 'abc' in row 3"
    else:
        path.write_bytes(garbage)
        match = "metrics.csv"
    with pytest.raises(RunFolderError, match=match):
        load_runs([str(finished)], finished.parent)


def test_runs_scored_differently_are_not_merged(tmp_path, cache, capsys):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    a = runner_mod.run(cfg(route), tmp_path / "out").path
    b = runner_mod.run(cfg(route, overrides=["matcher.ds=4"]), tmp_path / "out").path
    with pytest.raises(RunFolderError, match=r"matcher: .*--separate-runs"):
        load_runs([str(a), str(b)], tmp_path / "out")
    rs = load_runs([str(a), str(b)], tmp_path / "out", separate=True)
    assert len(set(rs.metrics["method"])) == 2


# ------------------------------------------------------------------------------ kill -9
SLOW_PLUGIN = """
import time
import numpy as np
from vprbench import Method, register_method

@register_method("slow-sad")
class SlowSAD(Method):
    metric = "l1"
    device_dependent = False

    @property
    def input_size(self):
        return (16, 8)

    def describe(self, frames):
        time.sleep(0.5)
        return frames.reshape(len(frames), -1).astype(np.float32)
"""


def test_kill_9_mid_run_then_rerun_gives_the_same_bytes(tmp_path, cache):
    route = make_route(tmp_path / "route", conditions=("a", "b", "c", "d"), n=30)
    plugin = tmp_path / "slow.py"
    plugin.write_text(SLOW_PLUGIN)
    cmd = [sys.executable, "-m", "vprbench.cli", "run", "--plugin", str(plugin), "--methods", "seqslam-sad,slow-sad",
           "--datasets", str(route), "--set", "dataset.tolerance=1"]
    proc = subprocess.Popen([*cmd, "--out", str(tmp_path / "killed")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    metrics = None
    while time.monotonic() < deadline:  # kill once seqslam-sad's cells are written, mid slow-sad
        found = list((tmp_path / "killed").glob("*/methods.csv"))
        if found and "slow-sad" in found[0].read_text():
            metrics = found[0].parent / "metrics.csv"
            break
        time.sleep(0.05)
    assert metrics is not None, "the run never reached slow-sad"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    run = metrics.parent
    assert json.loads((run / "run.json").read_text())["status"] == "partial"
    subprocess.run([*cmd, "--out", str(tmp_path / "killed")], check=True, timeout=180, capture_output=True)
    subprocess.run([*cmd, "--out", str(tmp_path / "whole")], check=True, timeout=180, capture_output=True)
    (whole,) = (tmp_path / "whole").iterdir()
    killed_bytes, whole_bytes = (run / "metrics.csv").read_bytes(), (whole / "metrics.csv").read_bytes()
    if killed_bytes != whole_bytes:
        import difflib

        diff = "\n".join(difflib.unified_diff(whole_bytes.decode().splitlines(), killed_bytes.decode().splitlines(),
                                              lineterm=""))
        pytest.fail(f"metrics.csv after kill -9 and resume differs from an uninterrupted run:\n{diff}")


def test_kill_9_during_a_cache_write_leaves_no_torn_entry(tmp_path, cache):
    from vprbench.store.cache import load_array

    target = cache / "torn" / "big.npy"
    code = (f"import numpy as np\nfrom pathlib import Path\nfrom vprbench.store.cache import save_array\n"
            f"a = np.ones((4000, 2000), np.float32)\nprint('go', flush=True)\n"
            f"while True:\n    save_array(Path({str(target)!r}), a)\n")
    for delay in (0.05, 0.2, 0.5):
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "go"
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        entry = load_array(target, shape=(4000, 2000), dtype=np.float32)
        assert entry is None or bool((entry == 1).all())  # absent or whole, never torn
