"""Freezing a player's weights during the other player's step of an alternating GAN update."""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

from torch import nn


@contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Turn off ``requires_grad`` of the modules' parameters inside the block, then restore it.

    Gradients still flow *through* a frozen module to its inputs (what the generator step needs
    from the discriminator), but none are accumulated in its weights: less backward work, and no
    stale ``.grad`` leaking into the frozen player's next step.
    """
    params = [p for m in modules for p in m.parameters()]
    saved = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(params, saved):
            p.requires_grad_(flag)
