"""A busy neighbour's cost (issue 20 item 5): the slowdown of a training epoch, a describe and a
tiled cell when one other CPU-bound process runs on the machine, under each thread setting.

``python tests/benchmarks/busy_neighbour.py [--repeat 3]`` prints one line per
(workload, setting): the median time alone, with one competitor (a pure-Python busy loop, the
commonest neighbour), and their ratio. Every (workload, setting) runs in a fresh interpreter,
because the OpenMP wait policy is read once, when torch loads ``libgomp``; inside it the
measurements alternate alone / with the competitor, so a change in the machine's load touches both.
On a shared machine, run it in a session of its own whose scheduling group has a higher priority
(``setsid sh -c 'echo -15 > /proc/self/autogroup; exec python …'``, root only, where the kernel groups
by session: ``/proc/sys/kernel/sched_autogroup_enabled``), so that the measurement and its
competitor, and not the other tenants, are the contest; say so beside the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

#: setting name → (environment, torch threads, BLAS threads)
SETTINGS = {
    "2 threads (spin-wait default)": ({}, 2, 2),  # torch's default on a 2-core machine, before issue 20
    "2 threads + OMP_WAIT_POLICY=PASSIVE": ({"OMP_WAIT_POLICY": "PASSIVE"}, 2, 2),
    "1 thread": ({}, 1, 1),
    "1 thread + OMP_WAIT_POLICY=PASSIVE": ({"OMP_WAIT_POLICY": "PASSIVE"}, 1, 1),  # vprbench's default
}
#: The setting a run uses unless told otherwise (vprbench.engine.threads).
DEFAULT_SETTING = "1 thread + OMP_WAIT_POLICY=PASSIVE"
WORKLOADS = ("epoch", "describe", "tiled")
#: The competitor: a pure-Python busy loop that ends with the process that started it.
HOG = "import os\nparent = os.getppid()\nwhile os.getppid() == parent:\n    pass"


def _workload(name: str):
    """The callable timed for ``name`` (built once; each call is one measurement)."""
    import numpy as np

    rng = np.random.default_rng(0)
    if name == "epoch":  # one MDFL training epoch (quick profile's batch) on 256 frames of 64×64
        from vprbench import TrainSet
        from vprbench.methods.mdfl import MDFL

        frames = rng.integers(0, 256, (256, 64, 64, 3), dtype=np.uint8)
        train = TrainSet(frames, np.arange(256) % 4, ["spring", "summer", "fall", "winter"])
        return lambda: MDFL({"epochs": 1, "batch_size": 64, "validation_share": 0.0}, seed=0).fit(train)
    if name == "describe":  # EfficientNet-Lite0 on 32 frames of 224×224 (the default run's describe)
        from vprbench.plugins.method_registry import create_method

        method = create_method("effnet-lite0")
        method.prepare()
        frames = rng.integers(0, 256, (32, 224, 224, 3), dtype=np.uint8)
        return lambda: method.describe(frames)
    if name == "tiled":  # a cell above TILED_CELLS: single-image k-NN and SeqSLAM from descriptors
        from vprbench.scoring.cell_scoring import TILED_CELLS, evaluate_cell_from_descriptors
        from vprbench.scoring.ground_truth import GroundTruth
        from vprbench.scoring.matching import SeqSLAMConfig

        n = int(TILED_CELLS ** 0.5) + 100
        ref = rng.standard_normal((n, 256)).astype(np.float32)
        query = (ref + 0.5 * rng.standard_normal((n, 256))).astype(np.float32)
        gt = GroundTruth.aligned(n, n, 1)
        return lambda: evaluate_cell_from_descriptors(ref, query, "cosine", gt, SeqSLAMConfig())
    raise ValueError(name)


def child(workload: str, torch_threads: int, repeat: int) -> None:
    """Runs in the measuring interpreter: alone / with a competitor, alternating, ``repeat`` times."""
    import torch

    torch.set_num_threads(torch_threads)
    fn = _workload(workload)
    fn()  # warm-up: first-call allocations, lazy imports
    alone, busy = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        alone.append(time.perf_counter() - t0)
        hog = subprocess.Popen([sys.executable, "-c", HOG])
        try:
            time.sleep(0.2)  # the competitor is running before the clock starts
            t0 = time.perf_counter()
            fn()
            busy.append(time.perf_counter() - t0)
        finally:
            hog.kill()
            hog.wait()
    print(json.dumps({"alone": alone, "busy": busy, "threads": torch.get_num_threads(),
                      "wait_policy": os.environ.get("OMP_WAIT_POLICY", "")}))


def measure(workload: str, setting: str, repeat: int = 3) -> dict:
    """Median seconds alone and with one competitor, and their ratio, for one workload and setting."""
    env_extra, torch_threads, blas_threads = SETTINGS[setting]
    env = {**os.environ, **env_extra, "OMP_NUM_THREADS": str(blas_threads), "MKL_NUM_THREADS": str(blas_threads),
           "OPENBLAS_NUM_THREADS": str(blas_threads)}
    env.pop("OMP_WAIT_POLICY", None) if "OMP_WAIT_POLICY" not in env_extra else None
    cmd = [sys.executable, __file__, "--child", workload, str(torch_threads), str(repeat)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, timeout=3600)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    alone, busy = statistics.median(got["alone"]), statistics.median(got["busy"])
    return {"workload": workload, "setting": setting, "alone_s": alone, "busy_s": busy, "slowdown": busy / alone,
            "runs": got}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workloads", default=",".join(WORKLOADS))
    parser.add_argument("--settings", default=",".join(SETTINGS))
    parser.add_argument("--json", help="also write every measurement to this file")
    args = parser.parse_args()
    rows = []
    for w in args.workloads.split(","):
        for s in args.settings.split(","):
            r = measure(w, s, args.repeat)
            rows.append(r)
            print(f"{w:<9} {s:<36} alone {r['alone_s']:7.2f} s   with a competitor {r['busy_s']:7.2f} s   "
                  f"slowdown {r['slowdown']:5.2f}x", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
