"""GAN losses on discriminator logits."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def d_loss(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """Discriminator loss ``-[log D(real) + log(1 - D(fake))]`` (mean over the batch)."""
    return F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits)) + \
        F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits))


def g_loss(fake_logits: torch.Tensor, *, non_saturating: bool = True) -> torch.Tensor:
    """Generator loss on the discriminator's logits for generated samples (mean over the batch).

    ``non_saturating=True``: ``-log D(fake)`` (Goodfellow et al. 2014), ≥ 0, strong gradients early.
    ``non_saturating=False``: the minimax form ``log(1 - D(fake))``, ≤ 0.
    """
    if non_saturating:
        return F.binary_cross_entropy_with_logits(fake_logits, torch.ones_like(fake_logits))
    return -F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits))


@torch.no_grad()
def discriminator_accuracy(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> float:
    """Fraction of real (logit > 0) and fake (logit < 0) samples classified right."""
    correct = (real_logits > 0).float().sum() + (fake_logits < 0).float().sum()
    return float(correct / (real_logits.numel() + fake_logits.numel()))
