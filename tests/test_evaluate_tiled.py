"""Large cells are matched from the descriptors in bounded memory, with the same numbers."""
import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

import vprbench.engine.runner as runner_mod
import vprbench.engine.tasks as tasks_mod
import vprbench.scoring.cell_scoring as cell_scoring
from vprbench.engine.config import build_config
from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.cell_scoring import evaluate_cell, evaluate_cell_from_descriptors
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig


@pytest.mark.parametrize("metric", ["l1", "l2", "cosine"])
def test_tiled_cell_equals_the_dense_cell(metric):
    rng = np.random.default_rng(1)
    places = rng.normal(size=(300, 32)).astype(np.float32)
    ref = places + 0.3 * rng.normal(size=places.shape).astype(np.float32)
    query = places[::-1].copy() + 0.3 * rng.normal(size=places.shape).astype(np.float32)
    gt = GroundTruth.aligned(300, 300, 1)
    dense, dense_curves = evaluate_cell(pairwise_distances(ref, query, metric), gt)
    tiled, tiled_curves = evaluate_cell_from_descriptors(ref, query, metric, gt)
    assert pd.DataFrame(dense).equals(pd.DataFrame(tiled))
    for m in dense_curves:
        np.testing.assert_array_equal(dense_curves[m].precision, tiled_curves[m].precision)


def test_the_runner_switches_paths_without_changing_a_byte(tmp_path, monkeypatch):
    route = make_route(tmp_path / "route", conditions=("a", "b", "c"), n=40)
    cfg = lambda: build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad"], datasets=[str(route)])  # noqa: E731
    dense = runner_mod.run(cfg(), tmp_path / "dense")
    monkeypatch.setattr(cell_scoring, "TILED_CELLS", 0)  # every cell through the tiled path
    tiled = runner_mod.run(cfg(), tmp_path / "tiled")
    assert (dense.path / "metrics.csv").read_bytes() == (tiled.path / "metrics.csv").read_bytes()


def test_the_run_log_says_how_a_tiled_cell_used_its_memory(tmp_path, monkeypatch):
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=40)
    monkeypatch.setattr(cell_scoring, "TILED_CELLS", 0)
    cfg = build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad"], datasets=[str(route)])
    run = runner_mod.run(cfg, tmp_path / "tiled")
    log = (run.path / "run.log").read_text()
    assert "tiled SeqSLAM over 40×40 (l1): 1 of 1 chunks of 1024 queries kept" in log
    assert "GiB available" in log and "none recomputed" in log


def test_the_matcher_budget_is_settable_and_changes_no_byte(tmp_path, monkeypatch):
    """``--set matcher.memory_mb=1`` forces 13 chunks of 32 queries over 400 frames (every chunk but the
    first recomputed); the metrics are those of the default budget (one chunk of 1024), byte for byte;
    run.json records the budget apart from the configuration (whose fingerprint it leaves alone)."""
    import json

    route = make_route(tmp_path / "route", conditions=("a", "b"), n=400)
    monkeypatch.setattr(cell_scoring, "TILED_CELLS", 0)
    runs = {}
    for name, sets in (("default", []), ("tiny", ["matcher.memory_mb=1"])):
        cfg = build_config(None, ["dataset.tolerance=1", *sets], methods=["seqslam-sad"], datasets=[str(route)])
        runs[name] = runner_mod.run(cfg, tmp_path / name)
    log = {k: (r.path / "run.log").read_text() for k, r in runs.items()}
    assert "1 of 1 chunks of 1024 queries kept" in log["default"]
    assert "1 of 13 chunks of 32 queries kept" in log["tiny"] and "12 recomputed" in log["tiny"]
    assert (runs["default"].path / "metrics.csv").read_bytes() == (runs["tiny"].path / "metrics.csv").read_bytes()
    rec = {k: json.loads((r.path / "run.json").read_text()) for k, r in runs.items()}
    assert rec["tiny"]["matcher_memory_mb"] == 1 and rec["default"]["matcher_memory_mb"] is None
    assert "memory_mb" not in rec["tiny"]["config"]["matcher"]
    assert rec["tiny"]["config_fingerprint"] == rec["default"]["config_fingerprint"]


def test_a_matcher_budget_too_small_for_the_route_names_the_key_and_the_fix():
    from vprbench.errors import ConfigError
    from vprbench.scoring.tiled_plan import plan

    with pytest.raises(ConfigError, match=r"matcher\.memory_mb=4 is too small for SeqSLAM over 20000 references: "
                                          r"the tiled search needs about 12 MiB .*--set matcher\.memory_mb=13"):
        plan(20000, SeqSLAMConfig(memory_mb=4), memory_mb=4, metric="l1")
    with pytest.raises(ConfigError, match="memory_mb"):
        build_config(None, ["matcher.memory_mb=0"], methods=["seqslam-sad"])


def test_a_budget_too_small_for_a_tiled_cell_is_refused_before_any_work():
    """The preflight (before any frame or training) refuses a budget a 6000 × 6000 cell cannot fit."""
    from vprbench.engine.preflight import prepare
    from vprbench.errors import ConfigError

    sets = ["dataset.test_frames=6000", "dataset.train_frames=10"]
    prepare(build_config(None, [*sets, "matcher.memory_mb=5"], methods=["seqslam-sad"]))  # fits: no error
    cfg = build_config(None, [*sets, "matcher.memory_mb=1"], methods=["seqslam-sad"])
    with pytest.raises(ConfigError, match=r"dataset 'synthetic-seasons': matcher\.memory_mb=1 is too small for SeqSLAM "
                                          r"over 6000 references.*--set matcher\.memory_mb=5\)"):
        prepare(cfg)


@pytest.mark.parametrize("tiled", [False, True])
def test_overflowing_distances_fail_the_method_on_both_paths(tmp_path, monkeypatch, tiled):
    """Finite descriptors whose l2 distances overflow float32 (inf) are refused on the tiled path as
    on the dense one (issue 25: every check on every branch), never scored."""
    from vprbench import Method
    from vprbench.plugins import method_registry as registry

    class Huge(Method):
        metric = "l2"

        def describe(self, frames):
            return (frames.reshape(len(frames), -1)[:, :8].astype(np.float32) + 1) * 3e19

    saved = registry.snapshot()
    registry.register_method("test-huge")(Huge)
    try:
        if tiled:
            monkeypatch.setattr(cell_scoring, "TILED_CELLS", 0)
        route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
        cfg = build_config(None, ["dataset.tolerance=1"], methods=["test-huge"], datasets=[str(route)])
        summary = runner_mod.run(cfg, tmp_path / "out")
    finally:
        registry.restore(saved)
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).iloc[0]
    assert meth.status == "failed"
    assert meth.reason.startswith("method 'test-huge': the l2 distances between 'a' and 'b' have ")
    assert meth.reason.endswith(" NaN/inf values; check its descriptors")
    assert not (summary.path / "metrics.csv").exists() or len(pd.read_csv(summary.path / "metrics.csv")) == 0


@pytest.mark.parametrize("metric,memory_mb", [("l1", None), ("l2", None), ("cosine", None), ("l1", 1.0)])
def test_the_ranking_takes_seqslams_distances_and_gives_the_dense_bytes(metric, memory_mb, monkeypatch):
    """Over 2500 queries (three blocks of 1024) the tiled cell computes every distance once: the
    single-image ranking takes its neighbours from SeqSLAM's first pass (before: each query's
    distances twice, 5000 columns); under a 1 MiB budget (chunks of 8 queries, not the ranking's
    blocks) the ranking computes its own. The numbers are the dense cell's in every case."""
    import vprbench.scoring.distances as dist_mod
    from vprbench.scoring.settings import CellSettings

    rng = np.random.default_rng(2)
    places = rng.normal(size=(2500, 16)).astype(np.float32)
    ref = (places + 0.4 * rng.normal(size=places.shape)).astype(np.float32)[:200]
    query = (places + 0.4 * rng.normal(size=places.shape)).astype(np.float32)
    gt = GroundTruth.from_positions(np.arange(200.0), np.arange(2500.0) % 200, radius=1.5)
    dense, dense_curves = evaluate_cell(pairwise_distances(ref, query, metric), gt)
    columns = []
    original = dist_mod.pairwise_distances
    monkeypatch.setattr(dist_mod, "pairwise_distances",
                        lambda r, q, m, *a, **k: columns.append(len(q)) or original(r, q, m, *a, **k))
    info: dict = {}
    tiled, tiled_curves = evaluate_cell_from_descriptors(ref, query, metric, gt,
                                                         CellSettings(SeqSLAMConfig(), memory_mb=memory_mb), info=info)
    assert pd.DataFrame(dense).equals(pd.DataFrame(tiled))
    for m in dense_curves:
        np.testing.assert_array_equal(dense_curves[m].precision, tiled_curves[m].precision)
    if memory_mb is None:
        assert sum(columns) == 2500 and info["ranking_blocks_shared"] == 3 and info["recomputed_chunks"] == 0
    else:
        assert info["chunk"] < 1024 and info["ranking_blocks_shared"] == 0


def test_the_jobs_workers_share_the_default_budget():
    """Each tiled cell is told how many processes score cells at once: the local executor's
    ``--jobs`` workers (sharing the machine's default budget), one for Ray."""
    assert tasks_mod._scoring_workers(build_config(None, [], jobs=2)) == 2
    assert tasks_mod._scoring_workers(build_config(None, [], jobs=3, executor="ray")) == 1
    assert tasks_mod._scoring_workers(build_config(None, [], jobs=1)) == 1
