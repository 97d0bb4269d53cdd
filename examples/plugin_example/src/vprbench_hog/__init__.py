"""``hog``: Histogram of Oriented Gradients (Dalal & Triggs 2005) as a whole-image place descriptor.

A third-party vprbench plugin: this package declares the entry point
``hog = "vprbench_hog:HOG"`` in the ``vprbench.methods`` group (see ``pyproject.toml``), so after
``pip install`` vprbench finds it without any import or ``--plugin`` flag. The class is *not*
decorated with ``@register_method``: the registry loads it from the entry point and names it
after the entry point.

The whole grayscale frame (``width × height``, default 160×96) is one HOG window: centred
``[-1, 0, 1]`` gradients; per ``cell × cell`` pixel cell a histogram of ``nbins`` unsigned
orientations (0–180°), each pixel voting with its gradient magnitude, split linearly between the
two nearest bins; 2×2-cell blocks moved by one cell, each L2-Hys normalised (L2, clip at 0.2,
L2 again). With the defaults that is 9×5 blocks × 36 = 1620 values. HOG is the hand-crafted
whole-image baseline of VPR-Bench (Zaffar et al. 2021); block normalisation gives it some
robustness to illumination change. Distance: cosine.

Written in NumPy (vectorised over frames) because OpenCV 5 no longer ships ``cv2.HOGDescriptor``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vprbench import ConfigError, Method

__all__ = ["HOG", "HOGConfig", "hog_descriptors"]


@dataclass
class HOGConfig:
    """Attributes: ``width``/``height`` of the frame = HOG window (px); ``cell`` side (px); ``nbins`` orientations."""

    width: int = 160
    height: int = 96
    cell: int = 16
    nbins: int = 9


def hog_descriptors(images: np.ndarray, cell: int, nbins: int) -> np.ndarray:
    """HOG of ``(N, H, W)`` grayscale images (any real dtype; ``H``, ``W`` multiples of ``cell``).

    Returns:
        ``(N, (H/cell - 1) · (W/cell - 1) · 4 · nbins)`` float32, every 4·nbins block L2-Hys normalised.
    """
    g = images.astype(np.float32) / 255.0
    n, h, w = g.shape
    gx = np.zeros_like(g)
    gy = np.zeros_like(g)
    gx[:, :, 1:-1] = g[:, :, 2:] - g[:, :, :-2]
    gy[:, 1:-1, :] = g[:, 2:, :] - g[:, :-2, :]
    mag = np.hypot(gx, gy)
    # Unsigned orientation in bin units; bin b covers [b, b+1) · 180°/nbins, centred at b + 0.5.
    pos = (np.arctan2(gy, gx) % np.pi) / (np.pi / nbins) - 0.5
    lo = np.floor(pos)
    w_hi = (pos - lo).astype(np.float32)
    lo = lo.astype(np.int64) % nbins
    votes = np.zeros((n, h, w, nbins), np.float32)
    np.put_along_axis(votes, lo[..., None], (mag * (1 - w_hi))[..., None], axis=-1)
    hi_votes = np.zeros_like(votes)
    np.put_along_axis(hi_votes, ((lo + 1) % nbins)[..., None], (mag * w_hi)[..., None], axis=-1)
    votes += hi_votes
    ny, nx = h // cell, w // cell
    cells = votes.reshape(n, ny, cell, nx, cell, nbins).sum(axis=(2, 4))  # (N, ny, nx, nbins)
    blocks = np.concatenate(
        [cells[:, :-1, :-1], cells[:, :-1, 1:], cells[:, 1:, :-1], cells[:, 1:, 1:]], axis=-1
    )  # (N, ny-1, nx-1, 4·nbins)
    eps = 1e-6
    blocks = blocks / np.sqrt((blocks**2).sum(-1, keepdims=True) + eps**2)
    blocks = np.minimum(blocks, 0.2)
    blocks = blocks / np.sqrt((blocks**2).sum(-1, keepdims=True) + eps**2)
    return blocks.reshape(n, -1).astype(np.float32)


class HOG(Method):
    """One HOG window over the whole grayscale frame; cosine distance."""

    name = "hog"  # the registry sets it to the entry point's name
    metric = "cosine"
    color = "gray"
    config_class = HOGConfig
    #: Frames per vectorised chunk (bounds memory: ~H·W·nbins·8 bytes per frame).
    chunk = 256

    def __init__(self, config=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        if c.cell < 2 or c.width % c.cell or c.height % c.cell or min(c.width, c.height) < 2 * c.cell:
            raise ConfigError(
                f"hog: width {c.width} and height {c.height} must be multiples of cell {c.cell} and at least 2 cells"
            )
        if c.nbins < 2:
            raise ConfigError(f"hog.nbins must be ≥ 2, got {c.nbins}")

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.config.width, self.config.height)

    @property
    def descriptor_size(self) -> int:
        """Values per frame: blocks × 4 cells × ``nbins``."""
        c = self.config
        return (c.height // c.cell - 1) * (c.width // c.cell - 1) * 4 * c.nbins

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """``(N, H, W, 1)`` uint8 grayscale → ``(N, descriptor_size)`` float32."""
        c = self.config
        gray = frames[..., 0]
        parts = [hog_descriptors(gray[i : i + self.chunk], c.cell, c.nbins) for i in range(0, len(gray), self.chunk)]
        return np.concatenate(parts) if parts else np.zeros((0, self.descriptor_size), np.float32)
