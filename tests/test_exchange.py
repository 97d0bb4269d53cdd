"""Issue #13 items 3, 4, 6: recall@N as configured, descriptors out (export) and in (precomputed),
and the Python API (vprbench.score, the README example, a cheap import)."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from doc_blocks import python_blocks

import vprbench
from vprbench.store import run_format as fmt
from vprbench.cli import main
from vprbench.engine.config import build_config
from vprbench.errors import ConfigError, MethodError
from vprbench.scoring.settings import CellSettings
from vprbench.scoring.cell_scoring import evaluate_cell
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------- recall@N
def test_recall_at_n_matches_a_hand_computed_example():
    # 6 references × 4 queries; true matches: q0 → {0}, q1 → {1, 2}, q2 → {5}, q3 → none.
    D = np.array([[0.1, 0.9, 0.8, 0.5],
                  [0.5, 0.6, 0.7, 0.4],
                  [0.2, 0.3, 0.6, 0.3],
                  [0.9, 0.1, 0.1, 0.2],
                  [0.8, 0.8, 0.2, 0.1],
                  [0.7, 0.7, 0.4, 0.6]], dtype=np.float32)
    gt = GroundTruth.explicit([[0], [1, 2], [5], []], n_ref=6)
    # Rankings (nearest first): q0: 0,2,1,… → hit at 1; q1: 3,2,… → hit at 2; q2: 3,4,5,… → hit at 3.
    # Q+ = 3 (q3 has no true match): R@1 = 1/3, R@2 = 2/3, R@3 = R@5 = 1.
    rows, _ = evaluate_cell(D, gt, CellSettings(SeqSLAMConfig(ds=2), "distance", recall_at=(2, 3)))
    single = rows["single"]
    assert single["r_at_1"] == pytest.approx(1 / 3)
    assert single["r_at_2"] == pytest.approx(2 / 3)
    assert single["r_at_3"] == pytest.approx(1.0)
    assert single["r_at_5"] == pytest.approx(1.0)
    seq = rows["seqslam"]  # one match per query: recall@N for N > 1 is undefined
    assert np.isnan(seq["r_at_2"]) and np.isnan(seq["r_at_3"]) and np.isnan(seq["r_at_5"])


def test_default_columns_are_unchanged_and_extra_recalls_follow_r_at_5():
    assert fmt.metric_columns() == fmt.METRIC_COLUMNS
    cols = fmt.metric_columns((20, 1, 10, 5))
    assert cols[cols.index("r_at_5") + 1: cols.index("r_at_5") + 3] == ["r_at_10", "r_at_20"]
    assert fmt.recall_n("r_at_100p") is None and fmt.metric_label("r_at_20") == "R@20"
    rows, _ = evaluate_cell(np.eye(8, dtype=np.float32)[::-1] + 1, GroundTruth.aligned(8, 8, 0), CellSettings(SeqSLAMConfig(ds=2)))
    assert {k for k in rows["single"] if k.startswith("r_at_")} == {"r_at_1", "r_at_5", "r_at_100p"}


def test_recall_at_is_configurable_and_checked():
    assert build_config(overrides=["metrics.recall_at=20,1,10"]).metrics.recall_at == [1, 5, 10, 20]
    assert build_config().metrics.recall_at == [1, 5]
    with pytest.raises(ConfigError, match=r"metrics.recall_at=\[0, 5\] has an item 0 that must be >= 1; e.g. --set metrics.recall_at=1,5"):
        build_config(overrides=["metrics.recall_at=0,5"])
    with pytest.raises(ConfigError, match="unknown parameter"):
        build_config(overrides=["metrics.recall=5"])


# --------------------------------------------------------------------- export and import
SMALL = ["--set", "dataset.train_frames=0", "--set", "dataset.gap=0", "--set", "dataset.test_frames=36",
         "--set", "matcher.ds=4", "--set", "metrics.recall_at=1,5,10"]
VALUE_COLUMNS = [c for c in fmt.metric_columns((10,)) if c not in ("method", "method_label", "inputs_fingerprint")]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A seqslam-sad run, its descriptor cache removed, then exported (recomputing them)."""
    import os
    import shutil

    out = tmp_path_factory.mktemp("exchange")
    assert main(["run", "--methods", "seqslam-sad", "--out", str(out), "--run-id", "orig", *SMALL]) == 0
    shutil.rmtree(Path(os.environ["VPRBENCH_CACHE"]) / "descriptors")
    from vprbench.engine.export import export_run

    summary = export_run(out / "orig", top_k=10)
    return out, summary


@pytest.mark.slow
def test_export_then_precomputed_reproduces_the_metrics_exactly(exported):
    out, summary = exported
    assert summary.recomputed == ["synthetic-seasons/seqslam-sad"]  # not in the cache: described again
    (h5,) = summary.descriptor_files
    assert main(["run", "--methods", "precomputed", "--set", f"precomputed.file={h5}", "--out", str(out),
                 "--run-id", "back", *SMALL]) == 0
    a = pd.read_csv(out / "orig" / "metrics.csv", dtype=str, keep_default_na=False)
    b = pd.read_csv(out / "back" / "metrics.csv", dtype=str, keep_default_na=False)
    assert list(a.columns) == list(b.columns) and "r_at_10" in a.columns
    assert len(a) == 12 and a[VALUE_COLUMNS].equals(b[VALUE_COLUMNS])
    assert set(b["method"]) == {"precomputed"}
    methods = pd.read_csv(out / "back" / "methods.csv")
    assert methods.loc[0, "match_ms_per_query"] > 0


@pytest.mark.slow
def test_exported_files_hold_names_descriptors_and_predictions(exported):
    out, summary = exported
    with h5py.File(summary.descriptor_files[0], "r") as f:
        names = [n.decode() for n in f["names"][()]]
        assert f["descriptors"].shape == (4 * 36, 2048) and f.attrs["metric"] == "l1"
        assert json.loads(f.attrs["conditions"]) == ["spring", "summer", "fall", "winter"]
    assert names[:2] == ["spring/000000", "spring/000001"] and names[-1] == "winter/000035"
    pred = pd.read_csv(next(p for p in summary.prediction_files if p.name == "spring__winter.csv"))
    assert list(pred.columns) == ["query", "rank", "reference", "distance", "correct"]
    assert len(pred) == 36 * 10 and (pred.groupby("query")["distance"].apply(lambda d: d.is_monotonic_increasing)).all()
    # The top-1 predictions give the run's single-image R@1 (every query here has a true match).
    metrics = pd.read_csv(out / "orig" / "metrics.csv")
    row = metrics[(metrics["pair"] == "spr-win") & (metrics["matcher"] == "single")].iloc[0]
    assert pred[pred["rank"] == 1]["correct"].mean() == pytest.approx(row["r_at_1"], abs=1e-6)
    assert pred[pred["rank"] <= 10].groupby("query")["correct"].any().mean() == pytest.approx(row["r_at_10"], abs=1e-6)


@pytest.mark.slow
def test_report_shows_every_recall_and_the_matching_time(exported):
    from vprbench.report import tables
    from vprbench.report.figures import method_colors, recall_figure
    from vprbench.store.run_reader import load_run, merge_runs

    out, _ = exported
    rs = merge_runs([load_run(out / "orig")])
    fig = recall_figure(rs, "synthetic-seasons", out / "rep", method_colors(rs), ("png",))
    assert fig is not None and fig.png.is_file() and fig.name == "recall_at_n_synthetic-seasons"
    single = tables.retrieval_table(rs, "single")
    assert [c.split(" ", 1)[1] for c in single.display.columns] == ["R@1 [matchable]", "R@5 [matchable]",
                                                                   "R@10 [matchable]", "R@100P", "EP"]
    cost = tables.cost_table(rs)
    assert "match ms / query" in cost.display.columns and cost.display.iloc[0]["match ms / query"] != "n/a"


def _write_hloc(path, entries):
    with h5py.File(path, "w") as f:
        for name, vec in entries.items():
            f.create_group(name).create_dataset("global_descriptor", data=vec)


def test_precomputed_reads_hloc_and_npy_layouts_and_names_missing_images(tmp_path):
    from vprbench.plugins.method_registry import create_method

    vecs = {f"a/{i:06d}": np.full(3, i, np.float32) for i in range(4)}
    _write_hloc(tmp_path / "feats.h5", vecs)
    m = create_method("precomputed", {"file": str(tmp_path / "feats.h5"), "metric": "cosine"})
    assert m.metric == "cosine" and not m.reads_frames
    np.testing.assert_array_equal(m.describe_images(["a/000002", "a/000000"]), [[2, 2, 2], [0, 0, 0]])
    with pytest.raises(MethodError, match=r"1 of 2 images are not in .*feats.h5 \(first: b/000001\)"):
        m.describe_images(["a/000001", "b/000001"])
    with pytest.raises(ConfigError, match="records no distance metric"):
        create_method("precomputed", {"file": str(tmp_path / "feats.h5")})

    np.save(tmp_path / "d.npy", np.arange(6, dtype=np.float32).reshape(3, 2))
    (tmp_path / "d.txt").write_text("x/1\nx/2\nx/3\n")
    m = create_method("precomputed", {"file": str(tmp_path / "d.npy"), "metric": "l2"})
    np.testing.assert_array_equal(m.describe_images(["x/3"]), [[4, 5]])
    before = m.fingerprint()
    (tmp_path / "d.txt").write_text("x/1\nx/2\n")  # a changed names file changes the cache key
    m2 = create_method("precomputed", {"file": str(tmp_path / "d.npy"), "metric": "l2"})
    assert m2.fingerprint() != before
    with pytest.raises(ConfigError, match="2 names for 3 descriptor rows"):
        m2.describe_images(["x/1"])
    with pytest.raises(ConfigError, match="does not exist"):
        create_method("precomputed", {"file": str(tmp_path / "nope.h5"), "metric": "l2"})


def test_precomputed_without_a_file_is_skipped_and_left_out_of_all():
    from vprbench.errors import MethodUnavailable
    from vprbench.engine.preflight import resolve_method_names
    from vprbench.plugins.method_registry import create_method

    with pytest.raises(MethodUnavailable, match="precomputed.file=PATH"):
        create_method("precomputed").prepare()
    assert "precomputed" not in resolve_method_names(build_config(methods="all"))


# ---------------------------------------------------------------------------- Python API
def score_examples() -> list[tuple[str, str]]:
    """The ``vprbench.score`` examples of docs/usage.md (once the README's) and docs/python-api.md."""
    return [(page, code) for page, code in python_blocks() if "vprbench.score(" in code]


def test_the_score_example_is_in_the_usage_and_the_api_page():
    assert {page for page, _ in score_examples()} >= {"docs/usage.md", "docs/python-api.md"}


@pytest.mark.parametrize("page,code", score_examples(), ids=lambda v: v if v.endswith(".md") else "")
def test_readme_python_example_runs(page, code, capsys):
    exec(compile(code, page, "exec"), {})
    out = capsys.readouterr().out
    assert "SeqSLAM AUC" in out and "r_at_10" in out


def test_score_equals_the_runner_cell_and_checks_its_inputs():
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(40, 8)).astype(np.float32)
    query = ref + 0.5 * rng.normal(size=ref.shape).astype(np.float32)
    gt = GroundTruth.aligned(40, 40, 1)
    result = vprbench.score(ref, query, gt, metric="l2", matcher={"ds": 6}, recall_at=[10])
    from vprbench.scoring.distances import pairwise_distances

    rows, curves = evaluate_cell(pairwise_distances(ref, query, "l2"), gt, CellSettings(SeqSLAMConfig(ds=6), "ratio", (10,)))
    assert result.metrics == rows or all(
        (a == b) or (isinstance(a, float) and np.isnan(a) and np.isnan(b))
        for m in rows for a, b in zip(rows[m].values(), result.metrics[m].values()))
    np.testing.assert_array_equal(result.curves["seqslam"].precision, curves["seqslam"].precision)
    assert list(result.table().index) == ["seqslam", "single"] and "r_at_10" in result.table().columns
    lists = [list(m) for m in gt.matches]
    assert vprbench.score(D=pairwise_distances(ref, query, "l2"), ground_truth=lists,
                          matcher={"ds": 6}).metrics["single"]["auc"] == result.metrics["single"]["auc"]
    with pytest.raises(ConfigError, match="40 references × 40 queries"):
        vprbench.score(ref[:30], query, gt)
    with pytest.raises(ConfigError, match="either ref and query"):
        vprbench.score(ref, query, gt, D=np.zeros((40, 40)))


def test_every_public_name_resolves_and_import_stays_cheap():
    for name in vprbench.__all__:
        assert getattr(vprbench, name) is not None, name
    code = ("import sys, vprbench; vprbench.score; vprbench.GroundTruth; vprbench.get_dataset; "
            "print(sorted(m for m in ('torch', 'cv2', 'h5py', 'pandas') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
