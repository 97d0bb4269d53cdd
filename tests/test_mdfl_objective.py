"""Which parameters each term of MDFL's joint loss trains (paper Eq. 8, 9, 12, 14), and the loss
readings the config offers. A term is checked on its own: its gradient must reach exactly the
modules the paper minimises it over."""
from __future__ import annotations

import pytest
import torch

from vprbench.methods.mdfl.config import MDFLConfig
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import backward_terms, image_reconstruction, term_gradients
from mdfl_terms import generator_terms

TINY = dict(stem_width=8, primary_types=1, primary_dim=8, n_capsules=4, capsule_dim=8, decoder_width=8,
            disc_width=8, routing_iters=1)


def _reached(net: MDFLNet, losses: dict[str, torch.Tensor], cfg: MDFLConfig) -> dict[str, bool]:
    """Which modules the terms' gradients reach, backpropagated as training does (routed)."""
    net.zero_grad(set_to_none=True)
    backward_terms(net, losses, cfg)
    out = {}
    for name in ("encoder", "decoder", "classifier", "discriminator"):
        grads = [p.grad for p in getattr(net, name).parameters()]
        out[name] = any(g is not None and float(g.abs().sum()) > 0 for g in grads)
    return out


def _terms(**cfg):
    config = MDFLConfig(**{**TINY, **cfg})
    torch.manual_seed(0)
    net = MDFLNet(config, 2, 2)
    x = torch.rand(6, 3, 64, 64) * 2 - 1
    y = torch.tensor([0, 1, 0, 1, 0, 1])
    return net, config, x, y


@pytest.mark.parametrize("term,expected", [
    ("image", {"encoder": True, "decoder": True, "classifier": False}),  # Eq. 12 over θ, φ
    ("feature", {"encoder": True, "decoder": True, "classifier": False}),  # Eq. 8 over θ, φ
    ("cond", {"encoder": True, "decoder": False, "classifier": True}),  # L_Cond on z_C
    ("gan", {"encoder": False, "decoder": True, "classifier": False}),  # Eq. 9: min over φ only
])
def test_each_term_trains_what_the_paper_minimises_it_over(term, expected):
    net, cfg, x, y = _terms()
    losses, _ = generator_terms(net, x, y, cfg)
    reached = _reached(net, {term: losses[term]}, cfg)
    assert {k: reached[k] for k in expected} == expected


def test_the_earlier_routing_lets_the_gan_term_train_the_encoder():
    net, cfg, x, y = _terms(gan_trains_encoder=True)
    losses, _ = generator_terms(net, x, y, cfg)
    assert _reached(net, {"gan": losses["gan"]}, cfg)["encoder"]


def test_cond_reaches_only_z_c_dims_of_the_capsules():
    """The classifier sees z_C only: its gradient w.r.t. z is zero on z_G."""
    for layout, n_c in (("dims", 2), ("capsules", 2 * 8)):
        net, cfg, x, y = _terms(z_c_layout=layout)
        enc = net.encoder(x)
        z = enc.z.detach().requires_grad_(True)
        loss = torch.nn.functional.cross_entropy(net.classifier(z[:, -n_c:]), y)
        loss.backward()
        assert enc.z_c.shape[1] == n_c and enc.z_g.shape[1] == cfg.z_dim - n_c
        assert float(z.grad[:, :-n_c].abs().sum()) == 0 and float(z.grad[:, -n_c:].abs().sum()) > 0


def test_the_classifier_is_a_plain_softmax_by_default():
    net, cfg, x, y = _terms()
    z_c = torch.randn(3, 2)
    assert cfg.cond_scale == 1.0
    torch.testing.assert_close(net.classifier(z_c), net.classifier.linear(z_c))


def test_image_loss_readings():
    x = torch.zeros(2, 3, 64, 64)
    x_hat = torch.full_like(x, 0.5)
    n = 3 * 64 * 64
    assert float(image_reconstruction(x_hat, x, "l2")) == pytest.approx((0.25 * n) ** 0.5, rel=1e-6)
    assert float(image_reconstruction(x_hat, x, "sse")) == pytest.approx(0.25 * n, rel=1e-6)
    assert float(image_reconstruction(x_hat, x, "mse")) == pytest.approx(0.25, rel=1e-6)
    assert float(image_reconstruction(x_hat, x, "l1")) == pytest.approx(0.5, rel=1e-6)
    assert MDFLConfig().image_loss == "l2"


def test_term_gradients_report_zero_gan_gradient_at_the_encoder():
    net, cfg, x, y = _terms()
    g = term_gradients(net, x, y, cfg)
    assert g["grad_gan_enc"] == 0.0 and g["grad_gan_dec"] > 0 and g["grad_image_enc"] > 0
    assert g["grad_cond_dec"] == 0.0 and "cos_gan_image_dec" in g and "cos_gan_image_enc" not in g
    assert all(p.grad is None for p in net.parameters())
    legacy = term_gradients(*_terms(gan_trains_encoder=True)[:1], x, y, MDFLConfig(**{**TINY, "gan_trains_encoder": True}))
    assert legacy["grad_gan_enc"] > 0 and -1.0 <= legacy["cos_gan_image_enc"] <= 1.0


# ------------------------------------------------------------------ one decoder pass (Eq. 9 routing)
def test_one_decoder_pass_gives_the_gradients_of_two():
    """The training step's backward (one x̂, L_GAN routed to φ) equals the two-decode formulation:
    every term on x̂ = q_φ(z), except L_GAN on q_φ(z.detach()), in one plain backward."""
    net, cfg, x, y = _terms()
    net.discriminator.eval()  # one spectral-norm estimate for both (training mode refines it per call)
    net.zero_grad(set_to_none=True)
    losses, _ = generator_terms(net, x, y, cfg)
    backward_terms(net, losses, cfg)
    routed = {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}

    net.zero_grad(set_to_none=True)
    enc = net.encoder(x)
    x_hat = net.decoder(enc.z)
    two = (torch.nn.functional.cross_entropy(net.classifier(enc.z_c), y)
           + image_reconstruction(x_hat, x, cfg.image_loss)
           + torch.nn.functional.mse_loss(net.encoder(x_hat).z, enc.z.detach())
           + torch.nn.functional.binary_cross_entropy_with_logits(
               net.discriminator(net.decoder(enc.z.detach())), torch.ones(len(x))))
    two.backward()
    reference = {n: p.grad for n, p in net.named_parameters()
                 if p.grad is not None and not n.startswith("discriminator")}
    assert set(routed) == set(reference)  # and no gradient in D_ω from the generator side
    for n in reference:
        torch.testing.assert_close(routed[n], reference[n], rtol=1e-4, atol=1e-6, msg=n)


def test_a_training_step_decodes_once_and_leaves_no_generator_gradient_in_the_discriminator():
    from vprbench.methods.mdfl.trainer import Trainer

    net, cfg, x, y = _terms()
    trainer = Trainer(net, cfg, torch.device("cpu"))
    decodes, disc_grads = [], []
    net.decoder.register_forward_hook(lambda *a: decodes.append(1))
    for p in net.discriminator.parameters():
        p.register_hook(lambda g: disc_grads.append(1))
    trainer.step(x, y)
    n_disc = len(list(net.discriminator.parameters()))
    assert len(decodes) == 1
    assert len(disc_grads) == n_disc  # the discriminator's own step only
