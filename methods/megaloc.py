"""``megaloc``: DINOv2 ViT-B/14 + SALAD aggregation (256-D clusters) + a linear projection to 8448-D.

MegaLoc (Berton & Masone, *MegaLoc: One Retrieval to Place Them All*, CVPR Workshops 2025;
github.com/gmberton/MegaLoc, MIT), trained on GSV-Cities, MSLS, MegaScenes, ScanNet and SF-XL. The
network is the authors' ``MegaLoc`` (``megaloc_model.py``):

- ``backbone``: the DINOv2 ViT-B/14 with the final norm; its [CLS] token and patch map;
- ``aggregator.agg``: SALAD's aggregator (:class:`~vprbench.methods.salad.SALADAggregator`) with
  64 clusters of 256 dims, a 256-D token and 512-wide MLPs: 64·256 + 256 = 16640 values, unit norm;
- ``aggregator.linear``: Linear(16640, 8448); the output is L2-normalised: **8448** values.

Two publications of the same network (``weights``):

``"huggingface"`` (default): ``model.safetensors`` of huggingface.co/gberton/MegaLoc, what the authors'
    ``torch.hub.load("gmberton/MegaLoc", "get_trained_model")`` loads since January 2026 (commit
    e31e8e0). Their re-implemented ViT has no ``mask_token``, so ``backbone.*`` holds the official keys
    less that one. Read with ``safetensors`` (no code execution). Kept at
    ``torch.hub.get_dir()/megaloc/model.safetensors`` (downloaded there when online).
``"github-v1"``: ``megaloc.torch`` of the v1.0 GitHub release, what the hub entry loaded before (commit
    0a6789f), into ``MegaLocModel`` whose backbone was the official hub ViT: keys ``backbone.model.*``
    with ``mask_token``. The file is read into the same tree: ``backbone.model.`` becomes ``backbone.``
    and ``mask_token``, which inference never uses, is set aside after its shape is checked.

Input: RGB, ImageNet mean/std; default 322×322, a vprbench choice (the resolution of SALAD, whose
aggregator MegaLoc keeps): the authors' model takes any size and rounds H and W to multiples of 14,
and VPR-methods-evaluation feeds MegaLoc each dataset's own resolution. Width and height here must be
multiples of 14, with more than 64 patches as SALAD's transport needs (set them to a dataset's native
size to reproduce that protocol).
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'megaloc': {"summary": 'MegaLoc (CVPR-W 2025): DINOv2 ViT-B/14 + SALAD aggregation + linear projection, 8448-D; L2 distance.', "learned": False, "weights": 'megaloc/model.safetensors'},
}

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method_registry import register_method
from vprbench.params import batch, side

from .dinov2_backbone import PATCH_SIZE, DinoVisionTransformer, check_patch_multiple, patch_grid
from .salad import SALADAggregator, check_more_patches_than_clusters
from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, extract_state_dict, hub_dir, l2_normalize, \
    read_checkpoint

HF_URL = "https://huggingface.co/gberton/MegaLoc/resolve/main/model.safetensors"
GITHUB_URL = "https://github.com/gmberton/MegaLoc/releases/download/v1.0/megaloc.torch"
CLUSTER_DIM, FEAT_DIM = 256, 8448
WEIGHTS = ("huggingface", "github-v1")


class MegaLocBackbone(DinoVisionTransformer):
    """The ViT-B/14 without ``mask_token``; ``(B, 3, H, W) → (patch map, [CLS])`` after the final norm."""

    def __init__(self) -> None:
        super().__init__("vitb14", mask_token=False)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # type: ignore[override]
        tokens = self.forward_tokens(x, norm=True)
        return patch_grid(tokens, x.shape[2], x.shape[3]), tokens[:, 0]


class MegaLocAggregator(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.agg = SALADAggregator(cluster_dim=CLUSTER_DIM)
        self.linear = nn.Linear(64 * CLUSTER_DIM + 256, FEAT_DIM)

    def forward(self, fmap: torch.Tensor, token: torch.Tensor) -> torch.Tensor:
        return self.linear(self.agg(fmap, token))


class MegaLocNet(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.backbone = MegaLocBackbone()
        self.aggregator = MegaLocAggregator()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return l2_normalize(self.aggregator(*self.backbone(x)), 1)


def read_safetensors(path: Path, owner: str) -> dict[str, torch.Tensor]:
    """All tensors of a ``.safetensors`` file (a JSON header and raw little-endian arrays: no code)."""
    try:
        from safetensors.torch import load_file
    except ImportError:  # pragma: no cover - a dependency of vprbench
        raise MethodUnavailable(f"{owner}: reading {path} needs the safetensors package (pip install safetensors)") from None
    try:
        return load_file(str(path), device="cpu")
    except Exception as exc:  # noqa: BLE001 - damaged or not a safetensors file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise MethodUnavailable(f"{owner}: cannot read weights file {path} ({type(exc).__name__}: {first[:200]}); "
                                "delete it and download it again") from None


def from_github_v1(state: dict[str, torch.Tensor], owner: str, path: Path) -> dict[str, torch.Tensor]:
    """``megaloc.torch`` keys (``backbone.model.*``, with ``mask_token``) → :class:`MegaLocNet`'s."""
    prefix = "backbone.model."
    if not any(k.startswith(prefix) for k in state):
        return state  # already the Hugging Face layout (or another file: load_strict names the difference)
    mask = state.get(prefix + "mask_token")
    if mask is not None and tuple(mask.shape) != (1, 768):
        raise MethodError(f"{owner}: {path} has {prefix}mask_token of shape {tuple(mask.shape)}, not (1, 768); "
                          "use megaloc.torch or model.safetensors")
    return {("backbone." + k[len(prefix):] if k.startswith(prefix) else k): v
            for k, v in state.items() if k != prefix + "mask_token"}


@dataclass
class MegaLocConfig:
    """Parameters of :class:`MegaLoc`.

    Attributes:
        weights: ``huggingface`` (default; ``model.safetensors``) or ``github-v1`` (``megaloc.torch``).
        weights_file: explicit path of that file (either layout is accepted); empty uses the torch hub folder.
        width, height: input size in pixels, multiples of 14 (default 322×322; see the module docstring).
        batch_size: frames per forward pass (memory only).
    """

    weights: Literal["huggingface", "github-v1"] = "huggingface"
    weights_file: str = ""
    width: int = side(322)
    height: int = side(322)
    batch_size: int = batch(16)


@register_method("megaloc")
class MegaLoc(PretrainedVPRMethod):
    """MegaLoc (CVPR-W 2025): DINOv2 ViT-B/14 + SALAD aggregation + linear projection, 8448-D; L2 distance."""

    config_class = MegaLocConfig
    min_side = 2 * PATCH_SIZE

    def check_variant(self) -> None:
        if self.config.weights not in WEIGHTS:
            raise ConfigError(f"megaloc.weights: {self.config.weights!r} is not one of {', '.join(WEIGHTS)}")
        check_patch_multiple(self.name, *self.input_size)
        check_more_patches_than_clusters(self.name, *self.input_size)

    def weights_source(self) -> WeightsSource:
        if self.config.weights == "github-v1":
            return WeightsSource(variant="MegaLoc v1.0 (GitHub release)", file_name="megaloc.torch", url=GITHUB_URL,
                                 cache_path=hub_dir() / "checkpoints" / "megaloc.torch")
        return WeightsSource(variant="MegaLoc (Hugging Face gberton/MegaLoc)", file_name="model.safetensors",
                             url=HF_URL, cache_path=hub_dir() / "megaloc" / "model.safetensors")

    def state_from_file(self, path: Path) -> dict[str, torch.Tensor]:
        with path.open("rb") as fh:
            head = fh.read(9)
        # A .safetensors file is an 8-byte header length, then the JSON header; torch files are zip
        # archives ("PK…") or legacy pickles, whatever their names.
        if path.suffix == ".safetensors" or head[8:9] == b"{":
            state = read_safetensors(path, self.name)
        else:
            state = extract_state_dict(read_checkpoint(path, self.name), self.name, path)
        return from_github_v1(state, self.name, path)

    def build_model(self) -> nn.Module:
        return MegaLocNet()
