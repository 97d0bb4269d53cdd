"""The place term in MDFL (w_place): P×K batches over the fitting places, L_Place on z_G, the
refusals, and what training logs."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from vprbench import TrainSet, create_method
from vprbench.errors import ConfigError, MethodError
from vprbench.methods.mdfl import MDFL, MDFLConfig
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import BatchExtras, backward_terms
from mdfl_terms import generator_terms
from vprbench.methods.mdfl.trainer import Trainer, place_loss_for

from test_mdfl import TINY

SMALL = {k: v for k, v in TINY.items() if k not in ("batch_size", "epochs")}


def route_set(n_places: int = 40, n_conditions: int = 3, seed: int = 0) -> TrainSet:
    """Frame-aligned traversals: a place's layout shared by every condition, under a texture of the
    condition's own that is stronger (so the same place in two conditions is a hard positive)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 80, (n_places, 8, 8, 3))
    frames, labels, places = [], [], []
    for c in range(n_conditions):
        texture = rng.integers(0, 170, (n_places, 16, 16, 3))
        img = np.repeat(np.repeat(base, 8, axis=1), 8, axis=2) + np.repeat(np.repeat(texture, 4, axis=1), 4, axis=2)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
        labels.append(np.full(n_places, c))
        places.append(np.arange(n_places))
    return TrainSet(np.concatenate(frames), np.concatenate(labels).astype(np.int64),
                    [f"c{i}" for i in range(n_conditions)], np.concatenate(places).astype(np.int64), "route")


def test_place_batches_hold_k_conditions_of_each_place_and_no_validation_place():
    train = route_set(n_places=200)
    m = MDFL({**TINY, "w_place": 1.0, "batch_size": 12})
    from vprbench.plugins import diagnostics as diag

    val = diag.ValidationSlice(train, m.config.validation_share)
    assert len(val)  # 30 of the 200 places held out under every condition
    sampler = m._place_sampler(train, val.fit_idx)
    trainer = Trainer(MDFLNet(m.config, 3, 3), m.config, torch.device("cpu"), sampler)
    fit_places = train.places[val.fit_idx]
    fit_conditions = train.conditions[val.fit_idx]
    n = 0
    for idx, places in trainer.batches(len(val.fit_idx), torch.Generator().manual_seed(0)):
        n += 1
        assert len(idx) == 12 and len(np.unique(places.numpy())) == 4  # P = 12 // 3 places, K = 3
        for p in np.unique(places.numpy()):
            mine = idx.numpy()[places.numpy() == p]
            assert set(fit_places[mine]) == {p} and sorted(fit_conditions[mine]) == [0, 1, 2]
        assert not set(fit_places[idx.numpy()]) & set(val.places)
    assert n >= 30  # every fitting place visited about once an epoch


def test_place_term_trains_the_encoder_only():
    cfg = MDFLConfig(**{**SMALL, "w_place": 1.0})
    torch.manual_seed(0)
    net = MDFLNet(cfg, 2, 2)
    x = torch.rand(8, 3, 64, 64) * 2 - 1
    y = torch.tensor([0, 1] * 4)
    places = torch.tensor([0, 0, 1, 1, 2, 2, 3, 3])
    losses, extras = generator_terms(net, x, y, cfg, ("place",),
                                     batch=BatchExtras(places=places, place_loss=place_loss_for(cfg)))
    assert losses["place"] >= 0 and 0 <= float(extras["place_active"]) <= 1
    net.zero_grad(set_to_none=True)
    backward_terms(net, losses, cfg)
    reached = {k: any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in getattr(net, k).parameters())
               for k in ("encoder", "decoder", "classifier", "discriminator")}
    assert reached == {"encoder": True, "decoder": False, "classifier": False, "discriminator": False}


def test_place_term_refuses_datasets_without_places_in_one_line():
    train = route_set()
    no_places = TrainSet(train.frames, train.conditions, train.condition_names, None, "no-places")
    with pytest.raises(MethodError, match="place") as err:
        MDFL({**TINY, "w_place": 1.0}).fit(no_places)
    assert "\n" not in str(err.value)
    MDFL({**TINY, "epochs": 1}).fit(no_places)  # without the term the paper's sampling needs none


def test_place_batch_must_hold_two_places_and_bad_values_are_config_errors():
    with pytest.raises(MethodError, match="batch_size"):
        MDFL({**TINY, "w_place": 1.0, "batch_size": 5}).fit(route_set())  # 5 // 3 conditions = 1 place
    with pytest.raises(MethodError, match="frames_per_place"):
        MDFL({**TINY, "w_place": 1.0, "place_k": 4}).fit(route_set())  # only 3 conditions
    for bad, match in (({"w_place": -1}, "w_place=-1.0 must be >= 0"), ({"place_margin": -0.1}, "place_margin=-0.1 must"),
                       ({"place_k": -2}, "place_k=-2 must"), ({"place_mining": "maybe"}, "is not true/false")):
        with pytest.raises(ConfigError, match=match):
            create_method("mdfl", bad)


def test_training_with_the_place_term_logs_it_and_is_deterministic():
    train = route_set()
    cfg = {**TINY, "epochs": 2, "w_place": 1.0, "batch_size": 12}
    a, b = MDFL(cfg, seed=1), MDFL(cfg, seed=1)
    a.fit(train)
    b.fit(train)
    np.testing.assert_array_equal(a.describe(train.frames[:5]), b.describe(train.frames[:5]))
    row = a.training_log[-1]
    assert {"place", "place_active", "grad_place_enc"} <= set(row)
    assert row["grad_place_enc"] > 0 and row["grad_place_dec"] == 0.0
    assert a.label == "mdfl (+1·L_Place)"
