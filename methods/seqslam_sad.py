"""``seqslam-sad``: SeqSLAM's own image feature (Milford & Wyeth 2012).

Frames are converted to grayscale and resized to 64×32 (width × height); every 8×8 patch is
normalised to zero mean and unit variance (OpenSeqSLAM's ``patchNormalize``, kept in float rather
than re-quantised to uint8), and the flattened image is the descriptor. Distances are the mean
absolute difference (``metric = "l1"``), i.e. SeqSLAM's sum of absolute differences divided by the
number of pixels. Patches with no spread (e.g. black tunnel frames) become all zeros.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'seqslam-sad': {"summary": 'Grayscale 64×32, 8-px patch normalisation, mean absolute difference.', "learned": False, "weights": None},
}

from dataclasses import dataclass

import numpy as np

from vprbench.errors import ConfigError
from vprbench.params import MAX_SIDE, param
from vprbench.plugins.method import Method
from vprbench.plugins.method_registry import register_method
from vprbench.scoring.patch_norm import patch_normalize


@dataclass
class SeqSLAMSADConfig:
    """Attributes: ``width``/``height`` of the downsampled image (px); ``patch``: normalisation patch side (px)."""

    width: int = param(64, ge=1, le=MAX_SIDE, doc="downsampled width (px), a multiple of patch")
    height: int = param(32, ge=1, le=MAX_SIDE, doc="downsampled height (px), a multiple of patch")
    patch: int = param(8, ge=1, le=MAX_SIDE, doc="side of the normalisation patches (px)")


@register_method("seqslam-sad")
class SeqSLAMSAD(Method):
    """Grayscale 64×32, 8-px patch normalisation, mean absolute difference."""

    metric = "l1"
    device_dependent = False  # NumPy only: the same bytes on any device
    color = "gray"
    config_class = SeqSLAMSADConfig

    def __init__(self, config=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        if c.width % c.patch or c.height % c.patch:
            raise ConfigError(f"seqslam-sad: width {c.width} and height {c.height} must be multiples of patch {c.patch}; "
                              "e.g. --set seqslam-sad.width=64 --set seqslam-sad.height=32 --set seqslam-sad.patch=8")

    @property
    def input_size(self) -> tuple[int, int]:
        return (self.config.width, self.config.height)

    def describe(self, frames: np.ndarray) -> np.ndarray:
        gray = frames[..., 0] if frames.ndim == 4 else frames
        return patch_normalize(gray, self.config.patch).reshape(len(frames), -1)
