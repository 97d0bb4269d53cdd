"""The condition adversary on z_G (methods/mdfl/adversary.py): the gradient-reversal layer, the
term's routing, DANN's schedule, configuration and checkpoints."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vprbench.errors import ConfigError
from vprbench.methods.mdfl import MDFL, MDFLConfig
from vprbench.methods.mdfl.adversary import ConditionAdversary, dann_scale, reverse_gradient
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import BatchExtras, backward_terms
from mdfl_terms import generator_terms

from test_mdfl import TINY, random_train_set

SMALL = {k: v for k, v in TINY.items() if k not in ("batch_size", "epochs")}


def test_gradient_reversal_flips_the_gradient_and_leaves_the_forward_unchanged():
    x = torch.randn(5, 7, requires_grad=True)
    w = torch.randn(5, 7)
    y = reverse_gradient(x, 0.3)
    assert torch.equal(y, x)
    (w * y).sum().backward()
    torch.testing.assert_close(x.grad, -0.3 * w)
    x.grad = None
    (w * reverse_gradient(x)).sum().backward()  # default scale 1
    torch.testing.assert_close(x.grad, -w)


def test_dann_schedule_rises_from_zero_towards_one():
    assert dann_scale(0.0) == 0.0
    values = [dann_scale(p) for p in np.linspace(0, 1, 11)]
    assert all(b > a for a, b in zip(values, values[1:]))
    assert dann_scale(1.0) == pytest.approx(2 / (1 + math.exp(-10)) - 1) and dann_scale(1.0) > 0.999


def _net(**cfg):
    config = MDFLConfig(**{**SMALL, "w_adv": 1.0, **cfg})
    torch.manual_seed(0)
    net = MDFLNet(config, 2, 2)
    x = torch.rand(6, 3, 64, 64) * 2 - 1
    y = torch.tensor([0, 1, 0, 1, 0, 1])
    return net, config, x, y


def _reached(net: MDFLNet) -> dict[str, bool]:
    return {name: any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in getattr(net, name).parameters())
            for name in ("encoder", "decoder", "classifier", "adversary")}


def test_the_adversary_term_trains_the_adversary_and_pushes_the_encoder_the_other_way():
    net, cfg, x, y = _net()
    losses, _ = generator_terms(net, x, y, cfg, ("adv",), batch=BatchExtras(adv_scale=0.5))
    net.zero_grad(set_to_none=True)
    backward_terms(net, {"adv": losses["adv"]}, cfg)
    assert _reached(net) == {"encoder": True, "decoder": False, "classifier": False, "adversary": True}
    reversed_grad = {n: p.grad.clone() for n, p in net.encoder.named_parameters()}
    adv_grad = {n: p.grad.clone() for n, p in net.adversary.named_parameters()}
    # the same cross-entropy without the reversal: the adversary's gradient is the same, the
    # encoder's is −λ times it
    net.zero_grad(set_to_none=True)
    z_g = net.encoder(x).z_g
    torch.nn.functional.cross_entropy(net.adversary.net(z_g), y).backward()
    for n, p in net.encoder.named_parameters():
        torch.testing.assert_close(reversed_grad[n], -0.5 * p.grad, rtol=1e-5, atol=1e-8, msg=n)
    for n, p in net.adversary.named_parameters():
        torch.testing.assert_close(adv_grad[n], p.grad, msg=n)


def test_the_adversary_sees_z_g_only():
    net, cfg, x, y = _net()
    assert isinstance(net.adversary, ConditionAdversary)
    enc = net.encoder(x)
    z = enc.z.detach().requires_grad_(True)
    torch.nn.functional.cross_entropy(net.adversary(z[:, : enc.z_g.shape[1]], 1.0), y).backward()
    assert float(z.grad[:, enc.z_g.shape[1]:].abs().sum()) == 0 and float(z.grad[:, : enc.z_g.shape[1]].abs().sum()) > 0
    linear = MDFLNet(MDFLConfig(**{**SMALL, "w_adv": 1.0, "adv_hidden": 0}), 2, 2).adversary
    assert isinstance(linear.net, torch.nn.Linear)


def test_no_adversary_without_its_weight_the_papers_mdfl():
    net = MDFLNet(MDFLConfig(**SMALL), 2, 2)
    assert net.adversary is None and not any(k.startswith("adversary") for k in net.state_dict())


@pytest.mark.parametrize("bad,match", [({"w_adv": -0.1}, "w_adv=-0.1 must be >= 0"),
                                       ({"adv_hidden": -1}, "adv_hidden=-1 must be >= 0"),
                                       ({"w_adv": "strong"}, "w_adv='strong' is not a number")])
def test_bad_adversary_values_raise_config_error(bad, match):
    from vprbench import create_method

    with pytest.raises(ConfigError, match=match):
        create_method("mdfl", bad)


def test_training_with_the_adversary_logs_it_and_round_trips_its_checkpoint(tmp_path):
    train = random_train_set(n_per_condition=8, n_conditions=2)
    m = MDFL({**TINY, "epochs": 2, "w_adv": 0.5}, seed=1)
    m.fit(train)
    row = m.training_log[-1]
    assert {"adv", "adv_acc", "adv_scale", "grad_adv_enc"} <= set(row) and 0 < row["adv_scale"] < 1
    assert row["grad_adv_dec"] == 0.0
    path = tmp_path / "mdfl.pt"
    torch.save(m.state_dict(), path)
    again = MDFL.from_checkpoint(path)
    assert again.net.adversary is not None
    np.testing.assert_array_equal(again.describe(train.frames[:4]), m.describe(train.frames[:4]))
    assert m.label == "mdfl (+0.5·L_Adv)"
