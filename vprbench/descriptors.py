"""Describe a dataset's test frames with a method, cached on disk with the time it took.

Cache: ``<cache>/descriptors/<dataset>-<dataset fp>/<method>-<method fp>[-<checkpoint>]/<condition>.npy``
plus ``timing.json`` (seconds spent in ``describe`` per condition), so a resumed or repeated run
reports the original ms per image instead of the time of reading a file.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .cache import cache_root, load_array, save_array
from .method import Method, check_descriptors


@dataclass
class Described:
    descriptors: dict[str, np.ndarray]  # condition → (N, D) float32
    seconds: float  # time spent in describe() over all conditions
    n_frames: int

    @property
    def ms_per_image(self) -> float:
        return 1000.0 * self.seconds / max(1, self.n_frames)


def descriptor_dir(method: Method, dataset, checkpoint_tag: str = "") -> Path:
    tag = f"-{checkpoint_tag}" if checkpoint_tag else ""
    return cache_root() / "descriptors" / f"{dataset.name}-{dataset.fingerprint()}" / f"{method.name}-{method.fingerprint()}{tag}"


def describe_dataset(method: Method, dataset, *, checkpoint_tag: str = "", use_cache: bool = True) -> Described:
    """Descriptors of every condition's test frames (validated: finite, ``(N, D)``)."""
    folder = descriptor_dir(method, dataset, checkpoint_tag)
    timing_path = folder / "timing.json"
    timing = json.loads(timing_path.read_text()) if use_cache and timing_path.is_file() else {}
    out: dict[str, np.ndarray] = {}
    seconds, n = 0.0, 0
    for c in dataset.conditions:
        cached = load_array(folder / f"{c}.npy") if use_cache and c in timing else None
        if cached is not None:
            out[c] = cached
            seconds += timing[c]
        else:
            frames = dataset.frames(c, "test", method.input_size, method.color)
            t0 = time.perf_counter()
            desc = method.describe(frames)
            dt = time.perf_counter() - t0
            out[c] = check_descriptors(desc, len(frames), method.name)
            seconds += dt
            timing[c] = dt
            if use_cache:
                save_array(folder / f"{c}.npy", out[c])
                timing_path.write_text(json.dumps(timing))
        n += len(out[c])
    return Described(out, seconds, n)
