"""The procedural route: a road through districts of buildings, trees, hedges and poles.

Everything here is *static* scene structure, identical in every traversal and condition, so it is
what a condition-invariant descriptor can learn to recognise. Units are metres. Coordinates of an
object are ``s`` (distance along the road), ``x`` (lateral offset from the road centre line,
negative = left) and ``y`` (height above the road surface).

The road bends and climbs: :meth:`Route.centre` and :meth:`Route.elevation` give the lateral and
vertical offset of the centre line at ``s`` (sums of a few slow sinusoids).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Facade and roof palettes (RGB, 0..1): brick, render, timber, concrete — typical street colours.
FACADE_COLOURS = np.array([
    [0.62, 0.30, 0.22], [0.80, 0.72, 0.58], [0.90, 0.88, 0.82], [0.55, 0.56, 0.58],
    [0.85, 0.78, 0.45], [0.45, 0.52, 0.62], [0.70, 0.45, 0.32], [0.35, 0.33, 0.32],
    [0.78, 0.60, 0.55], [0.60, 0.68, 0.55],
], np.float32)
ROOF_COLOURS = np.array([[0.35, 0.18, 0.14], [0.25, 0.25, 0.27], [0.45, 0.28, 0.20], [0.20, 0.22, 0.25]], np.float32)

# District kinds and the probability of each along the route.
DISTRICTS = ("town", "suburb", "park", "forest", "field")
DISTRICT_P = np.array([0.25, 0.30, 0.15, 0.15, 0.15])


@dataclass
class Buildings:
    """``(B,)`` arrays: side (±1), s0 < s1 (m, extent along the road), setback x of the road-facing
    facade (m, > 0), height, depth (m), colour ``(B, 3)``, roof kind (0 flat, 1 pitched), roof
    colour ``(B, 3)``, window grid (floors, window pitch along s in m) and window colour ``(B, 3)``."""

    side: np.ndarray
    s0: np.ndarray
    s1: np.ndarray
    setback: np.ndarray
    height: np.ndarray
    depth: np.ndarray
    colour: np.ndarray
    roof: np.ndarray
    roof_colour: np.ndarray
    floors: np.ndarray
    window_pitch: np.ndarray
    window_colour: np.ndarray


@dataclass
class Trees:
    """``(T,)`` arrays: s, x (lateral, m), kind (0 deciduous, 1 conifer), trunk height, crown
    radius (m), hue (0..1, picks the tree's shade within a season's palette), shape seed."""

    s: np.ndarray
    x: np.ndarray
    kind: np.ndarray
    trunk: np.ndarray
    crown: np.ndarray
    hue: np.ndarray
    shape: np.ndarray


@dataclass
class Strips:
    """Linear objects along the road (hedges, fences): side, s0, s1, x (m), height (m), kind."""

    side: np.ndarray
    s0: np.ndarray
    s1: np.ndarray
    x: np.ndarray
    height: np.ndarray
    kind: np.ndarray


@dataclass
class Poles:
    """Street lamps (kind 0), power poles (kind 1) and road signs (kind 2): s, x (m), height (m),
    kind, colour index (signs: which panel colour)."""

    s: np.ndarray
    x: np.ndarray
    height: np.ndarray
    kind: np.ndarray
    colour: np.ndarray


@dataclass
class GroundPatches:
    """World-anchored ground texture: ``(G,)`` arrays s0, s1, x0, x1 (m), shade (colour multiplier)
    and kind (0 grass/verge, 1 asphalt). Without it, flat ground becomes pure noise after patch
    normalisation; with it, the same place has the same texture in every traversal."""

    s0: np.ndarray
    s1: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    shade: np.ndarray
    kind: np.ndarray


@dataclass
class Route:
    """A generated route of ``length`` metres (plus margins for the view ahead)."""

    length: float
    road_half_width: float
    centre_terms: np.ndarray  # (K, 3): amplitude (m), wavelength (m), phase (rad)
    elevation_terms: np.ndarray
    buildings: Buildings
    trees: Trees
    strips: Strips
    poles: Poles
    ground: GroundPatches
    skyline: np.ndarray  # (M,) far ridge elevation in radians, one sample per SKYLINE_STEP m
    skyline_city: np.ndarray  # (M,) 1 where the far horizon is a distant city (blocky) rather than hills
    tree_blobs: np.ndarray  # (T, 5, 3) crown blobs of each tree: dx, dy, radius (in crown radii)

    SKYLINE_STEP = 0.5

    TABLE_STEP = 0.25

    def __post_init__(self) -> None:
        # Dense look-up tables of the centre line and elevation: interpolating them is far cheaper
        # than summing sinusoids for every projected point.
        self._s0 = -200.0
        grid = self._s0 + self.TABLE_STEP * np.arange(int((self.length + 600.0) / self.TABLE_STEP))
        self._grid = grid
        self._centre = _sines(self.centre_terms, grid)
        self._elev = _sines(self.elevation_terms, grid)

    def centre(self, s: np.ndarray) -> np.ndarray:
        """Lateral offset (m) of the road centre line at ``s``."""
        return np.interp(s, self._grid, self._centre)

    def centre_slope(self, s: float) -> float:
        return float(_sines_slope(self.centre_terms, np.asarray(s)))

    def elevation(self, s: np.ndarray) -> np.ndarray:
        """Height (m) of the road surface at ``s``."""
        return np.interp(s, self._grid, self._elev)

    def elevation_slope(self, s: float) -> float:
        return float(_sines_slope(self.elevation_terms, np.asarray(s)))


def _sines(terms: np.ndarray, s: np.ndarray) -> np.ndarray:
    s = np.asarray(s, dtype=np.float64)
    a, lam, ph = terms[:, 0], terms[:, 1], terms[:, 2]
    return np.sum(a * np.sin(2 * np.pi * s[..., None] / lam + ph), axis=-1)


def _sines_slope(terms: np.ndarray, s: np.ndarray) -> np.ndarray:
    a, lam, ph = terms[:, 0], terms[:, 1], terms[:, 2]
    return np.sum(a * 2 * np.pi / lam * np.cos(2 * np.pi * s[..., None] / lam + ph), axis=-1)


def district_map(rng: np.random.Generator, start: float, end: float) -> list[tuple[float, float, str]]:
    """Consecutive ``(s0, s1, kind)`` districts, 60–260 m long, covering ``start … end``."""
    out, s = [], start
    prev = None
    while s < end:
        kind = prev
        while kind == prev:  # neighbouring districts differ, so the route has distinct stretches
            kind = DISTRICTS[rng.choice(len(DISTRICTS), p=DISTRICT_P)]
        length = float(rng.uniform(60, 260))
        out.append((s, s + length, kind))
        s += length
        prev = kind
    return out


def generate_route(seed: int, length: float, road_half_width: float = 4.0) -> Route:
    """Lay out a route of ``length`` m (objects also cover 60 m before and 150 m after it)."""
    rng = np.random.default_rng([seed, 0x5EA5])
    start, end = -60.0, length + 150.0
    centre = np.stack([rng.uniform(4, 14, 3), rng.uniform(250, 900, 3), rng.uniform(0, 2 * np.pi, 3)], 1)
    elev = np.stack([rng.uniform(0.5, 2.5, 2), rng.uniform(200, 600, 2), rng.uniform(0, 2 * np.pi, 2)], 1)
    b, t, st, p = [], [], [], []
    for side in (-1, 1):
        for s0, s1, kind in district_map(rng, start, end):
            _fill_district(rng, kind, side, s0, s1, road_half_width, b, t, st, p)
    n_sky = int((end - start) / Route.SKYLINE_STEP) + 4000
    city = _skyline_city(rng, n_sky)
    towers = np.repeat(rng.uniform(0.008, 0.05, n_sky // 16 + 1), 16)[:n_sky]  # 8 m blocks
    ridge = _skyline(rng, n_sky)
    blobs = np.stack([rng.uniform(-0.6, 0.6, (len(t), 5)), rng.uniform(-0.5, 0.6, (len(t), 5)),
                      rng.uniform(0.45, 0.7, (len(t), 5))], -1)
    blobs[:, 0] = (0.0, 0.0, 0.75)  # a central blob so every crown is a solid mass
    return Route(
        length=length,
        road_half_width=road_half_width,
        centre_terms=centre,
        elevation_terms=elev,
        buildings=Buildings(*_columns(b, (1, 1, 1, 1, 1, 1, 3, 1, 3, 1, 1, 3))),
        trees=Trees(*_columns(t, (1,) * 7)),
        strips=Strips(*_columns(st, (1,) * 6)),
        poles=Poles(*_columns(p, (1,) * 5)),
        ground=GroundPatches(*_columns(_ground_patches(rng, start, end, road_half_width), (1,) * 6)),
        skyline=np.where(city > 0, np.maximum(0.3 * ridge, towers), ridge),
        skyline_city=city,
        tree_blobs=blobs.astype(np.float32),
    )


def _fill_district(rng, kind, side, s0, s1, half, b, t, st, p) -> None:
    """Append the objects of one district on one side of the road to the row lists."""
    kerb = half + 1.5  # sidewalk / verge begins here
    for ps in s0 + rng.uniform(0, s1 - s0, rng.poisson((s1 - s0) / 120)):  # road signs, any district
        p.append((ps, side * (half + 1.0), rng.uniform(2.2, 3.2), 2, rng.integers(5)))
    if kind in ("town", "suburb"):
        town = kind == "town"
        s = s0 + rng.uniform(0, 6)
        while s < s1:
            w = rng.uniform(10, 28) if town else rng.uniform(7, 14)
            if s + w > s1:
                break
            setback = kerb + (rng.uniform(1.0, 3.0) if town else rng.uniform(4.0, 9.0))
            floors = int(rng.integers(3, 8) if town else rng.integers(1, 3))
            height = floors * 3.0 + rng.uniform(0.3, 1.5)
            b.append((side, s, s + w, setback, height, rng.uniform(8, 14),
                      FACADE_COLOURS[rng.integers(len(FACADE_COLOURS))] * rng.uniform(0.85, 1.1),
                      0 if town and rng.random() < 0.7 else 1, ROOF_COLOURS[rng.integers(len(ROOF_COLOURS))],
                      floors, rng.uniform(2.2, 3.6), np.array([0.15, 0.18, 0.22]) * rng.uniform(0.7, 1.6)))
            if not town:  # front garden: a tree or a hedge in front of the house
                if rng.random() < 0.6:
                    t.append(_tree(rng, s + rng.uniform(1, w - 1), side * rng.uniform(kerb + 1, setback - 1),
                                   conifer_p=0.3))
                if rng.random() < 0.5:
                    st.append((side, s, s + w, side * (kerb + 0.6), rng.uniform(0.8, 1.6), 0))
            s += w + (rng.uniform(0, 3) if town else rng.uniform(3, 12))
        for ps in np.arange(s0 + rng.uniform(0, 25), s1, rng.uniform(22, 35)):
            p.append((ps, side * (half + 0.8), rng.uniform(6, 8), 0, 0))
    elif kind in ("park", "forest"):
        dense = kind == "forest"
        n = int((s1 - s0) / (3.5 if dense else 9.0))
        for _ in range(n):
            t.append(_tree(rng, rng.uniform(s0, s1), side * (kerb + rng.uniform(1.0, 18.0 if dense else 10.0)),
                           conifer_p=0.7 if dense else 0.25))
        if not dense and rng.random() < 0.7:
            st.append((side, s0, s1, side * (kerb + 0.4), rng.uniform(0.9, 1.3), 1))  # fence
    else:  # field: open land, a few lone trees, power line poles
        for _ in range(int((s1 - s0) / 45)):
            t.append(_tree(rng, rng.uniform(s0, s1), side * (kerb + rng.uniform(6, 30)), conifer_p=0.2))
        for ps in np.arange(s0 + rng.uniform(0, 40), s1, 40.0):
            p.append((ps, side * (half + 2.5), rng.uniform(8, 10), 1, 0))


def _tree(rng: np.random.Generator, s: float, x: float, conifer_p: float) -> tuple:
    conifer = rng.random() < conifer_p
    size = rng.uniform(0.7, 1.4)
    return (s, x, float(conifer), (1.2 if conifer else 2.2) * size, (1.6 if conifer else 2.4) * size,
            rng.random(), rng.integers(1 << 30))


def _ground_patches(rng: np.random.Generator, start: float, end: float, half: float) -> list[tuple]:
    """Grass tufts / bare patches beside the road (every ~1.5 m a side) and asphalt repairs (~3 m)."""
    rows = []
    for side in (-1, 1):
        s = np.arange(start, end, 1.5)
        s = s + rng.uniform(0, 1.5, len(s))
        x0 = side * (half + 1.5 + rng.uniform(0, 14, len(s)))
        for a, x, ln, wd, sh in zip(s, x0, rng.uniform(0.8, 3.5, len(s)), rng.uniform(0.5, 3.0, len(s)),
                                    rng.uniform(0.55, 1.5, len(s))):
            rows.append((a, a + ln, x, x + side * wd, sh, 0))
    for a in np.arange(start, end, 3.0) + rng.uniform(0, 3.0, len(np.arange(start, end, 3.0))):
        x = rng.uniform(-half, half - 0.5)
        rows.append((a, a + rng.uniform(0.8, 5.0), x, min(half, x + rng.uniform(0.5, 3.0)), rng.uniform(0.6, 1.4), 1))
    return rows


def _columns(rows: list[tuple], widths: tuple[int, ...]) -> list[np.ndarray]:
    """Row tuples → one float32 array per field, ``(n,)`` or ``(n, width)`` (also when ``n == 0``)."""
    out = []
    for i, w in enumerate(widths):
        col = np.array([row[i] for row in rows], np.float32)
        out.append(col.reshape((len(rows),) if w == 1 else (len(rows), w)))
    return out


def _skyline(rng: np.random.Generator, n: int) -> np.ndarray:
    """Far ridge elevation (radians above the horizon): layered smooth noise, 0.5 m per sample."""
    ridge = np.zeros(n)
    for wavelength, amp in ((1600, 0.05), (500, 0.03), (140, 0.012), (40, 0.004)):
        k = max(2, int(n * Route.SKYLINE_STEP / wavelength) + 2)
        knots = rng.uniform(-1, 1, k)
        ridge += amp * np.interp(np.linspace(0, k - 1, n), np.arange(k), knots)
    return np.clip(ridge + 0.035, 0.004, None)


def _skyline_city(rng: np.random.Generator, n: int) -> np.ndarray:
    """1 where the distant horizon shows a city (blocky towers) instead of hills."""
    city = np.zeros(n, np.float32)
    i = 0
    while i < n:
        run = int(rng.uniform(300, 1500) / Route.SKYLINE_STEP)
        if rng.random() < 0.35:
            city[i:i + run] = 1
        i += run
    return city
