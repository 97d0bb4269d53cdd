"""A single-file vprbench plugin: a spatial HSV colour-histogram descriptor.

Load it with ``vprbench run --plugin examples/my_method.py --methods hsv-hist ...`` (or
``vprbench list --plugin examples/my_method.py``). A file plugin registers its classes with
``@register_method("name")``; nothing else is needed.

The descriptor: the frame is split into a ``grid × grid`` layout of cells and each cell gets a
joint hue–saturation histogram (``h_bins × s_bins``, value/brightness ignored so that exposure
changes matter less), normalised to sum to 1. Cells are concatenated, so the descriptor keeps a
coarse spatial layout. Histograms are compared with the L1 distance (``metric = "l1"``), the
histogram-intersection distance for normalised histograms (Swain & Ballard 1991).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vprbench import ConfigError, Method, register_method


@dataclass
class HSVHistConfig:
    """Attributes: ``width``/``height`` input size (px); ``grid`` cells per side; bins of hue and saturation."""

    width: int = 128
    height: int = 64
    grid: int = 2
    h_bins: int = 8
    s_bins: int = 4


@register_method("hsv-hist")
class HSVHist(Method):
    """Per-cell hue–saturation histograms (grid² · h_bins · s_bins values), L1 distance."""

    metric = "l1"
    color = "rgb"
    config_class = HSVHistConfig

    def __init__(self, config=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        if c.grid < 1 or c.width % c.grid or c.height % c.grid:
            raise ConfigError(f"hsv-hist: width {c.width} and height {c.height} must be multiples of grid {c.grid} ≥ 1")
        if c.h_bins < 1 or c.s_bins < 1:
            raise ConfigError("hsv-hist: h_bins and s_bins must be ≥ 1")

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.config.width, self.config.height)

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """``(N, H, W, 3)`` uint8 RGB → ``(N, grid² · h_bins · s_bins)`` float32, each cell summing to 1."""
        c = self.config
        ch, cw = c.height // c.grid, c.width // c.grid
        out = np.empty((len(frames), c.grid * c.grid, c.h_bins * c.s_bins), np.float32)
        for i, frame in enumerate(frames):
            hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV)  # OpenCV's 8-bit hue is 0..179
            for r in range(c.grid):
                for k in range(c.grid):
                    cell = hsv[r * ch : (r + 1) * ch, k * cw : (k + 1) * cw]
                    hist = cv2.calcHist([cell], [0, 1], None, [c.h_bins, c.s_bins], [0, 180, 0, 256]).ravel()
                    out[i, r * c.grid + k] = hist / hist.sum()
        return out.reshape(len(frames), -1)
