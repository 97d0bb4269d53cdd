"""The DINOv2-era pretrained baselines ``salad``, ``boq``, ``megaloc`` and ``anyloc``.

The published files cannot be downloaded here, so each test writes a file with the *published* keys
and shapes and random values. The layouts below are written from the authors' code, independently of
vprbench's modules (a module named or nested differently, a missing layer or another shape fails here):

- DINOv2 (facebookresearch/dinov2 ``DinoVisionTransformer`` as ``hub/backbones.py`` builds it:
  ``img_size=518``, ``patch_size=14``, ``init_values=1.0``, ``block_chunks=0``): ``cls_token``,
  ``pos_embed`` (1, 1370, D), ``mask_token``, ``patch_embed.proj``, ``blocks.{i}.{norm1, attn.qkv,
  attn.proj, ls1.gamma, norm2, mlp.fc1, mlp.fc2, ls2.gamma}`` (ViT-g: ``mlp.w12``/``mlp.w3``,
  ``SwiGLUFFNFused``), ``norm``.
- SALAD (serizba/salad ``hubconf.dinov2_salad``, ``models/backbones/dinov2.py``,
  ``models/aggregators/salad.py``): ``backbone.model.`` + the ViT-B; ``aggregator.token_features.{0,2}``,
  ``aggregator.{cluster_features,score}.{0,3}`` (1×1 convs), ``aggregator.dust_bin`` ().
- MegaLoc (gmberton/MegaLoc ``megaloc_model.py`` at 1af071c; 0a6789f for ``megaloc.torch``):
  ``backbone.`` + the ViT-B without ``mask_token`` (v1.0: ``backbone.model.`` with it),
  ``aggregator.agg.`` = SALAD's with 256-D clusters, ``aggregator.linear`` (8448, 16640).
- BoQ (amaralibey/Bag-of-Queries ``hubconf.py``, ``src/backbones.py``, ``src/boq.py`` at 1a4965e):
  ``backbone.dino.`` + the ViT-B, or ``backbone.net.{0,1,4,5,6}`` = ResNet-50 conv1, bn1,
  layer1…layer3; ``aggregator.proj_c`` 3×3, ``norm_input``, ``boqs.{0,1}.{encoder (torch
  TransformerEncoderLayer), queries (1, 64, P), self_attn, norm_q, cross_attn, norm_out}``, ``fc`` (32, 128).
- AnyLoc (AnyLoc/DINO ``hubconf.py``, ``model_wrapper.py``, ``dinov2_extractor.py``, ``utilities.py`` at
  eea7d4c): the plain official ViT-g/14 file, and a (32, 1536) tensor per domain vocabulary.

Parity of the forward passes with the authors' own code is ``tests/test_dinov2_authors_parity.py``.
"""
from __future__ import annotations

import math
import os
import shutil
import time
import urllib.error
from pathlib import Path

import numpy as np
import pytest
import torch
import torchvision
from torch import nn

from vprbench.errors import ConfigError, MethodError, MethodUnavailable
from vprbench.methods import anyloc as anyloc_mod
from vprbench.methods import cnn_features, weight_files
from vprbench.methods import dinov2_backbone as vit_mod
from vprbench.plugins.method_registry import create_method, method_class
from vprbench.testing import check_method

Spec = dict[str, tuple[int, ...]]


# ---------------------------------------------------------------------------- published layouts
def vit_spec(prefix: str = "", *, dim: int = 768, depth: int = 12, swiglu_hidden: int = 0,
             mask_token: bool = True) -> Spec:
    """Keys and shapes of ``dinov2_vit*14_pretrain.pth`` under ``prefix``."""
    s: Spec = {"cls_token": (1, 1, dim), "pos_embed": (1, 1 + 37 * 37, dim), "patch_embed.proj.weight": (dim, 3, 14, 14),
               "patch_embed.proj.bias": (dim,), "norm.weight": (dim,), "norm.bias": (dim,)}
    if mask_token:
        s["mask_token"] = (1, dim)
    for i in range(depth):
        b = f"blocks.{i}."
        for norm in ("norm1", "norm2"):
            s.update({f"{b}{norm}.weight": (dim,), f"{b}{norm}.bias": (dim,)})
        s.update({f"{b}attn.qkv.weight": (3 * dim, dim), f"{b}attn.qkv.bias": (3 * dim,), f"{b}attn.proj.weight": (dim, dim),
                  f"{b}attn.proj.bias": (dim,), f"{b}ls1.gamma": (dim,), f"{b}ls2.gamma": (dim,)})
        if swiglu_hidden:
            s.update({f"{b}mlp.w12.weight": (2 * swiglu_hidden, dim), f"{b}mlp.w12.bias": (2 * swiglu_hidden,),
                      f"{b}mlp.w3.weight": (dim, swiglu_hidden), f"{b}mlp.w3.bias": (dim,)})
        else:
            s.update({f"{b}mlp.fc1.weight": (4 * dim, dim), f"{b}mlp.fc1.bias": (4 * dim,),
                      f"{b}mlp.fc2.weight": (dim, 4 * dim), f"{b}mlp.fc2.bias": (dim,)})
    return {prefix + k: v for k, v in s.items()}


def salad_aggregator_spec(prefix: str, cluster_dim: int) -> Spec:
    s: Spec = {"token_features.0.weight": (512, 768), "token_features.0.bias": (512,),
               "token_features.2.weight": (256, 512), "token_features.2.bias": (256,), "dust_bin": ()}
    for name, out in (("cluster_features", cluster_dim), ("score", 64)):
        s.update({f"{name}.0.weight": (512, 768, 1, 1), f"{name}.0.bias": (512,),
                  f"{name}.3.weight": (out, 512, 1, 1), f"{name}.3.bias": (out,)})
    return {prefix + k: v for k, v in s.items()}


def salad_spec() -> Spec:
    """``dino_salad.ckpt``."""
    return {**vit_spec("backbone.model."), **salad_aggregator_spec("aggregator.", 128)}


def megaloc_spec(v1: bool = False) -> Spec:
    """``model.safetensors`` (Hugging Face) or, ``v1``, ``megaloc.torch`` (v1.0 release)."""
    backbone = vit_spec("backbone.model.") if v1 else vit_spec("backbone.", mask_token=False)
    return {**backbone, **salad_aggregator_spec("aggregator.agg.", 256),
            "aggregator.linear.weight": (8448, 64 * 256 + 256), "aggregator.linear.bias": (8448,)}


def boq_spec(backbone: str) -> Spec:
    """``dinov2_12288.pth`` / ``resnet50_16384.pth``."""
    if backbone == "dinov2":
        s, channels, p = vit_spec("backbone.dino."), 768, 384
    else:
        with torch.device("meta"):
            r = torchvision.models.resnet50()
        s = {}
        for index, part in ((0, "conv1"), (1, "bn1"), (4, "layer1"), (5, "layer2"), (6, "layer3")):
            s.update({f"backbone.net.{index}.{k}": tuple(v.shape) for k, v in getattr(r, part).state_dict().items()})
        channels, p = 1024, 512
    a = "aggregator."
    s.update({f"{a}proj_c.weight": (p, channels, 3, 3), f"{a}proj_c.bias": (p,), f"{a}norm_input.weight": (p,),
              f"{a}norm_input.bias": (p,), f"{a}fc.weight": (32, 128), f"{a}fc.bias": (32,)})
    for i in range(2):
        b = f"{a}boqs.{i}."
        s[f"{b}queries"] = (1, 64, p)
        for attn in ("encoder.self_attn", "self_attn", "cross_attn"):
            s.update({f"{b}{attn}.in_proj_weight": (3 * p, p), f"{b}{attn}.in_proj_bias": (3 * p,),
                      f"{b}{attn}.out_proj.weight": (p, p), f"{b}{attn}.out_proj.bias": (p,)})
        s.update({f"{b}encoder.linear1.weight": (4 * p, p), f"{b}encoder.linear1.bias": (4 * p,),
                  f"{b}encoder.linear2.weight": (p, 4 * p), f"{b}encoder.linear2.bias": (p,)})
        for norm in ("encoder.norm1", "encoder.norm2", "norm_q", "norm_out"):
            s.update({f"{b}{norm}.weight": (p,), f"{b}{norm}.bias": (p,)})
    return s


VITG = {"dim": 1536, "depth": 40, "swiglu_hidden": 4096}  # dinov2 vit_giant2, ffn_layer="swiglufused"


def test_layout_anchors_from_the_authors_code():
    """Counts from the official models built with ``pretrained=False`` (dinov2 b8931f7), so that the
    layouts above cannot drift: ViT-B/14 86,580,480 parameters in 175 tensors, ViT-g/14 1,136,480,768."""
    b = vit_spec()
    assert len(b) == 175 and sum(math.prod(v) for v in b.values()) == 86_580_480
    g = vit_spec(**VITG)
    assert len(g) == 567 and sum(math.prod(v) for v in g.values()) == 1_136_480_768
    assert (int(1536 * 4 * 2 / 3) + 7) // 8 * 8 == 4096  # SwiGLUFFNFused's hidden width
    assert len(salad_spec()) == 175 + 13 and len(megaloc_spec()) == 174 + 15 and len(megaloc_spec(v1=True)) == 190
    assert boq_spec("resnet50")["backbone.net.6.5.conv3.weight"] == (1024, 256, 1, 1)
    assert not any(".layer4." in k or "net.7" in k for k in boq_spec("resnet50"))
    assert len(boq_spec("dinov2")) == 175 + 6 + 2 * 25


VARIANTS = [
    ("salad", {}, salad_spec()),
    ("boq", {}, boq_spec("dinov2")),
    ("boq", {"backbone": "resnet50"}, boq_spec("resnet50")),
    ("megaloc", {}, megaloc_spec()),
    ("anyloc", {}, vit_spec(**VITG)),
]


@pytest.mark.parametrize("name, config, spec", VARIANTS, ids=[f"{n}-{'-'.join(c.values()) or 'default'}"
                                                           for n, c, _ in VARIANTS])
def test_every_published_variant_has_the_published_layout(name, config, spec):
    m = create_method(name, config)
    with torch.device("meta"):
        model = m.build_model()
    got = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert sorted(set(spec) - set(got)) == [] and sorted(set(got) - set(spec)) == []
    assert {k: v for k, v in got.items() if spec[k] != v} == {}


#: AnyLoc/DINO hubconf.AVAIL_VLADCC_FILES and BASER_URL.
ANYLOC_VOCABULARIES = [f"dinov2_vitg14_l31_value_c32_{d}_c_centers.pt"
                       for d in ("indoor", "urban", "aerial", "structured", "unstructured", "global")]


def test_published_files_and_urls_are_the_authors(offline):
    rows = {
        ("salad", ()): ("checkpoints/dino_salad.ckpt",
                        "https://github.com/serizba/salad/releases/download/v1.0.0/dino_salad.ckpt"),
        ("boq", ()): ("checkpoints/dinov2_12288.pth",
                      "https://github.com/amaralibey/Bag-of-Queries/releases/download/v1.0/dinov2_12288.pth"),
        ("boq", (("backbone", "resnet50"),)): (
            "checkpoints/resnet50_16384.pth",
            "https://github.com/amaralibey/Bag-of-Queries/releases/download/v1.0/resnet50_16384.pth"),
        ("megaloc", ()): ("megaloc/model.safetensors", "https://huggingface.co/gberton/MegaLoc/resolve/main/model.safetensors"),
        ("megaloc", (("weights", "github-v1"),)): (
            "checkpoints/megaloc.torch", "https://github.com/gmberton/MegaLoc/releases/download/v1.0/megaloc.torch"),
        ("anyloc", ()): ("checkpoints/dinov2_vitg14_pretrain.pth",
                         "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitg14/dinov2_vitg14_pretrain.pth"),
    }
    for (name, cfg), (rel, url) in rows.items():
        src = create_method(name, dict(cfg)).weights_source()
        assert (src.cache_path, src.url, src.file_name, src.direct) == (offline / rel, url, Path(rel).name, True)
    for domain in anyloc_mod.DOMAINS:
        src = create_method("anyloc", {"domain": domain}).vocabulary_source()
        assert src.file_name in ANYLOC_VOCABULARIES and src.file_name.split("_")[5] == domain
        assert src.url == f"https://github.com/AnyLoc/DINO/releases/download/v1/{src.file_name}"
        assert src.cache_path == offline / "checkpoints" / "anyloc_files" / src.file_name
    assert len(anyloc_mod.DOMAINS) == len(ANYLOC_VOCABULARIES)
    assert create_method("salad").input_size == (322, 322) and create_method("megaloc").input_size == (322, 322)
    assert create_method("boq").input_size == (322, 322)
    assert create_method("boq", {"backbone": "resnet50"}).input_size == (384, 384)
    assert create_method("anyloc").input_size == (322, 322)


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
        elif len(shape) >= 2:
            state[k] = torch.randn(shape, generator=g) / math.sqrt(math.prod(shape[1:]))
        elif k.endswith("weight"):  # norm scales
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
    assert np.array_equal(d, m.describe(x))
    assert m.metric == "l2"
    assert len({tuple(row) for row in d.round(6)}) == len(x)
    return d


def assert_loaded(model: nn.Module, state: dict[str, torch.Tensor]) -> None:
    loaded = model.state_dict()
    assert set(loaded) == set(state)
    assert all(torch.equal(loaded[k].cpu(), state[k]) for k in state)


@pytest.fixture
def offline(tmp_path, monkeypatch):
    """An empty torch hub folder and no network; the (large) files written there are removed after the test."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(weight_files, "url_reachable", lambda url, timeout_s=5.0: False)

    def no_download(*args, **kwargs):
        raise urllib.error.URLError("network disabled by the test")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_download)
    yield tmp_path / "torch" / "hub"
    shutil.rmtree(tmp_path, ignore_errors=True)


def save(state: dict[str, torch.Tensor], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)
    return path


# ------------------------------------------------------------------------------------------ SALAD
def test_salad_loads_the_published_file_and_meets_the_contract(offline, tmp_path):
    state = random_state(salad_spec(), seed=1)
    path = save(state, tmp_path / "dino_salad.ckpt")
    config = {"weights_file": str(path), "width": 126, "height": 112, "batch_size": 4}  # 72 patches > 64 clusters
    m = create_method("salad", config)
    assert m.input_size == (126, 112) and m.label == "salad"
    assert_loaded(m.prepare(), state)
    check_descriptors(m, frames(3, 126, 112), 8448)
    report = check_method("salad", config=config)
    assert report["shape"] == (6, 8448) and "batch-independent" in report["checks"]


def salad_sinkhorn_reference(scores: np.ndarray, dust_bin: float, iters: int = 3) -> np.ndarray:
    """serizba/salad ``models/aggregators/salad.py`` ``get_matching_probs`` + ``log_otp_solver`` (OpenGlue's),
    for one image, in numpy."""
    m, n = scores.shape
    s = np.vstack([scores, np.full((1, n), dust_bin)])
    norm = -np.log(n + m)
    log_a, log_b = np.full(m + 1, norm), np.full(n, norm)
    log_a[-1] += np.log(n - m)
    u, v = np.zeros(m + 1), np.zeros(n)

    def logsumexp(x, axis):
        top = x.max(axis=axis, keepdims=True)
        return (top + np.log(np.exp(x - top).sum(axis=axis, keepdims=True))).squeeze(axis)

    for _ in range(iters):
        u = log_a - logsumexp(s + v[None, :], 1)
        v = log_b - logsumexp(s + u[:, None], 0)
    return s + u[:, None] + v[None, :] - norm


def test_salad_sinkhorn_is_the_authors_solver():
    from vprbench.methods.salad import sinkhorn_log_assignment

    g = torch.Generator().manual_seed(0)
    scores = 4.0 * torch.randn(2, 64, 90, generator=g, dtype=torch.float64)  # trained scores are far from 0
    got = sinkhorn_log_assignment(scores, torch.tensor(0.7, dtype=torch.float64)).numpy()
    for i in range(2):
        np.testing.assert_allclose(got[i], salad_sinkhorn_reference(scores[i].numpy(), 0.7), atol=1e-10)
    # Many iterations reach the marginals the solver is built for: column sums 1/(m+n) · (m+n) = 1.
    p = np.exp(sinkhorn_log_assignment(scores, torch.tensor(0.7, dtype=torch.float64), iters=200).numpy())
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-8)
    np.testing.assert_allclose(p[:, :-1].sum(2), 1.0, atol=1e-6)
    np.testing.assert_allclose(p[:, -1].sum(1), 90 - 64, atol=1e-6)


# -------------------------------------------------------------------------------------------- BoQ
def test_boq_dinov2_from_the_hub_folder_uses_the_last_block_before_the_norm(offline):
    state = random_state(boq_spec("dinov2"), seed=2)
    save(state, offline / "checkpoints" / "dinov2_12288.pth")
    m = create_method("boq", {"width": 42, "height": 56})
    net = m.prepare()  # found in the hub folder, no network
    assert_loaded(net, state)
    x = frames(2, 42, 56, seed=3)
    d = check_descriptors(m, x, 12288)
    with torch.no_grad():  # the file's final norm is not part of the authors' forward
        net.backbone.dino.norm.weight.mul_(3.0)
        net.backbone.dino.norm.bias.add_(1.0)
    np.testing.assert_array_equal(m.describe(x), d)


def test_boq_resnet50_variant(offline, tmp_path):
    state = random_state(boq_spec("resnet50"), seed=4)
    path = save(state, tmp_path / "resnet50_16384.pth")
    m = create_method("boq", {"backbone": "resnet50", "weights_file": str(path), "width": 64, "height": 48})
    assert m.label == "boq (resnet50)"
    assert_loaded(m.prepare(), state)
    check_descriptors(m, frames(2, 64, 48), 16384)
    assert create_method("boq", {"backbone": "resnet50", "width": 100}).input_size == (100, 384)


# ---------------------------------------------------------------------------------------- MegaLoc
def test_megaloc_loads_both_publications_to_the_same_network(offline, tmp_path):
    from safetensors.torch import save_file

    state = random_state(megaloc_spec(), seed=5)
    (offline / "megaloc").mkdir(parents=True)
    save_file(state, str(offline / "megaloc" / "model.safetensors"))
    m = create_method("megaloc", {"width": 126, "height": 112})
    assert_loaded(m.prepare(), state)
    x = frames(2, 126, 112, seed=6)
    d = check_descriptors(m, x, 8448)
    # The v1.0 release: the official hub ViT under backbone.model, with its mask token.
    v1 = {("backbone.model." + k[len("backbone."):] if k.startswith("backbone.") else k): v for k, v in state.items()}
    v1["backbone.model.mask_token"] = torch.randn(1, 768)
    assert set(v1) == set(megaloc_spec(v1=True))
    path = save(v1, tmp_path / "megaloc.torch")
    again = create_method("megaloc", {"weights": "github-v1", "weights_file": str(path), "width": 126, "height": 112})
    assert_loaded(again.prepare(), state)
    np.testing.assert_array_equal(again.describe(x), d)
    v1["backbone.model.mask_token"] = torch.randn(1, 384)
    save(v1, path)
    with pytest.raises(MethodError, match="mask_token of shape"):
        create_method("megaloc", {"weights_file": str(path)}).prepare()
    damaged = tmp_path / "model.safetensors"
    damaged.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(MethodUnavailable, match="cannot read weights file"):
        create_method("megaloc", {"weights_file": str(damaged)}).prepare()


# ----------------------------------------------------------------------------------------- AnyLoc
SMALL_G = vit_mod.ViTArch(64, 3, 2, "swiglu")  # a ViT of ViT-g's kind (SwiGLU), small enough for a test


def anyloc_vlad_reference(desc: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """AnyLoc/DINO ``utilities.VLAD.generate`` for one image, in numpy with its loop over clusters."""
    x = desc / np.linalg.norm(desc, axis=1, keepdims=True)
    labels = (x @ (centers / np.linalg.norm(centers, axis=1, keepdims=True)).T).argmax(1)
    v = np.zeros_like(centers)
    for k in range(len(centers)):
        v[k] = (x[labels == k] - centers[k]).sum(0)
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    v = v.reshape(-1)
    return v / np.linalg.norm(v)


@pytest.fixture
def small_anyloc(offline, monkeypatch):
    """The published ViT-g/14 (4.4 GB) replaced by :data:`SMALL_G`, read at block 2 of 3; its file and an
    ``indoor`` vocabulary in the hub folder under the published names."""
    monkeypatch.setitem(vit_mod.ARCHS, "vitg14", SMALL_G)
    monkeypatch.setattr(anyloc_mod, "LAYER", 2)
    state = random_state(vit_spec(dim=64, depth=3, swiglu_hidden=(int(64 * 4 * 2 / 3) + 7) // 8 * 8), seed=7)
    save(state, offline / "checkpoints" / "dinov2_vitg14_pretrain.pth")
    centers = 0.1 * torch.randn(32, 64, generator=torch.Generator().manual_seed(8))
    save(centers, offline / "checkpoints" / "anyloc_files" / "dinov2_vitg14_l31_value_c32_indoor_c_centers.pt")
    return state, centers


def test_anyloc_describes_with_the_domain_vocabulary(small_anyloc):
    state, centers = small_anyloc
    m = create_method("anyloc", {"domain": "indoor", "width": 42, "height": 56})
    assert m.label == "anyloc (indoor)"
    net = m.prepare()
    assert_loaded(net, state)
    assert torch.equal(net.centers, centers)
    x = frames(2, 42, 56, seed=9)
    d = check_descriptors(m, x, 32 * 64)
    # The facet is what the authors' forward hook on blocks[31].attn.qkv sees (here block 2).
    seen = []
    hook = net.blocks[2].attn.qkv.register_forward_hook(lambda mod, inp, out: seen.append(out))
    t = cnn_features.frames_to_tensor(x, mean=cnn_features.IMAGENET_MEAN, std=cnn_features.IMAGENET_STD)
    with torch.no_grad():
        net.forward_tokens(t)
    hook.remove()
    values = seen[0][:, 1:, 2 * 64:].double().numpy()  # patches only, the value third
    for i in range(2):
        np.testing.assert_allclose(d[i], anyloc_vlad_reference(values[i], centers.double().numpy()), atol=1e-5)
    assert check_method("anyloc", config={"domain": "indoor", "width": 42, "height": 42})["shape"] == (6, 2048)


def test_anyloc_vocabulary_is_checked_and_named(small_anyloc, tmp_path):
    with pytest.raises(MethodUnavailable) as info:  # the urban vocabulary is not there
        create_method("anyloc").prepare()
    msg = str(info.value)
    assert "\n" not in msg and "dinov2_vitg14_l31_value_c32_urban_c_centers.pt" in msg
    assert "https://github.com/AnyLoc/DINO/releases/download/v1/" in msg and "--set anyloc.vocabulary_file=PATH" in msg
    assert "it also needs" not in msg  # the ViT is there
    bad = save(torch.zeros(16, 64), tmp_path / "c_centers.pt")
    with pytest.raises(MethodError, match=r"\(16, 64\) tensor, not the 32×64 cluster centres"):
        create_method("anyloc", {"vocabulary_file": str(bad), "width": 42, "height": 42}).prepare()
    # Another file at the same path keys new descriptor caches.
    one = create_method("anyloc", {"vocabulary_file": str(bad)}).fingerprint()
    assert one != create_method("anyloc").fingerprint()
    save(torch.zeros(32, 64), bad)
    os.utime(bad, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert create_method("anyloc", {"vocabulary_file": str(bad)}).fingerprint() != one


# ------------------------------------------------------------------------- missing weights: skip
EXPECTED = {  # method → (file in the hub folder, its URL)
    "salad": ("checkpoints/dino_salad.ckpt", "https://github.com/serizba/salad/releases/download/v1.0.0/dino_salad.ckpt"),
    "boq": ("checkpoints/dinov2_12288.pth",
            "https://github.com/amaralibey/Bag-of-Queries/releases/download/v1.0/dinov2_12288.pth"),
    "megaloc": ("megaloc/model.safetensors", "https://huggingface.co/gberton/MegaLoc/resolve/main/model.safetensors"),
    "anyloc": ("checkpoints/anyloc_files/dinov2_vitg14_l31_value_c32_urban_c_centers.pt",
               "https://github.com/AnyLoc/DINO/releases/download/v1/dinov2_vitg14_l31_value_c32_urban_c_centers.pt"),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_missing_weights_are_one_line_unavailable(name, offline, tmp_path):
    rel, url = EXPECTED[name]
    field = "vocabulary_file" if name == "anyloc" else "weights_file"
    m = create_method(name)  # creating it needs no weights
    with pytest.raises(MethodUnavailable) as info:
        m.prepare()
    msg = str(info.value)
    assert "\n" not in msg and str(offline / rel) in msg and url in msg and f"--set {name}.{field}=PATH" in msg
    if name == "anyloc":  # both files are named at once
        assert "dinov2_vitg14_pretrain.pth" in msg and "--set anyloc.weights_file=PATH" in msg
        assert "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitg14/dinov2_vitg14_pretrain.pth" in msg
    missing = tmp_path / "nowhere" / "w.pth"
    with pytest.raises(MethodUnavailable) as info:
        create_method(name, {field: str(missing)}).prepare()
    assert str(missing) in str(info.value) and url in str(info.value) and "\n" not in str(info.value)
    reason = method_class(name).availability()
    assert reason and "\n" not in reason and "not found" in reason
    for path in [offline / rel] + ([offline / "checkpoints" / "dinov2_vitg14_pretrain.pth"] if name == "anyloc" else []):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    assert method_class(name).availability() is None


@pytest.mark.parametrize(
    "name, cfg, words",
    [
        ("salad", {"width": 320}, ["salad.width", "320", "14", "308", "322"]),
        ("salad", {"height": 14}, ["322×14", "28"]),
        ("salad", {"width": 42, "height": 56}, ["12 patches", "64 clusters", "126×126"]),
        ("megaloc", {"width": 112, "height": 112}, ["64 patches", "64 clusters"]),
        ("megaloc", {"weights": "v2"}, ["v2", "huggingface", "github-v1"]),
        ("boq", {"backbone": "resnet18"}, ["resnet18", "dinov2", "resnet50"]),
        ("boq", {"width": 320}, ["boq.width", "322"]),
        ("boq", {"backbone": "resnet50", "width": 16}, ["16", "32"]),
        ("anyloc", {"domain": "forest"}, ["forest", "urban", "unstructured"]),
        ("anyloc", {"batch_size": 0}, ["batch_size"]),
    ],
)
def test_unpublished_variants_fail_in_one_line(name, cfg, words):
    with pytest.raises(ConfigError) as info:
        create_method(name, cfg)
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_methods_all_takes_the_vit_b_baselines_and_anyloc_only_when_configured():
    from vprbench.engine.config import build_config
    from vprbench.engine.preflight import resolve_method_names

    every = resolve_method_names(build_config(methods="all"))
    assert {"salad", "boq", "megaloc"} <= set(every) and "anyloc" not in every
    assert "anyloc" in resolve_method_names(build_config(None, ["anyloc.domain=indoor"], methods="all"))
