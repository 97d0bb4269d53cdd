"""The BiGAN objective and one alternating training step.

BiGAN's minimax game (Donahue et al. 2017, eq. 3) over the joint discriminator ``D(x, z)``::

    min_{G,E} max_D  E_x[log D(x, E(x))] + E_z[log(1 - D(G(z), z))]

D is trained with the binary cross-entropy of "real pair ``(x, E(x))``" against "generated pair
``(G(z), z)``" (:func:`methods.adversarial.d_loss`). E and G are trained either with D's labels
flipped (``loss="flipped"``, the non-saturating form the BiGAN paper uses) or with the negated D
loss (``loss="minimax"``).
"""
from __future__ import annotations

import torch
from torch import nn

from vprbench.methods.adversarial import d_loss, discriminator_accuracy
from vprbench.methods.adversarial.freeze import frozen


def encoder_generator_loss(real_logits: torch.Tensor, fake_logits: torch.Tensor, form: str) -> torch.Tensor:
    """E/G loss from D's logits on ``(x, E(x))`` (``real_logits``) and ``(G(z), z)`` (``fake_logits``).

    ``"flipped"``: ``-log(1 - D(x, E(x))) - log D(G(z), z)``, ≥ 0 (labels swapped).
    ``"minimax"``: ``log D(x, E(x)) + log(1 - D(G(z), z))``, ≤ 0 (the game's value).
    """
    if form == "flipped":
        return d_loss(fake_logits, real_logits)
    return -d_loss(real_logits, fake_logits)


def alternating_step(
    encoder: nn.Module,
    generator: nn.Module,
    discriminator: nn.Module,
    opt_d: torch.optim.Optimizer,
    opt_eg: torch.optim.Optimizer,
    x: torch.Tensor,
    z: torch.Tensor,
    loss_form: str = "flipped",
) -> dict[str, float]:
    """One D update then one joint E+G update on the same batch.

    Args:
        x: ``(B, 3, 64, 64)`` real frames in [-1, 1].
        z: ``(B, latent_dim)`` prior samples.

    Returns:
        ``d_loss``, ``eg_loss`` and ``d_acc`` (D's accuracy on this batch's pairs before its update).
    """
    z_enc = encoder(x)          # E(x), with gradients for the E step
    x_gen = generator(z)        # G(z), with gradients for the G step

    opt_d.zero_grad(set_to_none=True)
    real = discriminator(x, z_enc.detach())
    fake = discriminator(x_gen.detach(), z)
    loss_d = d_loss(real, fake)
    loss_d.backward()
    opt_d.step()
    acc = discriminator_accuracy(real, fake)

    opt_eg.zero_grad(set_to_none=True)
    with frozen(discriminator):
        loss_eg = encoder_generator_loss(discriminator(x, z_enc), discriminator(x_gen, z), loss_form)
    loss_eg.backward()
    opt_eg.step()
    return {"d_loss": float(loss_d.detach()), "eg_loss": float(loss_eg.detach()), "d_acc": acc}
