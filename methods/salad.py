"""``salad``: DINOv2 ViT-B/14 + SALAD (Sinkhorn Algorithm for Locally Aggregated Descriptors).

SALAD (Izquierdo & Civera, *Optimal Transport Aggregation for Visual Place Recognition*, CVPR 2024;
github.com/serizba/salad, GPL-3.0), trained on GSV-Cities. The network is the authors'
``VPRModel(backbone_arch="dinov2_vitb14", backbone_config={"num_trainable_blocks": 4, "return_token": True,
"norm_layer": True}, agg_arch="SALAD", agg_config={"num_channels": 768, "num_clusters": 64,
"cluster_dim": 128, "token_dim": 256})`` as their ``hubconf.dinov2_salad`` builds it and loads
``dino_salad.ckpt`` into it strictly:

- ``backbone.model``: the DINOv2 ViT-B/14 (:mod:`vprbench.methods.dinov2_backbone`, official keys, with
  ``mask_token``); all 12 blocks and the final norm; the [CLS] token ``t`` and the patch map ``f``;
- ``aggregator``: ``token_features`` (Linear(768, 512), ReLU, Linear(512, 256)) on ``t``;
  ``cluster_features`` and ``score`` (1×1 Conv(768, 512), dropout, ReLU, 1×1 Conv(512, 128 | 64)) on
  ``f``; ``dust_bin`` (a scalar). Scores of the n patches for the m = 64 clusters, plus a dust-bin
  row, go through 3 log-domain Sinkhorn iterations (:func:`sinkhorn_log_assignment`); the
  assignment-weighted sums of the 128-D cluster features are L2-normalised per cluster; the result,
  ``[L2(g), vec(…)]``, is L2-normalised: 256 + 64·128 = **8448** values.

The training module's loss and miner (pytorch-metric-learning ``MultiSimilarityLoss`` /
``MultiSimilarityMiner``) hold no parameters or buffers, so the file holds exactly ``backbone.model.*``
and ``aggregator.*``. Weights: ``dino_salad.ckpt`` from the authors' v1.0.0 release (downloaded into
``torch.hub.get_dir()/checkpoints/`` when online, as their hub entry does).

Input: RGB, ImageNet mean/std, 322×322 (the authors' evaluation, ``eval.py --image_size 322 322``);
width and height must be multiples of 14, with more than 64 patches (the transport gives the dust
bin the mass n − m). The authors evaluate under CUDA float16 autocast; vprbench
computes in float32.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'salad': {"summary": 'SALAD (CVPR 2024): DINOv2 ViT-B/14 + Sinkhorn-assigned VLAD-like aggregation, 8448-D, GSV-Cities; L2 distance.', "learned": False, "weights": 'checkpoints/dino_salad.ckpt'},
}

import math
from dataclasses import dataclass

import torch
from torch import nn

from vprbench.errors import ConfigError
from vprbench.plugins.method_registry import register_method
from vprbench.params import batch, side

from .dinov2_backbone import PATCH_SIZE, DinoVisionTransformer, check_patch_multiple, patch_grid
from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, hub_dir, l2_normalize

SALAD_URL = "https://github.com/serizba/salad/releases/download/v1.0.0/dino_salad.ckpt"
NUM_CHANNELS, NUM_CLUSTERS, CLUSTER_DIM, TOKEN_DIM, MLP_DIM = 768, 64, 128, 256, 512


def sinkhorn_log_assignment(scores: torch.Tensor, dust_bin: torch.Tensor, iters: int = 3) -> torch.Tensor:
    """SALAD's optimal-transport assignment (OpenGlue's log-domain Sinkhorn, regularisation 1).

    Args:
        scores: ``(B, m, n)`` cluster scores of the ``n`` patches.
        dust_bin: scalar score of the extra "dust bin" row.

    Returns:
        ``(B, m + 1, n)`` log assignment, the dust bin last: the rows get mass ``1/(m+n)`` each (the
        dust bin ``(n−m)/(m+n)``), the columns ``1/(m+n)``; ``+ log(m + n)`` as the authors return it.
    """
    b, m, n = scores.shape
    cost = torch.cat((scores, dust_bin.to(scores.dtype).expand(b, 1, n)), dim=1)
    norm = -math.log(n + m)
    log_a = torch.full((b, m + 1), norm, dtype=scores.dtype, device=scores.device)
    log_a[:, -1] += math.log(n - m)
    log_b = torch.full((b, n), norm, dtype=scores.dtype, device=scores.device)
    u, v = torch.zeros_like(log_a), torch.zeros_like(log_b)
    for _ in range(iters):
        u = log_a - torch.logsumexp(cost + v.unsqueeze(1), dim=2)
        v = log_b - torch.logsumexp(cost + u.unsqueeze(2), dim=1)
    return cost + u.unsqueeze(2) + v.unsqueeze(1) - norm


def check_more_patches_than_clusters(owner: str, width: int, height: int, clusters: int = NUM_CLUSTERS) -> None:
    """SALAD's transport gives the dust bin the mass ``n − m``: it needs more patches ``n`` than clusters ``m``.

    Raises:
        ConfigError: ``(W/14)·(H/14) ≤ clusters``, naming the smallest square input that works.
    """
    n = (width // PATCH_SIZE) * (height // PATCH_SIZE)
    if n <= clusters:
        side = (math.isqrt(clusters) + 1) * PATCH_SIZE
        raise ConfigError(f"{owner}: a {width}×{height} input has {n} patches of {PATCH_SIZE} px; the optimal-transport "
                          f"aggregation needs more than its {clusters} clusters (e.g. {side}×{side} or larger)")


def conv_mlp(channels: int, hidden: int, out: int) -> nn.Sequential:
    """1×1 Conv, (dropout: identity at inference), ReLU, 1×1 Conv — the authors' indices 0 and 3."""
    return nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.Identity(), nn.ReLU(), nn.Conv2d(hidden, out, 1))


class SALADAggregator(nn.Module):
    """``(f (B, C, h, w), t (B, C)) → (B, token_dim + num_clusters·cluster_dim)``, L2-normalised
    (the authors' ``SALAD``; MegaLoc's ``FeatureAggregator`` is the same with 256-D clusters)."""

    def __init__(self, num_channels: int = NUM_CHANNELS, num_clusters: int = NUM_CLUSTERS,
                 cluster_dim: int = CLUSTER_DIM, token_dim: int = TOKEN_DIM, mlp_dim: int = MLP_DIM) -> None:
        super().__init__()
        self.token_features = nn.Sequential(nn.Linear(num_channels, mlp_dim), nn.ReLU(), nn.Linear(mlp_dim, token_dim))
        self.cluster_features = conv_mlp(num_channels, mlp_dim, cluster_dim)
        self.score = conv_mlp(num_channels, mlp_dim, num_clusters)
        self.dust_bin = nn.Parameter(torch.tensor(1.0))

    def forward(self, fmap: torch.Tensor, token: torch.Tensor) -> torch.Tensor:
        f = self.cluster_features(fmap).flatten(2)                            # (B, l, n)
        p = torch.exp(sinkhorn_log_assignment(self.score(fmap).flatten(2), self.dust_bin))[:, :-1]  # (B, m, n)
        clusters = l2_normalize(torch.einsum("bln,bmn->blm", f, p), 1)      # (B, l, m), per cluster
        g = l2_normalize(self.token_features(token), -1)
        return l2_normalize(torch.cat((g, clusters.flatten(1)), dim=-1), -1)


class NormedTokens(nn.Module):
    """``backbone.model`` = the ViT; ``(B, 3, H, W) → (patch map (B, D, H/14, W/14), [CLS] (B, D))``
    after the final norm (SALAD's ``DINOv2(norm_layer=True, return_token=True)``)."""

    def __init__(self, arch: str = "vitb14", *, mask_token: bool = True) -> None:
        super().__init__()
        self.model = DinoVisionTransformer(arch, mask_token=mask_token)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = self.model.forward_tokens(x, norm=True)
        return patch_grid(tokens, x.shape[2], x.shape[3]), tokens[:, 0]


class SALADNet(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.backbone = NormedTokens("vitb14")
        self.aggregator = SALADAggregator()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregator(*self.backbone(x))


@dataclass
class SALADConfig:
    """Parameters of :class:`SALAD`.

    Attributes:
        weights_file: explicit path of ``dino_salad.ckpt``; empty uses ``torch.hub.get_dir()/checkpoints/``.
        width, height: input size in pixels, multiples of 14 (default 322×322, the authors' evaluation).
        batch_size: frames per forward pass (memory only).
    """

    weights_file: str = ""
    width: int = side(322)
    height: int = side(322)
    batch_size: int = batch(16)


@register_method("salad")
class SALAD(PretrainedVPRMethod):
    """SALAD (CVPR 2024): DINOv2 ViT-B/14 + Sinkhorn-assigned VLAD-like aggregation, 8448-D, GSV-Cities; L2 distance."""

    config_class = SALADConfig
    min_side = 2 * PATCH_SIZE

    def check_variant(self) -> None:
        check_patch_multiple(self.name, *self.input_size)
        check_more_patches_than_clusters(self.name, *self.input_size)

    def weights_source(self) -> WeightsSource:
        return WeightsSource(variant="SALAD DINOv2 ViT-B/14", file_name="dino_salad.ckpt", url=SALAD_URL,
                             cache_path=hub_dir() / "checkpoints" / "dino_salad.ckpt")

    def build_model(self) -> nn.Module:
        return SALADNet()


__all__ = ["SALAD", "SALADAggregator", "SALADNet", "NormedTokens", "sinkhorn_log_assignment"]

