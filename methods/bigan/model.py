"""BiGAN networks for 64×64×3 images (Donahue, Krähenbühl & Darrell, ICLR 2017).

* :class:`Encoder` ``E: x → z`` — DCGAN conv trunk (``methods.adversarial.conv_trunk``) and a
  linear head; the descriptor of a frame is ``E(x)``.
* ``G: z → x`` — the shared DCGAN generator :class:`methods.adversarial.Decoder64`.
* :class:`JointDiscriminator` ``D(x, z)`` — an image path (conv trunk) and a latent path (MLP)
  whose features are concatenated and scored by a joint MLP, so D judges the *pair*: it can tell
  ``(x, E(x))`` from ``(G(z), z)`` even where the image and latent marginals already match.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from vprbench.methods.adversarial import Decoder64, conv_trunk, init_dcgan_weights


class Encoder(nn.Module):
    """``(B, 3, 64, 64)`` in [-1, 1] → ``(B, latent_dim)``.

    Args:
        norm: ``"batch"``, ``"instance"`` or ``"none"`` in the conv trunk.
        bounded: end in ``tanh`` (for a uniform prior on [-1, 1]); otherwise linear (Gaussian prior).
    """

    def __init__(self, latent_dim: int, width: int, *, norm: str = "batch", bounded: bool = False) -> None:
        super().__init__()
        self.trunk = conv_trunk(3, width, norm=norm)
        self.head = nn.Linear(8 * width * 4 * 4, latent_dim)
        self.bounded = bounded

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.head(self.trunk(x).flatten(1))
        return torch.tanh(z) if self.bounded else z


def _linear(c_in: int, c_out: int, spectral: bool) -> nn.Module:
    layer = nn.Linear(c_in, c_out)
    return nn.utils.parametrizations.spectral_norm(layer) if spectral else layer


class JointDiscriminator(nn.Module):
    """``D(x, z)``: image ``(B, 3, 64, 64)`` and latent ``(B, latent_dim)`` → logit ``(B,)``.

    Image path: conv trunk to ``(B, 8·width, 4, 4)``, flattened and projected to ``hidden``.
    Latent path: two ``hidden``-wide linear layers. Joint path: the concatenated ``2·hidden``
    features → ``hidden`` → one logit (> 0 = "a real image with its encoding").
    LeakyReLU(0.2) throughout, dropout ``dropout`` after each hidden layer.

    Args:
        norm: ``"spectral"`` (every conv and linear layer spectrally normalised), ``"batch"`` (BatchNorm in
            the conv trunk only) or ``"none"``.
    """

    def __init__(self, latent_dim: int, width: int, hidden: int, *, norm: str = "spectral", dropout: float = 0.2) -> None:
        super().__init__()
        sn = norm == "spectral"
        act = lambda: nn.LeakyReLU(0.2, inplace=True)  # noqa: E731
        drop = lambda: nn.Dropout(dropout) if dropout > 0 else nn.Identity()  # noqa: E731
        self.image_path = nn.Sequential(
            conv_trunk(3, width, norm=norm, dropout=dropout), nn.Flatten(),
            _linear(8 * width * 4 * 4, hidden, sn), act(), drop(),
        )
        self.latent_path = nn.Sequential(
            _linear(latent_dim, hidden, sn), act(), drop(),
            _linear(hidden, hidden, sn), act(), drop(),
        )
        self.joint = nn.Sequential(_linear(2 * hidden, hidden, sn), act(), drop(), _linear(hidden, 1, sn))

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        h = torch.cat([self.image_path(x), self.latent_path(z)], dim=1)
        return self.joint(h).squeeze(1)


def build_networks(cfg: dict[str, Any]) -> dict[str, nn.Module]:
    """Encoder, generator and discriminator for a resolved config (see ``config.resolve``), DCGAN-initialised.

    Returns:
        ``{"encoder": E, "generator": G, "discriminator": D}``.
    """
    nets = {
        "encoder": Encoder(cfg["latent_dim"], cfg["width"], norm=cfg["encoder_norm"], bounded=cfg["prior"] == "uniform"),
        "generator": Decoder64(cfg["latent_dim"], 3, cfg["width"]),
        "discriminator": JointDiscriminator(cfg["latent_dim"], cfg["width"], cfg["d_hidden"],
                                            norm=cfg["d_norm"], dropout=cfg["d_dropout"]),
    }
    for net in nets.values():
        init_dcgan_weights(net)
    return nets


def sample_prior(n: int, latent_dim: int, prior: str, *, generator: torch.Generator | None = None,
                 device: torch.device | str = "cpu") -> torch.Tensor:
    """``(n, latent_dim)`` samples of ``p(z)``: N(0, I) (``"gaussian"``) or U(-1, 1)^d (``"uniform"``)."""
    if prior == "gaussian":
        z = torch.randn(n, latent_dim, generator=generator)
    else:
        z = torch.rand(n, latent_dim, generator=generator).mul_(2).sub_(1)
    return z.to(device)
