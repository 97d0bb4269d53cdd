"""CPU time of the commands that should be instant (issue 20 item 6): ``vprbench --help``,
``vprbench list`` and ``vprbench datasets --help``, each in a fresh interpreter.

Run: ``pytest tests/benchmarks/test_cli_speed.py --benchmark-enable -q``. The figure is CPU time
(user + system of the child process, so other processes on a shared machine barely move it),
reported as a ratio to the limit of 0.5 s; ``python -c "import numpy"`` is measured in the same
process as the floor every command pays (the interpreter and NumPy).
"""
from __future__ import annotations

import resource
import subprocess
import sys

import pytest

LIMIT_CPU_S = 0.5


def child_cpu(argv: list[str]) -> float:
    """User + system CPU seconds of one child process running ``argv``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, timeout=120)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


@pytest.mark.parametrize("args", [["--help"], ["list"], ["datasets", "--help"]], ids=lambda a: " ".join(a))
def test_instant_command_cpu(benchmark, args):
    # A timing, so only under --benchmark-enable: on a loaded machine `list` read 0.57 s in the plain
    # suite (CI, exit 1). What keeps these commands instant in every run is deterministic:
    # tests/test_imports.py checks they import none of pandas, SciPy, torch or matplotlib.
    if benchmark.disabled:
        pytest.skip("a timing: run with --benchmark-enable")
    argv = [sys.executable, "-m", "vprbench.cli", *args]
    floor = min(child_cpu([sys.executable, "-c", "import numpy"]) for _ in range(3))
    cpu = benchmark.pedantic(lambda: min(child_cpu(argv) for _ in range(3)), rounds=3, iterations=1)
    benchmark.extra_info.update(cpu_s=cpu, floor_numpy_s=floor, ratio_to_limit=cpu / LIMIT_CPU_S)
    assert cpu <= LIMIT_CPU_S, f"vprbench {' '.join(args)}: {cpu:.2f} s CPU (limit {LIMIT_CPU_S} s)"
