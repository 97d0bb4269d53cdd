"""Render one frame of a traversal: sky, far skyline, road, then objects far-to-near, then weather.

Painter's order: a camera between the two roadsides sees an object at lateral offset ``|x|`` only
through space with smaller ``|x|``, so objects are drawn from the largest lateral offset band
inwards, and far-to-near within a band. Each condition's :class:`~.looks.Look` only changes
colours, foliage, snow, fog and precipitation — never geometry.
"""
from __future__ import annotations

import cv2
import numpy as np

from .canvas import FAR_M, NEAR_M, Camera, Canvas
from .looks import Look
from .objects import SNOW, mix, paint_objects
from .pixels import flat_colour, per_channel, scratch
from .trajectory import Traversal
from .world import Route

SKYLINE_DEPTH_M = 250.0


def render_frame(route: Route, trav: Traversal, i: int, look: Look, size: tuple[int, int],
                 rng: np.random.Generator) -> np.ndarray:
    """Frame ``i`` of ``trav`` under ``look`` at ``size = (W, H)``: ``(H, W, 3)`` uint8 RGB."""
    cam = Camera(route, trav.s[i], trav.lateral[i], trav.height, trav.yaw[i], trav.pitch[i], size)
    cv = Canvas(size, clear_image=False)  # the sky paints every pixel
    horizon = cam.cy + cam.f * cam.de0
    _sky(cv, cam, look, trav.clouds, horizon)
    _skyline(cv, cam, route, look, horizon)
    road_mask_rows = _ground(cv, cam, route, look, horizon)
    if look.shadow[0] > 0:
        _shadows(cv, cam, route, look)
    paint_objects(cv, cam, route, trav, look)
    if look.wet > 0:
        _reflect(cv, horizon, road_mask_rows, look.wet)
    cv.fog(look)
    cv.precipitation(look, rng)
    return cv.grade(look, rng)


# ------------------------------------------------------------------------------ background
def _sky(cv: Canvas, cam: Camera, look: Look, clouds: np.ndarray, horizon: float) -> None:
    h = cv.img.shape[0]
    t = np.clip(np.arange(h) / max(horizon, 1.0), 0, 1)[:, None] ** 0.7
    rows = np.asarray(look.sky_top, np.float32) * (1 - t) + np.asarray(look.sky_horizon, np.float32) * t  # (H, 3)
    # every row in its colour: a nearest-neighbour stretch copies the values exactly (and fast)
    cv2.resize(rows.astype(np.float32)[:, None, :], (cv.img.shape[1], h), dst=cv.img, interpolation=cv2.INTER_NEAREST)
    drift = cam.s * 4e-4  # clouds drift slowly across the sky as the camera moves
    for az, el, wid, hei, shade in clouds[: look.clouds]:
        a = az - cam.heading - drift
        if abs(a) > 1.2:
            continue
        u, v = cam.cx + cam.f * np.tan(a), horizon - cam.f * el
        colour = np.asarray(look.cloud, np.float32) * shade
        for k, off in enumerate((-0.35, 0.0, 0.35)):
            cv.ellipse((u + off * wid * cam.f, v - (k == 1) * hei * cam.f * 0.4),
                       (wid * cam.f * 0.45, hei * cam.f * (1.2 if k == 1 else 0.8)), colour, None)


def _skyline(cv: Canvas, cam: Camera, route: Route, look: Look, horizon: float) -> None:
    """Far hills / distant city as one polygon; moves slowly with the camera (weak parallax)."""
    w = cv.img.shape[1]
    u = np.arange(0, w + 4, 4, dtype=np.float64)
    theta = np.arctan((u - cam.cx) / cam.f) + cam.heading
    idx = (cam.s * 0.08 + theta * 300.0) / route.SKYLINE_STEP + 2000.0
    grid = np.arange(len(route.skyline))
    elev = np.interp(idx, grid, route.skyline)
    city = np.interp(idx, grid, route.skyline_city).mean()
    v = horizon - cam.f * np.tan(elev)
    pts = np.concatenate([np.stack([u, v], 1), [[u[-1], horizon + 2], [0, horizon + 2]]])
    hills = mix(mix(look.grass, look.conifer, 0.6), look.sky_horizon, 0.45)
    town = mix((0.40, 0.44, 0.52), look.sky_horizon, 0.4)
    colour = mix(mix(hills, town, city), SNOW, 0.6 * look.snow)
    cv.polys([np.round(pts * 16).astype(np.int32)], colour, SKYLINE_DEPTH_M)


def _ground(cv: Canvas, cam: Camera, route: Route, look: Look, horizon: float) -> tuple[int, np.ndarray]:
    """Grass, verges, road, tyre tracks and lane markings. Returns (first ground row, road mask)."""
    h, w = cv.depth.shape
    top = int(np.clip(np.ceil(horizon), 0, h))
    rows = np.arange(top, h, dtype=np.float32)
    cv.img[top:] = flat_colour(look.grass, cv.img.shape)[top:]
    cv.depth[top:] = np.minimum(cam.f * cam.height / np.maximum(rows - horizon, 0.5), 1e4)[:, None]
    half = route.road_half_width
    z = NEAR_M * (FAR_M / NEAR_M) ** np.linspace(0, 1, 18)
    s = cam.s + z
    road = mix(look.road, SNOW, look.snow_road)
    tracks = (-half / 2 - 0.8, -half / 2 + 0.8, half / 2 - 0.8, half / 2 + 0.8) if look.snow_road > 0 else ()
    # Every strip's 17 quads (rows: verges, road, tyre tracks, lane edges) projected in one batch:
    # ``(strips, 17, 4, 2)`` fixed-point vertices, each the very value of a strip projected alone.
    x01 = ([(side * half, side * (half + 1.5)) for side in (-1, 1)] + [(-half, half)]
           + [(x - 0.25, x + 0.25) for x in tracks] + [(x - 0.07, x + 0.07) for x in (-half + 0.15, half - 0.15)])
    x0, x1 = np.array(x01).T
    quads = np.stack([s[:-1], s[1:], s[1:], s[:-1]], 1)
    strips = list(cam.points(quads[None], np.stack([x0, x0, x1, x1], 1)[:, None, :], np.zeros((len(x0), 1, 1))))
    mask = scratch("road_mask", (h, w))
    mask.fill(0)
    sav = cv.img
    for side in (0, 1):
        cv.polys(list(strips[side]), look.verge, None)
    cv.polys(list(strips[2]), road, None)
    cv.img = mask  # the same polygon once more into the road mask (for wet reflections)
    cv.polys(list(strips[2]), (1.0, 1.0, 1.0), None)
    cv.img = sav
    for k in range(len(tracks)):  # dark tyre tracks through the snow, two per lane
        cv.polys(list(strips[3 + k]), mix(road, look.road, 0.5), None)
    _ground_texture(cam, route, look, road, cv)
    marking = mix(road, look.marking, look.marking_alpha)
    for k in (-2, -1):
        cv.polys(list(strips[k]), marking, None)
    first = np.floor(cam.s / 9.0) * 9.0
    d = first + 9.0 * np.arange(13)
    d = d[d + 3 > cam.s + NEAR_M]
    if len(d):  # centre-line dashes, 3 m long every 9 m: one quad each
        a = np.maximum(d, cam.s + NEAR_M)
        dashes = cam.points(np.stack([a, d + 3.0, d + 3.0, a], 1), np.array([-0.08, -0.08, 0.08, 0.08]), 0.0)
        for q in dashes:
            cv.polys([q], marking, None)
    return top, mask


def _ground_texture(cam: Camera, route: Route, look: Look, road: np.ndarray, cv: Canvas) -> None:
    """World-anchored grass patches and asphalt repairs; snow hides most of them."""
    g = route.ground
    vis = np.flatnonzero((g.s1 > cam.s + NEAR_M) & (g.s0 < cam.s + FAR_M * 0.7))
    if len(vis) == 0:
        return
    a = np.maximum(g.s0[vis].astype(np.float64), cam.s + NEAR_M)
    s1, x0, x1 = g.s1[vis], g.x0[vis], g.x1[vis]
    grass = g.kind[vis] == 0
    cover = np.where(grass, look.snow, look.snow_road)
    shade = 1.0 + (g.shade[vis].astype(np.float64) - 1.0) * (1.0 - 0.8 * cover)  # float64, as per patch before
    base = np.where(grass[:, None], np.asarray(look.grass, np.float32), np.asarray(road, np.float32))
    cols = np.clip(base * shade.astype(np.float32)[:, None], 0, 1).tolist()
    cv.fill_each(cam.points(np.stack([a, s1, s1, a], 1), np.stack([x0, x0, x1, x1], 1), 0.0), list(map(tuple, cols)))


def _shadows(cv: Canvas, cam: Camera, route: Route, look: Look) -> None:
    """Cast shadows of buildings, trees and poles on the ground: darken the ground under them."""
    dark, dx, ds = look.shadow
    lo, hi = cam.s + NEAR_M - 20.0, cam.s + FAR_M * 0.7
    layer = Canvas((cv.img.shape[1], cv.img.shape[0]), "shadow_layer")
    # Vertex arithmetic in the dtypes of the per-object code this replaced (float32 where a float32
    # route value meets a Python float), so every vertex lands on the same fixed-point pixel; only
    # points in front of the camera project sensibly, so ``s`` is clipped to the near plane.
    f32, near = np.float32, cam.s + NEAR_M
    shapes = []  # (s, x) of (n, k) vertices: buildings' roof outlines, tree crowns, poles

    b = route.buildings
    j = np.flatnonzero((b.s1 > lo) & (b.s0 < hi))
    if len(j):
        xf, h = (b.side[j] * b.setback[j]).astype(np.float64), b.height[j].astype(np.float64)
        s0, s1, hs = b.s0[j], b.s1[j], (h * ds).astype(f32)
        shapes.append((np.stack([s0, s1, s1 + hs, s0 + hs], 1), np.stack([xf, xf, xf + h * dx, xf + h * dx], 1)))
    t = route.trees
    ring = np.linspace(0, 2 * np.pi, 9)[:-1]
    j = np.flatnonzero((t.s > lo) & (t.s < hi))
    if len(j):
        conifer = t.kind[j] > 0
        yc = (t.trunk[j] + t.crown[j] * np.where(conifer, f32(1.6), f32(0.9))).astype(np.float64)
        r = t.crown[j].astype(np.float64) * np.where(conifer, 0.8, 1.0)
        sc = (t.s[j] + (yc * ds).astype(f32)).astype(np.float64)
        xc = (t.x[j] + (yc * dx).astype(f32)).astype(np.float64)
        shapes.append((sc[:, None] + (r * (1 + abs(ds)))[:, None] * np.sin(ring),
                       xc[:, None] + (r * (1 + abs(dx)))[:, None] * np.cos(ring)))
    p = route.poles
    j = np.flatnonzero((p.s > lo) & (p.s < hi))
    if len(j):
        s, x, h = p.s[j], p.x[j], p.height[j].astype(np.float64)
        hs, hx = (h * ds).astype(f32), x + (h * dx).astype(f32)
        shapes.append((np.stack([s, s, s + hs, s + hs], 1),
                       np.stack([x - f32(0.1), x + f32(0.1), hx + f32(0.1), hx - f32(0.1)], 1)))
    for s, x in shapes:
        layer.fill_each(cam.points(np.maximum(s.astype(np.float64), near), x, 0.0), (1.0, 1.0, 1.0))
    keep = np.multiply(np.float32(dark), layer.img[..., 0], out=scratch("shadow_keep", layer.depth.shape))
    cv.img *= per_channel(np.subtract(1.0, keep, out=keep))


def _reflect(cv: Canvas, horizon: float, ground: tuple[int, np.ndarray], wet: float) -> None:
    """Wet road: blend in the scene mirrored about the horizon, blurred (puddle-like sheen)."""
    top, mask = ground
    img = cv.img
    h = img.shape[0]
    src = np.clip(np.round(2 * horizon - np.arange(h)).astype(np.int64), 0, h - 1)
    mirrored = np.take(img, src, axis=0, out=scratch("reflect.mirrored", img.shape))
    refl = cv2.GaussianBlur(mirrored, (0, 0), sigmaX=1.5, sigmaY=4.0, dst=scratch("reflect.blurred", img.shape))
    a = per_channel(np.multiply(0.45 * wet, mask, out=scratch("reflect.a", mask.shape)))
    kept = np.subtract(1, a, out=scratch("reflect.kept", img.shape))
    kept *= img
    refl *= a
    np.add(kept, refl, out=img)  # img·(1 − a) + refl·a
