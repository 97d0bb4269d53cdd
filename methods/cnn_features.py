"""Shared machinery of the pretrained-CNN feature methods (``vgg16``, ``effnet-lite0``).

A :class:`CNNFeatureMethod` owns a convolutional trunk that maps a normalised ``(B, 3, H, W)``
batch to a feature map ``(B, C, h, w)``; the descriptor is that map pooled by
:func:`pool_features` and flattened. The trunk is built lazily on first use (:meth:`prepare`),
so that a method whose weights are missing can be listed and fails only when it is needed, with a
:class:`~vprbench.errors.MethodUnavailable` naming the missing file.

Weights of torchvision models are resolved by :func:`load_torchvision_weights`: an explicit file,
else the torch hub cache, else a download through torchvision's own weights mechanism — but only
after a short reachability probe (:func:`.weight_files.url_reachable`), so an offline machine fails in seconds
instead of hanging in ``urlopen``.
"""
from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method import Method
from vprbench.plugins.tensors import batched_inference, frames_to_tensor, resolve_device

from . import weight_files

#: How a ``(B, C, h, w)`` feature map becomes a descriptor: ``"none"`` flattens it (``C·h·w``
#: values, keeps the spatial layout), ``"avg"``/``"max"``/``"gem"`` pool globally over ``h, w``
#: (``C`` values; ``"max"`` is the MAC descriptor of Tolias et al. 2016, ``"gem"`` the generalised
#: mean of Radenović et al. 2018 with the fixed exponent :data:`GEM_P`).
POOLINGS = ("none", "avg", "max", "gem")

#: Exponent of the untrained GeM pooling (Radenović et al. 2018 initialise the learned ``p`` at 3).
GEM_P = 3.0

#: ImageNet mean and std of RGB in [0, 1] (the torchvision convention).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

def pool_features(fmap: torch.Tensor, pooling: str) -> torch.Tensor:
    """Pool a ``(B, C, h, w)`` feature map into ``(B, D)``: ``D = C·h·w`` (``"none"``) or ``C``."""
    if pooling == "avg":
        return fmap.mean(dim=(2, 3))
    if pooling == "max":
        return fmap.amax(dim=(2, 3))
    if pooling == "gem":  # features are clamped at a small positive value, as GeM does (ReLU maps)
        return fmap.clamp(min=1e-6).pow(GEM_P).mean(dim=(2, 3)).pow(1.0 / GEM_P)
    return fmap.reshape(fmap.shape[0], -1)  # logical NCHW order, whatever the memory format


def load_torchvision_weights(weights: Any, weights_file: str, owner: str) -> dict[str, torch.Tensor]:
    """Resolve a torchvision ``WeightsEnum`` member to a state dict, without hanging offline.

    Order: ``weights_file`` if given (must exist); else the torch hub cache
    (:func:`.weight_files.hub_checkpoint_path`); else ``weights.get_state_dict`` downloads into that cache, tried
    only when :func:`.weight_files.url_reachable` says the URL answers.

    Raises:
        MethodUnavailable: the file is missing and cannot be downloaded; the one-line message names
            the file, where to put it and the URL it comes from.
    """
    url = weights.url
    cached = weight_files.hub_checkpoint_path(url)
    file_name = cached.name
    if weights_file:
        path = Path(weights_file).expanduser()
        if not path.is_file():
            raise MethodUnavailable(
                f"{owner}: weights_file {path} does not exist; put {file_name} (from {url}) there, "
                f"or leave weights_file empty to use the torch hub cache {cached}"
            )
        return _torch_load(path, owner)
    if cached.is_file():
        return _torch_load(cached, owner)
    if not weight_files.url_reachable(url):
        raise MethodUnavailable(
            f"{owner}: ImageNet weights file {cached} is missing and {url} cannot be reached (offline?); "
            f"download it to that path (the torch hub cache; TORCH_HOME moves it), or pass --set {owner}.weights_file=PATH"
        )
    try:
        return weights.get_state_dict(progress=False, check_hash=True)
    except Exception as exc:  # noqa: BLE001 - network or hash failure: unavailable, in one line
        raise MethodUnavailable(
            f"{owner}: downloading {url} to {cached} failed ({type(exc).__name__}: {exc}); "
            f"download it by hand to {cached}, or pass --set {owner}.weights_file=PATH"
        ) from None


def _torch_load(path: Path, owner: str) -> dict[str, torch.Tensor]:
    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception as exc:  # noqa: BLE001
        raise MethodUnavailable(
            f"{owner}: cannot read weights file {path} ({type(exc).__name__}: {exc}); "
            "delete it and download it again"
        ) from None


class CNNFeatureMethod(Method):
    """Base of methods that describe frames by a pretrained CNN's (pooled) feature map.

    Subclasses set ``config_class`` (a dataclass with ``width``, ``height``, ``pooling`` and
    ``batch_size`` fields), ``mean``/``std`` (input normalisation in [0, 1] units) and implement
    :meth:`build_trunk`. Descriptors are float32, computed in ``eval()`` mode without gradients,
    in batches of ``config.batch_size``, with ``channels_last`` tensors (faster CPU convolutions).

    Metric: cosine. The trunks end in ReLU-like activations whose overall magnitude follows image
    contrast and exposure; cosine compares the pattern of activations and ignores that scale, as
    is usual for CNN place descriptors (Sünderhauf et al. 2015).
    """

    metric = "cosine"
    color = "rgb"
    mean: ClassVar[tuple[float, ...]] = IMAGENET_MEAN
    std: ClassVar[tuple[float, ...]] = IMAGENET_STD
    #: Smallest input side (px) the trunk accepts.
    min_side: ClassVar[int] = 32

    def __init__(self, config: Any = None, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        owner = self.name or type(self).__name__
        if c.pooling not in POOLINGS:
            raise ConfigError(f"{owner}.pooling: {c.pooling!r} is not one of {', '.join(POOLINGS)}")
        if min(c.width, c.height) < self.min_side:
            raise ConfigError(
                f"{owner}: input {c.width}×{c.height} is too small; width and height must be ≥ {self.min_side} px"
            )
        if c.batch_size < 1:
            raise ConfigError(f"{owner}.batch_size must be ≥ 1, got {c.batch_size}")
        self._trunk: nn.Module | None = None

    # --------------------------------------------------------------------------------- subclass
    def build_trunk(self) -> nn.Module:
        """Return the feature trunk ``(B, 3, H, W) → (B, C, h, w)`` with its weights loaded.

        Raises:
            MethodUnavailable: the weights cannot be found here.
        """
        raise NotImplementedError

    # ---------------------------------------------------------------------------------- contract
    @property
    def input_size(self) -> tuple[int, int]:
        return (self.config.width, self.config.height)

    def prepare(self) -> nn.Module:
        """Build the trunk once (eval mode, no gradients, channels_last, on ``device``) and return it.

        Raises:
            MethodUnavailable: the weights are missing (see :meth:`build_trunk`).
        """
        if self._trunk is None:
            trunk = self.build_trunk().eval()
            for p in trunk.parameters():
                p.requires_grad_(False)
            self._trunk = trunk.to(resolve_device(self.device), memory_format=torch.channels_last)
        return self._trunk

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """Describe ``(N, H, W, 3)`` uint8 RGB frames at :attr:`input_size`.

        Returns:
            ``(N, D)`` float32; ``D`` depends on the layer and ``pooling`` (see the subclass).
        """
        w, h = self.input_size
        if frames.ndim != 4 or frames.shape[1:] != (h, w, 3) or frames.dtype != np.uint8:
            raise MethodError(
                f"{self.name}: describe() expects (N, {h}, {w}, 3) uint8 RGB frames, got {frames.shape} {frames.dtype}; "
                f"resize frames to the method's input_size {w}×{h}"
            )
        trunk = self.prepare()
        pooling = self.config.pooling
        to_tensor = partial(
            frames_to_tensor, device=resolve_device(self.device), mean=self.mean, std=self.std, channels_last=True
        )
        return batched_inference(
            lambda x: pool_features(trunk(x), pooling),
            frames,
            batch_size=self.config.batch_size,
            to_tensor=to_tensor,
            desc=f"{self.name} describe",
        )
