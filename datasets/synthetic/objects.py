"""The objects beside the road (buildings, hedges and fences, trees, poles, parked cars), painted
far-to-near in lateral bands (the painter's order of :mod:`.render`).

Each object kind has a function that *records* its primitives in world coordinates into a
:class:`~.canvas.DrawList`. Trees, poles and cars do not depend on the camera except through their
depth ``s - cam.s``, so each is recorded once per condition (with a camera at ``s = 0``) and its
:class:`~.canvas.Recording` re-used by every frame that sees it; so are buildings and strips that
lie wholly between the near and far planes, while those the planes clip are recorded for their
frame. One :func:`~.canvas.paint_recordings` call then projects all of a frame's vertices at once
and paints them in order. The pixels and the ``cv2`` calls are those of recording every object
for every frame (tests/test_synthetic_render.py, tests/test_synthetic_digests.py).
"""
from __future__ import annotations

import weakref

import numpy as np

from .canvas import FAR_M, NEAR_M, Camera, Canvas, DrawList, Recording, paint_recordings
from .looks import Look
from .trajectory import Traversal
from .world import Route

SNOW = np.array([0.93, 0.94, 0.97], np.float32)
TRUNK = np.array([0.28, 0.22, 0.17], np.float32)
GLASS = np.array([0.12, 0.15, 0.19], np.float32)
WARM_LIGHT = np.array([1.0, 0.85, 0.55], np.float32)
SIGN_COLOURS = np.array([[0.1, 0.3, 0.7], [0.8, 0.1, 0.1], [0.1, 0.5, 0.25], [0.95, 0.75, 0.1], [0.2, 0.2, 0.2]],
                        np.float32)

#: Recordings kept per (route or traversal, condition) before the cache starts again (checked as a
#: frame starts, so one frame's objects more at most): about 2.3 KB
#: each (measured), so at most ~2.4 MB a cache; a frame sees ~45 objects and each is in view for
#: ~55 consecutive frames, so starting again costs one recording of the objects in view.
CACHE_OBJECTS = 1024


class _Origin:
    """The camera an object is recorded from when every frame that uses the recording sees it whole:
    at ``s = 0`` (a depth ``s - cam.s`` is then the position ``s``, the frame's ``cam.s`` subtracted
    when painting), no clipping, the near plane behind everything."""

    s, near_s = 0.0, -np.inf

    @staticmethod
    def clip_span(s0: float, s1: float) -> tuple[float, float]:
        return s0, s1


_ORIGIN = _Origin()
_CACHES: dict[int, dict] = {}


def mix(a, b, t: float) -> np.ndarray:
    return np.asarray(a, np.float32) * (1 - t) + np.asarray(b, np.float32) * t


def _cache(owner: object, look: Look) -> dict:
    """Recordings of ``owner``'s (a route's or traversal's) objects under ``look``: dropped with
    ``owner`` (so a later object at the same ``id`` never sees them), restarted past :data:`CACHE_OBJECTS`."""
    per_owner = _CACHES.get(id(owner))
    if per_owner is None:
        per_owner = _CACHES[id(owner)] = {}
        weakref.finalize(owner, _CACHES.pop, id(owner), None)
    cache = per_owner.get(look)
    if cache is None or len(cache) > CACHE_OBJECTS:
        cache = per_owner[look] = {}
    return cache


def paint_objects(cv: Canvas, cam: Camera, route: Route, trav: Traversal, look: Look) -> None:
    """Every object between the near and far planes: outer lateral bands (2 m wide) first, far-to-near
    within a band, ties in the order buildings, strips, trees, poles, cars (each by index)."""
    lo, hi = cam.s + NEAR_M, cam.s + FAR_M
    b, st, t, p, c = route.buildings, route.strips, route.trees, route.poles, trav.cars
    found = [np.flatnonzero((b.s1 > lo) & (b.s0 < hi)), np.flatnonzero((st.s1 > lo) & (st.s0 < hi)),
             np.flatnonzero((t.s > lo + 1.0) & (t.s < hi)), np.flatnonzero((p.s > lo + 0.5) & (p.s < hi)),
             np.flatnonzero((c[:, 0] > lo) & (c[:, 0] < hi))]
    # sort keys in each kind's own dtype (float32 route, float64 cars), as the per-object keys were
    lateral = [b.setback[found[0]], np.abs(st.x[found[1]]), np.abs(t.x[found[2]]) - t.crown[found[2]],
               np.abs(p.x[found[3]]), np.abs(c[found[4], 1]) - 0.9]
    along = [b.s0[found[0]], st.s0[found[1]], t.s[found[2]], p.s[found[3]], c[found[4], 0]]
    band = np.concatenate([-np.floor(x / 2.0) for x in lateral])
    order = np.lexsort((-np.concatenate(along).astype(np.float64), band))  # stable, like list.sort
    kinds = np.concatenate([np.full(len(f), k) for k, f in enumerate(found)])[order].tolist()
    index = np.concatenate(found)[order].tolist()
    # Buildings and strips inside both planes are seen whole, as from the origin camera; clipped
    # ones are recorded for this frame. (A building's end face shows when it starts past the near plane.)
    f64 = np.float64  # compared as clip_span compares them
    whole = [(b.s0[found[0]].astype(f64) > lo) & (b.s1[found[0]].astype(f64) <= hi),
             (st.s0[found[1]].astype(f64) >= lo) & (st.s1[found[1]].astype(f64) <= hi)]
    whole = np.concatenate(whole + [np.ones(sum(len(f) for f in found[2:]), bool)])[order].tolist()
    static, moving = _cache(route, look), _cache(trav, look)
    recs: list[Recording] = []
    for k, j, cached in zip(kinds, index, whole):
        if not cached:
            dl = DrawList(256)
            _RECORD[k](dl, cam, route, trav, look, j)
            recs.append(dl.recording())
            continue
        cache = moving if k == 4 else static
        rec = cache.get((k, j))
        if rec is None:
            dl = DrawList(256)
            _RECORD[k](dl, _ORIGIN, route, trav, look, j)
            rec = cache[(k, j)] = dl.recording(relative=True)
        recs.append(rec)
    paint_recordings(cam, cv, recs)


def _chunks(a: float, b: float, step: float = 6.0) -> np.ndarray:
    return np.linspace(a, b, max(1, int(np.ceil((b - a) / step))) + 1)


def _along(e: np.ndarray, x0, x1, y0, y1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices ``(n, 4)`` of quads spanning consecutive ``s`` edges ``e`` from (x0, y0) to (x1, y1)."""
    s = np.stack([e[:-1], e[1:], e[1:], e[:-1]], 1)
    return s, np.array([x0, x0, x1, x1]), np.array([y0, y0, y1, y1])


def _rect(x0: float, x1: float, y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Corners of an upright rectangle facing the camera (constant ``s``)."""
    return np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1])


def _building(dl: DrawList, cam: Camera, route: Route, trav: Traversal, look: Look, j: int) -> None:
    b = route.buildings
    span = cam.clip_span(float(b.s0[j]), float(b.s1[j]))
    if span is None:
        return
    side, h, d, s0 = float(b.side[j]), float(b.height[j]), float(b.depth[j]), float(b.s0[j])
    xf, xb, xm = side * b.setback[j], side * (b.setback[j] + d), side * (b.setback[j] + d / 2)
    wall = b.colour[j] * look.sun[0 if side < 0 else 1]
    end = b.colour[j] * look.sun[2] * 0.9
    e = _chunks(*span)
    zmid = (e[:-1] + e[1:]) / 2 - cam.s
    ridge = h + 0.3 * d
    if s0 > cam.near_s:  # the end face towards the camera (with its gable)
        dl.polys(s0, *_rect(xf, xb, 0, h), end, s0 - cam.s)
        if b.roof[j] > 0:
            dl.polys(s0, np.array([xf, xb, xm]), np.array([h, h, ridge]), end, s0 - cam.s)
    dl.polys(*_along(e, xf, xf, 0.0, h), wall, zmid)
    if b.roof[j] > 0:
        dl.polys(*_along(e, xf, xm, h, ridge), mix(b.roof_colour[j], SNOW, 0.9 * look.snow), zmid)
    else:
        dl.polys(*_along(e, xf, xf, h - 0.5, h), wall * 0.7, None)
        if look.snow > 0:
            dl.polys(*_along(e, xf, xf, h, h + 0.25), SNOW, None)
    # Windows: a grid on the road-facing facade (drawn without depth: they lie on the wall).
    pitch = float(b.window_pitch[j])
    cols = s0 + 1.0 + pitch * np.arange(int((b.s1[j] - s0 - 2.0) // pitch) + 1)
    cols = cols[(cols >= span[0]) & (cols + 1.2 <= span[1])]
    floors = 0.9 + 3.0 * np.arange(int(b.floors[j]))
    if len(cols) and len(floors):
        sc, fy = np.meshgrid(cols, floors)
        s = sc.ravel()[:, None] + np.array([0, 1.2, 1.2, 0])
        y = fy.ravel()[:, None] + np.array([0, 0, 1.5, 1.5])
        dl.polys(s, xf, y, mix(b.window_colour[j], WARM_LIGHT, look.window_light * 0.8), None)


def _strip(dl: DrawList, cam: Camera, route: Route, trav: Traversal, look: Look, j: int) -> None:
    st = route.strips
    span = cam.clip_span(float(st.s0[j]), float(st.s1[j]))
    if span is None:
        return
    x, h, side = float(st.x[j]), float(st.height[j]), float(np.sign(st.x[j]))
    e = _chunks(*span)
    zmid = (e[:-1] + e[1:]) / 2 - cam.s
    if st.kind[j] == 0:  # hedge: front face plus its top (where snow settles)
        front = np.asarray(look.conifer, np.float32) * 1.3
        dl.polys(*_along(e, x, x, 0.0, h), front, zmid)
        dl.polys(*_along(e, x, x + side * 0.8, h, h), mix(front * 1.2, SNOW, look.snow), None)
    else:  # fence: posts every 2.5 m and two rails
        wood = np.array([0.45, 0.38, 0.30], np.float32) * look.sun[0 if side < 0 else 1]
        posts = np.arange(np.ceil(span[0] / 2.5) * 2.5, span[1], 2.5)
        if len(posts):
            dl.polys(posts[:, None] + np.array([0, 0.12, 0.12, 0]), x, np.array([0, 0, h, h]), wood,
                     posts - cam.s)
        for y in (0.4 * h, 0.9 * h):
            dl.polys(*_along(e, x, x, y, y + 0.1), wood, None)


def _tree(dl: DrawList, cam: Camera, route: Route, trav: Traversal, look: Look, j: int) -> None:
    t = route.trees
    s, x, r, trunk = float(t.s[j]), float(t.x[j]), float(t.crown[j]), float(t.trunk[j])
    z = s - cam.s
    dl.polys(s, np.array([x - 0.15, x + 0.15, x + 0.1, x - 0.1]), np.array([0, 0, trunk + r, trunk + r]), TRUNK, z)
    if t.kind[j] > 0:  # conifer: three stacked tiers, snow along their lower edges
        green = np.asarray(look.conifer, np.float32)
        for k in range(3):
            base, hw = trunk + k * r * 0.8, r * (1.0 - 0.25 * k)
            dl.polys(s, np.array([x - hw, x + hw, x]), np.array([base, base, base + r * 1.6]), green * (0.8 + 0.1 * k), z)
            if look.snow > 0:
                dl.polys(s, np.array([x - hw, x + hw, x + 0.6 * hw, x - 0.6 * hw]),
                         np.array([base, base, base + 0.35 * r, base + 0.35 * r]), mix(green, SNOW, 0.85 * look.snow), z)
        return
    blobs = route.tree_blobs[j]  # (5, 3): dx, dy, radius in crown radii
    yc = trunk + r * 0.9
    if look.bare:  # leafless: branches from the trunk top towards the crown outline, then twigs
        ends = np.stack([x + blobs[:, 0] * r * 1.2, yc + blobs[:, 1] * r * 1.2], 1)
        tips = np.stack([x + blobs[:, 0] * r * 1.6, yc + (blobs[:, 1] + 0.5) * r * 1.2], 1)
        root = np.broadcast_to([x, trunk + 0.3 * r], ends.shape)
        dl.line(s, np.stack([root[:, 0], ends[:, 0]], 1), np.stack([root[:, 1], ends[:, 1]], 1), 0.12, TRUNK * 1.2)
        dl.line(s, np.stack([ends[:, 0], tips[:, 0]], 1), np.stack([ends[:, 1], tips[:, 1]], 1), 0.06, TRUNK * 1.3)
        return
    palette = look.foliage_palette
    base = palette[int(t.hue[j] * len(palette)) % len(palette)]
    fill = look.foliage_fill
    shades = look.ambient + (1 - look.ambient) * (0.6 + 0.4 * blobs[:, 1])
    rad = blobs[:, 2] * r * fill
    dl.ellipse(s, x + blobs[:, 0] * r * fill, yc + blobs[:, 1] * r * fill, rad, rad * 0.9, base[None] * shades[:, None])
    if t.hue[j] < look.blossom:
        dl.ellipse(s, x + 0.6 * blobs[:, 0] * r, yc + 0.6 * blobs[:, 1] * r + 0.3 * r, np.array([0.22 * r]),
                   np.array([0.2 * r]), (0.97, 0.85, 0.9))


def _pole(dl: DrawList, cam: Camera, route: Route, trav: Traversal, look: Look, j: int) -> None:
    p = route.poles
    s, x, h = float(p.s[j]), float(p.x[j]), float(p.height[j])
    z, side = s - cam.s, float(np.sign(x))
    if p.kind[j] == 0:  # street lamp with an arm over the road
        grey = np.array([0.30, 0.31, 0.33], np.float32)
        xa = x - side * 1.6
        dl.polys(s, *_rect(x - 0.08, x + 0.08, 0, h), grey, z)
        dl.polys(s, *_rect(x, xa, h - 0.12, h), grey, z)
        dl.polys(s, *_rect(xa - 0.3, xa + 0.3, h - 0.3, h - 0.12), mix((0.75, 0.75, 0.7), WARM_LIGHT, look.window_light), z)
    elif p.kind[j] == 2:  # road sign: a post with a coloured panel facing the camera
        panel = SIGN_COLOURS[int(p.colour[j]) % len(SIGN_COLOURS)]
        dl.polys(s, *_rect(x - 0.05, x + 0.05, 0, h), (0.5, 0.5, 0.52), z)
        dl.polys(s, *_rect(x - 0.45, x + 0.45, h - 0.2, h + 0.6), (0.92, 0.92, 0.92), z)
        dl.polys(s, *_rect(x - 0.38, x + 0.38, h - 0.13, h + 0.53), panel, z)
    else:  # wooden power pole with a cross-arm
        wood = np.array([0.33, 0.25, 0.18], np.float32)
        dl.polys(s, *_rect(x - 0.13, x + 0.13, 0, h), wood, z)
        dl.polys(s, *_rect(x - 1.1, x + 1.1, h - 0.7, h - 0.55), wood, z)


def _car(dl: DrawList, cam: Camera, route: Route, trav: Traversal, look: Look, j: int) -> None:
    s0, x, length = (float(v) for v in trav.cars[j, :3])
    paint = trav.cars[j, 3:].astype(np.float32)
    side = float(np.sign(x))
    z = s0 - cam.s
    xi, xo = x - side * 0.9, x + side * 0.9  # inner (road-facing) and outer side
    cabin = np.array([s0 + 0.9, s0 + length - 1.0])
    dl.polys(s0, *_rect(xi, xo, 0.3, 1.0), paint * 0.8, z)
    dl.polys(*_along(np.array([s0, s0 + length]), xi, xi, 0.3, 1.0), paint * look.sun[0 if side < 0 else 1], z)
    dl.polys(*_along(cabin, xi + side * 0.15, xi + side * 0.15, 1.0, 1.45), GLASS, z)
    dl.polys(s0 + 0.9, *_rect(xi + side * 0.15, xo - side * 0.15, 1.0, 1.45), GLASS, z)
    if look.snow > 0:
        dl.polys(*_along(cabin, xi, xo, 1.45, 1.45), SNOW, None)
    dl.ellipse(np.array([s0 + 0.8, s0 + length - 0.8]), xi, 0.3, np.array([0.16]), np.array([0.32]), (0.06, 0.06, 0.06))


_RECORD = {0: _building, 1: _strip, 2: _tree, 3: _pole, 4: _car}
