"""The cross-condition swap term in MDFL (w_swap): who is paired with whom, what its gradient
reaches, the refusals, what training logs, and that w_swap = 0 is today's model byte for byte."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch

from vprbench import TrainSet, create_method
from vprbench.engine.config import split_variant
from vprbench.errors import ConfigError, MethodError
from vprbench.methods.mdfl import MDFL, MDFLConfig
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import BatchExtras, backward_terms, swap_pairs, swap_reconstruction
from mdfl_terms import generator_terms

from test_mdfl import TINY
from test_mdfl_place import SMALL, route_set

#: sha256 (first 16 hex digits) of the weights and of the training log (loss values, not timings)
#: of :func:`_digest`'s seeded training, measured on the code before the swap term existed
#: (commit a5b05f4, torch 2.14.1, one thread): ``w_swap = 0`` must give these bytes.
BEFORE_SWAP = {
    "paper": ("7f7291c590bbba99", "408816c2d0242f01"),
    "w_place": ("56ceb1975a1f46f5", "a5329c4d539977dc"),
}
BEFORE_TORCH = "2.14.1"


def _digest(extra: dict) -> tuple[str, str]:
    """Hashes of a tiny deterministic training (2 epochs on :func:`route_set`, seed 1, one thread)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        m = MDFL({**TINY, "epochs": 2, "batch_size": 12, **extra}, seed=1)
        m.fit(route_set())
    finally:
        torch.set_num_threads(threads)
    weights = hashlib.sha256()
    for k, v in m.state_dict()["weights"].items():
        weights.update(k.encode())
        weights.update(v.numpy().tobytes())
    log = hashlib.sha256(repr([sorted((k, v) for k, v in row.items() if k != "seconds")
                               for row in m.training_log]).encode())
    return weights.hexdigest()[:16], log.hexdigest()[:16]


def test_swap_pairs_take_the_place_from_z_g_and_the_condition_from_another_place():
    # P = 3 places × K = 3 conditions, place-major (the place sampler's layout)
    places = torch.tensor([5, 5, 5, 9, 9, 9, 2, 2, 2])
    y = torch.tensor([0, 1, 2, 2, 0, 1, 1, 2, 0])
    rows, target, style = swap_pairs(y, places)
    assert rows.tolist() == list(range(9))
    assert (places[target] == places[rows]).all() and (y[target] != y[rows]).all()  # same place, other condition
    assert (y[style] == y[target]).all() and (places[style] != places[rows]).all()  # target's condition, other place
    assert target.tolist()[:3] == [1, 2, 0]  # the next frame of the place, cyclically
    # a place seen under one condition only has no partner; a condition no other place has is
    # taken from the target itself
    rows, target, style = swap_pairs(torch.tensor([0, 1, 0, 0]), torch.tensor([3, 3, 4, 4]))
    assert rows.tolist() == [0, 1] and target.tolist() == [1, 0] and style.tolist() == [1, 2]


def test_swap_term_reaches_encoder_and_decoder_and_nothing_else():
    cfg = MDFLConfig(**{**SMALL, "w_swap": 1.0, "w_adv": 1.0})
    torch.manual_seed(0)
    net = MDFLNet(cfg, 2, 2)
    x = torch.rand(8, 3, 64, 64) * 2 - 1
    y = torch.tensor([0, 1] * 4)
    places = torch.tensor([0, 0, 1, 1, 2, 2, 3, 3])
    losses, _ = generator_terms(net, x, y, cfg, ("swap",), batch=BatchExtras(places=places))
    assert set(losses) == {"swap"} and float(losses["swap"].detach()) > 0
    net.zero_grad(set_to_none=True)
    backward_terms(net, losses, cfg)
    reached = {k: any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in getattr(net, k).parameters())
               for k in ("encoder", "decoder", "classifier", "discriminator", "adversary")}
    assert reached == {"encoder": True, "decoder": True, "classifier": False, "discriminator": False,
                       "adversary": False}


def test_swap_term_reads_z_g_of_the_frame_and_z_c_of_the_style_frame_only():
    cfg = MDFLConfig(**{**SMALL, "w_swap": 1.0})
    torch.manual_seed(0)
    net = MDFLNet(cfg, 2, 2)
    x = torch.rand(4, 3, 64, 64) * 2 - 1
    enc = net.encoder(x)
    z = enc.z.detach().requires_grad_(True)
    n_g = enc.z_g.shape[1]
    split = type(enc)(z=z, z_g=z[:, :n_g], z_c=z[:, n_g:], assignment=enc.assignment)
    # frame 0 (place 0, condition 0) → target frame 1 (place 0, condition 1), z_C from frame 3 (place 1, condition 1)
    y, places = torch.tensor([0, 1, 0, 1]), torch.tensor([0, 0, 1, 1])
    rows, target, style = swap_pairs(y, places)
    assert (rows[0], target[0], style[0]) == (0, 1, 3)
    one = swap_reconstruction(net, x[:4], split, y, places, "l2")
    one.backward()
    g_used = z.grad[:, :n_g].abs().sum(1) > 0
    c_used = z.grad[:, n_g:].abs().sum(1) > 0
    assert g_used.tolist() == [True] * 4  # every frame's z_G is decoded once
    assert c_used.tolist() == [bool((style == i).any()) for i in range(4)]


def test_w_swap_zero_is_todays_model_byte_for_byte():
    if not torch.__version__.startswith(BEFORE_TORCH):
        pytest.skip(f"the recorded hashes are of torch {BEFORE_TORCH}; this is {torch.__version__}")
    assert _digest({}) == BEFORE_SWAP["paper"]
    assert _digest({"w_place": 1.0}) == BEFORE_SWAP["w_place"]
    assert MDFL(TINY).config.resolved()["w_swap"] == 0.0 and MDFL(TINY).label == "mdfl"


def test_w_swap_range_is_validated_in_one_line():
    with pytest.raises(ConfigError, match=r"w_swap=-0.5 must be >= 0") as err:
        create_method(*split_variant("mdfl[w_swap=-0.5]"))
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=r"w_swap='big' is not a number"):
        create_method("mdfl", {"w_swap": "big"})
    # the swap term alone is something to train
    zero = {w: 0 for w in ("w_feature", "w_gan", "w_cond", "w_image")}
    assert MDFLConfig(**zero, w_swap=1.0).w_swap == 1.0
    with pytest.raises(ConfigError, match="w_swap"):
        MDFLConfig(**zero)


def test_swap_term_refuses_datasets_without_places_in_one_line():
    train = route_set()
    no_places = TrainSet(train.frames, train.conditions, train.condition_names, None, "no-places")
    with pytest.raises(MethodError, match=r"mdfl \(w_swap > 0, on the place term's P×K batches\): .*gives no places") as err:
        MDFL({**TINY, "w_swap": 1.0}).fit(no_places)
    assert "\n" not in str(err.value)


def test_training_with_the_swap_term_logs_it_and_both_probes():
    train = route_set(n_places=60)
    m = MDFL({**TINY, "epochs": 2, "w_swap": 0.5, "w_place": 1.0, "batch_size": 12}, seed=1)
    report = m.fit(train)
    row = m.training_log[-1]
    assert {"swap", "place", "grad_swap_enc", "grad_swap_dec"} <= set(row)
    assert row["swap"] > 0 and row["grad_swap_enc"] > 0 and row["grad_swap_dec"] > 0
    assert m.label == "mdfl (+1·L_Place, +0.5·L_Swap)"
    d = report.diagnostics
    assert d["condition_probe_chance"] == pytest.approx(1 / 3, abs=0.01)
    for code in ("z_G", "z_C"):
        assert 0 <= d[f"condition_probe_from_{code}"] <= 1
    # a fresh probe reads the condition from z_C at least as well as the chance level
    assert d["condition_probe_from_z_C"] > d["condition_probe_chance"]
