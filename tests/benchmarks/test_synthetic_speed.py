"""Render speed of the procedural datasets (per native frame, 320×192 unless said).

Run: ``pytest tests/benchmarks/test_synthetic_speed.py --benchmark-enable``. Each round renders
``FRAMES`` fresh frames (a new dataset object, so nothing comes from the native-frame cache).
:func:`test_render_cpu_per_frame_against_its_drawing_calls` gives CPU ms per frame at 64×32 and
320×192 as a ratio to the frames' own cv2 drawing calls replayed in the same process.
"""
from __future__ import annotations

import time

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


class _Calls:
    """Stands in for ``cv2`` in :mod:`~vprbench.datasets.synthetic.canvas`: forwards every call and
    keeps each drawing call (``fillPoly``, ``ellipse``, ``line``) with its target's shape, to replay."""

    def __init__(self, cv2_module) -> None:
        self._cv2, self.log = cv2_module, []

    def __getattr__(self, name):
        fn = getattr(self._cv2, name)
        if name not in ("fillPoly", "ellipse", "line"):
            return fn

        def kept(target, *args):
            self.log.append((fn, target.shape, args))
            return fn(target, *args)
        return kept


def _replay_s(log, repeats: int = 3) -> float:
    """Best-of-``repeats`` CPU seconds of issuing the logged drawing calls again on buffers of their
    targets' shapes: what the frames' cv2 painting alone costs (the calls stay the same:
    tests/test_synthetic_render.py), the limit a Python renderer of these pixels approaches."""
    import numpy as np

    targets = {shape: np.zeros(shape, np.float32) for _, shape, _ in log}
    calls = [(fn, targets[shape], args) for fn, shape, args in log]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for fn, target, args in calls:
            fn(target, *args)
        best = min(best, time.process_time() - t0)
    return best


@pytest.mark.parametrize("size", [(64, 32), (320, 192)], ids=["64x32", "320x192"])
@pytest.mark.parametrize("name, condition", [("synthetic-seasons", "spring"), ("synthetic-seasons", "winter"),
                                             ("synthetic-weather", "rain")])
def test_render_cpu_per_frame_against_its_drawing_calls(benchmark, monkeypatch, name, condition, size):
    """CPU ms per native frame (consecutive frames of a fresh route, as a split renders them) and its
    ratio to the same frames' cv2 drawing calls replayed alone, measured in this process: ``extra_info``
    ``ms_per_frame``, ``draw_ms_per_frame``, ``ratio`` (no timed assertion: the machine may be busy).
    Under ``--benchmark-disable`` (the normal run) 2 frames, once, as a smoke test."""
    import cv2

    import vprbench.datasets.synthetic.canvas as canvas

    frames = 2 if benchmark.disabled else 150
    w, h = size

    def setup():
        ds = get_dataset(name, width=w, height=h, native_cache_mb=0)
        ds.use_disk_cache = False
        ds.native_frame(condition, 0, keep=False)  # the look's precipitation bank and noise field
        return (ds,), {}

    cpu = []

    def render(ds):
        t0 = time.process_time()
        for i in range(100, 100 + frames):
            ds.native_frame(condition, i, keep=False)
        cpu.append(time.process_time() - t0)

    benchmark.pedantic(render, setup=setup, rounds=1 if benchmark.disabled else 3, iterations=1)
    (ds,), _ = setup()
    calls = _Calls(cv2)
    with monkeypatch.context() as mp:
        mp.setattr(canvas, "cv2", calls)
        for i in range(100, 100 + frames):
            ds.native_frame(condition, i, keep=False)
    assert len(calls.log) > 10 * frames  # hundreds of polygons, ellipses and lines a frame
    ms, draw_ms = 1000 * min(cpu) / frames, 1000 * _replay_s(calls.log) / frames
    benchmark.extra_info.update({"frames": frames, "size": f"{w}x{h}", "calls_per_frame": len(calls.log) / frames,
                                 "ms_per_frame": round(ms, 3), "draw_ms_per_frame": round(draw_ms, 3),
                                 "ratio": round(ms / max(draw_ms, 1e-9), 2)})
