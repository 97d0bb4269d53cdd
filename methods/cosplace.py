"""``cosplace`` and ``eigenplaces``: a torchvision backbone + GeM + FC, trained on SF-XL.

CosPlace (Berton, Masone & Caputo, *Rethinking Visual Geo-localization for Large-Scale
Applications*, CVPR 2022) and EigenPlaces (Berton, Trivigno, Caputo & Masone, *EigenPlaces:
Training Viewpoint Robust Models for Visual Place Recognition*, ICCV 2023) share one network,
``GeoLocalizationNet`` of github.com/gmberton/CosPlace and github.com/gmberton/EigenPlaces (both MIT):

- ``backbone``: a torchvision ResNet without its average pool and FC (``children()[:-2]``:
  keys ``backbone.0`` = conv1, ``backbone.1`` = bn1, ``backbone.4…7`` = layer1…layer4), or VGG16's
  ``features`` without its last ReLU and max-pool (``backbone.0…28``);
- ``aggregation``: ``L2Norm → GeM → Flatten → Linear(C, D) → L2Norm`` (keys ``aggregation.1.p``,
  shape ``(1,)``, and ``aggregation.3.weight``/``.bias``; ``C`` = 512 for ResNet18 and VGG16, 2048
  for ResNet50/101/152). The first L2Norm normalises each location's C-vector before GeM.

Weights: the authors' torch.hub releases, ``{backbone}_{dim}_{method}.pth`` from
``https://github.com/gmberton/{CosPlace|EigenPlaces}/releases/download/v1.0/`` — the files
``torch.hub.load("gmberton/cosplace", "get_trained_model", …)`` fetches into
``torch.hub.get_dir()/checkpoints/``, where vprbench looks for them (see
:mod:`vprbench.methods.vpr_pretrained`). Published variants (:data:`PUBLISHED`): the default is
the hub default, ResNet50 with 2048-D descriptors.

Input: RGB, ImageNet mean/std (as the authors' test datasets), default 512×512 — the SF-XL
training and test resolution; any size ≥ 32 px works (GeM pools the whole map).
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'cosplace': {"summary": 'CosPlace (CVPR 2022): ResNet50 + GeM + FC, 2048-D, trained on SF-XL; L2 distance.', "learned": False, "weights": 'checkpoints/ResNet50_2048_cosplace.pth'},
    'eigenplaces': {"summary": 'EigenPlaces (ICCV 2023): ResNet50 + GeM + FC, 2048-D, trained on SF-XL; L2 distance.', "learned": False, "weights": 'checkpoints/ResNet50_2048_eigenplaces.pth'},
}

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn
from torchvision.models import resnet18, resnet50, resnet101, resnet152
from torchvision.models.vgg import cfgs, make_layers

from vprbench.errors import ConfigError
from vprbench.plugins.method_registry import register_method
from vprbench.params import MAX_DIM, batch, param, side

from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, hub_dir, l2_normalize

#: Published descriptor dimensions per backbone (the authors' ``hubconf.AVAILABLE_TRAINED_MODELS``).
PUBLISHED = {
    "cosplace": {
        "VGG16": (64, 128, 256, 512),
        "ResNet18": (32, 64, 128, 256, 512),
        "ResNet50": (32, 64, 128, 256, 512, 1024, 2048),
        "ResNet101": (32, 64, 128, 256, 512, 1024, 2048),
        "ResNet152": (32, 64, 128, 256, 512, 1024, 2048),
    },
    "eigenplaces": {
        "VGG16": (512,),
        "ResNet18": (256, 512),
        "ResNet50": (128, 256, 512, 1024, 2048),
        "ResNet101": (128, 256, 512, 1024, 2048),
    },
}
RELEASES = {"cosplace": "https://github.com/gmberton/CosPlace/releases/download/v1.0",
            "eigenplaces": "https://github.com/gmberton/EigenPlaces/releases/download/v1.0"}
#: Channels of the backbone's last feature map.
CHANNELS = {"VGG16": 512, "ResNet18": 512, "ResNet50": 2048, "ResNet101": 2048, "ResNet152": 2048}
RESNETS = {"ResNet18": resnet18, "ResNet50": resnet50, "ResNet101": resnet101, "ResNet152": resnet152}


class GeM(nn.Module):
    """Generalised-mean pooling (Radenović et al. 2018) with a learned exponent ``p`` (shape ``(1,)``):
    ``(mean over H, W of max(x, eps)^p)^(1/p)``, ``(B, C, H, W) → (B, C, 1, 1)``."""

    def __init__(self, p: float = 3.0, eps: float = 1e-6) -> None:
        super().__init__()
        self.p = nn.Parameter(torch.full((1,), p))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.clamp(min=self.eps).pow(self.p).mean(dim=(-2, -1), keepdim=True).pow(1.0 / self.p)


class L2Norm(nn.Module):
    """L2-normalise along ``dim`` (for ``(B, C, H, W)`` maps: each location's C-vector)."""

    def __init__(self, dim: int = 1) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return l2_normalize(x, self.dim)


class FlattenPooled(nn.Module):
    """``(B, C, 1, 1) → (B, C)``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.reshape(x.shape[0], x.shape[1])


def make_backbone(name: str) -> nn.Sequential:
    """The authors' cropped backbone, randomly initialised (the weights come from the file)."""
    if name == "VGG16":
        return nn.Sequential(*list(make_layers(cfgs["D"], batch_norm=False).children())[:-2])
    return nn.Sequential(*list(RESNETS[name](weights=None).children())[:-2])


class GeoLocalizationNet(nn.Module):
    """``backbone`` → ``aggregation`` (see the module docstring); ``(B, 3, H, W) → (B, dim)`` unit rows."""

    def __init__(self, backbone: str, dim: int) -> None:
        super().__init__()
        self.backbone = make_backbone(backbone)
        self.aggregation = nn.Sequential(L2Norm(), GeM(), FlattenPooled(), nn.Linear(CHANNELS[backbone], dim), L2Norm())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregation(self.backbone(x))


@dataclass
class GeoLocalizationConfig:
    """Parameters of :class:`CosPlace` and :class:`EigenPlaces`.

    Attributes:
        backbone: ``VGG16``, ``ResNet18``, ``ResNet50`` (default), ``ResNet101`` or ``ResNet152``
            (CosPlace only); see :data:`PUBLISHED`.
        descriptor_dim: output dimension (the authors' ``fc_output_dim``), one published for the backbone.
        weights_file: explicit path of ``{backbone}_{descriptor_dim}_{method}.pth``; empty uses the torch hub cache.
        width, height: input size in pixels (default 512×512).
        batch_size: frames per forward pass (memory only).
    """

    backbone: str = "ResNet50"
    descriptor_dim: int = param(2048, ge=1, le=MAX_DIM, doc="output dimension, one published for the backbone")
    weights_file: str = ""
    width: int = side(512)
    height: int = side(512)
    batch_size: int = batch(16)


class _GeoLocalizationMethod(PretrainedVPRMethod):
    config_class = GeoLocalizationConfig
    title = ""

    def check_variant(self) -> None:
        c, published = self.config, PUBLISHED[self.name]
        canonical = {b.lower(): b for b in published}
        if str(c.backbone).lower() not in canonical:
            raise ConfigError(f"{self.name}.backbone: {c.backbone!r} has no published {self.title} weights; "
                              f"use one of {', '.join(published)}")
        self.config = c = dataclasses.replace(c, backbone=canonical[str(c.backbone).lower()])
        if c.descriptor_dim not in published[c.backbone]:
            raise ConfigError(f"{self.name}.descriptor_dim: {c.descriptor_dim} is not published for {c.backbone}; "
                              f"use one of {', '.join(map(str, published[c.backbone]))}")

    @property
    def label(self) -> str:
        c = self.config
        default = type(self).config_class()
        if (c.backbone, c.descriptor_dim) == (default.backbone, default.descriptor_dim):
            return self.name
        return f"{self.name} ({c.backbone}/{c.descriptor_dim})"

    def weights_source(self) -> WeightsSource:
        c = self.config
        file_name = f"{c.backbone}_{c.descriptor_dim}_{self.name}.pth"
        return WeightsSource(variant=f"{self.title} {c.backbone}/{c.descriptor_dim}", file_name=file_name,
                             url=f"{RELEASES[self.name]}/{file_name}", cache_path=hub_dir() / "checkpoints" / file_name)

    def build_model(self) -> nn.Module:
        return GeoLocalizationNet(self.config.backbone, self.config.descriptor_dim)


@register_method("cosplace")
class CosPlace(_GeoLocalizationMethod):
    """CosPlace (CVPR 2022): ResNet50 + GeM + FC, 2048-D, trained on SF-XL; L2 distance."""

    title = "CosPlace"


@register_method("eigenplaces")
class EigenPlaces(_GeoLocalizationMethod):
    """EigenPlaces (ICCV 2023): ResNet50 + GeM + FC, 2048-D, trained on SF-XL; L2 distance."""

    title = "EigenPlaces"
