"""Inference speed of the ``bigan`` descriptor (``describe``: batched, no_grad, eval mode).

Run: ``pytest tests/benchmarks/test_bigan_speed.py --benchmark-enable``. The encoder's speed does
not depend on its weights, so an untrained network (``epochs=0``) of each profile is timed;
``extra_info`` records ms per image and bytes per descriptor.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from vprbench import TrainSet, create_method

N_FRAMES = 256


@pytest.mark.parametrize("profile", ["quick", "paper"])
def test_bigan_describe_ms_per_image(benchmark, profile):
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (N_FRAMES, 64, 64, 3), dtype=np.uint8)
    m = create_method("bigan", {"profile": profile, "epochs": 0})
    m.fit(TrainSet(frames, np.zeros(N_FRAMES, np.int64), ["x"]))  # builds the networks, trains nothing
    desc = benchmark.pedantic(m.describe, args=(frames,), rounds=3, warmup_rounds=1, iterations=1)
    assert desc.shape == (N_FRAMES, m.cfg["latent_dim"])
    benchmark.extra_info.update(
        profile=profile,
        frames=N_FRAMES,
        threads=torch.get_num_threads(),
        bytes_per_descriptor=m.descriptor_bytes,
        ms_per_image=1000 * benchmark.stats.stats.mean / N_FRAMES if benchmark.stats else None,
    )
