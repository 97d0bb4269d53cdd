"""``mixvpr``: ResNet-50 cropped after layer3 + the MixVPR feature-mixing aggregator.

MixVPR (Ali-bey, Chaib-draa & Giguère, *MixVPR: Feature Mixing for Visual Place Recognition*,
WACV 2023; github.com/amaralibey/MixVPR), trained on GSV-Cities. The network is the authors'
``VPRModel(backbone_arch="resnet50", layers_to_crop=[4], agg_arch="MixVPR", …)``:

- ``backbone.model``: torchvision ResNet-50 without layer4, average pool and FC (keys
  ``backbone.model.conv1``, ``.bn1``, ``.layer1…layer3``), giving a 1024×20×20 map at 320×320;
- ``aggregator``: the 400 spatial positions of each channel go through ``mix_depth = 4`` feature
  mixers (``aggregator.mix.{i}.mix.{0,1,3}``: LayerNorm(400), Linear(400, 400), ReLU,
  Linear(400, 400), with a residual), then ``channel_proj`` (Linear(1024, C)) and ``row_proj``
  (Linear(400, R)); the ``C × R`` result is flattened and L2-normalised.

Published variants (:data:`PUBLISHED`; the README's table and gmberton/VPR-methods-evaluation):
4096-D (C = 1024, R = 4; the default, the paper's main model), 512-D (256, 2) and 128-D (64, 2).
The files ``resnet50_MixVPR_{D}_channels({C})_rows({R}).ckpt`` are Google Drive downloads only,
so vprbench never downloads them: put the file into ``torch.hub.get_dir()/checkpoints/`` or pass
``--set mixvpr.weights_file=PATH``.

Input: fixed 320×320 RGB (the aggregator's layers are sized for a 20×20 map), ImageNet mean/std,
as the authors' ``demo.py`` and evaluation.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'mixvpr': {"summary": 'MixVPR (WACV 2023): ResNet-50 (to layer3) + feature mixing, 4096-D, GSV-Cities; L2 distance.', "learned": False, "weights": 'checkpoints/resnet50_MixVPR_4096_channels(1024)_rows(4).ckpt'},
}

from dataclasses import dataclass

import torch
from torch import nn
from torchvision.models import resnet50

from vprbench.errors import ConfigError
from vprbench.plugins.method_registry import register_method
from vprbench.params import MAX_DIM, batch, param

from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, hub_dir, l2_normalize

#: descriptor dim → (channel projection C, row projection R, Google Drive URL).
PUBLISHED = {
    4096: (1024, 4, "https://drive.google.com/file/d/1vuz3PvnR7vxnDDLQrdHJaOA04SQrtk5L/view"),
    512: (256, 2, "https://drive.google.com/file/d/1khiTUNzZhfV2UUupZoIsPIbsMRBYVDqj/view"),
    128: (64, 2, "https://drive.google.com/file/d/1DQnefjk1hVICOEYPwE4-CZAZOvi1NSJz/view"),
}
IN_CHANNELS, MAP_SIDE, MIX_DEPTH, MLP_RATIO = 1024, 20, 4, 1


class ResNet50UpToLayer3(nn.Module):
    """torchvision ResNet-50 through ``layer3`` under ``model`` (stride 16: 1024 × H/16 × W/16)."""

    def __init__(self) -> None:
        super().__init__()
        net = resnet50(weights=None)
        for unused in ("layer4", "avgpool", "fc"):  # no parameters of theirs in the published file
            setattr(net, unused, nn.Identity())
        self.model = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m = self.model
        x = m.maxpool(m.relu(m.bn1(m.conv1(x))))
        return m.layer3(m.layer2(m.layer1(x)))


class FeatureMixer(nn.Module):
    """``x + MLP(LayerNorm(x))`` over the last axis (the flattened spatial positions)."""

    def __init__(self, dim: int, mlp_ratio: float = MLP_RATIO) -> None:
        super().__init__()
        hidden = int(dim * mlp_ratio)
        self.mix = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.mix(x)


class MixVPRAggregator(nn.Module):
    """``(B, C_in, h, w) → (B, out_channels · out_rows)``, L2-normalised."""

    def __init__(self, out_channels: int, out_rows: int, in_channels: int = IN_CHANNELS,
                 side: int = MAP_SIDE, depth: int = MIX_DEPTH) -> None:
        super().__init__()
        hw = side * side
        self.mix = nn.Sequential(*[FeatureMixer(hw) for _ in range(depth)])
        self.channel_proj = nn.Linear(in_channels, out_channels)
        self.row_proj = nn.Linear(hw, out_rows)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.mix(x.reshape(x.shape[0], x.shape[1], -1))          # (B, C_in, hw)
        x = self.channel_proj(x.transpose(1, 2)).transpose(1, 2)     # (B, C, hw)
        x = self.row_proj(x)                                         # (B, C, R)
        return l2_normalize(x.reshape(x.shape[0], -1))


class MixVPRNet(nn.Module):
    def __init__(self, out_channels: int, out_rows: int) -> None:
        super().__init__()
        self.backbone = ResNet50UpToLayer3()
        self.aggregator = MixVPRAggregator(out_channels, out_rows)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregator(self.backbone(x))


@dataclass
class MixVPRConfig:
    """Parameters of :class:`MixVPR`.

    Attributes:
        descriptor_dim: 4096 (default), 512 or 128 (:data:`PUBLISHED`).
        weights_file: explicit path of ``resnet50_MixVPR_{D}_channels({C})_rows({R}).ckpt``; empty
            uses ``torch.hub.get_dir()/checkpoints/``.
        batch_size: frames per forward pass (memory only). The input is always 320×320.
    """

    descriptor_dim: int = param(4096, ge=1, le=MAX_DIM, doc="4096, 512 or 128")
    weights_file: str = ""
    batch_size: int = batch(16)


@register_method("mixvpr")
class MixVPR(PretrainedVPRMethod):
    """MixVPR (WACV 2023): ResNet-50 (to layer3) + feature mixing, 4096-D, GSV-Cities; L2 distance."""

    config_class = MixVPRConfig
    fixed_input = (320, 320)

    def check_variant(self) -> None:
        if self.config.descriptor_dim not in PUBLISHED:
            raise ConfigError(f"mixvpr.descriptor_dim: {self.config.descriptor_dim} is not published; "
                              f"use one of {', '.join(map(str, PUBLISHED))}")

    @property
    def label(self) -> str:
        d = self.config.descriptor_dim
        return self.name if d == MixVPRConfig.descriptor_dim else f"{self.name} ({d}-D)"

    def weights_source(self) -> WeightsSource:
        d = self.config.descriptor_dim
        channels, rows, url = PUBLISHED[d]
        file_name = f"resnet50_MixVPR_{d}_channels({channels})_rows({rows}).ckpt"
        return WeightsSource(variant=f"MixVPR ResNet50/{d}", file_name=file_name, url=url,
                             cache_path=hub_dir() / "checkpoints" / file_name, direct=False)

    def build_model(self) -> nn.Module:
        channels, rows, _ = PUBLISHED[self.config.descriptor_dim]
        return MixVPRNet(channels, rows)
