"""Projection and painting: a pinhole camera on the curved road and a colour + depth canvas.

The renderer paints polygons far-to-near (painter's algorithm) onto a float32 RGB image and
records each polygon's depth in a depth buffer, which :meth:`Canvas.fog` uses for distance
fog / haze. Points are drawn with 4 bits of sub-pixel precision so slow motion stays smooth.
Geometry is recorded in batches (:class:`DrawList`) and projected with one array operation per
frame; only the ``cv2`` drawing calls themselves go one primitive at a time, in painter's order.
The whole-image passes live in :mod:`.pixels`.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from . import pixels
from .looks import Look
from .pixels import SCALE, SHIFT
from .world import Route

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
        self.near_s = self.s + NEAR_M  # the near plane's route position (m)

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

    def __init__(self, capacity: int = 4096) -> None:
        self._buf = np.empty((3, capacity), np.float64)  # rows s, x, y of every vertex, grown as needed
        self._n = 0
        self.items: list[tuple] = []

    def _add(self, s, x, y) -> tuple[int, tuple[int, ...]]:
        b = np.broadcast(s, x, y)
        n, shape = b.size, b.shape
        if self._n + n > self._buf.shape[1]:
            self._buf = np.concatenate([self._buf, np.empty((3, max(n, self._buf.shape[1])))], 1)
        start = self._n
        buf = self._buf
        buf[0, start:start + n].reshape(shape)[...] = s
        buf[1, start:start + n].reshape(shape)[...] = x
        buf[2, start:start + n].reshape(shape)[...] = y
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
        np.maximum(self._buf[0, :self._n], s_min, out=self._buf[0, :self._n])

    def polys_each(self, s, x, y, colours, depth=None) -> None:
        """``n`` polygons (vertices broadcast to ``(n, k)``), each filled on its own (overlaps paint
        over, never cancel) in its own colour: ``colours`` ``(n, 3)`` or one colour; ``depth``: None
        or ``(n,)`` values."""
        start, shape = self._add(s, x, y)
        cols = np.broadcast_to(np.asarray(colours, np.float64), (shape[0], 3)).tolist()
        self.items.append(("each", start, shape, [tuple(c) for c in cols],
                           None if depth is None else np.broadcast_to(depth, shape[:1]).astype(np.float64).tolist()))

    def paint(self, cam: Camera, cv: "Canvas") -> None:
        paint_recordings(cam, cv, [self.recording()])

    def recording(self, relative: bool = False) -> "Recording":
        """The primitives recorded so far, ready to paint (:func:`paint_recordings`). ``relative``:
        they were recorded with a camera at ``s = 0``, so their depths are positions ``s`` (m) and
        painting subtracts the frame's camera position (the same float64 operation as ``s - cam.s``)."""
        return Recording(self._buf[:, :self._n], self.items, relative)


POLY, POLY_DEPTHS, EACH, ELLIPSE, LINE = range(5)


class Recording:
    """Paint-ready primitives of a :class:`DrawList` (one object of a frame, or a whole list).

    ``verts``: ``(5, n)`` float64 rows ``s, x, y`` (m) of every vertex, then the ellipse semi-axes
    ``rx, ry`` (m; 0 for other vertices). ``items``: ``(kind, start, count, shape, colour, extra)``
    with colours already the tuples of Python floats ``cv2`` takes; ``extra`` is a depth (m), a
    list of per-polygon depths, None, or a line's width (m). Frame-independent objects (trees,
    poles, cars) are recorded once per condition and re-used by every frame (render.py).
    """

    __slots__ = ("verts", "items", "relative", "n", "ellipses")

    def __init__(self, buf: np.ndarray, raw_items: list[tuple], relative: bool) -> None:
        n = buf.shape[1]
        verts = np.zeros((5, n))
        verts[:3] = buf
        items, ellipses = [], False
        for kind, start, shape, colour, extra in raw_items:
            cnt = math.prod(shape)
            if kind == "poly":
                shp = (shape if len(shape) == 2 else (1,) + shape) + (2,)
                if extra is None or np.ndim(extra) == 0:  # shape None: a single polygon
                    items.append((POLY, start, cnt, shp if shp[0] > 1 else None, _colour(colour),
                                  None if extra is None else float(extra)))
                else:
                    items.append((POLY_DEPTHS, start, cnt, shp, _colour(colour),
                                  np.asarray(extra, np.float64).tolist()))
            elif kind == "each":
                items.append((EACH, start, cnt, shape + (2,), colour, extra))
            elif kind == "ellipse":
                verts[3, start:start + cnt] = np.resize(np.asarray(extra[0], np.float64), cnt)
                verts[4, start:start + cnt] = np.resize(np.asarray(extra[1], np.float64), cnt)
                cols = (np.asarray(colour, np.float64).tolist() if np.ndim(colour) == 2 else [_colour(colour)] * cnt)
                items.append((ELLIPSE, start, cnt, None, [tuple(c) for c in cols], None))
                ellipses = True
            else:
                items.append((LINE, start, cnt, None, colour, extra))
        self.verts, self.items, self.relative, self.n, self.ellipses = verts, items, relative, n, ellipses


def paint_recordings(cam: Camera, cv: "Canvas", recs: list[Recording]) -> None:
    """Paint ``recs`` in order onto ``cv``: every vertex projected in one batch, then one ``cv2``
    call per primitive (polygons of one scalar-depth item in one call), in painter's order."""
    recs = [r for r in recs if r.items]
    if not recs:
        return
    verts = recs[0].verts if len(recs) == 1 else np.concatenate([r.verts for r in recs], 1)
    s = verts[0]
    u, v = cam.project(s, verts[1], verts[2])
    z = np.maximum(s - cam.s, NEAR_M)
    rounded = np.stack([np.round(u * SCALE), np.round(v * SCALE)], -1)
    fixed = rounded.astype(np.int32)
    if any(r.ellipses for r in recs):  # fixed-point centres and semi-axes, as Canvas.ellipse rounds them
        px = cam.f / z
        axes = np.maximum(1, np.round(np.stack([verts[3] * px, verts[4] * px], 1) * SCALE)).astype(np.int64)
        centres = rounded.astype(np.int64)
    img, dep = cv.img, cv.depth
    fill, line8 = cv2.fillPoly, cv2.LINE_8
    base = 0
    for rec in recs:
        sub = cam.s if rec.relative else 0.0
        for kind, start, cnt, shape, col, extra in rec.items:
            a = base + start
            if kind == POLY:
                polys = [fixed[a:a + cnt]] if shape is None else list(fixed[a:a + cnt].reshape(shape))
                fill(img, polys, col, line8, SHIFT)
                if extra is not None:
                    fill(dep, polys, extra - sub, line8, SHIFT)
            elif kind == POLY_DEPTHS:
                for q, d in zip(fixed[a:a + cnt].reshape(shape), extra):
                    fill(img, [q], col, line8, SHIFT)
                    fill(dep, [q], d - sub, line8, SHIFT)
            elif kind == EACH:
                if extra is None:
                    for q, c in zip(fixed[a:a + cnt].reshape(shape), col):
                        fill(img, [q], c, line8, SHIFT)
                else:
                    for q, c, d in zip(fixed[a:a + cnt].reshape(shape), col, extra):
                        fill(img, [q], c, line8, SHIFT)
                        fill(dep, [q], d - sub, line8, SHIFT)
            elif kind == ELLIPSE:
                cs, ax, zs = centres[a:a + cnt].tolist(), axes[a:a + cnt].tolist(), z[a:a + cnt].tolist()
                for k in range(cnt):
                    c, e = tuple(cs[k]), tuple(ax[k])
                    cv2.ellipse(img, c, e, 0, 0, 360, col[k], -1, line8, SHIFT)
                    cv2.ellipse(dep, c, e, 0, 0, 360, zs[k], -1, line8, SHIFT)
            else:  # as Canvas.line rounds its end points (half to even, like np.round)
                zz = z[a:a + cnt]
                width = max(1, int(round(extra * cam.f / zz.min())))
                ends, zs = rounded[a:a + cnt].astype(np.int64).tolist(), zz[::2].tolist()
                c = tuple(float(x) for x in col)
                for k in range(cnt // 2):
                    p0, p1 = tuple(ends[2 * k]), tuple(ends[2 * k + 1])
                    cv2.line(img, p0, p1, c, width, line8, SHIFT)
                    cv2.line(dep, p0, p1, zs[k], width, line8, SHIFT)
        base += rec.n


def _colour(colour) -> tuple[float, ...]:
    """A colour as the tuple of Python floats ``cv2`` takes (the float32 values exactly)."""
    return tuple(colour.tolist()) if isinstance(colour, np.ndarray) else tuple(float(c) for c in colour)


class Canvas:
    """Float32 RGB image (0..1) plus a depth buffer (m; 0 = sky, never fogged)."""

    def __init__(self, size: tuple[int, int], name: str = "canvas", clear_image: bool = True) -> None:
        """A cleared canvas of ``size = (W, H)`` on this thread's scratch buffers ``name``: valid
        until the next canvas of that name (one frame at a time; :func:`.pixels.scratch`).
        ``clear_image=False``: the image is left as it was, for a caller that paints every pixel first."""
        w, h = size
        self.img = pixels.scratch(name + ".img", (h, w, 3))
        self.depth = pixels.scratch(name + ".depth", (h, w))
        if clear_image:
            self.img.fill(0)
        self.depth.fill(0)

    def polys(self, pts: list[np.ndarray] | np.ndarray, colour, depth: float | None) -> None:
        """Fill polygons (fixed-point vertices) with ``colour``; record ``depth`` unless None."""
        if len(pts) == 0:
            return
        if not all(p.dtype == np.int32 for p in pts):  # cv2 takes (k, 2) int32 vertices as they are
            pts = [np.asarray(p, np.int32).reshape(-1, 2) for p in pts]
        elif not isinstance(pts, list):
            pts = list(pts)
        cv2.fillPoly(self.img, pts, _colour(colour), cv2.LINE_8, SHIFT)
        if depth is not None:
            cv2.fillPoly(self.depth, pts, float(depth), cv2.LINE_8, SHIFT)

    def fill_each(self, pts: np.ndarray, colours) -> None:
        """Fill each of the polygons ``pts`` ``(n, k, 2)`` (fixed-point vertices) on its own (overlaps
        paint over), in its colour: ``colours`` a list of ``n`` colour tuples, or one tuple for all."""
        fill, img, line8 = cv2.fillPoly, self.img, cv2.LINE_8
        if isinstance(colours, tuple):
            for q in pts:
                fill(img, [q], colours, line8, SHIFT)
        else:
            for q, c in zip(pts, colours):
                fill(img, [q], c, line8, SHIFT)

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
        pixels.fog(self.img, self.depth, look)

    def precipitation(self, look: Look, rng: np.random.Generator) -> None:
        """Rain streaks (slanted light lines) or snowflakes (dots), different in every frame."""
        pixels.precipitation(self.img, look, rng)

    def grade(self, look: Look, rng: np.random.Generator) -> np.ndarray:
        """Colour grading, blur and sensor noise; returns the ``(H, W, 3)`` uint8 frame."""
        return pixels.grade(self.img, look, rng)
