"""A whole run over a long four-condition route: ``seqslam-sad`` on all six pairs, with its CPU time
and peak memory (docs/large-datasets.md, "Nordland's length").

Run as a script::

    python tests/benchmarks/route_run.py --frames 5000            # then 10000; 27592 is Nordland's length
    python tests/benchmarks/route_run.py --frames 20000 --set matcher.memory_mb=1024
    python tests/benchmarks/route_run.py --frames 27592 --dim 4096     # a 4096-D float descriptor instead

It runs ``vprbench run --methods seqslam-sad --datasets synthetic-seasons`` with every frame a test
frame (``dataset.train_frames=0``, ``dataset.test_frames=FRAMES``) rendered natively at 64×32
(``dataset.width``/``height``: the size ``seqslam-sad`` describes, so no frame is resized), into a
fresh cache and run folder under ``--scratch``, and samples the resident memory of the command's
whole process tree (the run and its ``--jobs`` workers) every 0.2 s. Each pair of a route longer
than 5000 frames is a tiled cell (above ``TILED_CELLS``).

``--dim D`` measures the same route with a ``D``-dimensional float32 descriptor instead: it first
writes an HDF5 descriptor file (:func:`write_route_descriptors`, the matrix layout of
:mod:`vprbench.store.descriptor_files`, one row per test frame of every condition, named as the
route names its frames), then runs ``--methods precomputed --set precomputed.file=… --set
precomputed.metric=l2`` on the same route. That method reads no frame, so no frame is rendered
(``frame_files`` in the output counts the frame cache's files: 0). The file's generation is not
part of the run's figures (``generate_cpu_s`` apart). It also prints the run's own process's peak
RSS (``peak_driver_rss_mb``: under ``--jobs N`` the workers describe and score, the driver writes),
the AUC range of each matcher, and the file's size.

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

import numpy as np

#: The route's dataset parameters (besides ``dataset.test_frames``): every frame a test frame, 64×32.
ROUTE_PARAMS = {"train_frames": 0, "width": 64, "height": 32}


def write_route_descriptors(path: Path, frames: int, dim: int, *, seed: int = 0, latent: int = 32,
                            chunk: int = 1024) -> dict:
    """Write ``D = dim`` float32 descriptors of every test frame of the route (``synthetic-seasons``
    with :data:`ROUTE_PARAMS` and ``frames`` test frames per condition) to the HDF5 file ``path``,
    in blocks of ``chunk`` rows (bounded memory: a block of ``chunk × dim`` floats at a time).

    A frame at route position ``s`` (in frame spacings, ``Dataset.positions``) of condition ``c``
    gets ``g_c · z(s) W + a_c + σ_c · u V_c + 0.3 ε``: ``z`` a ``latent``-dimensional AR(1) walk
    along the route (correlation 0.9 per frame spacing, linearly interpolated between spacings), so
    neighbouring places look alike and places 20 frames apart do not; ``W`` a fixed ``(latent, dim)``
    projection; the condition's gain ``g_c``, offset ``a_c`` and appearance directions ``V_c``
    ``(latent, dim)``, weighted by ``σ_c`` with per-frame ``u`` ``(latent,)``; ``ε`` ``(dim,)`` per
    frame. The per-frame variation lies mostly in ``latent`` directions, as a real descriptor's
    does, so the task is about as hard at any ``dim`` (AUCs neither 0 nor 1). Seeded by ``seed``.
    Returns ``{"rows", "dim", "bytes", "generate_cpu_s"}``.
    """
    import h5py

    from vprbench.plugins.dataset_registry import get_dataset

    c0 = time.process_time()
    ds = get_dataset("synthetic-seasons", **ROUTE_PARAMS, test_frames=frames)
    rng = np.random.default_rng([seed, dim])
    walk = np.empty((ds.n_total + 2, latent), np.float32)
    walk[0] = rng.standard_normal(latent, dtype=np.float32)
    steps = rng.standard_normal(walk.shape, dtype=np.float32) * np.float32(np.sqrt(1 - 0.9**2))
    for t in range(1, len(walk)):
        walk[t] = 0.9 * walk[t - 1] + steps[t]
    project = rng.standard_normal((latent, dim), dtype=np.float32) / np.float32(np.sqrt(latent))
    names = [n for c in ds.conditions for n in ds.image_names(c, "test")]
    with h5py.File(path, "w") as f:
        f.create_dataset("names", data=np.array(names, dtype=object), dtype=h5py.string_dtype())
        out = f.create_dataset("descriptors", (len(names), dim), np.float32, chunks=(min(256, len(names)), dim))
        f.attrs["metric"] = "l2"
        f.attrs["method"] = f"route_run.write_route_descriptors(dim={dim}, seed={seed})"
        row = 0
        for k, c in enumerate(ds.conditions):
            gain, noise = 1.0 - 0.1 * k, 0.9 + 0.15 * k
            offset = 0.5 * rng.standard_normal(dim, dtype=np.float32)
            looks = rng.standard_normal((latent, dim), dtype=np.float32) / np.float32(np.sqrt(latent))
            s = ds.positions(c)[ds.indices(c, "test")] / ds.spacing_m
            for i in range(0, len(s), chunk):
                at = np.clip(s[i:i + chunk], 0, len(walk) - 1.001)
                lo = np.floor(at).astype(np.int64)
                w = (at - lo).astype(np.float32)[:, None]
                z = (1 - w) * walk[lo] + w * walk[lo + 1]
                block = gain * (z @ project) + offset
                block += np.float32(noise) * (rng.standard_normal((len(block), latent), dtype=np.float32) @ looks)
                block += np.float32(0.3) * rng.standard_normal(block.shape, dtype=np.float32)
                out[row:row + len(block)] = block
                row += len(block)
    return {"rows": len(names), "dim": dim, "bytes": Path(path).stat().st_size,
            "generate_cpu_s": round(time.process_time() - c0, 1)}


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


def _auc_range(runs: list[Path]) -> dict[str, list[float]]:
    """Matcher → ``[lowest, highest]`` AUC over the run's pairs (``metrics.csv``)."""
    import csv

    if not runs or not (runs[-1].parent / "metrics.csv").is_file():
        return {}
    out: dict[str, list[float]] = {}
    with open(runs[-1].parent / "metrics.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row.get("auc"):
                lo, hi = out.get(row["matcher"], [1.0, 0.0])
                out[row["matcher"]] = [min(lo, float(row["auc"])), max(hi, float(row["auc"]))]
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=5000, help="frames per condition (default 5000)")
    p.add_argument("--scratch", default="/tmp/vprbench-route", help="cache and run folder (emptied first)")
    p.add_argument("--set", action="append", default=[], help="more --set KEY=VALUE for the run")
    p.add_argument("--jobs", type=int, help="--jobs for the run (default: the run's own)")
    p.add_argument("--dim", type=int, help="score a generated DIM-D float32 descriptor (precomputed) instead of "
                                           "seqslam-sad (e.g. 4096)")
    args = p.parse_args(argv)
    scratch = Path(args.scratch)
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    method, generated = ["seqslam-sad"], {}
    if args.dim:
        generated = write_route_descriptors(scratch / "descriptors.h5", args.frames, args.dim)
        method = ["precomputed", "--set", f"precomputed.file={scratch / 'descriptors.h5'}",
                  "--set", "precomputed.metric=l2"]
    cmd = [sys.executable, "-m", "vprbench.cli", "run", "--methods", *method, "--datasets", "synthetic-seasons",
           "--out", str(scratch / "runs"), "--set", "dataset.train_frames=0", "--set", f"dataset.test_frames={args.frames}",
           "--set", "dataset.width=64", "--set", "dataset.height=32", *[x for s in args.set for x in ("--set", s)],
           *(["--jobs", str(args.jobs)] if args.jobs else [])]
    env = {**os.environ, "VPRBENCH_CACHE": str(scratch / "cache")}
    t0 = time.time()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    peak_sum = peak_one = peak_driver = 0.0
    while proc.poll() is None:
        rss = tree_rss_mb(proc.pid)
        peak_sum, peak_one = max(peak_sum, sum(rss)), max(peak_one, max(rss, default=0.0))
        peak_driver = max(peak_driver, rss[0])  # the run's own process (the --jobs workers are below it)
        time.sleep(0.2)
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    runs = sorted((scratch / "runs").glob("*/run.json"))
    timings = json.loads(runs[-1].read_text()).get("timings", {}) if runs else {}
    figures = {"frames": args.frames, "rc": proc.returncode, "wall_s": round(time.time() - t0, 1),
               "cpu_s": round(use.ru_utime + use.ru_stime, 1), "peak_tree_rss_mb": round(peak_sum),
               "peak_one_process_rss_mb": round(max(peak_one, use.ru_maxrss / 1024)),
               "loadavg_after": round(os.getloadavg()[0], 2), "sets": args.set,
               "stages_cpu": timings.get("stage_totals_cpu"), "stages": timings.get("stage_totals")}
    if args.dim:
        frame_files = [f for f in (scratch / "cache").rglob("*") if f.is_file() and "frames" in f.relative_to(
            scratch / "cache").parts[:1]]
        figures.update(dim=args.dim, peak_driver_rss_mb=round(peak_driver), frame_files=len(frame_files),
                       generated=generated, auc=_auc_range(runs))
    print(json.dumps(figures), flush=True)
    return figures


if __name__ == "__main__":
    main()
