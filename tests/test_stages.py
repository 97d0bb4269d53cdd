"""Where a run's time goes: the stage clock, the stage table in run.json, and its report table."""
import json

import numpy as np
import pandas as pd
import pytest
from test_runner import make_route

import vprbench.engine.runner as runner_mod
from vprbench.engine.unit_writer import Writer
from vprbench import stages
from vprbench.engine.config import build_config
from vprbench.report.cli import generate
from vprbench.store import run_format as fmt


class FakeTime:
    """perf_counter / process_time that advance only when told to."""

    def __init__(self):
        self.wall, self.cpu = 100.0, 10.0

    def advance(self, wall, cpu=None):
        self.wall += wall
        self.cpu += wall if cpu is None else cpu


@pytest.fixture
def fake_time(monkeypatch):
    t = FakeTime()
    monkeypatch.setattr(stages.time, "perf_counter", lambda: t.wall)
    monkeypatch.setattr(stages.time, "process_time", lambda: t.cpu)
    return t


def test_nested_stages_are_counted_once(fake_time):
    with stages.recording("fit") as clock:
        fake_time.advance(2.0)
        with stages.stage("frames"):
            fake_time.advance(3.0, cpu=1.0)
            with stages.stage("frames"):  # re-entered: still frames
                fake_time.advance(1.0)
        fake_time.advance(0.5)
        with stages.stage("diagnostics"):
            fake_time.advance(4.0)
    assert clock.seconds == {"fit": 2.5, "frames": 4.0, "diagnostics": 4.0}
    assert clock.cpu_seconds == {"fit": 2.5, "frames": 2.0, "diagnostics": 4.0}
    assert sum(clock.seconds.values()) == 10.5  # the block's whole wall time, once


def test_stages_outside_a_recording_record_nothing(fake_time):
    with stages.stage("frames"):
        fake_time.advance(1.0)
    with stages.recording() as clock:
        pass
    assert clock.seconds == {}


def test_a_recording_ends_with_its_block(fake_time):
    with stages.recording() as outer:
        with stages.recording("describe") as inner:  # a task run by the in-process executor
            with stages.stage("frames"):
                fake_time.advance(1.0)
        with stages.stage("writing"):
            fake_time.advance(2.0)
    assert inner.seconds == {"describe": 0.0, "frames": 1.0} and outer.seconds == {"writing": 2.0}


def test_the_run_records_its_stage_table_and_metrics_csv_holds_no_timing(tmp_path):
    route = make_route(tmp_path / "route")
    cfg = build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad"], datasets=[str(route)])
    summary = runner_mod.run(cfg, tmp_path / "out")
    timings = json.loads((summary.path / "run.json").read_text())["timings"]
    for key in fmt.STAGE_TIMING_KEYS:
        assert key in timings
    unit = timings["stages"]["route/seqslam-sad"]
    assert {"frames", "describe", "distances", "seqslam", "single", "metrics"} <= set(unit)
    assert {"preflight", "writing", "other"} <= set(timings["stages"]["run"])
    assert set(unit) <= set(fmt.STAGE_NAMES) and set(timings["stages"]["run"]) <= set(fmt.STAGE_NAMES)
    assert all(v >= 0 for v in unit.values())
    # In one process the stages (from preflight on) account for the run's wall time, which holds
    # total_seconds (counted from after the preflight) and the preflight.
    run_stages = timings["stages"]["run"]
    in_run = sum(unit.values()) + sum(v for k, v in run_stages.items() if k != "startup")
    assert timings["total_seconds"] <= in_run + 0.01
    assert in_run - run_stages["preflight"] <= timings["total_seconds"] + 1.0
    assert timings["stage_totals"]["frames"] == pytest.approx(unit["frames"], abs=1e-3)
    columns = set(pd.read_csv(summary.path / "metrics.csv").columns)
    assert not columns & set(fmt.STAGE_NAMES) and "seconds" not in " ".join(columns)

    _, tables, _ = generate([str(summary.path)], figures=False, formats=("md",))
    table = next(t for t in tables if t.name == "stages")
    assert list(table.display.index) == ["seqslam-sad — route", "run (not per method)", "all (wall s)", "all (CPU s)"]
    assert "frames" in table.display.columns and table.display.loc["all (wall s)", "all stages"] != ""
    assert np.isclose(table.data[table.data["key"] == "route/seqslam-sad"]["seconds"].sum(), sum(unit.values()))


def test_a_resumed_run_adds_up_its_segments(tmp_path, monkeypatch):
    route = make_route(tmp_path / "route")
    cfg = build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad"], datasets=[str(route)])
    real = Writer.cell
    calls = []

    def stop_after_one(self, *a, **k):
        if calls:
            raise KeyboardInterrupt
        calls.append(1)
        return real(self, *a, **k)

    monkeypatch.setattr(Writer, "cell", stop_after_one)
    with pytest.raises(KeyboardInterrupt):
        runner_mod.run(cfg, tmp_path / "out", run_id="r")
    first = json.loads((tmp_path / "out" / "r" / "run.json").read_text())["timings"]["stages"]
    monkeypatch.setattr(Writer, "cell", real)
    runner_mod.run(build_config(None, ["dataset.tolerance=1"], methods=["seqslam-sad"], datasets=[str(route)]),
                   tmp_path / "out", run_id="r")
    second = json.loads((tmp_path / "out" / "r" / "run.json").read_text())["timings"]["stages"]
    assert second["run"]["preflight"] > first["run"]["preflight"]  # both segments' preflights
    assert second["route/seqslam-sad"]["describe"] >= first["route/seqslam-sad"]["describe"]
