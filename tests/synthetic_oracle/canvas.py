"""Projection and painting: a pinhole camera on the curved road and a colour + depth canvas.

The renderer paints polygons far-to-near (painter's algorithm) onto a float32 RGB image and
records each polygon's depth in a depth buffer, which :meth:`Canvas.finish` uses for distance
fog / haze. Points are drawn with 4 bits of sub-pixel precision so slow motion stays smooth.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from vprbench.datasets.synthetic.looks import Look
from vprbench.datasets.synthetic.world import Route

SHIFT = 4  # sub-pixel bits for cv2 drawing
SCALE = 1 << SHIFT
NEAR_M = 1.0
FAR_M = 110.0


class Camera:
    """Pinhole camera at route position ``s`` looking along the road.

    ``hfov_deg`` is the horizontal field of view; the horizon sits at 45% of the height for zero
    pitch. Small-angle yaw/pitch are image shifts; the road's curvature and slope relative to the
    camera's tangent bend the projected geometry.
    """

    def __init__(self, route: Route, s: float, lateral: float, height: float, yaw: float, pitch: float,
                 size: tuple[int, int], hfov_deg: float = 75.0) -> None:
        w, h = size
        self.size = size
        self.f = (w / 2) / np.tan(np.deg2rad(hfov_deg) / 2)
        self.cx = w / 2 - self.f * yaw
        self.cy = 0.45 * h + self.f * pitch
        self.route, self.s, self.lateral, self.height = route, float(s), float(lateral), float(height)
        self.c0, self.dc0 = float(route.centre(np.array(s))), route.centre_slope(s)
        self.e0, self.de0 = float(route.elevation(np.array(s))), route.elevation_slope(s)
        self.heading = np.arctan(self.dc0)

    def depth(self, s: np.ndarray) -> np.ndarray:
        return np.asarray(s, dtype=np.float64) - self.s

    def project(self, s: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates ``(u, v)`` in pixels of world points (broadcast arrays, metres).

        Depths below :data:`NEAR_M` are clamped to it; callers clip geometry in ``s`` first.
        """
        s = np.asarray(s, dtype=np.float64)
        z = np.maximum(s - self.s, NEAR_M)
        xr = np.asarray(x) + self.route.centre(s) - self.c0 - self.dc0 * z - self.lateral
        yr = np.asarray(y) + self.route.elevation(s) - self.e0 - self.de0 * z - self.height
        return self.cx + self.f * xr / z, self.cy - self.f * yr / z

    def points(self, s, x, y) -> np.ndarray:
        """``(..., 2)`` int32 fixed-point polygon vertices for ``cv2`` drawing with ``shift=SHIFT``."""
        u, v = self.project(s, x, y)
        return np.stack([np.round(u * SCALE), np.round(v * SCALE)], -1).astype(np.int32)

    def clip_span(self, s0: float, s1: float) -> tuple[float, float] | None:
        """The visible part of the extent ``s0 … s1`` (between the near and far planes), or None."""
        a, b = max(s0, self.s + NEAR_M), min(s1, self.s + FAR_M)
        return (a, b) if b > a else None


class DrawList:
    """World-space primitives of one frame, projected in a single batch, then painted in order.

    Projecting point by point costs more Python overhead than painting; objects therefore only
    *record* polygons, ellipses and lines here, and :meth:`paint` projects every vertex at once.
    """

    def __init__(self) -> None:
        self._buf = np.empty((4096, 3), np.float64)  # (s, x, y) of every vertex, grown as needed
        self._n = 0
        self.items: list[tuple] = []

    def _add(self, s, x, y) -> tuple[int, tuple[int, ...]]:
        shape = np.broadcast_shapes(np.shape(s), np.shape(x), np.shape(y))
        n = math.prod(shape)
        if self._n + n > len(self._buf):
            self._buf = np.concatenate([self._buf, np.empty((max(n, len(self._buf)), 3))])
        start = self._n
        block = self._buf[start:start + n]
        for col, val in enumerate((s, x, y)):
            block[:, col].reshape(shape)[...] = val
        self._n += n
        return start, shape

    def polys(self, s, x, y, colour, depth) -> None:
        """Polygons with vertices ``(s, x, y)`` (broadcast to ``(n, k)`` or ``(k,)``); ``depth``:
        one value, ``(n,)`` values, or None (leave the depth buffer alone)."""
        start, shape = self._add(s, x, y)
        self.items.append(("poly", start, shape, colour, depth))

    def ellipse(self, s, x, y, rx_m, ry_m, colour) -> None:
        """Filled ellipses centred at ``(s, x, y)`` with semi-axes in metres (depth = their ``z``)."""
        start, shape = self._add(s, x, y)
        self.items.append(("ellipse", start, shape, colour, (np.ravel(rx_m), np.ravel(ry_m))))

    def line(self, s, x, y, width_m: float, colour) -> None:
        """Line segments: ``(s, x, y)`` broadcast to ``(n, 2)`` end points; width in metres."""
        start, shape = self._add(s, x, y)
        self.items.append(("line", start, shape, colour, width_m))

    def clip_near(self, s_min: float) -> None:
        """Move vertices behind ``s_min`` forward onto it (flat ground shapes starting behind the camera)."""
        np.maximum(self._buf[:self._n, 0], s_min, out=self._buf[:self._n, 0])

    def paint(self, cam: Camera, cv: "Canvas") -> None:
        if not self.items:
            return
        s, x, y = self._buf[:self._n].T
        u, v = cam.project(s, x, y)
        z = np.maximum(s - cam.s, NEAR_M)
        fixed = np.stack([np.round(u * SCALE), np.round(v * SCALE)], -1).astype(np.int32)
        for kind, start, shape, colour, extra in self.items:
            n = math.prod(shape)
            if kind == "poly":
                pts = fixed[start:start + n].reshape(shape + (2,))
                if pts.ndim == 2:
                    pts = pts[None]
                if extra is None or np.ndim(extra) == 0:
                    cv.polys(list(pts), colour, extra)
                else:
                    for q, d in zip(pts, extra):
                        cv.polys([q], colour, float(d))
            elif kind == "ellipse":
                px = cam.f / z[start:start + n]
                for k in range(n):
                    cv.ellipse((u[start + k], v[start + k]),
                               (extra[0][k % len(extra[0])] * px[k], extra[1][k % len(extra[1])] * px[k]),
                               colour[k] if np.ndim(colour) == 2 else colour, float(z[start + k]))
            else:
                uu, vv, zz = u[start:start + n].reshape(-1, 2), v[start:start + n].reshape(-1, 2), z[start:start + n]
                width = max(1, int(round(extra * cam.f / zz.min())))
                for k in range(len(uu)):
                    cv.line((uu[k, 0], vv[k, 0]), (uu[k, 1], vv[k, 1]), colour, width, float(zz[2 * k]))


class Canvas:
    """Float32 RGB image (0..1) plus a depth buffer (m; 0 = sky, never fogged)."""

    def __init__(self, size: tuple[int, int]) -> None:
        w, h = size
        self.img = np.zeros((h, w, 3), np.float32)
        self.depth = np.zeros((h, w), np.float32)

    def polys(self, pts: list[np.ndarray] | np.ndarray, colour, depth: float | None) -> None:
        """Fill polygons (fixed-point vertices) with ``colour``; record ``depth`` unless None."""
        if len(pts) == 0:
            return
        pts = [np.asarray(p, np.int32).reshape(-1, 1, 2) for p in pts]
        cv2.fillPoly(self.img, pts, tuple(float(c) for c in colour), cv2.LINE_8, SHIFT)
        if depth is not None:
            cv2.fillPoly(self.depth, pts, float(depth), cv2.LINE_8, SHIFT)

    def ellipse(self, centre: tuple[float, float], axes: tuple[float, float], colour, depth: float | None) -> None:
        c = (int(round(centre[0] * SCALE)), int(round(centre[1] * SCALE)))
        a = (max(1, int(round(axes[0] * SCALE))), max(1, int(round(axes[1] * SCALE))))
        cv2.ellipse(self.img, c, a, 0, 0, 360, tuple(float(x) for x in colour), -1, cv2.LINE_8, SHIFT)
        if depth is not None:
            cv2.ellipse(self.depth, c, a, 0, 0, 360, float(depth), -1, cv2.LINE_8, SHIFT)

    def line(self, p0, p1, colour, thickness: int, depth: float) -> None:
        a = (int(round(p0[0] * SCALE)), int(round(p0[1] * SCALE)))
        b = (int(round(p1[0] * SCALE)), int(round(p1[1] * SCALE)))
        t = max(1, int(thickness))
        cv2.line(self.img, a, b, tuple(float(x) for x in colour), t, cv2.LINE_8, SHIFT)
        cv2.line(self.depth, a, b, float(depth), t, cv2.LINE_8, SHIFT)

    # ------------------------------------------------------------------------- finishing passes
    def fog(self, look: Look) -> None:
        """Blend every pixel towards the fog colour by ``1 - exp(-depth / fog_m)`` (sky excluded)."""
        a = 1.0 - np.exp(self.depth * np.float32(-1.0 / look.fog_m))  # sky has depth 0 → a = 0
        self.img += (np.asarray(look.fog, np.float32) - self.img) * a[..., None]

    def precipitation(self, look: Look, rng: np.random.Generator) -> None:
        """Rain streaks (slanted light lines) or snowflakes (dots), different in every frame."""
        if look.rain <= 0 and look.snowfall <= 0:
            return
        layer = precipitation_layer(look, self.depth.shape, rng)[..., None]
        colour = np.float32(0.85) if look.rain > 0 else np.float32(0.97)
        self.img += (colour - self.img) * layer

    def grade(self, look: Look, rng: np.random.Generator) -> np.ndarray:
        """Colour grading, blur and sensor noise; returns the ``(H, W, 3)`` uint8 frame."""
        img = cv2.transform(self.img, grading_matrix(look))
        if look.gamma != 1.0:
            np.clip(img, 0, 1, out=img)
            img **= np.float32(look.gamma)
        if look.blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), look.blur)
        img *= 255.0
        if look.noise > 0:
            img += noise_patch(img.shape, rng) * np.float32(look.noise)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=64)
def grading_matrix(look: Look) -> np.ndarray:
    """``(3, 4)`` affine colour transform: tint × brightness, then saturation, then contrast about 0.5."""
    luma = np.array([0.299, 0.587, 0.114])
    sat = look.saturation * np.eye(3) + (1 - look.saturation) * np.outer(np.ones(3), luma)
    m = look.contrast * sat @ np.diag(np.asarray(look.tint) * look.brightness)
    return np.concatenate([m, np.full((3, 1), 0.5 * (1 - look.contrast))], 1).astype(np.float32)


_NOISE_BANK: dict[tuple[int, ...], np.ndarray] = {}


def noise_patch(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Unit Gaussian sensor noise of ``shape``: a random crop of a fixed, twice-as-large noise field
    (drawing fresh normals for every frame costs more than the rest of the frame)."""
    h, w = shape[:2]
    bank = _NOISE_BANK.get(shape)
    if bank is None:
        bank = np.random.default_rng(0x401E).standard_normal((2 * h, 2 * w) + tuple(shape[2:]), dtype=np.float32)
        _NOISE_BANK[shape] = bank
    y, x = rng.integers(0, h), rng.integers(0, w)
    return bank[y:y + h, x:x + w]


_PRECIPITATION_BANK: dict[tuple, np.ndarray] = {}
BANK_SIZE = 24


def precipitation_layer(look: Look, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """``(H, W)`` opacity 0..1 of rain streaks / snowflakes: one of :data:`BANK_SIZE` pre-drawn layers,
    shifted by a random offset (drawing hundreds of anti-aliased strokes per frame is slow)."""
    key = (look.rain, look.snowfall, shape)
    bank = _PRECIPITATION_BANK.get(key)
    if bank is None:
        bank = np.stack([_draw_precipitation(look, shape, np.random.default_rng([0xA1A, k])) for k in range(BANK_SIZE)])
        _PRECIPITATION_BANK[key] = bank
    k, dx, dy = rng.integers(BANK_SIZE), rng.integers(shape[1]), rng.integers(shape[0])
    return np.roll(bank[k], (dy, dx), axis=(0, 1))


def _draw_precipitation(look: Look, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    layer = np.zeros((h, w), np.float32)
    scale = w / 320.0
    for _ in range(look.rain):
        a, b, ln = rng.uniform(0, w), rng.uniform(-20, h), rng.uniform(6, 22) * scale
        sl = 0.18 + 0.05 * rng.standard_normal()
        cv2.line(layer, (int(a * SCALE), int(b * SCALE)), (int((a + sl * ln) * SCALE), int((b + ln) * SCALE)),
                 0.35, 1, cv2.LINE_AA, SHIFT)
    for _ in range(look.snowfall):
        a, b, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0.6, 2.0) * scale
        cv2.circle(layer, (int(a * SCALE), int(b * SCALE)), max(1, int(r * SCALE)), 0.9, -1, cv2.LINE_AA, SHIFT)
    return np.clip(layer, 0, 1)
