"""The frames stage on the ``--jobs`` workers (issue 28): each traversal split of a synthetic route
rendered into the frame cache by a worker, the cache's bytes and ``metrics.csv`` those of ``--jobs 1``;
a worker that dies costs only the parallelism (docs/architecture.md: the executor maps stage calls)."""
from pathlib import Path

import pytest
from dead_pool import DeadPool

import vprbench.engine.executors as executors_mod
import vprbench.engine.runner as runner_mod
from vprbench.datasets.synthetic.dataset import SyntheticRoute
from vprbench.engine.config import build_config

TOY = str(Path(__file__).with_name("toy_learned.py"))
ROUTE = ["dataset.train_frames=12", "dataset.test_frames=10", "dataset.gap=0", "dataset.width=64",
         "dataset.height=32", "toy-learned.epochs=1", "matcher.ds=4"]


pytestmark = pytest.mark.usefixtures("registries")  # every registry put back after each test (tests/conftest.py)


@pytest.fixture
def renders_here(monkeypatch):
    """Frames rendered by this process (the spawned workers import the real renderer)."""
    count = []
    real = SyntheticRoute._render_sizes

    def counted(self, condition, indices, sizes, keep_native):
        count.append((condition, len(indices), tuple(sizes)))
        return real(self, condition, indices, sizes, keep_native)

    monkeypatch.setattr(SyntheticRoute, "_render_sizes", counted)
    return count


def run(out, cache, monkeypatch, jobs, methods=("toy-learned", "seqslam-sad")):
    monkeypatch.setenv("VPRBENCH_CACHE", str(cache))
    cfg = build_config(None, ROUTE, methods=list(methods), datasets=["synthetic-seasons"], plugins=[TOY], jobs=jobs)
    return runner_mod.run(cfg, out, run_id="r").path


def frame_files(cache: Path) -> dict[str, bytes]:
    return {str(p.relative_to(cache)): p.read_bytes() for p in sorted((cache / "frames").rglob("*.npy"))}


def test_jobs_2_renders_every_split_on_the_workers_with_the_bytes_of_jobs_1(tmp_path, monkeypatch, renders_here):
    one = run(tmp_path / "one", tmp_path / "c1", monkeypatch, jobs=1)
    here_one = list(renders_here)
    renders_here.clear()
    two = run(tmp_path / "two", tmp_path / "c2", monkeypatch, jobs=2)
    assert ('spring', 10, ((16, 8), (64, 32))) in here_one  # jobs 1: the test split, its two sizes at once, here
    # jobs 2: no split here — every traversal split was a worker's call (this process draws only the
    # run folder's example thumbnails, a few frames each)
    assert [r for r in renders_here if r[1] >= 10] == [] and all(r[2] == ((96, 64),) for r in renders_here)
    a, b = frame_files(tmp_path / "c1"), frame_files(tmp_path / "c2")
    # 4 conditions: train 16×8 rgb, test 16×8 rgb and 64×32 gray
    assert len(a) == 12 and a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    assert (one / "metrics.csv").read_bytes() == (two / "metrics.csv").read_bytes()
    import json

    stages = json.loads((two / "run.json").read_text())["timings"]["stages"]
    assert stages["synthetic-seasons/toy-learned@seed0"]["frames"] > 0  # the workers' frames, charged as before


def test_a_split_wanted_at_one_size_is_rendered_on_a_worker_too(tmp_path, monkeypatch, renders_here):
    one = run(tmp_path / "one", tmp_path / "c1", monkeypatch, jobs=1, methods=("seqslam-sad",))
    two = run(tmp_path / "two", tmp_path / "c2", monkeypatch, jobs=2, methods=("seqslam-sad",))
    a, b = frame_files(tmp_path / "c1"), frame_files(tmp_path / "c2")
    assert len(a) == 4 and a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    assert (one / "metrics.csv").read_bytes() == (two / "metrics.csv").read_bytes()
    assert {r[0] for r in renders_here} == {"spring", "summer", "fall", "winter"}  # jobs 1 only


def test_frames_whose_worker_dies_are_rendered_here_the_same_bytes(tmp_path, monkeypatch, renders_here):
    one = run(tmp_path / "one", tmp_path / "c1", monkeypatch, jobs=1)
    renders_here.clear()
    monkeypatch.setattr(executors_mod, "ProcessPoolExecutor", DeadPool)
    two = run(tmp_path / "two", tmp_path / "c2", monkeypatch, jobs=2)
    assert ('winter', 10, ((16, 8), (64, 32))) in renders_here  # made here instead
    assert frame_files(tmp_path / "c1") == frame_files(tmp_path / "c2")
    assert (one / "metrics.csv").read_bytes() == (two / "metrics.csv").read_bytes()

