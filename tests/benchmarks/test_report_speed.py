"""Speed of ``vprbench report`` on a run of 5 methods × 2 datasets (pytest-benchmark).

Run: ``pytest tests/benchmarks/test_report_speed.py --benchmark-enable -q``. The run folder is the
made-up fixture of ``tests/report_fixtures.py`` at a realistic size (1000 test queries, a PR curve
point per query, 4 and 3 conditions, two learned methods with 30 logged epochs). One round is the
whole report: read and validate the folder, every table (Markdown, CSV, LaTeX), every figure
(PNG and PDF), ``report.md`` and ``report.html``. ``--no-figures`` is timed apart.

``test_report_cpu_ratio`` gives the report's CPU seconds as a ratio to a floor measured in the
same process (reading the folder plus saving one empty figure), so that numbers taken on a
loaded machine compare: ``--benchmark-json`` holds ``ratio_to_floor`` and ``figures_share``.

``test_report_collector_and_fsyncs`` records the garbage collector's share of the report's CPU
(``gc_share``: about a tenth at Python's default threshold, under a twentieth with the report's
``gc.freeze`` and threshold) and how many files and folders were fsynced (one per folder, no file:
docs/architecture.md invariant 9, asserted since it does not depend on the machine).
"""
from __future__ import annotations

import time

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


def _cpu(fn, repeat: int = 3) -> float:
    """Least CPU seconds (user + system of this process) of ``repeat`` calls of ``fn``."""
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def _floor(results) -> float:
    """The report's unit of work, measured in the same process: read and check the run folder
    (``load_runs``: every CSV, the AUC check against ``predictions/``) and save one empty figure
    as PNG and PDF (matplotlib's fixed cost per file)."""
    import io

    from matplotlib.figure import Figure

    from vprbench.store.run_reader import load_runs

    def once():
        load_runs(["bench"], results)
        fig = Figure(figsize=(4, 3))
        fig.add_subplot()
        for fmt in ("png", "pdf"):
            fig.savefig(io.BytesIO(), format=fmt, dpi=110)
    return _cpu(once, repeat=7)  # small: the least of more calls


def test_report_cpu_ratio(benchmark, results):
    """The whole report's CPU seconds as a multiple of :func:`_floor` (same process, same machine,
    so a busy neighbour moves both alike); recorded, not asserted: the figure to compare across
    commits is ``ratio_to_floor`` in the benchmark's extra_info."""
    repeat = 1 if benchmark.disabled else 3  # the plain test suite: one of each
    if not benchmark.disabled:
        generate(["bench"], results=results, paper=True)  # imports and font caches warm, as in a second report
    floor = _floor(results)
    cpu = benchmark.pedantic(lambda: _cpu(lambda: generate(["bench"], results=results, paper=True), repeat),
                             rounds=1, iterations=1)
    tables = _cpu(lambda: generate(["bench"], results=results, paper=True, figures=False), repeat)
    benchmark.extra_info.update(cpu_s=cpu, floor_cpu_s=floor, ratio_to_floor=cpu / floor,
                                tables_only_cpu_s=tables, figures_share=(cpu - tables) / cpu)
    assert floor > 0 and cpu > floor


def test_report_collector_and_fsyncs(benchmark, results, monkeypatch):
    """The collector's CPU seconds during one report, as a share of the report's (both measured in this
    process, so a busy neighbour moves them alike), and the fsyncs of files and of folders."""
    import gc
    import os
    import stat

    generate(["bench"], results=results, paper=True)  # imports and font caches warm
    spent, started, syncs = [0.0], [0.0], {"files": 0, "folders": 0}

    def collector(phase, info):
        if phase == "start":
            started[0] = time.process_time()
        else:
            spent[0] += time.process_time() - started[0]

    real_fsync = os.fsync

    def fsync(fd):
        syncs["folders" if stat.S_ISDIR(os.fstat(fd).st_mode) else "files"] += 1
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    gc.callbacks.append(collector)
    try:
        cpu = benchmark.pedantic(lambda: _cpu(lambda: generate(["bench"], results=results, paper=True), 1),
                                 rounds=1, iterations=1)
    finally:
        gc.callbacks.remove(collector)
    benchmark.extra_info.update(cpu_s=cpu, gc_cpu_s=spent[0], gc_share=spent[0] / cpu, **syncs)
    assert syncs["files"] == 0 and 1 <= syncs["folders"] <= 3
