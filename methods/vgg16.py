"""``vgg16``: convolutional features of torchvision's ImageNet VGG16 (Simonyan & Zisserman 2015).

The MDFL paper's VGG16 baseline is "convolution layer feature from VGG network trained on
ImageNet". The descriptor is the activation of one layer of ``torchvision.models.vgg16``'s
``features`` trunk, optionally pooled (``pooling``: ``none`` flattens, ``avg``/``max`` pool
globally), compared with cosine distance.

Layers (``layer``; sizes for the default 224×224 input; the trunk is cut right after the layer):

=========  ================================  =====================
name       what                              map, flattened size
=========  ================================  =====================
conv3_3    3rd conv of block 3, after ReLU   256×56×56, 802816
pool3      max-pool after block 3            256×28×28, 200704
conv4_3    3rd conv of block 4, after ReLU   512×28×28, 401408
pool4      max-pool after block 4            512×14×14, 100352
conv5_3    3rd conv of block 5, after ReLU   512×14×14, 100352
pool5      max-pool after block 5 (default)  512×7×7,   25088
=========  ================================  =====================

Why ``pool5`` by default: it is the output of the whole convolutional trunk, the "VGG16 conv
feature" of the NetVLAD-era baselines (conv5_3 through its max-pool); its 2×2 max-pooling adds
some tolerance to small shifts, it keeps a coarse 7×7 spatial layout (which sequence matching on
forward-facing routes benefits from), and at 25088 floats (98 KiB) per frame it is 4× smaller
than conv5_3, which matters for long routes. Sünderhauf et al. (2015) found mid-level layers
(conv3/conv4) more robust to appearance change and late layers to viewpoint change, so
``conv4_3`` and ``conv5_3`` are offered for that trade-off.

Weights (``weights``): ``"imagenet"`` uses ``torchvision.models.VGG16_Weights.IMAGENET1K_V1``
from ``weights_file`` if given, else the torch hub cache
(``torch.hub.get_dir()/checkpoints/vgg16-397923af.pth``), else torchvision's download — tried
only when the URL answers within a few seconds, otherwise :class:`MethodUnavailable` is raised
when the model is first needed. ``"random"`` (for tests and ablations) initialises the trunk as
torchvision does (Kaiming normal, zero bias) from a fixed seed; such a method is labelled
``"vgg16 (random weights)"`` and has its own fingerprint.

Input: RGB at ``width``×``height`` (default 224×224), scaled to [0, 1] and normalised with the
ImageNet mean and std, as the weights were trained.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'vgg16': {"summary": 'ImageNet VGG16 conv features (default pool5, flattened), cosine distance.', "learned": False, "weights": 'checkpoints/vgg16-397923af.pth'},
}

import hashlib
from dataclasses import dataclass

import torch
from torch import nn
from torchvision.models import VGG16_Weights
from torchvision.models.vgg import cfgs, make_layers

from vprbench.errors import ConfigError, MethodError
from vprbench.plugins.method_registry import register_method
from vprbench.params import batch, side

from .cnn_features import CNNFeatureMethod, load_torchvision_weights
from .weight_files import hub_checkpoint_path

#: Friendly layer name → number of modules of ``vgg16().features`` kept (the cut is after it).
LAYERS = {"conv3_3": 16, "pool3": 17, "conv4_3": 23, "pool4": 24, "conv5_3": 30, "pool5": 31}
WEIGHTS = ("imagenet", "random")


@dataclass
class VGG16Config:
    """Parameters of :class:`VGG16`.

    Attributes:
        layer: one of :data:`LAYERS` (default ``pool5``; see the module docstring for why).
        pooling: ``none`` (flatten the map), ``avg`` or ``max`` (global pooling → 256/512-D).
        weights: ``imagenet`` or ``random`` (seeded Kaiming init; for tests only).
        weights_file: explicit path of ``vgg16-397923af.pth``; empty uses the torch hub cache.
        width, height: input size in pixels.
        batch_size: frames per forward pass (memory only; ~100 MB per frame at 224×224 during the pass).
    """

    layer: str = "pool5"
    pooling: str = "none"
    weights: str = "imagenet"
    weights_file: str = ""
    width: int = side(224)
    height: int = side(224)
    batch_size: int = batch(16)


@register_method("vgg16")
class VGG16(CNNFeatureMethod):
    """ImageNet VGG16 conv features (default pool5, flattened), cosine distance."""

    config_class = VGG16Config

    def __init__(self, config=None, **kwargs) -> None:
        super().__init__(config, **kwargs)
        c = self.config
        if c.layer not in LAYERS:
            raise ConfigError(f"vgg16.layer: {c.layer!r} is not one of {', '.join(LAYERS)}")
        if c.weights not in WEIGHTS:
            raise ConfigError(f"vgg16.weights: {c.weights!r} is not one of {', '.join(WEIGHTS)}")
        if c.weights == "random" and c.weights_file:
            raise ConfigError("vgg16: weights_file is given but weights='random'; drop one of the two")

    @classmethod
    def availability(cls) -> str | None:
        """``None`` when the ImageNet weights are in the torch hub cache, else why not (no network used).

        A configured ``weights_file`` or ``weights="random"`` is not known here; the check at first
        use (:meth:`prepare`) is the authoritative one.
        """
        cached = hub_checkpoint_path(VGG16_Weights.IMAGENET1K_V1.url)
        if cached.is_file():
            return None
        return (
            f"ImageNet weights {cached} not found: downloaded on first use when online; offline, put the file "
            "there or pass --set vgg16.weights_file=PATH"
        )

    @property
    def random_weights(self) -> bool:
        return self.config.weights == "random"

    @property
    def label(self) -> str:
        return f"{self.name} (random weights)" if self.random_weights else self.name

    def fingerprint(self, **kwargs) -> str:
        # Random weights depend on the seed although nothing is learned: make the seed part of it.
        base = super().fingerprint(**kwargs)
        if not self.random_weights:
            return base
        return hashlib.sha256(f"{base}/random-seed={self.seed}".encode()).hexdigest()[:16]

    def build_trunk(self) -> nn.Module:
        n_keep = LAYERS[self.config.layer]
        if self.random_weights:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(self.seed)
                trunk = make_layers(cfgs["D"], batch_norm=False)[:n_keep]
                for m in trunk.modules():  # the same init as torchvision.models.VGG.__init__
                    if isinstance(m, nn.Conv2d):
                        nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                        nn.init.zeros_(m.bias)
            return trunk
        state = load_torchvision_weights(VGG16_Weights.IMAGENET1K_V1, self.config.weights_file, "vgg16")
        trunk = make_layers(cfgs["D"], batch_norm=False)[:n_keep]
        wanted = trunk.state_dict().keys()
        features = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
        missing = [k for k in wanted if k not in features]
        if missing:
            raise MethodError(
                f"vgg16: the weights file has no {', '.join('features.' + k for k in missing[:3])}; "
                "it is not a torchvision VGG16 (no batch-norm) state dict — use vgg16-397923af.pth"
            )
        trunk.load_state_dict({k: features[k] for k in wanted})
        return trunk
