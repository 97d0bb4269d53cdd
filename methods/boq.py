"""``boq``: Bag-of-Queries on a DINOv2 ViT-B/14 (default) or a ResNet-50 cropped after layer3.

BoQ (Ali-bey, Chaib-draa & Giguère, *BoQ: A Place is Worth a Bag of Learnable Queries*, CVPR 2024;
github.com/amaralibey/Bag-of-Queries, MIT), trained on GSV-Cities. The network is the authors'
``hubconf.VPRModel(backbone, aggregator)`` as ``get_trained_boq`` builds it and loads strictly
(repository commit 1a4965e):

- ``backbone``: ``backbone="dinov2"``: ``backbone.dino`` = the DINOv2 ViT-B/14, all 12 blocks, patch
  tokens *without* the final norm (``backbone.dino.norm`` is in the file but unused, as in the authors'
  forward); ``backbone="resnet50"``: ``backbone.net`` = Sequential(conv1, bn1, ReLU, max-pool, layer1,
  layer2, layer3) of torchvision's ResNet-50 (1024 channels, stride 16);
- ``aggregator``: ``proj_c`` 3×3 Conv(C, P) (P = 384 for DINOv2, 512 for ResNet-50), ``norm_input``
  LayerNorm(P) over the flattened positions, then two ``boqs.{i}`` blocks, each a
  ``TransformerEncoderLayer(P, P/64 heads, 4P, post-norm, ReLU)`` over the positions and 64 learned
  ``queries`` that go through self-attention + LayerNorm (``self_attn``, ``norm_q``) and then
  cross-attend to the positions (``cross_attn``, ``norm_out``); the 2·64 outputs are mixed by ``fc``
  (Linear(128, 32)) per channel: P·32 values, L2-normalised — **12288** (DINOv2) or **16384** (ResNet-50).

The transformer parts are torch's own ``nn.TransformerEncoderLayer`` and ``nn.MultiheadAttention``, as in
the authors' code, so their keys (``in_proj_weight``, ``out_proj``, ``linear1``, ``norm1`` …) are torch's.

Weights: ``dinov2_12288.pth`` / ``resnet50_16384.pth`` from the authors' v1.0 release, downloaded into
``torch.hub.get_dir()/checkpoints/`` when online. Input: RGB, ImageNet mean/std; 322×322 for DINOv2
and 384×384 for ResNet-50 (the authors' README; they trained at 320×320); any size with sides
≥ 32 px (ResNet-50) or multiples of 14 (DINOv2) works.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'boq': {"summary": 'BoQ (CVPR 2024): DINOv2 ViT-B/14 (or ResNet-50) + Bag-of-Queries aggregation, 12288-D, GSV-Cities; L2 distance.', "learned": False, "weights": 'checkpoints/dinov2_12288.pth'},
}

from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn
from torchvision.models import resnet50

from vprbench.errors import ConfigError
from vprbench.plugins.method_registry import register_method
from vprbench.params import batch, side

from .dinov2_backbone import DinoVisionTransformer, check_patch_multiple, patch_grid
from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, hub_dir, l2_normalize

RELEASE = "https://github.com/amaralibey/Bag-of-Queries/releases/download/v1.0"
NUM_QUERIES, NUM_LAYERS, ROW_DIM = 64, 2, 32
#: backbone → (backbone channels, projected channels P, descriptor dim, authors' input size (w, h)).
PUBLISHED = {"dinov2": (768, 384, 12288, (322, 322)), "resnet50": (1024, 512, 16384, (384, 384))}


class BoQBlock(nn.Module):
    """One BoQ block: ``(B, n, P) → (refined positions (B, n, P), query outputs (B, Q, P))``."""

    def __init__(self, dim: int, num_queries: int = NUM_QUERIES) -> None:
        super().__init__()
        heads = dim // 64
        self.encoder = nn.TransformerEncoderLayer(d_model=dim, nhead=heads, dim_feedforward=4 * dim,
                                                  dropout=0.0, batch_first=True)
        self.queries = nn.Parameter(torch.zeros(1, num_queries, dim))
        self.self_attn = nn.MultiheadAttention(dim, num_heads=heads, batch_first=True)
        self.norm_q = nn.LayerNorm(dim)
        self.cross_attn = nn.MultiheadAttention(dim, num_heads=heads, batch_first=True)
        self.norm_out = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.encoder(x)
        q = self.queries.expand(x.shape[0], -1, -1)
        q = self.norm_q(q + self.self_attn(q, q, q, need_weights=False)[0])
        return x, self.norm_out(self.cross_attn(q, x, x, need_weights=False)[0])


class BoQAggregator(nn.Module):
    """``(B, C, h, w) → (B, P · row_dim)``, L2-normalised."""

    def __init__(self, in_channels: int, proj_channels: int, num_queries: int = NUM_QUERIES,
                 num_layers: int = NUM_LAYERS, row_dim: int = ROW_DIM) -> None:
        super().__init__()
        self.proj_c = nn.Conv2d(in_channels, proj_channels, kernel_size=3, padding=1)
        self.norm_input = nn.LayerNorm(proj_channels)
        self.boqs = nn.ModuleList(BoQBlock(proj_channels, num_queries) for _ in range(num_layers))
        self.fc = nn.Linear(num_layers * num_queries, row_dim)

    def forward(self, fmap: torch.Tensor) -> torch.Tensor:
        x = self.norm_input(self.proj_c(fmap).flatten(2).transpose(1, 2))  # (B, n, P)
        outs = []
        for block in self.boqs:
            x, out = block(x)
            outs.append(out)
        out = self.fc(torch.cat(outs, dim=1).transpose(1, 2))                # (B, P, row_dim)
        return l2_normalize(out.flatten(1), -1)


class DinoPatchMap(nn.Module):
    """``backbone.dino``; ``(B, 3, H, W) → (B, 768, H/14, W/14)`` from the last block, before the final norm."""

    def __init__(self) -> None:
        super().__init__()
        self.dino = DinoVisionTransformer("vitb14")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return patch_grid(self.dino.forward_tokens(x, norm=False), x.shape[2], x.shape[3])


class ResNet50ToLayer3(nn.Module):
    """``backbone.net`` = torchvision ResNet-50's stem and layer1…layer3 as one Sequential (indices 0…6)."""

    def __init__(self) -> None:
        super().__init__()
        r = resnet50(weights=None)
        self.net = nn.Sequential(r.conv1, r.bn1, r.relu, r.maxpool, r.layer1, r.layer2, r.layer3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class BoQNet(nn.Module):
    def __init__(self, backbone: str) -> None:
        super().__init__()
        channels, proj, _, _ = PUBLISHED[backbone]
        self.backbone = DinoPatchMap() if backbone == "dinov2" else ResNet50ToLayer3()
        self.aggregator = BoQAggregator(channels, proj)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregator(self.backbone(x))


@dataclass
class BoQConfig:
    """Parameters of :class:`BoQ`.

    Attributes:
        backbone: ``dinov2`` (default; 12288-D) or ``resnet50`` (16384-D).
        weights_file: explicit path of ``dinov2_12288.pth`` / ``resnet50_16384.pth``; empty uses
            ``torch.hub.get_dir()/checkpoints/``.
        width, height: input size in pixels; unset: the authors' size for the backbone (322×322 DINOv2,
            384×384 ResNet-50). For DINOv2 both must be multiples of 14.
        batch_size: frames per forward pass (memory only).
    """

    backbone: Literal["dinov2", "resnet50"] = "dinov2"
    weights_file: str = ""
    width: int | None = side(None)
    height: int | None = side(None)
    batch_size: int = batch(16)


@register_method("boq")
class BoQ(PretrainedVPRMethod):
    """BoQ (CVPR 2024): DINOv2 ViT-B/14 (or ResNet-50) + Bag-of-Queries aggregation, 12288-D, GSV-Cities; L2 distance."""

    config_class = BoQConfig

    @property
    def input_size(self) -> tuple[int, int]:
        c = self.config
        default = PUBLISHED.get(c.backbone, PUBLISHED["dinov2"])[3]
        return (c.width or default[0], c.height or default[1])

    def check_variant(self) -> None:
        if self.config.backbone not in PUBLISHED:
            raise ConfigError(f"boq.backbone: {self.config.backbone!r} has no published BoQ weights; "
                              f"use one of {', '.join(PUBLISHED)}")
        if self.config.backbone == "dinov2":
            check_patch_multiple(self.name, *self.input_size)

    @property
    def label(self) -> str:
        return self.name if self.config.backbone == "dinov2" else f"{self.name} ({self.config.backbone})"

    def weights_source(self) -> WeightsSource:
        b = self.config.backbone
        file_name = f"{b}_{PUBLISHED[b][2]}.pth"
        variant = "BoQ DINOv2 ViT-B/14" if b == "dinov2" else "BoQ ResNet-50"
        return WeightsSource(variant=variant, file_name=file_name, url=f"{RELEASE}/{file_name}",
                             cache_path=hub_dir() / "checkpoints" / file_name)

    def build_model(self) -> nn.Module:
        return BoQNet(self.config.backbone)
