"""A run killed without cleanup (``kill -9``, or a SIGTERM nobody handles) leaves no ``--jobs``
worker behind: before, killing a 27,592-frame route's driver left its two workers computing on,
holding 4 GB, until they were killed by hand."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from test_runner import make_route

HOLDING_PLUGIN = '''
import os, time
import numpy as np
from vprbench import Method, register_method


@register_method("holding-sad")
class HoldingSAD(Method):
    """Writes its worker's pid, then describes for a minute (a long cell of a long route)."""
    metric = "l1"
    device_dependent = False

    @property
    def input_size(self):
        return (16, 8)

    def describe(self, frames):
        with open(os.environ["HOLD_PIDS"], "a") as fh:
            fh.write(f"{os.getpid()}\\n")
        time.sleep(60)
        return frames.reshape(len(frames), -1).astype(np.float32)
'''


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie has exited (its parent has not reaped it yet)
        return fh.read().rsplit(")", 1)[1].split()[0] != "Z"


def test_workers_exit_when_the_run_is_killed(tmp_path, monkeypatch):
    monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / "cache"))
    pids = tmp_path / "pids"
    monkeypatch.setenv("HOLD_PIDS", str(pids))
    route = make_route(tmp_path / "route", conditions=("a", "b"), n=30)
    plugin = tmp_path / "holding.py"
    plugin.write_text(HOLDING_PLUGIN)
    proc = subprocess.Popen([sys.executable, "-m", "vprbench.cli", "run", "--plugin", str(plugin), "--methods",
                             "holding-sad", "--datasets", str(route), "--jobs", "2", "--out", str(tmp_path / "out")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300  # a loaded machine starts workers slowly
    while time.monotonic() < deadline and not (pids.is_file() and pids.read_text().strip()):
        assert proc.poll() is None, "the run ended before its worker described"
        time.sleep(0.1)
    worker = int(pids.read_text().split()[0])
    assert worker != proc.pid and _alive(worker)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and _alive(worker):
        time.sleep(0.2)
    alive = _alive(worker)
    if alive:
        os.kill(worker, signal.SIGKILL)
    assert not alive, f"worker {worker} of the killed run was still running 20 s after its run was killed"
