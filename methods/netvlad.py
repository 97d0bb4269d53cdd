"""``netvlad``: VGG16 cropped at conv5_3 + the NetVLAD layer (64 clusters) + optional whitening (PCA).

NetVLAD (Arandjelović, Gronat, Torii, Pajdla & Sivic, *NetVLAD: CNN architecture for weakly
supervised place recognition*, CVPR 2016). One network, three publications of its weights:

``weights="pitts30k"`` (default) and ``"tokyotm"``: the authors' own MATLAB models
    (github.com/Relja/netvlad, MIT; ``vd16_pitts30k_conv5_3_vlad_preL2_intra_white``), as the
    ``.mat`` structs that hloc publishes (``Pitts30K_struct.mat``/``TokyoTM_struct.mat``, exported
    with uzh-rpg/netvlad_tf_open's ``net_class2struct.m``) and that hloc and
    gmberton/VPR-methods-evaluation load — the NetVLAD most papers compare against.
    ``descriptor_dim`` 4096 (whitened PCA, the default) or 32768 (no PCA). Input: RGB in 0…255
    minus the file's average image (``net.meta.normalization.averageImage``), no scaling.
    Cached where hloc keeps it: ``torch.hub.get_dir()/netvlad/VGG16-NetVLAD-{Pitts30K|TokyoTM}.mat``.
``"patchnetvlad-pitts30k"`` and ``"patchnetvlad-msls"``: the PyTorch NetVLAD models with WPCA of
    QVPR/Patch-NetVLAD (MIT), ``{pitts|mapillary}_WPCA{4096|512|128}.pth.tar``; ImageNet mean/std.
``"nanne-pitts30k"``: the pytorch-NetVlad checkpoint of Nanne/pytorch-NetVlad (no PCA: 32768-D;
    Google Drive only); ImageNet mean/std.

The module tree is pytorch-NetVlad's (and Patch-NetVLAD's), so their files load strictly:
``encoder`` = torchvision VGG16 ``features`` without the last ReLU and max-pool (``encoder.0…28``;
conv5_3 *before* ReLU), ``pool`` = NetVLAD (``pool.conv.weight`` (64, 512, 1, 1), no bias;
``pool.centroids`` (64, 512)), and with PCA ``WPCA.0`` (Conv2d(32768, P, 1)). Forward:
L2-normalise each location's 512-vector; soft-assign to the 64 clusters (1×1 conv, softmax);
sum the assignment-weighted residuals to each centroid; L2-normalise per cluster
(intra-normalisation), flatten cluster-major, L2-normalise; then ``WPCA`` and L2-normalise.

The MATLAB file is converted into that tree when read (:func:`matlab_state_dict`): conv weights
``S×S×IN×OUT`` → ``OUT×IN×S×S``; the assignment weights ``D×K`` → ``K×D×1×1``; the stored
centroids are the negated centres (the MATLAB layer adds them); and MATLAB's VLAD vector is
dimension-major (``d·K + k``), so the whitening matrix's columns are reordered to the
cluster-major order used here — the whitened descriptor is the MATLAB one; the 32768-D one is a
fixed permutation of it (the same distances).

Default input 640×480, the resolution of Pittsburgh (on which the models were trained and tested)
and Patch-NetVLAD's resize; any size ≥ 32 px works.
"""
from __future__ import annotations

#: What `vprbench list` shows of the method(s) this module registers, read from the source without
#: importing it (vprbench.plugins.method_registry): summary = the class docstring's first line.
VPRBENCH_METHODS = {
    'netvlad': {"summary": "NetVLAD (CVPR 2016): VGG16 + NetVLAD + whitening, the authors' Pitts30k model, 4096-D; L2 distance.", "learned": False, "weights": 'netvlad/VGG16-NetVLAD-Pitts30K.mat'},
}

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torchvision.models.vgg import cfgs, make_layers

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.plugins.method_registry import register_method
from vprbench.params import MAX_DIM, batch, param, side

from .vpr_pretrained import PretrainedVPRMethod, WeightsSource, extract_state_dict, hub_dir, l2_normalize, \
    read_checkpoint

NUM_CLUSTERS, ENCODER_DIM = 64, 512
VLAD_DIM = NUM_CLUSTERS * ENCODER_DIM  # 32768

HLOC_NETVLAD = "https://cvg-data.inf.ethz.ch/hloc/netvlad"
PATCH_NETVLAD = "https://huggingface.co/TobiasRobotics/Patch-NetVLAD/resolve/main"
NANNE_DRIVE = "https://drive.google.com/open?id=17luTjZFCX639guSVy00OUtzfTQo4AMF2"

#: weights → (format, published descriptor dims, what for messages).
WEIGHTS = {
    "pitts30k": ("matlab", (4096, VLAD_DIM), "NetVLAD VGG16 Pitts30k (MATLAB)"),
    "tokyotm": ("matlab", (4096, VLAD_DIM), "NetVLAD VGG16 TokyoTM (MATLAB)"),
    "patchnetvlad-pitts30k": ("torch", (4096, 512, 128), "Patch-NetVLAD's NetVLAD Pitts30k"),
    "patchnetvlad-msls": ("torch", (4096, 512, 128), "Patch-NetVLAD's NetVLAD MSLS"),
    "nanne-pitts30k": ("torch", (VLAD_DIM,), "pytorch-NetVlad VGG16 Pitts30k"),
}
MATLAB_FILES = {"pitts30k": ("Pitts30K_struct.mat", "VGG16-NetVLAD-Pitts30K.mat"),
                "tokyotm": ("TokyoTM_struct.mat", "VGG16-NetVLAD-TokyoTM.mat")}


class NetVLADLayer(nn.Module):
    """NetVLAD pooling (vladv1: assignment conv without bias): ``(B, D, H, W) → (B, K·D)``, unit rows.

    ``conv`` (K, D, 1, 1) soft-assigns each location, ``centroids`` (K, D) are the cluster centres.
    """

    def __init__(self, num_clusters: int = NUM_CLUSTERS, dim: int = ENCODER_DIM) -> None:
        super().__init__()
        self.conv = nn.Conv2d(dim, num_clusters, kernel_size=1, bias=False)
        self.centroids = nn.Parameter(torch.empty(num_clusters, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, d = x.shape[:2]
        x = l2_normalize(x, 1)  # each location's descriptor
        assign = torch.softmax(self.conv(x).reshape(b, self.centroids.shape[0], -1), dim=1)  # (B, K, HW)
        flat = x.reshape(b, d, -1)                                                        # (B, D, HW)
        # Σ_i a_ki (x_i − c_k) = (A Xᵀ)_k − c_k Σ_i a_ki
        vlad = assign @ flat.transpose(1, 2) - self.centroids[None] * assign.sum(-1, keepdim=True)  # (B, K, D)
        vlad = l2_normalize(vlad, 2)  # intra-normalisation
        return l2_normalize(vlad.reshape(b, -1), 1)


class NetVLADNet(nn.Module):
    """``encoder`` → ``pool`` (→ ``WPCA`` → L2): ``(B, 3, H, W) → (B, pca_dim or K·D)``."""

    def __init__(self, pca_dim: int | None, num_clusters: int = NUM_CLUSTERS) -> None:
        super().__init__()
        self.encoder = nn.Sequential(*list(make_layers(cfgs["D"], batch_norm=False).children())[:-2])
        self.pool = NetVLADLayer(num_clusters, ENCODER_DIM)
        if pca_dim:
            self.WPCA = nn.Sequential(nn.Conv2d(num_clusters * ENCODER_DIM, pca_dim, kernel_size=1))

    def aggregate(self, fmap: torch.Tensor) -> torch.Tensor:
        v = self.pool(fmap)
        if hasattr(self, "WPCA"):
            v = l2_normalize(self.WPCA(v[:, :, None, None]).reshape(v.shape[0], -1), 1)
        return v

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.aggregate(self.encoder(x))


# ------------------------------------------------------------------------------ MATLAB files
def _field(obj: Any, name: str, default: Any = None) -> Any:
    return getattr(obj, name, default)


def matlab_state_dict(net: Any, pca_dim: int | None, owner: str = "netvlad") -> tuple[dict[str, torch.Tensor], np.ndarray]:
    """Convert a NetVLAD MATLAB ``net`` struct (``loadmat(…, struct_as_record=False, squeeze_me=True)["net"]``)
    to :class:`NetVLADNet`'s state dict.

    Returns:
        ``(state, average_rgb)``: the state dict and the average image's RGB mean (0…255 units).

    Raises:
        MethodError: the struct is not a VGG16 NetVLAD network (names what is missing).
    """
    layers = list(np.atleast_1d(_field(net, "layers", [])))
    names = [str(_field(layer, "name", "")).replace(":", "_") for layer in layers]
    convs = [layer for layer, name in zip(layers, names) if _field(layer, "type") == "conv" and name != "WPCA"]
    vgg_convs = [i for i, m in enumerate(make_layers(cfgs["D"], batch_norm=False)[:-2]) if isinstance(m, nn.Conv2d)]
    if len(convs) != len(vgg_convs) or "vlad_core" not in names:
        raise MethodError(f"{owner}: the MATLAB file has {len(convs)} conv layers and "
                          f"{'a' if 'vlad_core' in names else 'no'} vlad:core layer; a VGG16 NetVLAD network has "
                          f"{len(vgg_convs)} and one — use {', '.join(f for f, _ in MATLAB_FILES.values())}")
    state: dict[str, torch.Tensor] = {}
    for index, layer in zip(vgg_convs, convs):
        w, b = layer.weights
        state[f"encoder.{index}.weight"] = torch.from_numpy(np.ascontiguousarray(np.asarray(w, np.float32).transpose(3, 2, 0, 1)))
        state[f"encoder.{index}.bias"] = torch.from_numpy(np.asarray(b, np.float32).reshape(-1).copy())
    assign, centres = layers[names.index("vlad_core")].weights  # both D × K
    assign, centres = np.asarray(assign, np.float32), np.asarray(centres, np.float32)
    state["pool.conv.weight"] = torch.from_numpy(np.ascontiguousarray(assign.T))[:, :, None, None]
    state["pool.centroids"] = torch.from_numpy(np.ascontiguousarray(-centres.T))  # MATLAB adds the stored offsets
    if pca_dim:
        if "WPCA" not in names:
            raise MethodError(f"{owner}: the MATLAB file has no WPCA layer; use descriptor_dim={VLAD_DIM}")
        w, b = layers[names.index("WPCA")].weights
        w = np.asarray(w, np.float32).reshape(-1, np.asarray(b).size)  # (D·K, P), rows in MATLAB order d·K + k
        d, k = assign.shape
        if w.shape[0] != d * k:
            raise MethodError(f"{owner}: the MATLAB WPCA layer takes {w.shape[0]} inputs, the VLAD vector has {d * k}")
        w = w.reshape(d, k, -1).transpose(2, 1, 0)  # (P, K, D): columns in the cluster-major order of NetVLADLayer
        state["WPCA.0.weight"] = torch.from_numpy(np.ascontiguousarray(w)).reshape(w.shape[0], -1, 1, 1)
        state["WPCA.0.bias"] = torch.from_numpy(np.asarray(b, np.float32).reshape(-1).copy())
    avg = np.asarray(_field(_field(_field(net, "meta"), "normalization"), "averageImage", np.zeros(0)), np.float64)
    if avg.ndim == 3 and avg.shape[2] == 3:
        average_rgb = avg[0, 0, :]
    elif avg.shape == (3,):
        average_rgb = avg
    else:
        raise MethodError(f"{owner}: the MATLAB file's net.meta.normalization.averageImage has shape {avg.shape}; "
                          "expected H×W×3 or 3 values")
    return state, average_rgb


def read_matlab(path: Path, pca_dim: int | None, owner: str) -> tuple[dict[str, torch.Tensor], np.ndarray]:
    """Read a NetVLAD ``*_struct.mat`` file (see :func:`matlab_state_dict`)."""
    from scipy.io import loadmat

    try:
        mat = loadmat(str(path), struct_as_record=False, squeeze_me=True)
    except Exception as exc:  # noqa: BLE001
        raise MethodUnavailable(f"{owner}: cannot read MATLAB weights file {path} ({type(exc).__name__}: {exc}); "
                                "delete it and download it again") from None
    if "net" not in mat:
        raise MethodError(f"{owner}: {path} has no 'net' struct; use {', '.join(f for f, _ in MATLAB_FILES.values())}")
    return matlab_state_dict(mat["net"], pca_dim, owner)


# ---------------------------------------------------------------------------------- the method
@dataclass
class NetVLADConfig:
    """Parameters of :class:`NetVLAD`.

    Attributes:
        weights: ``pitts30k`` (default), ``tokyotm``, ``patchnetvlad-pitts30k``, ``patchnetvlad-msls``
            or ``nanne-pitts30k`` (see the module docstring).
        descriptor_dim: 4096 (default; whitened PCA) or 32768 (MATLAB models); 4096, 512 or 128
            (Patch-NetVLAD); 32768 (pytorch-NetVlad).
        weights_file: explicit path of the weight file; empty uses the torch hub folder.
        width, height: input size in pixels (default 640×480).
        batch_size: frames per forward pass (memory only).
    """

    weights: str = "pitts30k"
    descriptor_dim: int = param(4096, ge=1, le=MAX_DIM, doc="4096 (whitened PCA) or 32768")
    weights_file: str = ""
    width: int = side(640)
    height: int = side(480)
    batch_size: int = batch(8)


@register_method("netvlad")
class NetVLAD(PretrainedVPRMethod):
    """NetVLAD (CVPR 2016): VGG16 + NetVLAD + whitening, the authors' Pitts30k model, 4096-D; L2 distance."""

    config_class = NetVLADConfig

    def check_variant(self) -> None:
        c = self.config
        if c.weights not in WEIGHTS:
            raise ConfigError(f"netvlad.weights: {c.weights!r} is not one of {', '.join(WEIGHTS)}")
        dims = WEIGHTS[c.weights][1]
        if c.descriptor_dim not in dims:
            raise ConfigError(f"netvlad.descriptor_dim: {c.descriptor_dim} is not published for weights={c.weights}; "
                              f"use one of {', '.join(map(str, dims))}")

    @property
    def pca_dim(self) -> int | None:
        return None if self.config.descriptor_dim == VLAD_DIM else self.config.descriptor_dim

    @property
    def label(self) -> str:
        c, default = self.config, NetVLADConfig()
        if (c.weights, c.descriptor_dim) == (default.weights, default.descriptor_dim):
            return self.name
        return f"{self.name} ({c.weights}, {c.descriptor_dim}-D)"

    def weights_source(self) -> WeightsSource:
        c = self.config
        fmt, _, variant = WEIGHTS[c.weights]
        variant = f"{variant} {c.descriptor_dim}-D"
        if fmt == "matlab":
            published, hloc_name = MATLAB_FILES[c.weights]
            return WeightsSource(variant, published, f"{HLOC_NETVLAD}/{published}", hub_dir() / "netvlad" / hloc_name)
        if c.weights == "nanne-pitts30k":
            return WeightsSource(variant, "vgg16_netvlad_checkpoint/checkpoints/checkpoint.pth.tar", NANNE_DRIVE,
                                 hub_dir() / "netvlad" / "vgg16_netvlad_checkpoint" / "checkpoints" / "checkpoint.pth.tar",
                                 direct=False)
        prefix = "pitts" if c.weights == "patchnetvlad-pitts30k" else "mapillary"
        file_name = f"{prefix}_WPCA{c.descriptor_dim}.pth.tar"
        return WeightsSource(variant, file_name, f"{PATCH_NETVLAD}/{file_name}?download=true",
                             hub_dir() / "checkpoints" / file_name)

    def state_from_file(self, path: Path) -> dict[str, torch.Tensor]:
        if WEIGHTS[self.config.weights][0] != "matlab":
            return extract_state_dict(read_checkpoint(path, self.name), self.name, path)
        state, average_rgb = read_matlab(path, self.pca_dim, self.name)
        # MatConvNet input: RGB in 0…255 minus the average image; in frames_to_tensor's [0, 1] units.
        self.mean = tuple(float(v) / 255.0 for v in average_rgb)
        self.std = (1.0 / 255.0,) * 3
        return state

    def build_model(self) -> nn.Module:
        return NetVLADNet(self.pca_dim)
