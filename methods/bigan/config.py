"""BiGAN configuration: one dataclass, two profiles, resolved in one place.

Every hyper-parameter field defaults to ``None`` = "take it from the profile". :func:`resolve`
fills them from :data:`PROFILES` (coercing ``--set`` strings to the profile value's type), so the
method's fingerprint is computed from the *resolved* values and changes whenever a profile does.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from vprbench.errors import ConfigError

#: Profile name → every hyper-parameter. ``quick`` trains in about 2 minutes on 2 CPU cores on
#: ``synthetic-seasons`` (2400 frames); ``paper`` is the DCGAN-sized model for a GPU.
PROFILES: dict[str, dict[str, Any]] = {
    "quick": dict(
        latent_dim=64, width=16, d_hidden=256, epochs=12, batch_size=64,
        lr=2e-4, betas=(0.5, 0.999), weight_decay=2.5e-5, prior="gaussian", loss="flipped",
        encoder_norm="batch", d_norm="spectral", d_dropout=0.5, probe_frames=256,
    ),
    "paper": dict(
        latent_dim=200, width=64, d_hidden=1024, epochs=100, batch_size=128,
        lr=2e-4, betas=(0.5, 0.999), weight_decay=2.5e-5, prior="gaussian", loss="flipped",
        encoder_norm="batch", d_norm="spectral", d_dropout=0.2, probe_frames=1024,
    ),
}

CHOICES = {
    "prior": ("gaussian", "uniform"),
    "loss": ("flipped", "minimax"),
    "encoder_norm": ("batch", "instance", "none"),
    "d_norm": ("spectral", "batch", "none"),
}


@dataclass
class BiGANConfig:
    """Parameters of the ``bigan`` method (``None`` = the profile's value).

    Attributes:
        profile: ``"quick"`` (CPU, default) or ``"paper"`` (GPU).
        latent_dim: size ``d`` of ``z`` = the descriptor length (``4·d`` bytes as float32).
        width: channels of the first conv layer of E, G and D's image path (DCGAN's ``ndf``/``ngf``).
        d_hidden: width of D's latent path and joint MLP.
        epochs, batch_size: training length and mini-batch size (frames).
        lr, betas, weight_decay: Adam for both players (BiGAN paper: 2e-4, β1 = 0.5, 2.5e-5).
        prior: ``"gaussian"`` N(0, I) or ``"uniform"`` U(-1, 1)^d; the encoder's output layer
            follows the support (linear resp. tanh).
        loss: E/G objective, ``"flipped"`` (non-saturating: train E and G with D's labels
            swapped, as in the BiGAN paper) or ``"minimax"`` (the saturating original).
        encoder_norm: feature normalisation in E (``batch`` as DCGAN, ``instance``, ``none``).
        d_norm: normalisation in D (``spectral``, ``batch``, ``none``).
        d_dropout: dropout in D's layers (0 disables); higher in ``quick`` so that D does not win the
            short training outright (see the ``method`` module docstring).
        probe_frames: training frames used for the per-epoch health probe.
    """

    profile: str = "quick"
    latent_dim: int | None = None
    width: int | None = None
    d_hidden: int | None = None
    epochs: int | None = None
    batch_size: int | None = None
    lr: float | None = None
    betas: tuple[float, float] | None = None
    weight_decay: float | None = None
    prior: str | None = None
    loss: str | None = None
    encoder_norm: str | None = None
    d_norm: str | None = None
    d_dropout: float | None = None
    probe_frames: int | None = None

    def __post_init__(self) -> None:
        resolved = resolve(self)
        for k, v in resolved.items():
            if k != "profile" and getattr(self, k) is not None:
                setattr(self, k, v)  # keep coerced overrides, leave profile-taken fields None


def resolve(config: BiGANConfig) -> dict[str, Any]:
    """Every field's effective value: the override where set, else the profile's.

    Raises:
        ConfigError: unknown profile, a value of the wrong type, or an invalid choice.
    """
    if config.profile not in PROFILES:
        raise ConfigError(f"bigan.profile: unknown profile {config.profile!r}; choose one of {', '.join(PROFILES)}")
    base = PROFILES[config.profile]
    out: dict[str, Any] = {"profile": config.profile}
    for f in dataclasses.fields(config):
        if f.name == "profile":
            continue
        value = getattr(config, f.name)
        out[f.name] = base[f.name] if value is None else _coerce(f.name, value, base[f.name])
    for key, allowed in CHOICES.items():
        if out[key] not in allowed:
            raise ConfigError(f"bigan.{key}: {out[key]!r} is not one of {', '.join(allowed)}")
    for key in ("latent_dim", "width", "d_hidden", "epochs", "batch_size", "probe_frames"):
        if out[key] < (0 if key == "epochs" else 1):
            raise ConfigError(f"bigan.{key}: must be positive, got {out[key]}")
    if not 0.0 <= out["d_dropout"] < 1.0:
        raise ConfigError(f"bigan.d_dropout: must be in [0, 1), got {out['d_dropout']}")
    return out


def _coerce(name: str, value: Any, like: Any) -> Any:
    """Convert ``value`` (maybe a ``--set`` string) to the type of the profile value ``like``."""
    try:
        if isinstance(like, tuple):
            parts = value.split(",") if isinstance(value, str) else list(value)
            result = tuple(type(like[0])(p) for p in parts)
            if len(result) != len(like):
                raise ValueError(value)
            return result
        if isinstance(like, str):
            return str(value)
        if isinstance(like, int) and isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        return type(like)(value)
    except (TypeError, ValueError):
        raise ConfigError(f"bigan.{name}: cannot read {value!r} as {type(like).__name__} "
                          f"(e.g. {name}={','.join(map(str, like)) if isinstance(like, tuple) else like})") from None
