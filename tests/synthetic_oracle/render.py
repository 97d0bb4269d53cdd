"""Render one frame of a traversal: sky, far skyline, road, then objects far-to-near, then weather.

Painter's order: a camera between the two roadsides sees an object at lateral offset ``|x|`` only
through space with smaller ``|x|``, so objects are drawn from the largest lateral offset band
inwards, and far-to-near within a band. Each condition's :class:`~.looks.Look` only changes
colours, foliage, snow, fog and precipitation — never geometry.
"""
from __future__ import annotations

import numpy as np

from .canvas import FAR_M, NEAR_M, Camera, Canvas, DrawList
from vprbench.datasets.synthetic.looks import Look
from vprbench.datasets.synthetic.trajectory import Traversal
from vprbench.datasets.synthetic.world import Route

SNOW = np.array([0.93, 0.94, 0.97], np.float32)
TRUNK = np.array([0.28, 0.22, 0.17], np.float32)
GLASS = np.array([0.12, 0.15, 0.19], np.float32)
WARM_LIGHT = np.array([1.0, 0.85, 0.55], np.float32)
SKYLINE_DEPTH_M = 250.0
SIGN_COLOURS = np.array([[0.1, 0.3, 0.7], [0.8, 0.1, 0.1], [0.1, 0.5, 0.25], [0.95, 0.75, 0.1], [0.2, 0.2, 0.2]],
                        np.float32)


def mix(a, b, t: float) -> np.ndarray:
    return np.asarray(a, np.float32) * (1 - t) + np.asarray(b, np.float32) * t


def render_frame(route: Route, trav: Traversal, i: int, look: Look, size: tuple[int, int],
                 rng: np.random.Generator) -> np.ndarray:
    """Frame ``i`` of ``trav`` under ``look`` at ``size = (W, H)``: ``(H, W, 3)`` uint8 RGB."""
    cam = Camera(route, trav.s[i], trav.lateral[i], trav.height, trav.yaw[i], trav.pitch[i], size)
    cv = Canvas(size)
    horizon = cam.cy + cam.f * cam.de0
    _sky(cv, cam, look, trav.clouds, horizon)
    _skyline(cv, cam, route, look, horizon)
    road_mask_rows = _ground(cv, cam, route, look, horizon)
    if look.shadow[0] > 0:
        _shadows(cv, cam, route, look)
    _objects(cv, cam, route, trav, look)
    if look.wet > 0:
        _reflect(cv, horizon, road_mask_rows, look.wet)
    cv.fog(look)
    cv.precipitation(look, rng)
    return cv.grade(look, rng)


# ------------------------------------------------------------------------------ background
def _sky(cv: Canvas, cam: Camera, look: Look, clouds: np.ndarray, horizon: float) -> None:
    h = cv.img.shape[0]
    t = np.clip(np.arange(h) / max(horizon, 1.0), 0, 1)[:, None] ** 0.7
    cv.img[:] = (np.asarray(look.sky_top, np.float32) * (1 - t) + np.asarray(look.sky_horizon, np.float32) * t)[:, None, :]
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
    cv.img[top:] = np.asarray(look.grass, np.float32)
    cv.depth[top:] = np.minimum(cam.f * cam.height / np.maximum(rows - horizon, 0.5), 1e4)[:, None]
    half = route.road_half_width
    z = NEAR_M * (FAR_M / NEAR_M) ** np.linspace(0, 1, 18)
    s = cam.s + z

    def strip(x0: float, x1: float, s_edges: np.ndarray = s) -> list[np.ndarray]:
        quads = np.stack([s_edges[:-1], s_edges[1:], s_edges[1:], s_edges[:-1]], 1)
        return list(cam.points(quads, np.array([x0, x0, x1, x1]), 0.0))

    road = mix(look.road, SNOW, look.snow_road)
    mask = np.zeros((h, w), np.float32)
    sav = cv.img
    for side in (-1, 1):
        cv.polys(strip(side * half, side * (half + 1.5)), look.verge, None)
    cv.polys(strip(-half, half), road, None)
    cv.img = mask  # the same polygon once more into the road mask (for wet reflections)
    cv.polys(strip(-half, half), (1.0, 1.0, 1.0), None)
    cv.img = sav
    if look.snow_road > 0:  # dark tyre tracks through the snow, two per lane
        for x in (-half / 2 - 0.8, -half / 2 + 0.8, half / 2 - 0.8, half / 2 + 0.8):
            cv.polys(strip(x - 0.25, x + 0.25), mix(road, look.road, 0.5), None)
    _ground_texture(cam, route, look, road, cv)
    marking = mix(road, look.marking, look.marking_alpha)
    for x in (-half + 0.15, half - 0.15):
        cv.polys(strip(x - 0.07, x + 0.07), marking, None)
    first = np.floor(cam.s / 9.0) * 9.0
    dashes = [d for d in first + 9.0 * np.arange(13) if d + 3 > cam.s + NEAR_M]
    for d in dashes:
        cv.polys(strip(-0.08, 0.08, np.array([max(d, cam.s + NEAR_M), d + 3.0])), marking, None)
    return top, mask


def _ground_texture(cam: Camera, route: Route, look: Look, road: np.ndarray, cv: Canvas) -> None:
    """World-anchored grass patches and asphalt repairs; snow hides most of them."""
    g = route.ground
    vis = np.flatnonzero((g.s1 > cam.s + NEAR_M) & (g.s0 < cam.s + FAR_M * 0.7))
    dl = DrawList()
    for j in vis:
        a = max(float(g.s0[j]), cam.s + NEAR_M)
        grass = g.kind[j] == 0
        cover = look.snow if grass else look.snow_road
        shade = 1.0 + (float(g.shade[j]) - 1.0) * (1.0 - 0.8 * cover)
        base = np.asarray(look.grass if grass else road, np.float32)
        dl.polys(np.array([a, g.s1[j], g.s1[j], a]), np.array([g.x0[j], g.x0[j], g.x1[j], g.x1[j]]), 0.0,
                 np.clip(base * shade, 0, 1), None)
    dl.paint(cam, cv)


def _shadows(cv: Canvas, cam: Camera, route: Route, look: Look) -> None:
    """Cast shadows of buildings, trees and poles on the ground: darken the ground under them."""
    dark, dx, ds = look.shadow
    lo, hi = cam.s + NEAR_M - 20.0, cam.s + FAR_M * 0.7
    layer = Canvas((cv.img.shape[1], cv.img.shape[0]))
    dl = DrawList()
    b = route.buildings
    for j in np.flatnonzero((b.s1 > lo) & (b.s0 < hi)):
        xf, h = float(b.side[j] * b.setback[j]), float(b.height[j])
        dl.polys(np.array([b.s0[j], b.s1[j], b.s1[j] + h * ds, b.s0[j] + h * ds]),
                 np.array([xf, xf, xf + h * dx, xf + h * dx]), 0.0, (1.0, 1.0, 1.0), None)
    t = route.trees
    ring = np.linspace(0, 2 * np.pi, 9)[:-1]
    for j in np.flatnonzero((t.s > lo) & (t.s < hi)):
        yc = float(t.trunk[j] + (t.crown[j] * (1.6 if t.kind[j] > 0 else 0.9)))
        r = float(t.crown[j]) * (0.8 if t.kind[j] > 0 else 1.0)
        dl.polys(t.s[j] + yc * ds + r * (1 + abs(ds)) * np.sin(ring), t.x[j] + yc * dx + r * (1 + abs(dx)) * np.cos(ring),
                 0.0, (1.0, 1.0, 1.0), None)
    p = route.poles
    for j in np.flatnonzero((p.s > lo) & (p.s < hi)):
        h = float(p.height[j])
        dl.polys(np.array([p.s[j], p.s[j], p.s[j] + h * ds, p.s[j] + h * ds]),
                 np.array([p.x[j] - 0.1, p.x[j] + 0.1, p.x[j] + h * dx + 0.1, p.x[j] + h * dx - 0.1]), 0.0,
                 (1.0, 1.0, 1.0), None)
    dl.clip_near(cam.s + NEAR_M)  # only points in front of the camera project sensibly
    dl.paint(cam, layer)
    cv.img *= (1.0 - np.float32(dark) * layer.img[..., :1])


def _reflect(cv: Canvas, horizon: float, ground: tuple[int, np.ndarray], wet: float) -> None:
    """Wet road: blend in the scene mirrored about the horizon, blurred (puddle-like sheen)."""
    import cv2

    top, mask = ground
    h = cv.img.shape[0]
    src = np.clip(np.round(2 * horizon - np.arange(h)).astype(np.int64), 0, h - 1)
    refl = cv2.GaussianBlur(cv.img[src], (0, 0), sigmaX=1.5, sigmaY=4.0)
    a = (0.45 * wet * mask)[..., None]
    cv.img = cv.img * (1 - a) + refl * a


# --------------------------------------------------------------------------------- objects
def _objects(cv: Canvas, cam: Camera, route: Route, trav: Traversal, look: Look) -> None:
    items: list[tuple[float, float, object, int]] = []
    hi = cam.s + FAR_M
    b = route.buildings
    for j in np.flatnonzero((b.s1 > cam.s + NEAR_M) & (b.s0 < hi)):
        items.append((b.setback[j], b.s0[j], _building, j))
    st = route.strips
    for j in np.flatnonzero((st.s1 > cam.s + NEAR_M) & (st.s0 < hi)):
        items.append((abs(st.x[j]), st.s0[j], _strip, j))
    t = route.trees
    for j in np.flatnonzero((t.s > cam.s + NEAR_M + 1.0) & (t.s < hi)):
        items.append((abs(t.x[j]) - t.crown[j], t.s[j], _tree, j))
    p = route.poles
    for j in np.flatnonzero((p.s > cam.s + NEAR_M + 0.5) & (p.s < hi)):
        items.append((abs(p.x[j]), p.s[j], _pole, j))
    c = trav.cars
    for j in np.flatnonzero((c[:, 0] > cam.s + NEAR_M) & (c[:, 0] < hi)):
        items.append((abs(c[j, 1]) - 0.9, c[j, 0], _car, j))
    # Outer lateral bands first (2 m wide), far-to-near within a band.
    items.sort(key=lambda it: (-np.floor(it[0] / 2.0), -it[1]))
    dl = DrawList()
    for _, _, fn, j in items:
        fn(dl, cam, route, trav, look, j)
    dl.paint(cam, cv)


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
    if s0 > cam.s + NEAR_M:  # the end face towards the camera (with its gable)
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
