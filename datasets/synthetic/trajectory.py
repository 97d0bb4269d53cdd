"""Per-traversal camera paths and the things that differ between traversals (parked cars, clouds).

Every traversal drives the same route at nominally ``spacing`` metres per frame, but with its own
smooth speed variation, lateral offset, yaw, pitch and camera height (:class:`Jitter`), so the
frames of two traversals are at different positions and seen from slightly different viewpoints.
The position jitter is tapered to zero at the split boundaries, so the train and test portions of
every traversal start and end at the same places (every test query then has a true reference).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Jitter:
    """Viewpoint and speed variation of a traversal.

    Attributes:
        position_frames: amplitude of the position drift, in frame spacings (the speed then
            varies by roughly ``± position_frames · π / correlation_frames``).
        correlation_frames: length scale (frames) of the smooth variations.
        lateral_m: lateral offset std (m): a per-traversal constant plus a slow wander of half that.
        yaw_deg, pitch_deg: heading / tilt std (degrees), constant plus wander as above.
        height_m: camera height std (m) around 1.6 m (per-traversal constant).
    """

    position_frames: float = 1.5
    correlation_frames: float = 50.0
    lateral_m: float = 0.3
    yaw_deg: float = 1.0
    pitch_deg: float = 0.5
    height_m: float = 0.05

    def fingerprint(self) -> dict:
        return asdict(self)


@dataclass
class Traversal:
    """Camera poses of every frame of one traversal plus its transient objects.

    Attributes:
        s: ``(N,)`` position along the route (m).
        lateral: ``(N,)`` lateral offset of the camera from the road centre (m, + = right).
        yaw, pitch: ``(N,)`` radians (+ yaw = looking right, + pitch = looking up).
        height: camera height above the road (m).
        cars: ``(C, 6)`` parked cars: s (rear end, m), x (m), length, r, g, b.
        clouds: ``(K, 5)`` clouds: azimuth (rad), elevation (rad), width, height (rad), shade.
    """

    s: np.ndarray
    lateral: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    height: float
    cars: np.ndarray
    clouds: np.ndarray


def gaussian_filter_wrap(x: np.ndarray, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter1d(x, sigma, mode="wrap")`` of a ``(n,)`` float64 array, the
    same bytes without importing SciPy (a second of a report's start): the same normalised kernel
    of radius ``int(truncate * sigma + 0.5)``, and each output the centre tap plus the symmetric
    pairs from the outermost in, SciPy's order of float64 operations
    (tests/test_synthetic_render.py compares the two)."""
    x = np.asarray(x, dtype=np.float64)
    radius, n = int(truncate * float(sigma) + 0.5), len(x)
    taps = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * taps ** 2)
    weights = (phi / phi.sum())[::-1]
    padded = np.pad(x, radius, mode="wrap")
    out = padded[radius:radius + n] * weights[radius]
    for j in range(radius, 0, -1):
        out = out + (padded[radius - j:radius - j + n] + padded[radius + j:radius + j + n]) * weights[radius + j]
    return out


def smooth_noise(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """``(n,)`` zero-mean noise with unit std and correlation length ``scale`` samples."""
    pad = int(3 * scale) + 1
    x = gaussian_filter_wrap(rng.standard_normal(n + 2 * pad), scale / 2)[pad:pad + n]
    return (x - x.mean()) / (x.std() + 1e-12)


def boundary_taper(n: int, boundaries: list[int], width: float) -> np.ndarray:
    """``(n,)`` weights that are 0 at each boundary index and rise smoothly to 1 over ``width``."""
    i = np.arange(n, dtype=np.float64)
    w = np.ones(n)
    for b in boundaries:
        w = np.minimum(w, np.clip(np.abs(i - b) / width, 0, 1))
    return np.sin(w * np.pi / 2) ** 2


def make_traversal(seed: int, index: int, n_frames: int, spacing: float, jitter: Jitter,
                   boundaries: list[int], road_half_width: float, n_clouds: int) -> Traversal:
    """The camera path and transient objects of traversal ``index`` (deterministic from the seed)."""
    rng = np.random.default_rng([seed, 0x7AAF, index])
    corr = jitter.correlation_frames
    taper = boundary_taper(n_frames, boundaries, width=corr / 2)
    drift = jitter.position_frames * smooth_noise(rng, n_frames, corr) * taper
    s = spacing * (np.arange(n_frames) + drift)

    def const_plus_wander(std: float) -> np.ndarray:
        return std * (rng.standard_normal() + 0.5 * smooth_noise(rng, n_frames, 2 * corr))

    lateral = const_plus_wander(jitter.lateral_m)
    yaw = np.deg2rad(const_plus_wander(jitter.yaw_deg))
    pitch = np.deg2rad(const_plus_wander(jitter.pitch_deg))
    height = 1.6 + jitter.height_m * float(rng.standard_normal())

    # Parked cars along both kerbs: different cars in every traversal (a realistic distractor).
    length = s[-1] + 200.0
    slots = np.arange(-40.0, length, 7.0)
    cars = []
    for side in (-1, 1):
        keep = rng.random(len(slots)) < 0.18
        for s0 in slots[keep]:
            colour = rng.choice([[0.7, 0.1, 0.1], [0.1, 0.2, 0.5], [0.85, 0.85, 0.85], [0.1, 0.1, 0.1],
                                 [0.5, 0.5, 0.52], [0.2, 0.4, 0.25], [0.8, 0.7, 0.2]])
            cars.append([s0 + rng.uniform(0, 2), side * (road_half_width - 1.1), rng.uniform(3.8, 4.8), *colour])
    cars_arr = np.array(cars, np.float64).reshape(-1, 6)

    clouds = np.stack([rng.uniform(-1.2, 1.2, n_clouds), rng.uniform(0.05, 0.35, n_clouds),
                       rng.uniform(0.08, 0.3, n_clouds), rng.uniform(0.02, 0.06, n_clouds),
                       rng.uniform(0.85, 1.05, n_clouds)], 1) if n_clouds else np.zeros((0, 5))
    return Traversal(s, lateral, yaw, pitch, height, cars_arr, clouds)
