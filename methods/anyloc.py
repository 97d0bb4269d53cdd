"""``anyloc``: AnyLoc-VLAD-DINOv2 — DINOv2 ViT-g/14 layer-31 value features + hard-assignment VLAD
with a published per-domain vocabulary.

AnyLoc (Keetha, Mishra, Karhade, Jatavallabhula, Scherer, Krishna & Garg, *AnyLoc: Towards Universal
Visual Place Recognition*, RA-L 2023; github.com/AnyLoc/AnyLoc and its torch.hub repository
github.com/AnyLoc/DINO, BSD-3-Clause). Nothing is trained: the descriptor is the authors'
``AnyLocVladDinov2`` of ``torch.hub.load("AnyLoc/DINO", "get_vlad_model", domain=…)`` (AnyLoc/DINO
commit eea7d4c):

1. the official DINOv2 **ViT-g/14** (``dinov2_vitg14_pretrain.pth``, :mod:`vprbench.methods.dinov2_backbone`)
   runs to block 31 of 40; the *value* third of that block's ``attn.qkv`` output, patch tokens only
   (the [CLS] token dropped), L2-normalised per patch: ``n × 1536`` local descriptors;
2. each is assigned to the nearest of the 32 cluster centres by cosine similarity (hard assignment;
   ties to the lowest index); the residuals ``x − c_k`` (to the stored, not normalised, centres) are
   summed per cluster, L2-normalised per cluster (intra-normalisation), flattened cluster-major and
   L2-normalised: 32 · 1536 = **49152** values.

Vocabularies (``domain``): the cluster centres are separate published files,
``dinov2_vitg14_l31_value_c32_{domain}_c_centers.pt`` (a (32, 1536) float tensor) of the AnyLoc/DINO v1
release, one per domain the authors built them for — ``urban`` (default, as the authors' demo: Oxford,
St Lucia, Pitts30k), ``indoor`` (Baidu Mall, Gardens Point, 17 Places), ``aerial`` (Nardo-Air, VP-Air),
``structured`` (urban + indoor), ``unstructured`` (aerial, Hawkins, Laurel Caverns, Mid-Atlantic Ridge) and
``global`` (all). They are published for ViT-g/14 layer 31 only, so AnyLoc does not use the ViT-B/14 of
the other DINOv2 baselines. Both files are looked for where the authors' loaders keep them
(``<hub>/checkpoints/`` and ``<hub>/checkpoints/anyloc_files/``) and downloaded there when online.

Input: RGB, ImageNet mean/std; default 322×322 (a vprbench choice, the resolution of the other DINOv2
baselines: the authors feed whole images center-cropped to multiples of 14, and their torch.hub
example 224×224). Width and height must be multiples of 14. The ViT-g/14 has 1.1 B parameters (4.4 GB
in float32).
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'anyloc': {"summary": 'AnyLoc-VLAD-DINOv2 (RA-L 2023): DINOv2 ViT-g/14 layer-31 values + VLAD on a domain vocabulary, 49152-D; L2 distance.', "learned": False, "weights": ('checkpoints/dinov2_vitg14_pretrain.pth', 'checkpoints/anyloc_files/dinov2_vitg14_l31_value_c32_urban_c_centers.pt')},
}

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method_registry import register_method
from vprbench.params import batch, side

from .dinov2_backbone import ARCHS, PATCH_SIZE, DinoVisionTransformer, ViTArch, check_patch_multiple, dinov2_weights
from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, hub_dir, l2_normalize, locate_weights, read_checkpoint

VOCABULARY_URL = "https://github.com/AnyLoc/DINO/releases/download/v1"
DOMAINS = ("urban", "indoor", "aerial", "structured", "unstructured", "global")
#: The published AnyLoc-VLAD-DINOv2: backbone, block whose facet is read, facet, number of clusters.
BACKBONE, LAYER, FACET, NUM_CLUSTERS = "vitg14", 31, "value", 32
#: The authors' name of a domain's vocabulary file (AnyLoc/DINO ``hubconf.AVAIL_VLADCC_FILES``).
VOCABULARY_FILE = "dinov2_vitg14_l31_value_c32_{domain}_c_centers.pt"


def vlad(descriptors: torch.Tensor, centers: torch.Tensor) -> torch.Tensor:
    """AnyLoc's hard-assignment VLAD (``utilities.VLAD.generate``), batched.

    Args:
        descriptors: ``(B, n, D)`` local descriptors (normalised here).
        centers: ``(K, D)`` cluster centres, used as stored for the residuals.

    Returns:
        ``(B, K·D)`` unit rows, cluster-major.
    """
    x = l2_normalize(descriptors, 2)
    labels = (x @ l2_normalize(centers, 1).T).argmax(dim=2)                       # (B, n)
    onehot = nn.functional.one_hot(labels, centers.shape[0]).to(x.dtype)          # (B, n, K)
    # Σ_{i ∈ k} (x_i − c_k) = (Aᵀ X)_k − |k| c_k
    v = onehot.transpose(1, 2) @ x - onehot.sum(1).unsqueeze(2) * centers[None]  # (B, K, D)
    return l2_normalize(l2_normalize(v, 2).flatten(1), 1)


class AnyLocNet(DinoVisionTransformer):
    """The ViT (keys as the official file) + ``centers``, the vocabulary: a plain attribute, set after
    the ViT is loaded (it is not part of the weight file)."""

    def __init__(self, arch: str | ViTArch = BACKBONE, layer: int = LAYER, facet: str = FACET) -> None:
        super().__init__(arch)
        self.layer, self.facet = layer, facet
        self.centers: torch.Tensor | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        if self.centers is None:
            raise RuntimeError("AnyLocNet.centers is not set: load a vocabulary first")
        local = self.attention_facet(x, self.layer, self.facet)[:, 1:]  # patches only
        return vlad(local, self.centers.to(x.device))


@dataclass
class AnyLocConfig:
    """Parameters of :class:`AnyLoc`.

    Attributes:
        domain: vocabulary: ``urban`` (default), ``indoor``, ``aerial``, ``structured``, ``unstructured``
            or ``global`` (see the module docstring).
        weights_file: explicit path of ``dinov2_vitg14_pretrain.pth``; empty uses ``<hub>/checkpoints/``.
        vocabulary_file: explicit path of the domain's ``…_c_centers.pt``; empty uses
            ``<hub>/checkpoints/anyloc_files/``.
        width, height: input size in pixels, multiples of 14 (default 322×322).
        batch_size: frames per forward pass (memory only).
    """

    domain: Literal["urban", "indoor", "aerial", "structured", "unstructured", "global"] = "urban"
    weights_file: str = ""
    vocabulary_file: str = ""
    width: int = side(322)
    height: int = side(322)
    batch_size: int = batch(4)


@register_method("anyloc")
class AnyLoc(PretrainedVPRMethod):
    """AnyLoc-VLAD-DINOv2 (RA-L 2023): DINOv2 ViT-g/14 layer-31 values + VLAD on a domain vocabulary, 49152-D; L2 distance."""

    config_class = AnyLocConfig
    min_side = 2 * PATCH_SIZE
    #: ``--methods all`` leaves it out unless it is given parameters (``--set anyloc.…``): its ViT-g/14 is a
    #: 4.4 GB download and about 10× the compute of the ViT-B/14 baselines per frame (32 of its 40
    #: blocks, each 4× a ViT-B block).
    in_all = False

    def check_variant(self) -> None:
        if self.config.domain not in DOMAINS:
            raise ConfigError(f"anyloc.domain: {self.config.domain!r} has no published vocabulary; "
                              f"use one of {', '.join(DOMAINS)}")
        check_patch_multiple(self.name, *self.input_size)

    @property
    def label(self) -> str:
        return self.name if self.config.domain == AnyLocConfig.domain else f"{self.name} ({self.config.domain})"

    def weights_source(self) -> WeightsSource:
        return dinov2_weights(BACKBONE)

    def vocabulary_source(self) -> WeightsSource:
        name = VOCABULARY_FILE.format(domain=self.config.domain)
        return WeightsSource(variant=f"AnyLoc {self.config.domain}", file_name=name, url=f"{VOCABULARY_URL}/{name}",
                             cache_path=hub_dir() / "checkpoints" / "anyloc_files" / name, noun="vocabulary")

    @classmethod
    def availability(cls) -> str | None:
        """``None`` when both default files (ViT-g/14 weights, urban vocabulary) are in the hub folder."""
        for source, field in ((cls().weights_source(), "weights_file"), (cls().vocabulary_source(), "vocabulary_file")):
            if not source.cache_path.is_file():
                return (f"{source.variant} {source.noun} {source.cache_path} not found: downloaded on first use when "
                        f"online; offline, put {source.file_name} (from {source.url}) there, or pass "
                        f"--set {cls.name}.{field}=PATH")
        return None

    def fingerprint(self, **kwargs) -> str:
        """As the base (config, code, an explicit ``weights_file``'s size and time), plus the same for an
        explicit ``vocabulary_file``."""
        import hashlib

        base = super().fingerprint(**kwargs)
        path = Path(self.config.vocabulary_file).expanduser() if self.config.vocabulary_file else None
        if path is None or not path.is_file():
            return base
        st = path.stat()
        return hashlib.sha256(f"{base}/vocabulary={st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:16]

    def read_vocabulary(self) -> torch.Tensor:
        """The ``(32, 1536)`` cluster centres of the configured domain (located like the weights).

        Raises:
            MethodUnavailable: the file is missing here or unreadable.
            MethodError: it is not a ``(32, 1536)`` tensor.
        """
        source = self.vocabulary_source()
        path = locate_weights(self.name, source, self.config.vocabulary_file, field="vocabulary_file")
        obj = read_checkpoint(path, self.name)
        want = (NUM_CLUSTERS, ARCHS[BACKBONE].embed_dim)
        if isinstance(obj, np.ndarray):
            obj = torch.from_numpy(obj)
        if not isinstance(obj, torch.Tensor) or tuple(obj.shape) != want or not obj.is_floating_point():
            got = f"a {tuple(obj.shape)} tensor" if isinstance(obj, torch.Tensor) else type(obj).__name__
            raise MethodError(f"{self.name}: {path} holds {got}, not the {want[0]}×{want[1]} cluster centres of "
                              f"{source.file_name} (from {source.url})")
        return obj.float()

    def prepare(self) -> nn.Module:
        """The vocabulary first (small: a missing one fails before 4.4 GB are read), then the ViT-g/14,
        strictly (see :meth:`PretrainedVPRMethod.prepare`)."""
        if self._model is None:
            try:
                centers = self.read_vocabulary()
            except MethodUnavailable as exc:
                raise MethodUnavailable(f"{exc}{self._backbone_also_missing()}") from None
            model = super().prepare()
            model.centers = centers.to(model.cls_token.device)  # type: ignore[union-attr]
        return self._model

    def _backbone_also_missing(self) -> str:
        """``"; it also needs …"`` when the ViT-g/14 file is not here either (one message for both files)."""
        source = self.weights_source()
        path = Path(self.config.weights_file).expanduser() if self.config.weights_file else source.cache_path
        if path.is_file():
            return ""
        return (f"; it also needs {source.file_name} (from {source.url}) at {path}"
                f"{'' if self.config.weights_file else f' or --set {self.name}.weights_file=PATH'}")

    def build_model(self) -> nn.Module:
        return AnyLocNet(BACKBONE, LAYER, FACET)
