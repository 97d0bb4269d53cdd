"""A run's frames at every size it asks for, decoded (or rendered) once: the same bytes, less work."""
import os

import numpy as np
import pytest
from test_runner import make_route

import vprbench.datasets.image_files as base_mod
import vprbench.datasets.synthetic.dataset as synthetic_mod
from vprbench.plugins.dataset_registry import get_dataset

#: What the default run's methods ask for: SeqSLAM-SAD, MDFL/BiGAN (also on the training split), EfficientNet.
NEEDS = [("test", (64, 32), "gray"), ("train", (64, 64), "rgb"), ("test", (64, 64), "rgb"), ("test", (96, 80), "rgb")]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    def fresh(name):
        monkeypatch.setenv("VPRBENCH_CACHE", str(tmp_path / name))
    return fresh


def every_frame(ds):
    return {(c, split, size, color): ds.frames(c, split, size, color) for c in ds.conditions
            for split, size, color in NEEDS}


def test_planned_synthetic_frames_are_the_one_size_bytes_rendered_once(cache, monkeypatch):
    params = dict(train_frames=12, test_frames=15, gap=2)
    cache("plain")
    plain = get_dataset("synthetic-seasons", **params)
    plain._native_budget = 0  # as a run whose native frames outgrow the memory budget
    renders = []
    real = synthetic_mod.render_frame
    monkeypatch.setattr(synthetic_mod, "render_frame", lambda *a, **k: renders.append(a[2]) or real(*a, **k))
    expected = every_frame(plain)
    assert len(renders) == 4 * (3 * 15 + 12)  # every size rendered its frames again

    cache("planned")
    planned = get_dataset("synthetic-seasons", **params)
    renders.clear()
    planned.cache_frames(NEEDS)  # the runner's frames stage
    got = every_frame(planned)
    assert len(renders) == 4 * (15 + 12)  # each native frame once
    assert got.keys() == expected.keys()
    for key in expected:
        assert got[key].dtype == np.uint8 and np.array_equal(got[key], expected[key]), key

    again = get_dataset("synthetic-seasons", **params)  # a second run on the cache: nothing rendered
    renders.clear()
    again.cache_frames(NEEDS)
    assert all(np.array_equal(a, expected[k]) for k, a in every_frame(again).items()) and not renders


def test_planned_image_files_are_decoded_once(tmp_path, cache, monkeypatch):
    route = make_route(tmp_path / "route", n=30)
    decoded = []
    real = base_mod.read_image
    monkeypatch.setattr(base_mod, "read_image", lambda p: decoded.append(p) or real(p))
    needs = [("test", (32, 16), "gray"), ("test", (64, 32), "rgb"), ("test", (20, 12), "rgb")]
    cache("plain")
    plain = get_dataset(str(route), tolerance=1)
    expected = {(c, n): plain.frames(c, *n) for c in plain.conditions for n in needs}
    assert len(decoded) == 3 * 30 * 3
    cache("planned")
    planned = get_dataset(str(route), tolerance=1)
    decoded.clear()
    planned.cache_frames(needs)
    got = {(c, n): planned.frames(c, *n) for c in planned.conditions for n in needs}
    assert len(decoded) == 3 * 30
    assert all(np.array_equal(got[k], expected[k]) for k in expected)


def test_a_size_outside_the_plan_loads_alone(cache):
    cache("outside")
    ds = get_dataset("synthetic-seasons", train_frames=0, test_frames=12, gap=0)
    ds.frames("spring", "test", (32, 32), "rgb")  # nothing planned: only that size is made
    folder = ds._frame_path("spring", "test", (32, 32), "rgb").parent
    assert sorted(p.name for p in folder.glob("*.npy")) == ["spring-test-32x32-rgb.npy"]
    ds.cache_frames([("test", (64, 32), "gray"), ("test", (64, 64), "rgb")])  # the frames stage: the planned sizes
    planned = {f"{c}-test-{s}.npy" for c in ds.conditions for s in ("64x32-gray", "64x64-rgb")}
    assert sorted(p.name for p in folder.glob("*.npy")) == sorted(planned | {"spring-test-32x32-rgb.npy"})
    ds.frames("spring", "test", (64, 32), "gray")  # a planned size: read from the cache, nothing new made
    assert sorted(p.name for p in folder.glob("*.npy")) == sorted(planned | {"spring-test-32x32-rgb.npy"})
    assert os.environ["VPRBENCH_CACHE"].endswith("outside")
