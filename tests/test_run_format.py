"""docs/results-format.md is checked against the one module that defines the run-folder format."""
import re
from pathlib import Path

from vprbench.store import run_format as fmt

DOC = (Path(__file__).resolve().parents[1] / "docs" / "results-format.md").read_text()


def section(title: str) -> str:
    start = DOC.index(title)
    nxt = DOC.find("\n## ", start + len(title))
    return DOC[start: nxt if nxt > 0 else None]


def test_metrics_columns_are_the_documented_ones():
    rows = [line for line in section("## `metrics.csv` columns").splitlines() if line.startswith("| `")]
    documented = {name for row in rows for name in re.findall(r"`([a-z_0-9]+)`", row.split("|")[1])}
    assert documented == set(fmt.METRIC_COLUMNS)


def test_methods_columns_are_the_documented_ones_in_order():
    text = section("## `methods.csv` columns")
    listed = re.search(r"`(dataset, method.*?)`", text, flags=re.S).group(1)
    assert [c.strip() for c in listed.replace("\n", " ").split(",")] == fmt.METHOD_COLUMNS


def test_files_and_curve_columns_are_documented():
    files = section("| file | content |")
    for name in (fmt.RUN_JSON, fmt.METRICS_CSV, fmt.METHODS_CSV, fmt.RUN_LOG):
        assert f"`{name}`" in files
    assert "`pr/<dataset>/<method>/<ref>__<query>__<matcher>.csv`" in files
    assert "`training/<dataset>/<method>.csv`" in files
    assert ", ".join(fmt.CURVE_COLUMNS) in section("## `pr/…csv` columns")
    assert fmt.pr_path(Path("R"), "d", "m", "a", "b", "seqslam") == Path("R/pr/d/m/a__b__seqslam.csv")
    assert fmt.pr_path(Path("R"), "d", "m", "a", "b", "seqslam", 3) == Path("R/pr/d/m@seed3/a__b__seqslam.csv")
    assert fmt.training_path(Path("R"), "d", "m", "0") == Path("R/training/d/m@seed0.csv")
    assert "`predictions/<dataset>/<method>/<ref>__<query>.csv`" in files
    assert ", ".join(fmt.PREDICTION_COLUMNS) in section("## `predictions/…csv` columns")
    assert fmt.predictions_path(Path("R"), "d", "m", "a", "b") == Path("R/predictions/d/m/a__b.csv")
    assert fmt.predictions_path(Path("R"), "d", "m", "a", "b", 2) == Path("R/predictions/d/m@seed2/a__b.csv")


def test_every_metric_and_matcher_has_its_function():
    assert [m.column for m in fmt.METRICS] == ["auc", "r_at_1", "r_at_5", "r_at_100p", "extended_precision"]
    assert [m.name for m in fmt.MATCHERS] == ["seqslam", "single"]
    assert all(callable(m.fn) and m.builtin for m in (*fmt.METRICS, *fmt.MATCHERS))


def test_stage_timings_are_the_documented_ones():
    """Every stage of the run's stage table, and every timings key holding it, is documented."""
    text = section("## Stage timings")
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    documented = [re.match(r"\| `([a-z_]+)`", row).group(1) for row in rows]
    assert documented == list(fmt.STAGE_NAMES)
    for key in fmt.STAGE_TIMING_KEYS:
        assert f"`{key}`" in text and f'"{key}"' in DOC
