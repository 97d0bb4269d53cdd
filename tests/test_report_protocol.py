"""The report's protocol card, its one list of what did not run, and its tolerance curves (issue 26
items 4–6). The default-shaped run is a real one (seqslam-sad on synthetic-seasons, position ground
truth, both matchers, 40 test frames); the other folders come from tests/report_fixtures.py."""
import json

import numpy as np
import pandas as pd
import pytest
from report_fixtures import FakeMethod, write_fake_run

from vprbench.errors import RunFolderError
from vprbench.report.cli import generate
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.metrics import QueryOutcome, auc, pr_curve, recall_at_1
from vprbench.store.run_reader import load_runs


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    from vprbench.cli import main

    root = tmp_path_factory.mktemp("proto")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VPRBENCH_CACHE", str(root / "cache"))
        assert main(["run", "--methods", "seqslam-sad", "--out", str(root / "results"), "--run-id", "r", "--set",
                     "dataset.train_frames=0", "--set", "dataset.gap=0", "--set", "dataset.test_frames=40"]) == 0
        generate([str(root / "results" / "r")], results=root / "results", examples=0)
    return root / "results" / "r"


# ------------------------------------------------------------------------------ the protocol card
def test_the_run_records_its_protocol_and_the_report_shows_it_first(small_run):
    entry = json.loads((small_run / "run.json").read_text())["protocol"]["synthetic-seasons"]
    assert entry["pairs"][0] == ["spring", "summer"] and entry["reference"] == ["spring", "summer", "fall"]
    assert (entry["ground_truth"], entry["tolerance"], entry["tolerance_unit"]) == ("positions", 3.0, "m")
    assert (entry["recall_over"], entry["ds"], entry["test_frames"], entry["train_frames"]) == ("matchable", 10, 40, 0)
    assert entry["input_size"] == {"seqslam-sad": "64×32 gray"}
    card = pd.read_csv(small_run / "tables" / "protocol.csv")
    assert list(card.columns[:7]) == ["dataset", "reference", "query", "pairs", "direction", "ground_truth", "tolerance"]
    row = card.iloc[0]
    assert (row["dataset"], row["ground_truth"], row["tolerance"], row["recall_over"], row["ds"]) == (
        "synthetic-seasons", "positions", 3.0, "matchable", 10)
    md = (small_run / "report.md").read_text()
    assert md.index("## Protocol") < md.index("## Mean AUC")
    assert "| ground truth | positions, within 3.0 m |" in md
    assert "| input: seqslam-sad | 64×32 gray |" in md
    assert "| SeqSLAM ds (frames) | 10 |" in md
    html = (small_run / "report.html").read_text()
    assert html.index("<h2>Protocol</h2>") < html.index("Mean AUC")


def _with_radius(run, dataset, radius):
    record = json.loads((run / "run.json").read_text())
    record["datasets"][dataset]["ground_truth"] = {"kind": "positions", "radius_m": radius}
    (run / "run.json").write_text(json.dumps(record))


def test_runs_with_different_tolerances_are_refused_or_shown_apart(tmp_path, capsys):
    from vprbench.cli import main

    _with_radius(write_fake_run(tmp_path, "a"), "gtav", 3.0)
    _with_radius(write_fake_run(tmp_path, "b", seed=1), "gtav", 25.0)
    with pytest.raises(RunFolderError, match=r"\(tolerance on gtav: a=3.0 m, b=25.0 m\); pass --separate-runs"):
        load_runs(["a", "b"], tmp_path)
    assert main(["report", "a", "b", "--results", str(tmp_path), "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "tolerance on gtav: a=3.0 m, b=25.0 m" in err[0]
    out = tmp_path / "merged"
    assert main(["report", "a", "b", "--results", str(tmp_path), "--no-figures", "--separate-runs",
                 "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| protocol |"))
    assert "gtav [a]" in header and "gtav [b]" in header and "| synthetic-seasons |" in header + "|"
    assert set(pd.read_csv(out / "tables" / "protocol.csv")["run_id"]) == {"a", "b"}


def test_runs_with_the_same_protocol_merge_into_one_column(tmp_path):
    write_fake_run(tmp_path, "a")
    write_fake_run(tmp_path, "b", seed=1)
    out = tmp_path / "merged"
    generate(["a", "b"], results=tmp_path, out=out, figures=False, examples=0)
    header = next(line for line in (out / "report.md").read_text().splitlines() if line.startswith("| protocol |"))
    assert header == "| protocol | synthetic-seasons | gtav |"


# ------------------------------------------------------------------------------ what did not run, once
def test_each_skip_note_appears_once_at_the_end(tmp_path):
    reason = ("pretrained weights not found at /root/.cache/torch/hub/checkpoints/boq.pth;\n"
              "download them with `vprbench weights fetch boq`,\n  or set VPRBENCH_WEIGHTS")
    methods = (FakeMethod("seqslam-sad"), FakeMethod("boq", status="skipped", reason=reason),
               FakeMethod("vgg16", status="skipped", reason="no weights"), FakeMethod("mdfl", learned=True))
    run = write_fake_run(tmp_path, methods=methods)
    generate([str(run)], results=tmp_path, figures=False, examples=0)
    md = (run / "report.md").read_text()
    line = ("- boq — skipped: pretrained weights not found at /root/.cache/torch/hub/checkpoints/boq.pth; download "
            "them with `vprbench weights fetch boq`, or set VPRBENCH_WEIGHTS")
    assert md.count("/root/.cache/torch/hub/checkpoints/boq.pth") == 1 and line in md.splitlines()
    assert md.count("no weights") == 1
    sections = [s for s in md.splitlines() if s.startswith("## ")]
    assert sections[-1] == "## Not run"
    assert md.index("## Not run") < md.index(line) and md.rindex("\n## ") == md.index("\n## Not run")
    assert "| boq |" not in md and "| vgg16 |" not in md  # Table 1 lists what ran
    html = (run / "report.html").read_text()
    page, rest = html.split("<h2>Runs: configuration and provenance</h2>")
    appendix, not_run = rest.split("<h2>Not run</h2>")  # the appendix: run.json itself, folded
    assert "boq.pth" not in page and "no weights" not in page
    assert not_run.count("boq.pth") == 1 and not_run.count("no weights") == 1


# ------------------------------------------------------------------------------ tolerance curves
def test_tolerance_curves_equal_metrics_at_the_runs_tolerance_and_r1_never_falls(small_run):
    curves = pd.read_csv(small_run / "tables" / "tolerance.csv")
    assert list(curves.columns[:8]) == ["dataset", "method", "matcher", "ref_condition", "query_condition",
                                        "tolerance", "tolerance_unit", "auc"] and "r_at_1" in curves
    assert sorted(curves["tolerance"].unique()) == list(np.arange(0, 3.01, 0.25))
    metrics = pd.read_csv(small_run / "metrics.csv")
    keys = ["dataset", "method", "matcher", "ref_condition", "query_condition"]
    own = curves[curves["tolerance"] == 3.0].merge(metrics, on=keys, suffixes=("", "_run"))
    assert len(own) == len(metrics) == 12
    assert np.allclose(own["auc"], own["auc_run"], atol=1e-6, rtol=0)
    assert np.allclose(own["r_at_1"], own["r_at_1_run"], atol=1e-6, rtol=0)
    for _, cell in curves.groupby(keys):
        assert cell["r_at_1"].is_monotonic_increasing
    assert curves["r_at_1"].min() < curves["r_at_1"].max()  # the curves do move with the tolerance
    assert (small_run / "figures" / "tolerance_synthetic-seasons.png").is_file()
    assert "## AUC / R@1 against the ground-truth tolerance" in (small_run / "report.md").read_text()


def _random_cell(seed, n=60):
    rng = np.random.default_rng(seed)
    best = rng.integers(0, n, n)  # 40 % anywhere, 60 % within 3 frames of the query, 10 % unscored
    best = np.where(rng.random(n) < 0.6, np.clip(np.arange(n) + rng.integers(-3, 4, n), 0, n - 1), best)
    best[rng.random(n) < 0.1] = -1
    confidence = np.where(best >= 0, rng.random(n).round(2), np.nan)  # rounded: tied confidences too
    return best, confidence


def test_the_default_shaped_run_stores_the_positions_its_curves_read(small_run):
    """synthetic-seasons has position ground truth: the run stores each condition's 40 test positions
    (the curves above were computed from them, not from the dataset)."""
    from vprbench.store.positions import read_positions

    record = json.loads((small_run / "run.json").read_text())
    conditions = record["datasets"]["synthetic-seasons"]["conditions"]
    assert sorted(p.name for p in (small_run / "positions" / "synthetic-seasons").iterdir()) == sorted(
        f"{c}.npy" for c in conditions)
    for c in conditions:
        positions, why = read_positions(small_run, "synthetic-seasons", c)
        assert why == "" and positions.shape[0] == 40 and positions.dtype == np.float64


@pytest.mark.parametrize("over", ["matchable", "all"])
def test_aligned_curve_is_the_ground_truth_builders_at_every_tolerance(over):
    from vprbench.report.tables.tolerance import cell_curve, tolerances

    best, confidence = _random_cell(0)
    n = len(best)
    steps = tolerances(4, "frames")
    outcome = QueryOutcome(best, confidence, np.zeros(n, bool), np.ones(n, bool))
    offset = np.abs(np.maximum(best, 0) - np.arange(n)).astype(float)
    aucs, r1, _ = cell_curve(outcome, offset, np.zeros(n), steps, 4.0, over)
    for k, t in enumerate(steps):
        gt = GroundTruth.aligned(n, n, int(t))
        assert aucs[k] == auc(pr_curve(best, confidence, gt))
        assert r1[k] == pytest.approx(recall_at_1(best, gt, over), abs=1e-15)


def test_position_curve_is_the_ground_truth_builders_and_keeps_the_runs_denominator():
    from vprbench.report.tables.tolerance import cell_curve, tolerances

    best, confidence = _random_cell(1)
    n = len(best)
    rng = np.random.default_rng(2)
    ref = np.cumsum(rng.uniform(0.5, 2.0, n))
    query = ref + rng.normal(0, 1.0, n)
    from scipy.spatial import cKDTree

    nearest = cKDTree(ref[:, None]).query(query[:, None])[0]
    offset = np.abs(ref[np.maximum(best, 0)] - query)
    steps = tolerances(3.0, "m")
    outcome = QueryOutcome(best, confidence, np.zeros(n, bool), np.ones(n, bool))
    aucs, r1, n_pos = cell_curve(outcome, offset, nearest, steps, 3.0, "matchable")
    own = GroundTruth.from_positions(ref, query, 3.0)
    for k, t in enumerate(steps):
        gt = GroundTruth.from_positions(ref, query, t)
        assert n_pos[k] == gt.has_match.sum()
        if gt.has_match.any():
            assert aucs[k] == pytest.approx(auc(pr_curve(best, confidence, gt)), abs=1e-15)
        assert r1[k] == pytest.approx(gt.is_correct(best)[own.has_match].sum() / own.has_match.sum(), abs=1e-15)
    assert r1[-1] == pytest.approx(recall_at_1(best, own, "matchable"), abs=1e-15)
    assert np.all(np.diff(r1) >= 0)
    assert n_pos[0] < n_pos[-1]  # the matchable queries do grow: a denominator that followed them could fall


def test_a_method_that_failed_after_some_pairs_keeps_its_values_and_its_reason_is_said_once(tmp_path):
    run = write_fake_run(tmp_path, methods=(FakeMethod("seqslam-sad"), FakeMethod("bigan", learned=True)))
    methods = pd.read_csv(run / "methods.csv", dtype={"reason": object})
    methods.loc[methods["method"] == "bigan", ["status", "reason"]] = ["failed", "RuntimeError: NaN in epoch 3"]
    methods.to_csv(run / "methods.csv", index=False)
    generate([str(run)], results=tmp_path, figures=False, examples=0)
    md = (run / "report.md").read_text()
    assert md.count("NaN in epoch 3") == 1 and "- bigan — failed: RuntimeError: NaN in epoch 3" in md.splitlines()
    table1 = md[md.index("## Mean AUC"):].split("\n\n")[1]
    assert "\n| bigan | " in table1 and "| bigan | failed" not in table1  # the pairs it scored still count
