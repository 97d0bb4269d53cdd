"""One cell of a long route, scored end to end by the tiled path, with its time and peak memory.

Run as a script (one process per measurement, so the peak RSS is this cell's alone)::

    python tests/benchmarks/route_cell.py --frames 20000 --width 32 --height 16
    python tests/benchmarks/route_cell.py --frames 20000 --code /path/to/old/checkout   # the "before"

It generates two traversals of a route (``--frames`` frames each: smooth random grey images, the
query traversal a noisy, brightness-shifted revisit), turns them into ``seqslam-sad`` descriptors
(8-px patch normalisation, ``width × height`` pixels, metric ``l1``) and scores the pair as
``vprbench run`` scores a cell above the dense threshold: ``evaluate_cell_from_descriptors`` (single
image from blocked k-NN, SeqSLAM tiled, every metric). ``--code DIR`` puts ``DIR`` first on
``sys.path``, so the same measurement runs against another checkout of vprbench (the module paths of
the layout before the rooms — ``vprbench.evaluate``, ``vprbench.ground_truth`` — are found too).

Prints one JSON line: seconds of the cell, peak RSS of the process (``ru_maxrss``) and RSS before the
cell, the metrics of both matchers (so two checkouts can be compared number for number), the tiled
plan where the code reports it, threads, load average, and which vprbench ran.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import resource
import sys
import time


def route_descriptors(frames: int, width: int, height: int, patch: int = 8, seed: int = 0):
    """``(ref, query)`` ``(frames, width·height)`` float32 seqslam-sad descriptors of one route."""
    import numpy as np

    rng = np.random.default_rng(seed)
    out = []
    # Places along the route: coarse images that change smoothly (AR(1), correlation 0.9 frame to
    # frame), upsampled 4×: neighbouring frames look alike, frames 30 apart do not.
    coarse = np.empty((frames, height // 4, width // 4), np.float32)
    coarse[0] = rng.standard_normal(coarse.shape[1:])
    step = rng.standard_normal(coarse.shape).astype(np.float32) * np.float32(np.sqrt(1 - 0.9**2))
    for t in range(1, frames):
        coarse[t] = 0.9 * coarse[t - 1] + step[t]
    places = np.repeat(np.repeat(coarse, 4, axis=1), 4, axis=2)
    for gain, noise in ((1.0, 0.5), (0.7, 0.9)):  # reference; query: darker and noisier
        img = 128 + 40 * gain * places + 40 * noise * rng.standard_normal(places.shape).astype(np.float32)
        img = np.clip(img, 0, 255).astype(np.uint8).astype(np.float32)
        x = img.reshape(frames, height // patch, patch, width // patch, patch)
        mean = x.mean(axis=(2, 4), keepdims=True)
        std = x.std(axis=(2, 4), keepdims=True, ddof=1)
        z = np.divide(x - mean, std, out=np.zeros_like(x), where=std > 1e-6)
        out.append(np.ascontiguousarray(z.reshape(frames, -1), dtype=np.float32))
        del img, x, z
    return out[0], out[1]


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=20000, help="frames per traversal (default 20000)")
    p.add_argument("--width", type=int, default=32, help="seqslam-sad image width (default 32)")
    p.add_argument("--height", type=int, default=16, help="seqslam-sad image height (default 16)")
    p.add_argument("--threads", type=int, default=1, help="torch (and kernel) threads (default 1)")
    p.add_argument("--code", help="a vprbench checkout to measure instead of the installed one")
    p.add_argument("--dense", action="store_true", help="score the cell through the dense path instead")
    p.add_argument("--memory-mb", type=float, help="the tiled matcher's budget in MiB (default: the code's own)")
    args = p.parse_args(argv)
    if args.code:
        sys.path.insert(0, os.path.abspath(args.code))
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    import vprbench

    root = os.path.dirname(os.path.abspath(vprbench.__file__))
    if os.path.isdir(os.path.join(root, "scoring")):  # the layout in rooms
        import importlib

        renamed = os.path.isfile(os.path.join(root, "scoring", "cell_scoring.py"))  # scoring/cell.py before
        used = importlib.import_module("vprbench.scoring.cell_scoring" if renamed else "vprbench.scoring.cell")
        evaluate_cell, evaluate_cell_from_descriptors = used.evaluate_cell, used.evaluate_cell_from_descriptors
        from vprbench.scoring.distances import pairwise_distances
        from vprbench.scoring.ground_truth import GroundTruth
        from vprbench.scoring.matching import SeqSLAMConfig
    else:  # the flat layout before it
        from vprbench.distances import pairwise_distances
        from vprbench.evaluate import evaluate_cell, evaluate_cell_from_descriptors
        from vprbench.ground_truth import GroundTruth
        from vprbench.matching import SeqSLAMConfig
        from vprbench import evaluate as used
    # An editable install's import hook can serve a module the checkout lacks from elsewhere: refuse.
    if not os.path.abspath(used.__file__).startswith(root + os.sep):
        raise SystemExit(f"route_cell: {used.__name__} came from {used.__file__}, not from {root}")

    t0 = time.perf_counter()
    ref, query = route_descriptors(args.frames, args.width, args.height)
    gen_s = time.perf_counter() - t0
    gt = GroundTruth.aligned(len(ref), len(query), 1)
    rss_before = _rss_mb()
    info: dict = {}
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    c0 = time.process_time()
    settings_api = "settings" in inspect.signature(evaluate_cell_from_descriptors).parameters
    if settings_api:  # the code since CellSettings: one settings object instead of loose options
        from vprbench.scoring.settings import CellSettings

        settings = CellSettings(SeqSLAMConfig(), "ratio", memory_mb=args.memory_mb)
    if args.dense:
        rows, _ = (evaluate_cell(pairwise_distances(ref, query, "l1"), gt, settings) if settings_api else
                   evaluate_cell(pairwise_distances(ref, query, "l1"), gt, SeqSLAMConfig(), "ratio"))
    else:
        budget = {} if args.memory_mb is None else {"memory_mb": args.memory_mb}
        if settings_api:
            rows, _ = evaluate_cell_from_descriptors(ref, query, "l1", gt, settings, info=info)
        elif "info" in inspect.signature(evaluate_cell_from_descriptors).parameters:
            rows, _ = evaluate_cell_from_descriptors(ref, query, "l1", gt, SeqSLAMConfig(), "ratio", info=info, **budget)
        else:  # code before the info argument: its plan for this cell, from its own planner
            rows, _ = evaluate_cell_from_descriptors(ref, query, "l1", gt, SeqSLAMConfig(), "ratio", **budget)
            tiled = importlib.import_module(used.__name__.rsplit(".", 1)[0] + ".seqslam_tiled")
            p = tiled.plan(len(ref), SeqSLAMConfig(), metric="l1", n_query=len(query), **budget)
            n_chunks = -(-len(query) // p["chunk"])
            info = {"chunk": p["chunk"], "n_chunks": n_chunks, "kept_chunks": min(p["keep"], n_chunks),
                    "recomputed_chunks": n_chunks - min(p["keep"], n_chunks),
                    "memory_mb": args.memory_mb or "default of that code"}
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    figures = {
        "frames": args.frames, "dim": ref.shape[1], "path": "dense" if args.dense else "tiled",
        "seconds": round(seconds, 2), "cpu_seconds": round(cpu, 2),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "rss_before_cell_mb": round(rss_before, 1), "generate_s": round(gen_s, 1),
        "threads": torch.get_num_threads(), "loadavg_before_after": [round(load, 2), round(os.getloadavg()[0], 2)],
        "vprbench": os.path.dirname(os.path.abspath(vprbench.__file__)),
        "plan": {k: v for k, v in info.items() if k in ("chunk", "n_chunks", "kept_chunks", "recomputed_chunks",
                                                        "memory_mb", "memory_from")},
        "phases_s": {k: round(v, 2) for k, v in info.get("seconds", {}).items()},
        "metrics": {m: {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in r.items()
                        if isinstance(v, (int, float, str))} for m, r in rows.items()},
    }
    print(json.dumps(figures), flush=True)
    return figures


if __name__ == "__main__":
    main()
