"""The synthetic routes' frames keep their bytes: sha256 digests of sampled native frames of every
condition of both routes, at the default size (320×192) and at 64×32, and of the 27,612-frame route
(``train_frames=0, test_frames=27592``: Nordland's length, 64×32) far along it — the table computed by
the renderer before its object recordings were cached (issue 28), so a speed-up that moves a pixel
fails here (with the frame-cache fingerprints, ``GENERATOR_VERSION``, unchanged)."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from vprbench.datasets import get_dataset

#: "route WxH frames condition" → first 16 hex digits of the sha256 of its sampled frames' bytes
#: (``(H, W, 3)`` uint8 each, in index order): 40 frames evenly over the route, 10 on the long one.
DIGESTS = {
    "synthetic-seasons 320x192 970 spring": "18a163c455fc116c",
    "synthetic-seasons 320x192 970 summer": "9ce4cd72fc25008c",
    "synthetic-seasons 320x192 970 fall": "718b06a34ae048b4",
    "synthetic-seasons 320x192 970 winter": "615c08f5d1bc5176",
    "synthetic-weather 320x192 970 overcast": "4fb354d49ab3ccb0",
    "synthetic-weather 320x192 970 rain": "50fcbd73be2a9808",
    "synthetic-weather 320x192 970 fog": "1be228c299c39811",
    "synthetic-seasons 64x32 970 spring": "2ef3fb697abffdba",
    "synthetic-seasons 64x32 970 summer": "ea20fd89bc407b5b",
    "synthetic-seasons 64x32 970 fall": "f03b5d99d3a117d9",
    "synthetic-seasons 64x32 970 winter": "7ea375ceeba5e71a",
    "synthetic-weather 64x32 970 overcast": "0a6ef03999239608",
    "synthetic-weather 64x32 970 rain": "7e47a29f3c9270cb",
    "synthetic-weather 64x32 970 fog": "3bda124b6d2a14dd",
    "synthetic-seasons 64x32 27612 spring": "402f9818134bb876",
    "synthetic-seasons 64x32 27612 summer": "569decb3e583f7d1",
    "synthetic-seasons 64x32 27612 fall": "ea96ac7c4b00e693",
    "synthetic-seasons 64x32 27612 winter": "b48af756269b5514",
}

CASES = {
    "seasons": ("synthetic-seasons", {}),
    "weather": ("synthetic-weather", {}),
    "seasons-64x32": ("synthetic-seasons", dict(width=64, height=32)),
    "weather-64x32": ("synthetic-weather", dict(width=64, height=32)),
    "seasons-27592": ("synthetic-seasons", dict(width=64, height=32, train_frames=0, test_frames=27592)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_sampled_frames_keep_their_bytes(case):
    name, params = CASES[case]
    ds = get_dataset(name, native_cache_mb=0, **params)
    ds.use_disk_cache = False
    n = 40 if ds.n_total < 5000 else 10
    idx = np.linspace(0, ds.n_total - 1, n).round().astype(int).tolist()
    got = {}
    for k, c in enumerate(ds.conditions):
        # every other condition rendered last frame first: a frame's bytes do not depend on which
        # frames (and which cached object recordings) came before it
        order = idx if k % 2 == 0 else idx[::-1]
        frames = {i: ds.native_frame(c, i, keep=False) for i in order}
        h = hashlib.sha256()
        for i in idx:
            assert frames[i].shape == (ds.render_size[1], ds.render_size[0], 3) and frames[i].dtype == np.uint8
            h.update(frames[i].tobytes())
        got[f"{name} {ds.render_size[0]}x{ds.render_size[1]} {ds.n_total} {c}"] = h.hexdigest()[:16]
    want = {key: DIGESTS[key] for key in got}
    assert len(got) == len(ds.conditions) and got == want


def test_object_recordings_are_bounded_and_dropped_with_their_route(monkeypatch):
    """A cache that starts again every few objects paints the same bytes; a route's recordings go
    with the route (a later route at the same ``id`` never sees them)."""
    import gc

    import vprbench.datasets.synthetic.objects as objects

    monkeypatch.setattr(objects, "CACHE_OBJECTS", 3)
    name, params = CASES["seasons-64x32"]
    ds = get_dataset(name, native_cache_mb=0, **params)
    ds.use_disk_cache = False
    idx = np.linspace(0, ds.n_total - 1, 40).round().astype(int).tolist()
    h = hashlib.sha256()
    for i in idx:
        h.update(ds.native_frame("winter", i, keep=False).tobytes())
    assert h.hexdigest()[:16] == DIGESTS["synthetic-seasons 64x32 970 winter"]
    owners = [id(ds.route), id(ds.traversal("winter"))]
    sizes = [len(cache) for o in owners for cache in objects._CACHES[o].values()]
    # restarted past CACHE_OBJECTS = 3 at a frame's start: at most one frame's objects (< 64) more
    assert len(sizes) == 2 and max(sizes) < 3 + 64
    del ds
    gc.collect()
    assert not any(o in objects._CACHES for o in owners)
