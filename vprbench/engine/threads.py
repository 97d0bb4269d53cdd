"""How many threads a run's torch work uses and how idle threads wait: chosen once, recorded.

The default is **one torch thread** (``threads = 1``; ``--threads N`` for more, ``--threads 0`` for
torch's own choice, one per core) and ``OMP_WAIT_POLICY=PASSIVE`` (set by the ``vprbench`` command
before torch loads, unless the environment already sets it). Why, measured on the 2-core CI-size
machine with one competing CPU-bound process (``tests/benchmarks/busy_neighbour.py``, two sessions,
the machine shared with other work):

* torch's OpenMP threads spin while they wait for each other; when a neighbour holds a core, two
  spinning threads slowed a training epoch 2.8–3.1× and a describe 2.0× (the issue that asked for
  this saw 20–30×); ``PASSIVE`` (threads sleep instead of spinning) brought that to 1.4–1.7× and
  1.6×; one thread to 1.1–1.2× for both;
* alone, two threads took 0.74–1.11× one thread's time on the epoch and 0.70–0.76× on
  EfficientNet's describe — but a run's second core is better spent on a second task (a ``--jobs`` worker
  process, :mod:`vprbench.engine.executors`), where two threads per process would make the run its
  own busy neighbour;
* the thread count changes float32 sums, so it changes trained weights and descriptors: a fixed
  default gives the same bytes for the same configuration on any machine, where "one per core"
  gave different numbers on a laptop and a server. It is never chosen by load (a benchmark whose
  numbers depend on what else ran is not reproducible); it is recorded in ``run.json``
  (``threads``, ``cpu_policy``) and keys every cache entry it can change.

The wait policy changes no number (only how a waiting thread passes its time).
"""
from __future__ import annotations

import os
import sys
from typing import Any

from vprbench.worker_processes import cpus_available

#: What an idle OpenMP thread does by default under the ``vprbench`` command.
WAIT_POLICY = "PASSIVE"

_set_by_us: dict[str, Any] = {}


def set_wait_policy() -> None:
    """``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets one; call before torch is imported
    (OpenMP reads it once, when torch loads it). Remembers whether it came in time."""
    if "OMP_WAIT_POLICY" not in os.environ:
        os.environ["OMP_WAIT_POLICY"] = WAIT_POLICY
        _set_by_us["omp_wait_policy"] = "vprbench"
    _set_by_us.setdefault("omp_wait_policy", "environment")
    _set_by_us["torch_loaded_first"] = "torch" in sys.modules


def cpu_policy(requested: int) -> dict[str, Any]:
    """What ``run.json`` records under ``cpu_policy``: the torch threads in effect and how they
    were chosen, the interop threads, the OpenMP wait policy and where it came from, the CPUs, and
    the allocator setting (:mod:`vprbench.engine.allocator`)."""
    import torch

    from vprbench.engine.allocator import allocator_policy

    policy = os.environ.get("OMP_WAIT_POLICY")
    source = _set_by_us.get("omp_wait_policy", "environment" if policy else "unset")
    if policy and _set_by_us.get("torch_loaded_first"):
        source += " (set after torch loaded: not in effect)"
    return {"torch_threads": torch.get_num_threads(), "requested": requested,
            "chosen_by": "torch's default (one per core)" if requested == 0 else "configuration",
            "interop_threads": torch.get_num_interop_threads(),
            "omp_wait_policy": policy or "unset (OpenMP's default: spin, then sleep)", "omp_wait_policy_from": source,
            "cpus_available": cpus_available(), "allocator": allocator_policy()}
