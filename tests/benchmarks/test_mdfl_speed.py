"""Inference speed of ``mdfl`` (default config) on CPU: ms per 64×64 image, and bytes per descriptor.

Run: ``pytest tests/benchmarks/test_mdfl_speed.py --benchmark-only``. The paper quotes 30 ms per
image (on a GPU) and 1 KB per descriptor; ``extra_info`` records ms/image, the batch size and the
descriptor size. The weights do not change the cost, so the model is fitted for a single step.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from vprbench import TrainSet
from vprbench.methods.mdfl import MDFL

N_FRAMES = 256


@pytest.fixture(scope="module")
def model() -> MDFL:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    m = MDFL({"epochs": 1, "batch_size": 8}, seed=0)
    m.fit(TrainSet(frames, np.arange(8) % 4, ["spring", "summer", "fall", "winter"]))
    return m


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return np.random.default_rng(1).integers(0, 256, (N_FRAMES, 64, 64, 3), dtype=np.uint8)


@pytest.mark.parametrize("batch_size", [64, 1])
def test_describe_ms_per_image(benchmark, model, frames, batch_size):
    model.batch_size = batch_size
    sample = frames if batch_size > 1 else frames[:32]
    out = benchmark.pedantic(model.describe, args=(sample,), rounds=3, warmup_rounds=1, iterations=1)
    assert out.shape == (len(sample), model.descriptor_dim)
    benchmark.extra_info.update({"batch_size": batch_size, "images": len(sample),
                                 "bytes_per_descriptor": model.descriptor_bytes,
                                 "torch_threads": torch.get_num_threads()})
    if benchmark.stats is not None:  # None under --benchmark-disable (the project's default addopts)
        benchmark.extra_info["ms_per_image"] = 1000 * benchmark.stats.stats.mean / len(sample)
