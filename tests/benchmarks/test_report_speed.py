"""Speed of ``vprbench report`` on a run of 5 methods × 2 datasets (pytest-benchmark).

Run: ``pytest tests/benchmarks/test_report_speed.py --benchmark-enable -q``. The run folder is the
made-up fixture of ``tests/report_fixtures.py`` at a realistic size (1000 test queries, a PR curve
point per query, 4 and 3 conditions, two learned methods with 30 logged epochs). One round is the
whole report: read and validate the folder, every table (Markdown, CSV, LaTeX), every figure
(PNG and PDF), ``report.md`` and ``report.html``. ``--no-figures`` is timed apart.
"""
from __future__ import annotations


import pytest

from report_fixtures import FakeMethod, write_fake_run
from vprbench.report.cli import generate

METHODS = (FakeMethod("mdfl", learned=True), FakeMethod("seqslam-sad"), FakeMethod("vgg16"),
           FakeMethod("bigan", learned=True), FakeMethod("effnet-lite0"))
DATASETS = {"nordland": ["spring", "summer", "fall", "winter"],
            "gtav": ["sunny", "rainy", "foggy"]}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    write_fake_run(root, "bench", datasets=DATASETS, methods=METHODS, n_queries=1000,
                   curve_points=1000, epochs=30)
    return root


@pytest.mark.parametrize("figures", [True, False], ids=["full", "tables-only"])
def test_report_generation_time(benchmark, results, figures):
    rs, tables, written = benchmark.pedantic(
        generate, args=(["bench"],), kwargs={"results": results, "paper": True, "figures": figures},
        rounds=3, warmup_rounds=1, iterations=1)
    assert len(rs.runs) == 1 and written
    benchmark.extra_info.update(methods=len(METHODS), datasets=len(DATASETS),
                                files_written=len(written))
