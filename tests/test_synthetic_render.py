"""The array renderer of the synthetic routes paints the very pixels of the per-primitive one it
replaced (frozen in tests/synthetic_oracle/): every condition of both routes, frames spread over
the train split, the gap and the test split, at the native size and at another one."""
from __future__ import annotations

import numpy as np
import pytest
from synthetic_oracle import render_frame as oracle_render_frame

from vprbench.datasets import get_dataset
from vprbench.datasets.synthetic.render import render_frame


def _route(name: str, **params):
    ds = get_dataset(name, **params)
    ds.use_disk_cache = False
    return ds


ROUTES = {  # the default routes (the default run's frames) and a small one at another size and seed
    "seasons": lambda: _route("synthetic-seasons"),
    "weather": lambda: _route("synthetic-weather"),
    "small": lambda: _route("synthetic-weather", train_frames=40, test_frames=40, gap=10, width=160, height=96,
                            seed=3),
}


def _frames(ds, index: int, condition: str) -> tuple[np.ndarray, np.ndarray]:
    k = ds.conditions.index(condition)
    trav, look = ds.traversal(condition), ds.looks[condition]
    seed = [ds.seed, 0xF4A3E, k, index]
    new = render_frame(ds.route, trav, index, look, ds.render_size, np.random.default_rng(seed))
    old = oracle_render_frame(ds.route, trav, index, look, ds.render_size, np.random.default_rng(seed))
    return new, old


@pytest.mark.parametrize("route", sorted(ROUTES))
def test_array_renderer_paints_the_oracles_pixels(route):
    ds = ROUTES[route]()
    positions = np.linspace(0, ds.n_total - 1, 7).round().astype(int)
    differing = []
    for c, condition in enumerate(ds.conditions):
        for index in positions[c % 2::2] if route != "small" else positions:
            new, old = _frames(ds, int(index), condition)
            assert new.shape == old.shape == (ds.render_size[1], ds.render_size[0], 3) and new.dtype == np.uint8
            if not np.array_equal(new, old):
                differing.append((condition, int(index), int((new != old).any(-1).sum())))
    assert differing == [], f"(condition, frame, differing pixels): {differing}"


def test_dataset_frames_are_the_oracles():
    """Through the dataset (its per-frame random stream, the native cache): the same bytes."""
    ds = ROUTES["seasons"]()
    for condition, index in (("winter", 601), ("summer", 5)):
        _, old = _frames(ds, index, condition)
        assert np.array_equal(ds.native_frame(condition, index, keep=False), old)


class _Recorder:
    """Stands in for ``cv2`` in a renderer module: forwards every call, logs the drawing ones with
    their arguments (the target image left out: the two renderers draw on different buffers)."""

    def __init__(self, cv2_module, log: list) -> None:
        self._cv2, self._log = cv2_module, log

    def __getattr__(self, name):
        fn = getattr(self._cv2, name)
        if name not in ("fillPoly", "ellipse", "line", "circle"):
            return fn

        def logged(target, *args):
            self._log.append((name, target.ndim, tuple(_plain(a) for a in args)))
            return fn(target, *args)
        return logged


def _plain(a):
    if isinstance(a, np.ndarray):
        return a.reshape(-1, 2).tolist() if a.dtype == np.int32 else a.tolist()
    if isinstance(a, (list, tuple)):
        return tuple(_plain(x) for x in a)
    return a


def test_array_renderer_issues_the_oracles_drawing_calls(monkeypatch):
    """Stronger than equal pixels: every polygon, ellipse and line lands on the same fixed-point
    vertices in the same colour and order (a vertex off by a rounding can hide under later paint)."""
    import cv2
    import synthetic_oracle.canvas as old_canvas

    import vprbench.datasets.synthetic.canvas as new_canvas
    import vprbench.datasets.synthetic.pixels as new_pixels

    for route in ("seasons", "weather"):
        ds = ROUTES[route]()
        for k, condition in enumerate(ds.conditions):
            for index in range(k, ds.n_total, 53):  # ~130 frames: a vertex rounding slip shows in a few %
                logs = []
                for modules, render in (((new_canvas, new_pixels), render_frame), ((old_canvas,), oracle_render_frame)):
                    modules[-1]._PRECIPITATION_BANK.clear()  # both draw their rain / snow banks here
                    log: list = []
                    with monkeypatch.context() as mp:
                        for m in modules:
                            mp.setattr(m, "cv2", _Recorder(cv2, log))
                        render(ds.route, ds.traversal(condition), index, ds.looks[condition], ds.render_size,
                               np.random.default_rng([9, k, index]))
                    logs.append(log)
                new, old = logs
                assert len(new) == len(old) and new == old, (route, condition, index)
