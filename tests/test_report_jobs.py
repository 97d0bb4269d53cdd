"""``vprbench report --jobs N`` (vprbench/report/figure_pool.py): figures drawn by forked worker
processes while the report's process builds the tables — the same files for every ``N``, the
workers' files made durable with the report's own, an error or Ctrl-C in either process stops the
report with its message and leaves no worker behind."""
from __future__ import annotations

import multiprocessing
import os
import stat

import pytest

from tests.report_fixtures import FakeMethod, small_real_run, write_fake_run
from vprbench.report import cli as report_cli
from vprbench.report.cli import generate
from vprbench.report.figure_pool import can_fork

pytestmark = pytest.mark.skipif(not can_fork(), reason="figure workers are forked (Linux only)")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A small real run (SeqSLAM on 30 synthetic test frames: plots, tolerance and an example strip)
    and a made-up run with learned methods (training figures)."""
    root = tmp_path_factory.mktemp("report-jobs")
    small_real_run(root, "real")
    write_fake_run(root / "results", "fake", methods=(FakeMethod("mdfl", learned=True), FakeMethod("bigan", learned=True),
                                                      FakeMethod("seqslam-sad")), epochs=4)
    return root / "results"


def _files(folder):
    """Every file of a report folder and its bytes (report.html without its generation time)."""
    out = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if path.name == "report.html":
            start = data.index(b"<p>Generated ")
            data = data[:start] + data[data.index(b" from the files", start):]
        out[str(path.relative_to(folder))] = data
    return out


@pytest.mark.parametrize("run_id", ["real", "fake"])
def test_every_jobs_count_writes_the_same_files(results, tmp_path, run_id):
    reports = {}
    for jobs in (1, 2, 3):
        _, drawn, written = generate([run_id], results=results, out=tmp_path / f"jobs{jobs}", jobs=jobs)
        reports[jobs] = (_files(tmp_path / f"jobs{jobs}"), [f.name for f in drawn])
    files, names = reports[1]
    assert any(k.startswith(("figures/training_", "figures/examples_")) for k in files)
    assert sum(k.endswith(".pdf") for k in files) >= 3 and sum(k.endswith(".png") for k in files) >= 5
    for jobs in (2, 3):
        assert reports[jobs][1] == names  # the same figures, in the same page order
        assert reports[jobs][0].keys() == files.keys()
        assert [k for k in files if reports[jobs][0][k] != files[k]] == []
    assert multiprocessing.active_children() == []


def test_a_pdf_drawn_twice_is_the_same_bytes(results, tmp_path):
    generate(["fake"], results=results, out=tmp_path / "a", jobs=1)
    generate(["fake"], results=results, out=tmp_path / "b", jobs=1)
    pdfs = sorted(p.name for p in (tmp_path / "a" / "figures").glob("*.pdf"))
    assert pdfs and all((tmp_path / "a" / "figures" / n).read_bytes() == (tmp_path / "b" / "figures" / n).read_bytes()
                        for n in pdfs)


def no_grid_figures(rs, *args):
    """The grid's heat maps left out: the only figures the report's own process draws."""
    return []


def test_the_workers_figures_are_made_durable_by_the_report(results, tmp_path, monkeypatch):
    """The workers skip each file's fsync inside the report's deferred block (their copy of it);
    the report fsyncs their folder with its own: once per folder, figures/ included — here written
    by the workers alone (the heat maps, drawn in the report's process, are left out)."""
    import vprbench.report.figures as figures

    monkeypatch.setattr(figures, "grid_figures", no_grid_figures)
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        if stat.S_ISDIR(os.fstat(fd).st_mode) and os.getpid() == parent:
            synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        return real_fsync(fd)

    parent = os.getpid()
    monkeypatch.setattr(os, "fsync", fsync)
    _, _, written = generate(["real"], results=results, out=tmp_path / "r", jobs=2)
    assert sorted(synced) == sorted({str(p.parent) for p in written})
    assert str(tmp_path / "r" / "figures") in synced


def failing_figure(rs, *args):
    """A drawing function that fails (module level: a worker finds it by name)."""
    raise RuntimeError("the PR figure could not be drawn")


def test_a_figure_that_fails_in_a_worker_stops_the_report_with_its_error(results, tmp_path, monkeypatch):
    import vprbench.report.figures as figures

    first = generate(["real"], results=results, out=tmp_path / "r", jobs=2)[2]
    before = {p: p.read_bytes() for p in first if p.parent.name == "figures"}
    monkeypatch.setattr(figures, "pr_figure", failing_figure)
    with pytest.raises(RuntimeError, match="the PR figure could not be drawn"):
        generate(["real"], results=results, out=tmp_path / "r", jobs=2)
    assert {p: p.read_bytes() for p in before} == before  # the previous report's figures, whole
    assert multiprocessing.active_children() == []


def test_ctrl_c_while_the_tables_are_built_leaves_no_worker(results, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report_cli, "all_tables", interrupted)
    with pytest.raises(KeyboardInterrupt):
        generate(["fake"], results=results, out=tmp_path / "r", jobs=2)
    assert multiprocessing.active_children() == []


def test_jobs_on_the_command_line(results, tmp_path, capsys):
    from vprbench.cli import main

    assert main(["report", "real", "--results", str(results), "--out", str(tmp_path / "r"), "--jobs", "2"]) == 0
    assert "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:
        main(["report", "real", "--results", str(results), "--jobs", "-1"])
    assert refused.value.code == 2
    assert "'-1': give a whole number, 0 or more" in capsys.readouterr().err


def read_marker(rs, key):
    """A drawing call that returns what the run set holds under ``key`` when it runs."""
    return rs.derived.get(key)


def test_a_figure_kept_here_sees_what_this_process_computed_after_the_workers_forked(results):
    """The grid's heat maps read the intervals the grid table computes: drawn in the report's
    process (``here``), they find them; a worker, forked before, would not (and would compute them again)."""
    from vprbench.report.figure_pool import FigurePool
    from vprbench.store.run_reader import load_runs

    rs = load_runs(["fake"], results)
    with FigurePool(rs, 2) as pool:
        pool.submit(read_marker, "marker")             # a worker: forked before the marker was set
        pool.submit(read_marker, "marker", here=True)  # this process, when the results are taken
        rs.derived["marker"] = "computed after the fork"
        assert pool.results() == [None, "computed after the fork"]
    assert multiprocessing.active_children() == []


def dying_figure(rs, *args):
    """A drawing call whose worker process dies (killed, out of memory)."""
    os._exit(1)


def test_a_worker_that_dies_gives_one_line_naming_jobs_1(results, tmp_path, monkeypatch):
    import vprbench.report.figures as figures
    from vprbench.report.figure_pool import FigureWorkerError

    monkeypatch.setattr(figures, "speed_size_figure", dying_figure)
    with pytest.raises(FigureWorkerError, match="rerun with --jobs 1"):
        generate(["real"], results=results, out=tmp_path / "r", jobs=2)
    assert multiprocessing.active_children() == []
