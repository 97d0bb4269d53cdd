"""How ``vprbench report`` writes its files (docs/architecture.md invariant 9): each one atomically
(temporary name, then rename), one ``fsync`` per folder instead of one per file, and the previous
report's files kept until the new ones are in place; the run's own data keeps an fsync per file.
"""
from __future__ import annotations

import os
import stat

import pytest

from tests.report_fixtures import small_real_run
from vprbench.report import cli as report_cli
from vprbench.report.cli import generate
from vprbench.store.atomic import atomic_write_text


@pytest.fixture(scope="module")
def run_root(tmp_path_factory):
    """A small real run (SeqSLAM on 30 synthetic test frames): tables, figures and an example strip."""
    return small_real_run(tmp_path_factory.mktemp("durability"), "r")


def _count_syscalls(monkeypatch):
    """Record every ``os.fsync`` (whether of a folder) and every ``os.replace`` target."""
    seen = {"files": 0, "folders": 0, "replaced": []}
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        seen["folders" if stat.S_ISDIR(os.fstat(fd).st_mode) else "files"] += 1
        return real_fsync(fd)

    def replace(src, dst, *a, **k):
        seen["replaced"].append(os.path.abspath(dst))
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return seen


def test_the_report_fsyncs_each_folder_once_not_each_file(run_root, monkeypatch):
    seen = _count_syscalls(monkeypatch)
    _, _, written = generate(["r"], results=run_root)
    folders = {p.parent for p in written}
    assert len(written) >= 30 and len(folders) == 3  # the run folder, tables/, figures/
    assert seen["files"] == 0, f"{seen['files']} files fsynced one by one"
    assert seen["folders"] == len(folders)


def test_every_report_file_is_renamed_into_place(run_root, monkeypatch):
    """No file of the report is written in place (the example strip was: a crash left half a PNG)."""
    seen = _count_syscalls(monkeypatch)
    _, _, written = generate(["r"], results=run_root)
    assert any(p.name.startswith("examples_") for p in written)
    assert [str(p) for p in written if os.path.abspath(p) not in seen["replaced"]] == []


def test_a_report_that_fails_midway_keeps_the_previous_files(run_root, monkeypatch):
    _, _, first = generate(["r"], results=run_root)
    before = {p: p.read_bytes() for p in first if p.parent.name == "figures"}
    assert before

    def broken(*args, **kwargs):
        raise RuntimeError("interrupted while drawing")

    monkeypatch.setattr(report_cli, "_submit_figures", broken)
    with pytest.raises(RuntimeError):
        generate(["r"], results=run_root)
    assert {p: p.read_bytes() for p in before if p.is_file()} == before  # old figures, whole


def test_stale_files_go_once_the_new_report_is_written(run_root):
    stale = run_root / "r" / "figures" / "old_figure.png"
    stale.write_bytes(b"x")
    _, _, written = generate(["r"], results=run_root)
    assert not stale.exists() and all(p.is_file() for p in written)


def test_the_runs_own_files_keep_an_fsync_each(tmp_path, monkeypatch):
    from vprbench.store.atomic import derived_files

    seen = _count_syscalls(monkeypatch)
    atomic_write_text(tmp_path / "metrics.csv", "a\n1\n")
    assert (seen["files"], seen["folders"]) == (1, 0)
    with pytest.raises(ValueError):
        with derived_files():
            atomic_write_text(tmp_path / "sub" / "report.md", "x")
            atomic_write_text(tmp_path / "sub" / "report.html", "y")
            raise ValueError("a failure after two files")
    # the two derived files: no fsync each, their folder fsynced once even though the block failed
    assert (seen["files"], seen["folders"]) == (1, 1)
    assert (tmp_path / "sub" / "report.md").read_text() == "x"


def test_the_collector_runs_less_while_a_report_is_written_and_is_restored(run_root, monkeypatch):
    """Drawing allocates artists by the hundred thousand: during the report the objects alive before
    it are frozen out of the collector's passes and its youngest generation waits for 10,000
    allocations (Python's 700 cost a tenth of the report's CPU); both undone afterwards, also on a failure."""
    import gc

    seen = {}
    real = report_cli.all_tables

    def spy(*args, **kwargs):
        seen.update(threshold=gc.get_threshold()[0], frozen=gc.get_freeze_count())
        return real(*args, **kwargs)

    monkeypatch.setattr(report_cli, "all_tables", spy)
    before = gc.get_threshold()
    generate(["r"], results=run_root, figures=False)
    assert seen["threshold"] >= 10_000 and seen["frozen"] > 1000
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0

    def broken(*args, **kwargs):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(report_cli, "all_tables", broken)
    with pytest.raises(RuntimeError):
        generate(["r"], results=run_root)
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0


def test_a_callers_frozen_objects_stay_frozen_after_a_report(run_root):
    """``gc.unfreeze`` thaws every frozen object, not only the report's: a program that froze its
    own (e.g. before forking workers) finds them still frozen after ``generate``."""
    import gc

    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        generate(["r"], results=run_root, figures=False)
        assert frozen > 0 and gc.get_freeze_count() > frozen // 2  # (a frozen object freed meanwhile leaves the count)
    finally:
        gc.unfreeze()
