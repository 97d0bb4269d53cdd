"""DCGAN-style convolutional blocks for 64×64 images (Radford et al. 2016)."""
from __future__ import annotations

import torch
from torch import nn

Norm = str  # "batch", "instance", "spectral", "none"


def _norm(kind: Norm, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=True)
    return nn.Identity()


def conv_trunk(in_channels: int = 3, width: int = 32, *, norm: Norm = "batch", n_down: int = 4,
               dropout: float = 0.0) -> nn.Sequential:
    """Strided 4×4 convolutions halving the resolution ``n_down`` times, LeakyReLU(0.2).

    Input ``(B, in_channels, 64, 64)`` → output ``(B, width * 2**(n_down-1), 64 / 2**n_down, …)``,
    i.e. ``(B, 8·width, 4, 4)`` with the defaults. ``norm="spectral"`` wraps every convolution in
    spectral normalisation (a stable choice for discriminators); the first layer never has a
    feature norm, as in DCGAN.
    """
    layers: list[nn.Module] = []
    c_in, c_out = in_channels, width
    for i in range(n_down):
        conv = nn.Conv2d(c_in, c_out, 4, stride=2, padding=1, bias=norm in ("none", "spectral") or i == 0)
        if norm == "spectral":
            conv = nn.utils.parametrizations.spectral_norm(conv)
        layers.append(conv)
        normed = i > 0 and norm not in ("spectral", "none")
        if normed:
            layers.append(_norm(norm, c_out))
        # not in place after InstanceNorm: its output is a view (of a (1, B·C, H, W) batch norm),
        # and an in-place op on a view costs its backward three full copies (autograd's
        # CopySlices); the same numbers, LeakyReLU's mask is the sign of its input or its output
        layers.append(nn.LeakyReLU(0.2, inplace=not (normed and norm == "instance")))
        if dropout > 0:
            layers.append(nn.Dropout2d(dropout))
        c_in, c_out = c_out, c_out * 2
    return nn.Sequential(*layers)


class Decoder64(nn.Module):
    """Latent ``(B, latent_dim)`` → image ``(B, out_channels, 64, 64)`` in [-1, 1] (tanh).

    A linear layer to ``8·width × 4 × 4`` then four transposed 4×4 convolutions with BatchNorm and
    ReLU, the DCGAN generator.
    """

    def __init__(self, latent_dim: int, out_channels: int = 3, width: int = 32) -> None:
        super().__init__()
        self.width = width
        self.fc = nn.Sequential(nn.Linear(latent_dim, 8 * width * 16), nn.BatchNorm1d(8 * width * 16), nn.ReLU(True))
        chans = [8 * width, 4 * width, 2 * width, width]
        ups: list[nn.Module] = []
        for c_in, c_out in zip(chans[:-1], chans[1:]):
            ups += [nn.ConvTranspose2d(c_in, c_out, 4, 2, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(True)]
        ups += [nn.ConvTranspose2d(width, out_channels, 4, 2, 1), nn.Tanh()]
        self.up = nn.Sequential(*ups)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = self.fc(z).view(z.shape[0], 8 * self.width, 4, 4)
        return self.up(h)


def init_dcgan_weights(module: nn.Module) -> None:
    """DCGAN initialisation: conv weights N(0, 0.02), norm weights N(1, 0.02), biases 0."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            w = getattr(m, "parametrizations", None)
            weight = m.parametrizations.weight.original if w is not None and hasattr(w, "weight") else m.weight
            nn.init.normal_(weight, 0.0, 0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d, nn.InstanceNorm2d)) and m.weight is not None:
            nn.init.normal_(m.weight, 1.0, 0.02)
            nn.init.zeros_(m.bias)
