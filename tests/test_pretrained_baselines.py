"""The pretrained VPR baselines ``netvlad``, ``cosplace``, ``eigenplaces`` and ``mixvpr``.

The published weight files are not here (the machine is offline), so each test writes a file with
the *published* keys and shapes and random values. The layouts below are written from the
authors' code, independently of vprbench's modules, so that a structural mismatch (a module
named or nested differently, a missing layer, another shape) fails here:

- CosPlace / EigenPlaces (gmberton/CosPlace, gmberton/EigenPlaces ``GeoLocalizationNet``):
  ``backbone = nn.Sequential(*list(torchvision_resnet.children())[:-2])`` (VGG16:
  ``features.children()[:-2]``) and ``aggregation = nn.Sequential(L2Norm(), GeM(), Flatten(),
  nn.Linear(C, dim), L2Norm())`` with ``GeM.p = Parameter(torch.ones(1) * 3)``.
- NetVLAD (Nanne/pytorch-NetVlad ``main.py``/``netvlad.py``, QVPR/Patch-NetVLAD ``models_generic.py``):
  ``encoder`` = VGG16 ``features[:-2]``, ``pool.conv`` Conv2d(512, 64, 1, bias=False),
  ``pool.centroids`` (64, 512), ``WPCA.0`` Conv2d(32768, P, 1); checkpoint ``{"state_dict": …}``.
  The MATLAB struct (Relja/netvlad, as read by hloc's ``extractors/netvlad.py``): ``net.layers``
  with convs ``S×S×IN×OUT``, ``vlad:core`` weights ``D×K`` (assignment, negated centres), ``WPCA``
  ``1×1×(D·K)×P``; ``net.meta.normalization.averageImage``.
- MixVPR (amaralibey/MixVPR ``VPRModel``, ``models/backbones/resnet.py``, ``models/aggregators/mixvpr.py``):
  ``backbone.model`` = torchvision resnet50 with layer4/avgpool/fc removed; ``aggregator.mix.{i}.mix``
  = Sequential(LayerNorm(400), Linear(400, 400), ReLU, Linear(400, 400)) for i < 4,
  ``aggregator.channel_proj`` Linear(1024, C), ``aggregator.row_proj`` Linear(400, R).
"""
from __future__ import annotations

import functools
import math
import os
import time
import urllib.error
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torchvision
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.methods import cnn_features, weight_files
from vprbench.methods import cosplace as cosplace_mod
from vprbench.methods import mixvpr as mixvpr_mod
from vprbench.methods import netvlad as netvlad_mod
from vprbench.plugins.method_registry import create_method, method_class

Spec = dict[str, tuple[int, ...]]

VGG_CONVS = [0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28]  # conv positions in vgg16().features
VGG_OUT = [64, 64, 128, 128, 256, 256, 256, 512, 512, 512, 512, 512, 512]
VGG_IN = [3] + VGG_OUT[:-1]


# ---------------------------------------------------------------------------- published layouts
def _torchvision_keys(module: nn.Module, prefix: str, drop: tuple[str, ...] = ()) -> Spec:
    return {f"{prefix}{k}": tuple(v.shape) for k, v in module.state_dict().items() if not k.startswith(drop)}


@functools.lru_cache(maxsize=None)
def _geolocalization_trunk(backbone: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    with torch.device("meta"):
        if backbone == "VGG16":
            trunk = nn.Sequential(*list(torchvision.models.vgg16().features.children())[:-2])
        else:
            trunk = nn.Sequential(*list(getattr(torchvision.models, backbone.lower())().children())[:-2])
    return tuple(_torchvision_keys(trunk, "backbone.").items())


def geolocalization_spec(backbone: str, dim: int) -> Spec:
    """Keys and shapes of ``{backbone}_{dim}_{cosplace|eigenplaces}.pth``."""
    spec = dict(_geolocalization_trunk(backbone))
    channels = {"VGG16": 512, "ResNet18": 512}.get(backbone, 2048)
    spec.update({"aggregation.1.p": (1,), "aggregation.3.weight": (dim, channels), "aggregation.3.bias": (dim,)})
    return spec


def netvlad_spec(pca_dim: int | None) -> Spec:
    """Keys and shapes of pytorch-NetVlad's / Patch-NetVLAD's ``state_dict``."""
    spec: Spec = {}
    for i, cin, cout in zip(VGG_CONVS, VGG_IN, VGG_OUT):
        spec[f"encoder.{i}.weight"] = (cout, cin, 3, 3)
        spec[f"encoder.{i}.bias"] = (cout,)
    spec["pool.conv.weight"] = (64, 512, 1, 1)
    spec["pool.centroids"] = (64, 512)
    if pca_dim:
        spec["WPCA.0.weight"] = (pca_dim, 32768, 1, 1)
        spec["WPCA.0.bias"] = (pca_dim,)
    return spec


def mixvpr_spec(channels: int, rows: int) -> Spec:
    """Keys and shapes of ``resnet50_MixVPR_{D}_channels({C})_rows({R}).ckpt``."""
    with torch.device("meta"):
        resnet = torchvision.models.resnet50()
    spec = _torchvision_keys(resnet, "backbone.model.", drop=("layer4.", "fc."))
    for i in range(4):
        p = f"aggregator.mix.{i}.mix"
        spec.update({f"{p}.0.weight": (400,), f"{p}.0.bias": (400,), f"{p}.1.weight": (400, 400), f"{p}.1.bias": (400,),
                     f"{p}.3.weight": (400, 400), f"{p}.3.bias": (400,)})
    spec.update({"aggregator.channel_proj.weight": (channels, 1024), "aggregator.channel_proj.bias": (channels,),
                 "aggregator.row_proj.weight": (rows, 400), "aggregator.row_proj.bias": (rows,)})
    return spec


def test_layout_anchors_from_the_authors_code():
    """Hand-checked entries, so that the generated layouts above cannot drift with torchvision."""
    s = geolocalization_spec("ResNet50", 2048)
    assert len(s) == 318 + 3  # resnet50 without fc: 318 tensors
    assert s["backbone.0.weight"] == (64, 3, 7, 7) and s["backbone.1.running_var"] == (64,)
    assert s["backbone.4.0.downsample.0.weight"] == (256, 64, 1, 1)
    assert s["backbone.7.2.conv3.weight"] == (2048, 512, 1, 1) and s["aggregation.3.weight"] == (2048, 2048)
    s = geolocalization_spec("VGG16", 512)
    assert max(int(k.split(".")[1]) for k in s if k.startswith("backbone.")) == 28  # conv5_3, before its ReLU
    s = mixvpr_spec(1024, 4)
    assert s["backbone.model.layer3.5.conv3.weight"] == (1024, 256, 1, 1)
    assert not any(".layer4." in k or k.startswith("backbone.model.fc") for k in s)
    assert sum(k.startswith("backbone.") for k in s) == 318 - (3 * 18 + 6)  # minus layer4: 3 blocks + downsample
    assert len(netvlad_spec(4096)) == 13 * 2 + 2 + 2


def _variants():
    for method, table in cosplace_mod.PUBLISHED.items():
        for backbone, dims in table.items():
            for dim in dims:
                yield method, {"backbone": backbone, "descriptor_dim": dim}, geolocalization_spec(backbone, dim)
    for weights, (_, dims, _) in netvlad_mod.WEIGHTS.items():
        for dim in dims:
            yield "netvlad", {"weights": weights, "descriptor_dim": dim}, netvlad_spec(None if dim == 32768 else dim)
    for dim, (channels, rows, _) in mixvpr_mod.PUBLISHED.items():
        yield "mixvpr", {"descriptor_dim": dim}, mixvpr_spec(channels, rows)


VARIANTS = list(_variants())


@pytest.mark.parametrize("name, config, spec", VARIANTS,
                         ids=[f"{n}-{'-'.join(map(str, c.values()))}" for n, c, _ in VARIANTS])
def test_every_published_variant_has_the_published_layout(name, config, spec):
    m = create_method(name, config)
    with torch.device("meta"):
        model = m.build_model()
    got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert sorted(set(spec) - set(got)) == [] and sorted(set(got) - set(spec)) == []
    assert {k: v for k, v in got.items() if spec[k] != v} == {}


def test_published_variant_tables_match_the_authors():
    # gmberton/CosPlace and gmberton/EigenPlaces hubconf.AVAILABLE_TRAINED_MODELS
    assert cosplace_mod.PUBLISHED["cosplace"]["ResNet18"] == (32, 64, 128, 256, 512)
    assert cosplace_mod.PUBLISHED["cosplace"]["VGG16"] == (64, 128, 256, 512)
    assert cosplace_mod.PUBLISHED["eigenplaces"] == {"VGG16": (512,), "ResNet18": (256, 512),
                                                     "ResNet50": (128, 256, 512, 1024, 2048),
                                                     "ResNet101": (128, 256, 512, 1024, 2048)}
    # amaralibey/MixVPR README and VPR-methods-evaluation's MODELS_INFO
    assert {d: v[:2] for d, v in mixvpr_mod.PUBLISHED.items()} == {4096: (1024, 4), 512: (256, 2), 128: (64, 2)}
    src = create_method("cosplace").weights_source()
    assert src.url == "https://github.com/gmberton/CosPlace/releases/download/v1.0/ResNet50_2048_cosplace.pth"
    src = create_method("eigenplaces", {"backbone": "resnet18", "descriptor_dim": 256}).weights_source()
    assert src.file_name == "ResNet18_256_eigenplaces.pth" and "gmberton/EigenPlaces/releases/download/v1.0/" in src.url


# --------------------------------------------------------------------------------------- helpers
def random_state(spec: Spec, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random tensors of the given shapes, scaled so that a deep network stays finite."""
    g = torch.Generator().manual_seed(seed)
    state = {}
    for k, shape in spec.items():
        if k.endswith("num_batches_tracked"):
            state[k] = torch.tensor(7, dtype=torch.int64)
        elif k.endswith("running_var"):
            state[k] = torch.rand(shape, generator=g) + 0.5
        elif k.endswith(".p"):
            state[k] = torch.full(shape, 3.0) + 0.2 * torch.rand(shape, generator=g)
        elif len(shape) >= 2:
            state[k] = torch.randn(shape, generator=g) / math.sqrt(math.prod(shape[1:]))
        elif k.endswith("weight"):  # batch/layer norm scale
            state[k] = 1.0 + 0.1 * torch.randn(shape, generator=g)
        else:
            state[k] = 0.1 * torch.randn(shape, generator=g)
    return state


def frames(n: int, w: int, h: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


def check_descriptors(m, x: np.ndarray, dim: int) -> np.ndarray:
    d = m.describe(x)
    assert d.shape == (len(x), dim) and d.dtype == np.float32 and np.isfinite(d).all()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(d, m.describe(x))  # deterministic
    assert m.metric == "l2"
    assert len({tuple(row) for row in d.round(6)}) == len(x)  # different frames, different descriptors
    return d


def assert_loaded(model: nn.Module, state: dict[str, torch.Tensor]) -> None:
    loaded = model.state_dict()
    assert set(loaded) == set(state)
    assert all(torch.equal(loaded[k].cpu(), state[k].float() if state[k].is_floating_point() else state[k])
               for k in state)


@pytest.fixture
def offline(tmp_path, monkeypatch):
    """An empty torch hub folder and no network."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(weight_files, "url_reachable", lambda url, timeout_s=5.0: False)

    def no_download(*args, **kwargs):
        raise urllib.error.URLError("network disabled by the test")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_download)
    return tmp_path / "torch" / "hub"


# ------------------------------------------------------------------------- CosPlace, EigenPlaces
@pytest.mark.parametrize("name", ["cosplace", "eigenplaces"])
def test_geolocalization_default_loads_the_published_file(name, offline, tmp_path):
    state = random_state(geolocalization_spec("ResNet50", 2048), seed=1)
    path = tmp_path / f"ResNet50_2048_{name}.pth"
    torch.save(state, path)  # the hub releases are plain state dicts
    m = create_method(name, {"weights_file": str(path), "width": 64, "height": 64})
    assert m.label == name and m.config.backbone == "ResNet50" and m.config.descriptor_dim == 2048
    assert_loaded(m.prepare(), state)
    d = check_descriptors(m, frames(3, 64, 64), 2048)
    again = create_method(name, {"weights_file": str(path), "width": 64, "height": 64, "batch_size": 1})
    np.testing.assert_allclose(again.describe(frames(3, 64, 64)), d, rtol=1e-4, atol=1e-5)


def test_geolocalization_forward_is_the_authors_formula(offline):
    """L2Norm over channels → GeM(p) → Linear → L2Norm, checked in numpy on the backbone's map."""
    state = random_state(geolocalization_spec("ResNet18", 256), seed=2)
    offline.joinpath("checkpoints").mkdir(parents=True)
    torch.save(state, offline / "checkpoints" / "ResNet18_256_cosplace.pth")  # found in the hub cache
    m = create_method("cosplace", {"backbone": "ResNet18", "descriptor_dim": 256, "width": 96, "height": 64})
    assert m.label == "cosplace (ResNet18/256)"
    x = frames(2, 96, 64, seed=3)
    net = m.prepare()
    t = cnn_features.frames_to_tensor(x, mean=cnn_features.IMAGENET_MEAN, std=cnn_features.IMAGENET_STD)
    with torch.no_grad():
        fmap = net.backbone(t).numpy().astype(np.float64)  # (2, 512, 2, 3)
    f = fmap / np.maximum(np.linalg.norm(fmap, axis=1, keepdims=True), 1e-12)
    p = float(state["aggregation.1.p"])
    gem = (np.maximum(f, 1e-6) ** p).mean(axis=(2, 3)) ** (1 / p)
    y = gem @ state["aggregation.3.weight"].double().numpy().T + state["aggregation.3.bias"].double().numpy()
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    np.testing.assert_allclose(m.describe(x), y, atol=2e-5)


def test_geolocalization_vgg16_variant_loads(offline, tmp_path):
    state = random_state(geolocalization_spec("VGG16", 512), seed=4)
    path = tmp_path / "VGG16_512_eigenplaces.pth"
    torch.save(state, path)
    m = create_method("eigenplaces", {"backbone": "VGG16", "descriptor_dim": 512, "weights_file": str(path),
                                      "width": 48, "height": 32})
    check_descriptors(m, frames(2, 48, 32), 512)


@pytest.mark.parametrize(
    "name, cfg, words",
    [
        ("cosplace", {"backbone": "ResNet34"}, ["ResNet34", "ResNet18", "ResNet152"]),
        ("eigenplaces", {"backbone": "ResNet152"}, ["ResNet152", "ResNet101"]),
        ("cosplace", {"backbone": "ResNet18", "descriptor_dim": 2048}, ["2048", "ResNet18", "512"]),
        ("eigenplaces", {"descriptor_dim": 32}, ["32", "128"]),
        ("cosplace", {"width": 16}, ["32"]),
        ("netvlad", {"weights": "pitts250k"}, ["pitts250k", "tokyotm"]),
        ("netvlad", {"weights": "nanne-pitts30k", "descriptor_dim": 4096}, ["4096", "32768"]),
        ("netvlad", {"descriptor_dim": 512}, ["512", "4096"]),
        ("mixvpr", {"descriptor_dim": 2048}, ["2048", "4096", "128"]),
        ("mixvpr", {"batch_size": 0}, ["batch_size"]),
    ],
)
def test_unpublished_variants_fail_in_one_line(name, cfg, words):
    with pytest.raises(ConfigError) as info:
        create_method(name, cfg)
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_a_file_of_another_variant_is_refused_by_name(offline, tmp_path):
    path = tmp_path / "ResNet18_512_cosplace.pth"
    torch.save(random_state(geolocalization_spec("ResNet18", 512)), path)
    m = create_method("cosplace", {"backbone": "ResNet18", "descriptor_dim": 256, "weights_file": str(path)})
    with pytest.raises(MethodError) as info:
        m.prepare()
    msg = str(info.value)
    assert "aggregation.3.weight (512, 512) vs (256, 512)" in msg and "ResNet18_256_cosplace.pth" in msg
    torch.save({"something": "else"}, path)
    with pytest.raises(MethodError, match="no state dict"):
        create_method("cosplace", {"backbone": "ResNet18", "descriptor_dim": 512, "weights_file": str(path)}).prepare()
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(MethodUnavailable, match="cannot read weights file"):
        create_method("cosplace", {"backbone": "ResNet18", "descriptor_dim": 512, "weights_file": str(path)}).prepare()


# -------------------------------------------------------------------------------------- NetVLAD
def test_netvlad_patchnetvlad_checkpoint_loads(offline, tmp_path):
    """``pitts_WPCA128.pth.tar``: a training checkpoint ({"state_dict", numpy best_score, …})."""
    state = random_state(netvlad_spec(128), seed=5)
    path = tmp_path / "pitts_WPCA128.pth.tar"
    torch.save({"epoch": 12, "state_dict": state, "recalls": {1: np.float64(0.8), 5: np.float64(0.9)},
                "best_score": np.float64(0.9), "optimizer": {"state": {}, "param_groups": [{"lr": 1e-4}]},
                "parallel": False}, path)
    m = create_method("netvlad", {"weights": "patchnetvlad-pitts30k", "descriptor_dim": 128,
                                  "weights_file": str(path), "width": 64, "height": 48})
    assert m.label == "netvlad (patchnetvlad-pitts30k, 128-D)"
    assert m.mean == cnn_features.IMAGENET_MEAN and m.std == cnn_features.IMAGENET_STD
    assert_loaded(m.prepare(), state)
    check_descriptors(m, frames(3, 64, 48), 128)


def test_netvlad_pytorch_netvlad_legacy_checkpoint_loads(offline, tmp_path):
    """Nanne's checkpoint (torch < 1.6 format, 32768-D); DataParallel's ``module.`` is tolerated."""
    state = random_state(netvlad_spec(None), seed=6)
    path = tmp_path / "checkpoint.pth.tar"
    parallel = {k.replace("encoder.", "encoder.module.").replace("pool.", "pool.module."): v for k, v in state.items()}
    torch.save({"epoch": 3, "state_dict": parallel, "best_score": np.float64(0.85)}, path,
               _use_new_zipfile_serialization=False)
    m = create_method("netvlad", {"weights": "nanne-pitts30k", "descriptor_dim": 32768, "weights_file": str(path),
                                  "width": 32, "height": 32})
    assert_loaded(m.prepare(), state)
    check_descriptors(m, frames(2, 32, 32), 32768)


def netvlad_reference_nanne(fmap: np.ndarray, conv_w: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """pytorch-NetVlad's ``NetVLAD.forward`` for one image, written in numpy (loop over clusters)."""
    d = fmap.shape[0]
    x = fmap.reshape(d, -1)
    x = x / np.linalg.norm(x, axis=0, keepdims=True)
    s = conv_w[:, :, 0, 0] @ x
    a = np.exp(s - s.max(0)) / np.exp(s - s.max(0)).sum(0)
    vlad = np.stack([((x - centroids[k][:, None]) * a[k]).sum(1) for k in range(len(centroids))])
    vlad /= np.linalg.norm(vlad, axis=1, keepdims=True)
    v = vlad.reshape(-1)
    return v / np.linalg.norm(v)


def test_netvlad_layer_is_pytorch_netvlads_formula():
    torch.manual_seed(0)
    layer = netvlad_mod.NetVLADLayer(num_clusters=5, dim=512)
    nn.init.normal_(layer.conv.weight)
    nn.init.normal_(layer.centroids, std=0.05)
    fmap = torch.randn(2, 512, 3, 4)
    with torch.no_grad():
        got = layer(fmap).numpy()
    for i in range(2):
        ref = netvlad_reference_nanne(fmap[i].double().numpy(), layer.conv.weight.detach().double().numpy(),
                                      layer.centroids.detach().double().numpy())
        np.testing.assert_allclose(got[i], ref, atol=1e-5)


def matlab_layers(pca_out: int, k: int = 64, seed: int = 7, full_convs: bool = True) -> list[dict]:
    """A NetVLAD MATLAB ``net.layers`` list like ``vd16_pitts30k_conv5_3_vlad_preL2_intra_white``."""
    rng = np.random.default_rng(seed)

    def cell(*arrays):
        c = np.empty(len(arrays), dtype=object)
        c[:] = list(arrays)
        return c

    layers, conv = [], 0
    blocks = [2, 2, 3, 3, 3]
    for b, n in enumerate(blocks, start=1):
        for j in range(1, n + 1):
            cin, cout = (VGG_IN[conv], VGG_OUT[conv]) if full_convs else (1, 1)
            w = (rng.standard_normal((3, 3, cin, cout)) / math.sqrt(9 * cin)).astype(np.float32)
            bias = (0.1 * rng.standard_normal(cout)).astype(np.float32)
            layers.append({"name": f"conv{b}_{j}", "type": "conv", "weights": cell(w, bias),
                           "pad": np.ones(4), "stride": np.ones(2)})
            conv += 1
            if not (b == 5 and j == n):
                layers.append({"name": f"relu{b}_{j}", "type": "relu", "leak": 0.0})
        if b < 5:
            layers.append({"name": f"pool{b}", "type": "pool", "method": "max", "pool": np.full(2, 2.0)})
    layers.append({"name": "preL2", "type": "normalize", "param": np.array([1024, 1e-12, 1, 0.5])})
    assign = rng.standard_normal((512, k)).astype(np.float32)
    offsets = (0.05 * rng.standard_normal((512, k))).astype(np.float32)
    layers.append({"name": "vlad:core", "type": "custom", "K": float(k), "D": 512.0, "weights": cell(assign, offsets)})
    layers.append({"name": "vlad:intranorm", "type": "normalize", "param": np.array([1024, 1e-12, 1, 0.5])})
    layers.append({"name": "postL2", "type": "custom"})
    wpca = (rng.standard_normal((1, 1, 512 * k, pca_out)) / math.sqrt(512 * k)).astype(np.float32)
    bias = (0.01 * rng.standard_normal(pca_out)).astype(np.float32)
    layers.append({"name": "WPCA", "type": "conv", "weights": cell(wpca, bias), "pad": 0.0, "stride": np.ones(2)})
    layers.append({"name": "finalL2", "type": "custom"})
    return layers


def write_matlab(path: Path, layers: list[dict], average_rgb=(122.6, 116.7, 104.0)) -> None:
    from scipy.io import savemat

    cells = np.empty(len(layers), dtype=object)
    cells[:] = layers
    average = np.broadcast_to(np.asarray(average_rgb, np.float32), (4, 4, 3)).copy()  # an average image
    savemat(str(path), {"net": {"layers": cells, "meta": {"normalization": {"averageImage": average}}}})


def test_netvlad_matlab_file_loads_and_sets_its_average_image(offline, tmp_path):
    """hloc's ``Pitts30K_struct.mat`` layout (published conv and VLAD shapes; WPCA reduced to 16
    outputs to keep the file small: the published 1×1×32768×4096 is 512 MiB)."""
    layers = matlab_layers(pca_out=16)
    offline.joinpath("netvlad").mkdir(parents=True)
    path = offline / "netvlad" / "VGG16-NetVLAD-Pitts30K.mat"  # where hloc and VPR-methods-evaluation keep it
    write_matlab(path, layers)
    m = create_method("netvlad", {"descriptor_dim": 32768, "width": 32, "height": 32})
    net = m.prepare()  # found in the hub folder, no network
    assert m.mean == pytest.approx(tuple(v / 255 for v in (122.6, 116.7, 104.0)), abs=1e-6)
    assert m.std == (1 / 255,) * 3
    assert not hasattr(net, "WPCA")
    w = layers[0]["weights"][0]  # conv1_1, 3×3×3×64 (S×S×IN×OUT)
    np.testing.assert_array_equal(net.encoder[0].weight.numpy(), w.transpose(3, 2, 0, 1))
    assert layers[-7]["name"] == "conv5_3"
    np.testing.assert_array_equal(net.encoder[28].bias.numpy(), layers[-7]["weights"][1])
    np.testing.assert_array_equal(net.pool.centroids.numpy(), -layers[-5]["weights"][1].T)
    check_descriptors(m, frames(2, 32, 32), 32768)
    # The whitened variant needs the 4096-output WPCA layer: this file's is refused by name.
    with pytest.raises(MethodError) as info:
        create_method("netvlad", {"width": 32, "height": 32}).prepare()
    assert "WPCA.0.weight (16, 32768, 1, 1) vs (4096, 32768, 1, 1)" in str(info.value)


def test_netvlad_matlab_conversion_is_the_matlab_network():
    """VLAD + whitening of a converted MATLAB struct equal the MATLAB/netvlad_tf_open computation:
    residuals to the *added* offsets, intra-normalisation, the dimension-major vector, ``Wᵀv + b``."""
    k, pca = 4, 8
    layers = matlab_layers(pca_out=pca, k=k, full_convs=False)
    net_struct = SimpleNamespace(
        layers=[SimpleNamespace(**{kk: v for kk, v in layer.items()}) for layer in layers],
        meta=SimpleNamespace(normalization=SimpleNamespace(averageImage=np.array([1.0, 2.0, 3.0]))))
    for layer in net_struct.layers:  # loadmat(squeeze_me=True) squeezes the 1×1×(D·K)×P WPCA weights
        if layer.name == "WPCA":
            squeezed = np.empty(2, dtype=object)
            squeezed[0], squeezed[1] = layer.weights[0].squeeze(), layer.weights[1]
            layer.weights = squeezed
    state, average = netvlad_mod.matlab_state_dict(net_struct, pca)
    np.testing.assert_array_equal(average, [1.0, 2.0, 3.0])
    net = netvlad_mod.NetVLADNet(pca, num_clusters=k)
    net.pool.load_state_dict({n.removeprefix("pool."): v for n, v in state.items() if n.startswith("pool.")})
    net.WPCA.load_state_dict({n.removeprefix("WPCA."): v for n, v in state.items() if n.startswith("WPCA.")})
    fmap = torch.randn(1, 512, 3, 5, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        got = net.aggregate(fmap).numpy()[0]
    a_w, offsets = (np.asarray(w, np.float64) for w in layers[-5]["weights"])  # D × K each
    wpca, bias = layers[-2]["weights"][0].squeeze().astype(np.float64), layers[-2]["weights"][1].astype(np.float64)
    x = fmap[0].double().numpy().reshape(512, -1)
    x = x / np.linalg.norm(x, axis=0, keepdims=True)                       # preL2
    s = a_w.T @ x
    a = np.exp(s - s.max(0)) / np.exp(s - s.max(0)).sum(0)                 # soft assignment (K × N)
    v = np.einsum("kn,dkn->dk", a, x[:, None, :] + offsets[:, :, None])   # D × K, offsets added
    v /= np.linalg.norm(v, axis=0, keepdims=True)                         # intra-normalisation
    v = v.reshape(-1)                                                     # index d·K + k
    v /= np.linalg.norm(v)
    y = wpca.T @ v + bias
    np.testing.assert_allclose(got, y / np.linalg.norm(y), atol=1e-5)


# --------------------------------------------------------------------------------------- MixVPR
def test_mixvpr_default_loads_the_published_file(offline, tmp_path):
    state = random_state(mixvpr_spec(1024, 4), seed=8)
    path = tmp_path / "resnet50_MixVPR_4096_channels(1024)_rows(4).ckpt"
    torch.save(state, path)
    m = create_method("mixvpr", {"weights_file": str(path), "batch_size": 2})
    assert m.input_size == (320, 320) and m.label == "mixvpr"
    net = m.prepare()
    assert_loaded(net, state)
    x = frames(2, 320, 320, seed=9)
    d = check_descriptors(m, x, 4096)
    # The aggregator is the authors' formula: mixers over the 400 positions, channel then row projection.
    t = cnn_features.frames_to_tensor(x, mean=cnn_features.IMAGENET_MEAN, std=cnn_features.IMAGENET_STD)
    with torch.no_grad():
        fmap = net.backbone(t).double().numpy()
    assert fmap.shape == (2, 1024, 20, 20)
    z = fmap.reshape(2, 1024, 400)
    sd = {k: v.double().numpy() for k, v in state.items()}
    for i in range(4):
        p = f"aggregator.mix.{i}.mix"
        ln = (z - z.mean(-1, keepdims=True)) / np.sqrt(z.var(-1, keepdims=True) + 1e-5) * sd[f"{p}.0.weight"] + sd[f"{p}.0.bias"]
        z = z + np.maximum(ln @ sd[f"{p}.1.weight"].T + sd[f"{p}.1.bias"], 0) @ sd[f"{p}.3.weight"].T + sd[f"{p}.3.bias"]
    z = (z.transpose(0, 2, 1) @ sd["aggregator.channel_proj.weight"].T + sd["aggregator.channel_proj.bias"]).transpose(0, 2, 1)
    z = (z @ sd["aggregator.row_proj.weight"].T + sd["aggregator.row_proj.bias"]).reshape(2, -1)
    np.testing.assert_allclose(d, z / np.linalg.norm(z, axis=1, keepdims=True), atol=2e-5)


def test_mixvpr_small_variant_from_the_hub_folder(offline):
    offline.joinpath("checkpoints").mkdir(parents=True)
    state = random_state(mixvpr_spec(64, 2), seed=10)
    torch.save(state, offline / "checkpoints" / "resnet50_MixVPR_128_channels(64)_rows(2).ckpt")
    m = create_method("mixvpr", {"descriptor_dim": 128})
    assert m.label == "mixvpr (128-D)"
    assert_loaded(m.prepare(), state)
    d = m.describe(frames(1, 320, 320))
    assert d.shape == (1, 128) and d.dtype == np.float32 and abs(np.linalg.norm(d) - 1) < 1e-5


# ------------------------------------------------------------------------- missing weights: skip
EXPECTED = {  # method → (file name in the hub folder, where to get it)
    "netvlad": ("netvlad/VGG16-NetVLAD-Pitts30K.mat", "https://cvg-data.inf.ethz.ch/hloc/netvlad/Pitts30K_struct.mat"),
    "cosplace": ("checkpoints/ResNet50_2048_cosplace.pth",
                 "https://github.com/gmberton/CosPlace/releases/download/v1.0/ResNet50_2048_cosplace.pth"),
    "eigenplaces": ("checkpoints/ResNet50_2048_eigenplaces.pth",
                    "https://github.com/gmberton/EigenPlaces/releases/download/v1.0/ResNet50_2048_eigenplaces.pth"),
    "mixvpr": ("checkpoints/resnet50_MixVPR_4096_channels(1024)_rows(4).ckpt",
               "https://drive.google.com/file/d/1vuz3PvnR7vxnDDLQrdHJaOA04SQrtk5L/view"),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_missing_weights_are_one_line_unavailable(name, offline, tmp_path):
    rel, url = EXPECTED[name]
    m = create_method(name)  # creating it needs no weights
    with pytest.raises(MethodUnavailable) as info:
        m.prepare()
    msg = str(info.value)
    assert "\n" not in msg and str(offline / rel) in msg and url in msg and f"--set {name}.weights_file=PATH" in msg
    with pytest.raises(MethodUnavailable):
        m.describe(frames(1, *m.input_size))
    missing = tmp_path / "nowhere" / "w.pth"
    with pytest.raises(MethodUnavailable) as info:
        create_method(name, {"weights_file": str(missing)}).prepare()
    assert str(missing) in str(info.value) and url in str(info.value) and "\n" not in str(info.value)
    reason = method_class(name).availability()
    assert reason and str(offline / rel) in reason and "weights_file" in reason and "\n" not in reason
    (offline / rel).parent.mkdir(parents=True, exist_ok=True)
    (offline / rel).write_bytes(b"")
    assert method_class(name).availability() is None


def test_direct_urls_are_downloaded_into_the_hub_folder_when_online(offline, monkeypatch):
    state = random_state(geolocalization_spec("ResNet18", 32), seed=11)
    fetched = []

    def fake_download(url, dst, progress=True):
        fetched.append(url)
        torch.save(state, dst)

    monkeypatch.setattr(weight_files, "url_reachable", lambda url, timeout_s=5.0: True)
    monkeypatch.setattr(torch.hub, "download_url_to_file", fake_download)
    m = create_method("cosplace", {"backbone": "ResNet18", "descriptor_dim": 32, "width": 32, "height": 32})
    assert_loaded(m.prepare(), state)
    assert fetched == ["https://github.com/gmberton/CosPlace/releases/download/v1.0/ResNet18_32_cosplace.pth"]
    assert (offline / "checkpoints" / "ResNet18_32_cosplace.pth").is_file()
    # A failed download is unavailable, in one line; Google Drive files are never fetched.
    monkeypatch.setattr(torch.hub, "download_url_to_file",
                        lambda *a, **k: (_ for _ in ()).throw(urllib.error.URLError("reset by peer")))
    with pytest.raises(MethodUnavailable, match="downloading .*reset by peer"):
        create_method("eigenplaces").prepare()
    with pytest.raises(MethodUnavailable, match="Google Drive"):
        create_method("mixvpr").prepare()
    assert len(fetched) == 1


def test_fingerprint_follows_the_variant_and_the_weights_file(tmp_path):
    path = tmp_path / "w.pth"
    base = create_method("cosplace").fingerprint()
    assert create_method("cosplace", {"descriptor_dim": 512}).fingerprint() != base
    assert create_method("eigenplaces").fingerprint() != base
    path.write_bytes(b"one")
    one = create_method("cosplace", {"weights_file": str(path)}).fingerprint()
    path.write_bytes(b"other")
    os.utime(path, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert create_method("cosplace", {"weights_file": str(path)}).fingerprint() != one
    assert create_method("cosplace", seed=3).fingerprint() == base  # pretrained: the seed does not matter


def test_runner_skips_each_missing_baseline_and_runs_a_loaded_one(offline, tmp_path):
    import pandas as pd

    import vprbench.engine.runner as runner_mod
    from vprbench.engine.config import build_config
    import cv2

    route = tmp_path / "route"
    rng = np.random.default_rng(0)
    places = rng.integers(0, 256, (12, 24, 32, 3), dtype=np.uint8)
    for k, condition in enumerate(("day", "night")):
        (route / condition).mkdir(parents=True)
        for i, img in enumerate(places):
            cv2.imwrite(str(route / condition / f"{i:04d}.png"), (img * (1 - 0.3 * k)).astype(np.uint8))
    path = tmp_path / "ResNet18_256_eigenplaces.pth"
    torch.save(random_state(geolocalization_spec("ResNet18", 256), seed=12), path)
    overrides = ["dataset.tolerance=1", "eigenplaces.backbone=ResNet18", "eigenplaces.descriptor_dim=256",
                 f"eigenplaces.weights_file={path}", "eigenplaces.width=32", "eigenplaces.height=32"]
    cfg = build_config(None, overrides, methods=["netvlad", "cosplace", "mixvpr", "eigenplaces"], datasets=[str(route)])
    summary = runner_mod.run(cfg, tmp_path / "out")
    meth = pd.read_csv(summary.path / "methods.csv", keep_default_na=False).set_index("method")
    for name in ("netvlad", "cosplace", "mixvpr"):
        assert meth.loc[name, "status"] == "skipped"
        assert EXPECTED[name][0].split("/")[-1] in meth.loc[name, "reason"]
    assert meth.loc["eigenplaces", "status"] == "ok" and int(meth.loc["eigenplaces", "descriptor_dim"]) == 256
    assert len(summary.skipped) == 3 and not summary.failed
    assert set(pd.read_csv(summary.path / "metrics.csv")["method"]) == {"eigenplaces"}
