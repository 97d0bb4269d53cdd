"""An extension in one file: a descriptor method (``vprbench run --plugin examples/extending/my_method.py
--methods tiny-thumb``).

The descriptor: the grey frame shrunk to 16×8 pixels, minus its mean, compared with the L2
distance. ``@vprbench.register_method`` registers it; its parameters are the fields of its config
dataclass (``--set tiny-thumb.width=24``), typed and range-checked once, before any work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import vprbench
from vprbench.params import param


@dataclass
class TinyThumbConfig:
    """Attributes: ``width``/``height`` of the thumbnail (px)."""

    width: int = param(16, ge=2, doc="thumbnail width (px)")
    height: int = param(8, ge=2, doc="thumbnail height (px)")


@vprbench.register_method("tiny-thumb")
class TinyThumb(vprbench.Method):
    """Grey 16×8 thumbnail minus its mean, L2 distance."""

    metric = "l2"
    color = "gray"
    config_class = TinyThumbConfig

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.config.width, self.config.height)

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """``(N, H, W[, 1])`` uint8 frames → ``(N, H·W)`` float32 descriptors."""
        flat = frames.reshape(len(frames), -1).astype(np.float32)
        return flat - flat.mean(axis=1, keepdims=True)
