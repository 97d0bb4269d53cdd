"""How a condition changes the appearance of the same scene: palettes, light, snow, fog, rain.

A :class:`Look` holds every appearance parameter the renderer uses; the presets below are the
seasons of ``synthetic-seasons`` and the weathers of ``synthetic-weather``. Colours are RGB in
0..1. None of these parameters moves an object: geometry is the same in every condition, which is
what makes place recognition across conditions possible.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Look:
    """Appearance parameters of one condition.

    Attributes:
        sky_top, sky_horizon: sky gradient colours.
        clouds: number of cloud blobs per frame's sky (they differ per traversal); cloud: their colour.
        sun: light on the facades of buildings on the left side of the road, on the right side,
            and on faces towards the camera (multipliers); ``ambient`` the floor of shading in shadowed parts (tree crown bottoms).
        grass, road, verge: ground colours (verge = sidewalk/shoulder); ``marking``: lane-line
            colour (faded into the road by ``marking_alpha`` < 1).
        foliage: deciduous crown palette ``(K, 3)``; a tree picks a shade by its hue; ``foliage_fill``
            scales crown size (thin spring crowns, full summer ones); ``bare``: deciduous trees
            without leaves (winter); ``blossom``: share of deciduous trees with blossom dots.
        conifer: conifer (and hedge) colour.
        snow: 0..1 snow cover of ground, roofs, hedges and conifers; ``snow_road``: share of the
            road covered (tyre tracks stay dark).
        fog_m: visibility distance (m): colours blend to ``fog`` as ``1 - exp(-z / fog_m)``.
        rain: rain streaks per frame; ``wet``: road darkening and sheen 0..1.
        snowfall: snowflakes per frame.
        tint, saturation, contrast, brightness, gamma: global colour grading of the finished frame.
        window_light: how bright windows are (lit windows on dull days).
        noise: sensor noise std (in 0..255 units); ``blur``: Gaussian blur sigma (native px).
        shadow: ``(darkness 0..1, dx, ds)``: cast shadows on the ground; a point at height ``y``
            throws its shadow ``y · dx`` m sideways and ``y · ds`` m along the road (sun direction).
    """

    sky_top: tuple = (0.35, 0.55, 0.85)
    sky_horizon: tuple = (0.75, 0.85, 0.95)
    clouds: int = 6
    cloud: tuple = (0.95, 0.95, 0.97)
    sun: tuple = (1.0, 0.75, 0.9)
    ambient: float = 0.55
    grass: tuple = (0.35, 0.55, 0.20)
    road: tuple = (0.32, 0.32, 0.34)
    verge: tuple = (0.60, 0.58, 0.55)
    marking: tuple = (0.95, 0.95, 0.90)
    marking_alpha: float = 1.0
    foliage: tuple = ((0.20, 0.45, 0.15), (0.25, 0.50, 0.18), (0.18, 0.40, 0.12))
    foliage_fill: float = 1.0
    bare: bool = False
    blossom: float = 0.0
    conifer: tuple = (0.10, 0.25, 0.12)
    snow: float = 0.0
    snow_road: float = 0.0
    fog_m: float = 1500.0
    fog: tuple = (0.80, 0.83, 0.88)
    rain: int = 0
    wet: float = 0.0
    snowfall: int = 0
    tint: tuple = (1.0, 1.0, 1.0)
    saturation: float = 1.0
    contrast: float = 1.0
    brightness: float = 1.0
    gamma: float = 1.0
    window_light: float = 0.0
    noise: float = 2.0
    blur: float = 0.0
    shadow: tuple = (0.0, 0.0, 0.0)

    def fingerprint(self) -> dict:
        return asdict(self)

    @property
    def foliage_palette(self) -> np.ndarray:
        return np.asarray(self.foliage, np.float32)


SPRING = Look(
    sky_top=(0.40, 0.60, 0.88), sky_horizon=(0.78, 0.86, 0.95), clouds=8,
    sun=(0.95, 0.80, 0.88), grass=(0.40, 0.65, 0.25),
    foliage=((0.55, 0.78, 0.30), (0.45, 0.70, 0.25), (0.62, 0.80, 0.38), (0.50, 0.72, 0.32)),
    foliage_fill=0.75, blossom=0.3, conifer=(0.15, 0.32, 0.15), tint=(1.0, 1.0, 1.02), shadow=(0.3, 0.8, 0.5),
)
SUMMER = Look(
    sky_top=(0.20, 0.45, 0.85), sky_horizon=(0.65, 0.80, 0.95), clouds=3,
    sun=(1.15, 0.65, 0.9), ambient=0.45, grass=(0.50, 0.58, 0.22), road=(0.36, 0.35, 0.35),
    foliage=((0.12, 0.35, 0.10), (0.18, 0.42, 0.12), (0.10, 0.30, 0.12), (0.22, 0.40, 0.10)),
    foliage_fill=1.1, conifer=(0.08, 0.22, 0.10), tint=(1.06, 1.02, 0.94), saturation=1.15, contrast=1.15,
    brightness=1.05, shadow=(0.5, 0.5, -0.4),
)
FALL = Look(
    sky_top=(0.50, 0.58, 0.72), sky_horizon=(0.85, 0.80, 0.72), clouds=10, cloud=(0.85, 0.84, 0.82),
    sun=(0.70, 1.05, 0.85), ambient=0.5, grass=(0.48, 0.45, 0.22), verge=(0.55, 0.50, 0.42),
    foliage=((0.85, 0.45, 0.10), (0.75, 0.25, 0.08), (0.90, 0.70, 0.15), (0.60, 0.35, 0.12), (0.55, 0.50, 0.15)),
    foliage_fill=0.9, conifer=(0.12, 0.24, 0.12), tint=(1.10, 0.98, 0.85),
    saturation=1.05, brightness=0.9, window_light=0.2, shadow=(0.45, -1.6, 0.9),
)
WINTER = Look(
    sky_top=(0.70, 0.73, 0.78), sky_horizon=(0.88, 0.89, 0.91), clouds=0,
    sun=(0.85, 0.85, 0.85), ambient=0.7, grass=(0.93, 0.94, 0.97), road=(0.55, 0.55, 0.58),
    verge=(0.90, 0.91, 0.94), marking_alpha=0.15, bare=True, conifer=(0.12, 0.20, 0.14),
    snow=1.0, snow_road=0.7, fog_m=300.0, fog=(0.86, 0.87, 0.90), snowfall=120,
    tint=(0.95, 0.98, 1.05), saturation=0.45, contrast=0.85, brightness=1.0, window_light=0.5, noise=3.0,
)

# Weather: late-summer scene (GTAV-like) under three weathers.
_WEATHER_BASE = replace(SUMMER, clouds=0, foliage_fill=1.0, shadow=(0.0, 0.0, 0.0))  # no sun
OVERCAST = replace(
    _WEATHER_BASE, sky_top=(0.62, 0.64, 0.68), sky_horizon=(0.80, 0.81, 0.83), clouds=14, cloud=(0.70, 0.71, 0.74),
    sun=(0.85, 0.85, 0.85), ambient=0.65, tint=(0.98, 1.0, 1.02), saturation=0.75, contrast=0.9,
    brightness=0.9, fog_m=300.0, fog=(0.78, 0.79, 0.81), window_light=0.2,
)
RAIN = replace(
    _WEATHER_BASE, sky_top=(0.38, 0.40, 0.44), sky_horizon=(0.55, 0.56, 0.58), clouds=16, cloud=(0.42, 0.43, 0.46),
    sun=(0.75, 0.75, 0.75), ambient=0.6, road=(0.22, 0.23, 0.25), wet=0.6, rain=160, fog_m=200.0,
    fog=(0.50, 0.52, 0.55), tint=(0.92, 0.97, 1.05), saturation=0.6, contrast=0.9, brightness=0.8,
    window_light=0.7, noise=3.0, blur=0.5,
)
FOG = replace(
    _WEATHER_BASE, sky_top=(0.80, 0.80, 0.80), sky_horizon=(0.82, 0.82, 0.82), clouds=0,
    sun=(0.8, 0.8, 0.8), ambient=0.7, fog_m=60.0, fog=(0.80, 0.80, 0.79), saturation=0.5, contrast=0.9,
    window_light=0.4, noise=3.0, blur=0.5,
)

SEASONS: dict[str, Look] = {"spring": SPRING, "summer": SUMMER, "fall": FALL, "winter": WINTER}
WEATHER: dict[str, Look] = {"overcast": OVERCAST, "rain": RAIN, "fog": FOG}

__all__ = ["Look", "SEASONS", "WEATHER"]
