"""Seeds as an axis of a run, method variants, and the report's bootstrap intervals."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

import vprbench.engine.runner as runner_mod
from vprbench.plugins import method_registry as registry
from vprbench.engine.config import build_config
from vprbench.errors import ConfigError
from vprbench.scoring.metrics import bootstrap_auc
from vprbench.report.intervals import Bootstrap
from vprbench.store.consistency import outcome_of
from vprbench.store.run_reader import load_runs
from vprbench.report.tables import all_tables

TOY = str(Path(__file__).resolve().parent / "toy_learned.py")


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch, registries):
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def seeded_run(tmp_path_factory):
    import os

    root = tmp_path_factory.mktemp("seeds")
    before = os.environ.get("VPRBENCH_CACHE")
    os.environ["VPRBENCH_CACHE"] = str(root / "cache")
    saved = registry.snapshot()
    try:
        route = make_route(root / "route", conditions=("a", "b", "c"), n=40)
        cfg = build_config(None, ["dataset.train_frames=20", "dataset.test_frames=20", "dataset.tolerance=1",
                                  "matcher.ds=4"],
                           methods=["seqslam-sad", "toy-learned", "toy-learned[epochs=2]"], datasets=[str(route)],
                           plugins=[TOY], seeds="0,1,2")
        return runner_mod.run(cfg, root / "out")
    finally:
        registry.restore(saved)
        if before is None:
            del os.environ["VPRBENCH_CACHE"]
        else:
            os.environ["VPRBENCH_CACHE"] = before


def test_learned_methods_run_once_per_seed_fixed_methods_once(seeded_run):
    m = pd.read_csv(seeded_run.path / "metrics.csv", keep_default_na=False, dtype=str)
    per = m.groupby("method")["seed"].apply(lambda s: sorted(set(s)))
    assert per["seqslam-sad"] == [""]
    assert per["toy-learned"] == ["0", "1", "2"] and per["toy-learned[epochs=2]"] == ["0", "1", "2"]
    assert len(m) == (1 + 3 + 3) * 3 * 2  # (fixed + 2 learned × 3 seeds) × 3 pairs × 2 matchers
    rec = json.loads((seeded_run.path / "run.json").read_text())
    assert rec["seeds"] == [0, 1, 2] and isinstance(rec["threads"], int)
    assert {"route/toy-learned@seed0", "route/toy-learned@seed2", "route/seqslam-sad"} <= set(rec["methods"])
    assert (seeded_run.path / "training" / "route" / "toy-learned@seed1.csv").is_file()
    fps = {rec["methods"][f"route/toy-learned@seed{s}"]["fingerprint"] for s in range(3)}
    assert len(fps) == 3  # each seed is its own training


def test_per_query_files_reproduce_the_stored_auc(seeded_run):
    rs = load_runs([str(seeded_run.path)], seeded_run.path.parent)
    for r in rs.metrics.itertuples():
        o = outcome_of(rs.run(r.run_id).predictions_path(r.dataset, r.base_method, r.ref_condition,
                                                           r.query_condition, r.seed), r.matcher)
        assert len(o.best_ref) == r.n_queries
        got = bootstrap_auc(o, np.ones((1, len(o.best_ref))))[0]
        assert got == pytest.approx(r.auc, abs=5e-6)  # metrics.csv holds %.6g


def test_report_gives_seed_spread_intervals_and_paired_differences(seeded_run):
    rs = load_runs([str(seeded_run.path)], seeded_run.path.parent)
    tables = {t.name: t for t in all_tables(rs)}
    t1 = tables["table1_auc_seqslam"]
    toy = t1.display.loc["toy-learned", "route"]
    assert "(n=3)" in toy and "±" in toy and "[" in toy
    row = t1.data[(t1.data["method"] == "toy-learned")].iloc[0]
    assert row["ci_low"] <= row["mean"] + 1e-9 and row["mean"] - 1e-9 <= row["ci_high"]
    ablation = tables["ablation_toy-learned_seqslam"]
    assert list(ablation.data["method"]) == ["toy-learned[epochs=2]"]
    d = ablation.data.iloc[0]
    assert d["ci_low"] <= d["ci_high"] and d["verdict"] in ("within noise", "better", "worse")
    assert (d["verdict"] == "within noise") == (d["ci_low"] <= 0 <= d["ci_high"])
    vs = tables["paired_vs_seqslam-sad_seqslam"]
    assert set(vs.data["method"]) == {"toy-learned", "toy-learned[epochs=2]"}


def test_report_pairs_every_method_with_each_method_asked_for(seeded_run):
    """``--against seqslam-sad,toy-learned``: a second paired table, every other method minus toy-learned,
    whose differences are the negatives of the seqslam-sad table's on the same draws."""
    rs = load_runs([str(seeded_run.path)], seeded_run.path.parent)
    tables = {t.name: t for t in all_tables(rs, against=("seqslam-sad", "toy-learned"))}
    vs = tables["paired_vs_toy-learned_seqslam"]
    assert set(vs.data["method"]) == {"seqslam-sad", "toy-learned[epochs=2]"}
    sad = vs.data.set_index("method").loc["seqslam-sad"]
    mirror = tables["paired_vs_seqslam-sad_seqslam"].data.set_index("method").loc["toy-learned"]
    assert sad["difference"] == pytest.approx(-mirror["difference"])
    assert "paired_vs_toy-learned_seqslam" not in {t.name for t in all_tables(rs)}  # only when asked
    from vprbench.cli import build_parser
    assert build_parser().parse_args(["report", "--against", "seqslam-sad,mdfl"]).against == ("seqslam-sad", "mdfl")


def test_paired_difference_of_a_method_with_itself_is_exactly_zero(seeded_run):
    rs = load_runs([str(seeded_run.path)], seeded_run.path.parent)
    boot = Bootstrap(rs, "seqslam")
    same = boot.paired_difference("route", "seqslam-sad", "seqslam-sad")
    assert (same.estimate, same.low, same.high) == (0.0, 0.0, 0.0) and same.contains_zero


def test_seeds_and_variants_are_checked():
    with pytest.raises(ConfigError, match="distinct integers"):
        build_config(None, None, seeds="0,0")
    with pytest.raises(ConfigError, match="distinct integers"):
        build_config(None, None, seeds="a")
    cfg = build_config(None, ["seeds=3,4"])
    assert cfg.run_seeds() == [3, 4]
    assert build_config(None, None).run_seeds() == [0]
    with pytest.raises(ConfigError, match="PARAM=VALUE"):
        from vprbench.engine.preflight import make_method

        make_method("mdfl[w_gan]", build_config(None, None))


def test_query_counts_follow_each_cells_number_of_queries(seeded_run):
    rs = load_runs([str(seeded_run.path)], seeded_run.path.parent)
    boot = Bootstrap(rs, "seqslam")
    a, b = boot._counts("route", "a-b", 20, True), boot._counts("route", "a-b", 12, True)
    assert a.shape == (boot.draws, 20) and b.shape == (boot.draws, 12)
    assert (a.sum(axis=1) == 20).all() and (b.sum(axis=1) == 12).all()
    np.testing.assert_array_equal(a, boot._counts("route", "x-y", 20, True))  # shared across pairs
