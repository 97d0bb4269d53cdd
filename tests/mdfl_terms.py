"""The encoder/decoder/classifier loss terms of one MDFL batch, forward pass included: what the
objective tests check (the trainer interleaves the discriminator's steps between the forward pass and
the terms, so it calls :func:`terms_from` itself)."""
from __future__ import annotations

import torch

from vprbench.methods.mdfl.config import MDFLConfig
from vprbench.methods.mdfl.model import MDFLNet
from vprbench.methods.mdfl.objective import BatchExtras, active_terms, needs_decoder, terms_from


def generator_terms(net: MDFLNet, x: torch.Tensor, y: torch.Tensor, cfg: MDFLConfig,
                    terms: tuple[str, ...] | None = None, *, batch: BatchExtras | None = None,
                    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Loss terms of the encoder/decoder/classifier step (forward pass included).

    Args:
        x: ``(B, 3, 64, 64)`` real images in [-1, 1]; y: ``(B,)`` int64 condition labels.
        terms: which terms to compute (default: those with a non-zero weight).
        batch: what the optional terms need (:class:`BatchExtras`).

    Returns:
        ``(losses, extras)``: term name → scalar tensor; ``extras`` holds ``logits`` (classifier
        output) and ``x_hat`` (decoded images, absent if no term needs them). Backpropagate the
        losses with :func:`backward_terms`, which routes each term to the parameters the paper
        minimises it over (``L_GAN`` shares ``x̂`` with the other terms).
    """
    terms = active_terms(cfg) if terms is None else terms
    enc = net.encoder(x)
    x_hat = net.decoder(enc.z) if needs_decoder(terms) else None
    return terms_from(net, x, y, enc, x_hat, cfg, terms, batch)
