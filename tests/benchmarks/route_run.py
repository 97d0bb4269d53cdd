"""A whole run over a long four-condition route: ``seqslam-sad`` on all six pairs, with its CPU time
and peak memory (docs/large-datasets.md, "Nordland's length").

Run as a script::

    python tests/benchmarks/route_run.py --frames 5000            # then 10000; 27592 is Nordland's length
    python tests/benchmarks/route_run.py --frames 20000 --set matcher.memory_mb=1024

It runs ``vprbench run --methods seqslam-sad --datasets synthetic-seasons`` with every frame a test
frame (``dataset.train_frames=0``, ``dataset.test_frames=FRAMES``) rendered natively at 64×32
(``dataset.width``/``height``: the size ``seqslam-sad`` describes, so no frame is resized), into a
fresh cache and run folder under ``--scratch``, and samples the resident memory of the command's
whole process tree (the run and its ``--jobs`` workers) every 0.2 s. Each pair of a route longer
than 5000 frames is a tiled cell (above ``TILED_CELLS``).

Prints one JSON line: wall and CPU seconds of the command (user + system, all its processes), the
peak of the tree's summed RSS, the largest single process's peak RSS (what ``/usr/bin/time -v``
reports as its maximum resident set size), and the run's stage table (``run.json`` ``timings``).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            kids.setdefault(ppid, []).append(int(d))
    return kids


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def tree_rss_mb(pid: int) -> list[float]:
    """RSS (MiB) of ``pid`` and every process below it."""
    kids, todo, out = _children(), [pid], []
    while todo:
        p = todo.pop()
        out.append(_rss_mb(p))
        todo += kids.get(p, [])
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=5000, help="frames per condition (default 5000)")
    p.add_argument("--scratch", default="/tmp/vprbench-route", help="cache and run folder (emptied first)")
    p.add_argument("--set", action="append", default=[], help="more --set KEY=VALUE for the run")
    p.add_argument("--jobs", type=int, help="--jobs for the run (default: the run's own)")
    args = p.parse_args(argv)
    scratch = Path(args.scratch)
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    cmd = [sys.executable, "-m", "vprbench.cli", "run", "--methods", "seqslam-sad", "--datasets", "synthetic-seasons",
           "--out", str(scratch / "runs"), "--set", "dataset.train_frames=0", "--set", f"dataset.test_frames={args.frames}",
           "--set", "dataset.width=64", "--set", "dataset.height=32", *[x for s in args.set for x in ("--set", s)],
           *(["--jobs", str(args.jobs)] if args.jobs else [])]
    env = {**os.environ, "VPRBENCH_CACHE": str(scratch / "cache")}
    t0 = time.time()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    peak_sum = peak_one = 0.0
    while proc.poll() is None:
        rss = tree_rss_mb(proc.pid)
        peak_sum, peak_one = max(peak_sum, sum(rss)), max(peak_one, max(rss, default=0.0))
        time.sleep(0.2)
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    runs = sorted((scratch / "runs").glob("*/run.json"))
    timings = json.loads(runs[-1].read_text()).get("timings", {}) if runs else {}
    figures = {"frames": args.frames, "rc": proc.returncode, "wall_s": round(time.time() - t0, 1),
               "cpu_s": round(use.ru_utime + use.ru_stime, 1), "peak_tree_rss_mb": round(peak_sum),
               "peak_one_process_rss_mb": round(max(peak_one, use.ru_maxrss / 1024)),
               "loadavg_after": round(os.getloadavg()[0], 2), "sets": args.set,
               "stages_cpu": timings.get("stage_totals_cpu"), "stages": timings.get("stage_totals")}
    print(json.dumps(figures), flush=True)
    return figures


if __name__ == "__main__":
    main()
