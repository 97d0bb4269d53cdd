"""Render speed of the procedural datasets (per native frame, 320×192).

Run: ``pytest tests/benchmarks/test_synthetic_speed.py --benchmark-enable``. Each round renders
``FRAMES`` fresh frames (a new dataset object, so nothing comes from the native-frame cache).
"""
from __future__ import annotations

import pytest

from vprbench.datasets import get_dataset

FRAMES = 40


@pytest.mark.parametrize("name, condition", [("synthetic-seasons", "spring"), ("synthetic-seasons", "winter"),
                                             ("synthetic-weather", "rain"), ("synthetic-weather", "fog")])
def test_render_frames(benchmark, name, condition):
    def setup():
        ds = get_dataset(name, train_frames=200, test_frames=100, native_cache_mb=0)
        ds.native_frame(condition, 0)  # warm the per-look precipitation bank and noise field
        return (ds,), {}

    def render(ds):
        for i in range(100, 100 + FRAMES):
            ds.native_frame(condition, i)

    benchmark.extra_info["frames_per_round"] = FRAMES
    benchmark.pedantic(render, setup=setup, rounds=3, iterations=1)


@pytest.mark.slow
def test_full_default_seasons_train_and_test_at_64x32(benchmark):
    """All train + test frames of the default ``synthetic-seasons`` (4 × 950) resized to 64×32 gray."""
    def run():
        ds = get_dataset("synthetic-seasons")
        ds.use_disk_cache = False
        for c in ds.conditions:
            ds.frames(c, "train", (64, 32), "gray")
            ds.frames(c, "test", (64, 32), "gray")

    benchmark.pedantic(run, rounds=1, iterations=1)
