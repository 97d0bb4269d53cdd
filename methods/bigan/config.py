"""BiGAN configuration: one dataclass, two profiles, resolved in one place.

Every hyper-parameter field defaults to ``None`` = "take it from the profile"; the config fills
them from :data:`PROFILES` when it is built, as MDFL's does (``--set`` strings are typed by :mod:`vprbench.params`), so the
method's fingerprint is computed from the *resolved* values and changes whenever a profile does.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from vprbench.params import MAX_BATCH, MAX_EPOCHS, MAX_FRAMES, MAX_WIDTH, check, param

#: Profile name → every hyper-parameter. ``quick``: the default run's (12 epochs of 1024 frames);
#: ``standard``: quick's model trained longer, for the docs' tables on 2 CPU cores; ``paper``: the
#: DCGAN-sized model for a GPU. What chose each schedule and the prior: :data:`CHOSEN_BY`.
PROFILES: dict[str, dict[str, Any]] = {
    "quick": dict(
        latent_dim=64, width=16, d_hidden=256, epochs=12, batch_size=64, max_train_frames=1024, diagnostics_every=3,
        lr=2e-4, betas=(0.5, 0.999), weight_decay=2.5e-5, prior="gaussian", loss="flipped",
        encoder_norm="batch", d_norm="spectral", d_dropout=0.5, probe_frames=256,
    ),
    "standard": dict(
        latent_dim=64, width=16, d_hidden=256, epochs=16, batch_size=64, max_train_frames=0, diagnostics_every=1,
        lr=2e-4, betas=(0.5, 0.999), weight_decay=2.5e-5, prior="gaussian", loss="flipped",
        encoder_norm="batch", d_norm="spectral", d_dropout=0.5, probe_frames=256,
    ),
    "paper": dict(
        latent_dim=200, width=64, d_hidden=1024, epochs=50, batch_size=128, max_train_frames=0, diagnostics_every=1,
        lr=2e-4, betas=(0.5, 0.999), weight_decay=2.5e-5, prior="gaussian", loss="flipped",
        encoder_norm="batch", d_norm="spectral", d_dropout=0.2, probe_frames=1024,
    ),
}

#: Where each choice was measured on the validation slice of the training frames (the experiment's
#: README: command, machine, date, candidates), as a repository path with the section's anchor.
CHOSEN_BY: dict[str, str] = {
    "quick": "experiments/learned-schedules/README.md#bigan-quick",
    "standard": "experiments/learned-schedules/README.md#bigan-standard",
    "paper": "experiments/learned-schedules/README.md#bigan-paper",
    "prior": "experiments/learned-schedules/README.md#bigan-prior",
}
SCHEDULE = ("epochs", "batch_size", "max_train_frames", "diagnostics_every")

#: Whether a profile ends its fit with the linear probe of the condition from ``E(x)``
#: (``probe_condition_from_z``: 5-fold cross-validated logistic regression on up to 2000 fitting
#: frames, which also describes them). ``quick``, the default run's, skips it (with scikit-learn's
#: import it was most of the fit's diagnostics there: docs/speed.md); ``standard``/``paper`` keep
#: the full record. Not a parameter: the probe draws no random number training uses.
PROBE: dict[str, bool] = {"quick": False, "standard": True, "paper": True}


def recorded_choices(profile: str) -> dict[str, Any]:
    """What ``run.json`` and the checkpoint record about the defaults: the profile's schedule and
    prior, each with the experiment it came from."""
    return {"profile": {"name": profile, "schedule": {k: PROFILES[profile][k] for k in SCHEDULE},
                        "chosen_by": CHOSEN_BY[profile]},
            "prior": {"picked": PROFILES[profile]["prior"], "chosen_by": CHOSEN_BY["prior"]}}


@dataclass
class BiGANConfig:
    """Parameters of the ``bigan`` method (``None`` = the profile's value).

    Attributes:
        profile: ``"quick"`` (CPU, default), ``"standard"`` (CPU, the measured tables of docs/measured.md) or ``"paper"`` (GPU).
        latent_dim: size ``d`` of ``z`` = the descriptor length (``4·d`` bytes as float32).
        width: channels of the first conv layer of E, G and D's image path (DCGAN's ``ndf``/``ngf``).
        d_hidden: width of D's latent path and joint MLP.
        epochs, batch_size: training length and mini-batch size (frames).
        max_train_frames: frames drawn (a fresh seeded draw each epoch) from the training frames
            per epoch; ``0`` = all of them.
        diagnostics_every: log the health measures and ``val_auc`` every this many epochs and
            after the last (they run in eval mode and never change the training).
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
        validation_share: share of the training places (the last part of the train range) held
            out of training to score retrieval every epoch (``val_auc``; see
            :mod:`vprbench.plugins.diagnostics`); ``0`` trains on everything.
    """

    profile: Literal["quick", "standard", "paper"] = "quick"
    latent_dim: int | None = param(None, ge=1, le=MAX_WIDTH)
    width: int | None = param(None, ge=1, le=MAX_WIDTH)
    d_hidden: int | None = param(None, ge=1, le=MAX_WIDTH)
    epochs: int | None = param(None, ge=0, le=MAX_EPOCHS)
    batch_size: int | None = param(None, ge=1, le=MAX_BATCH)
    max_train_frames: int | None = param(None, ge=0, le=MAX_FRAMES)
    diagnostics_every: int | None = param(None, ge=1, le=MAX_EPOCHS)
    lr: float | None = param(None, gt=0)
    betas: tuple[float, float] | None = param(None, ge=0, lt=1, doc="Adam betas")
    weight_decay: float | None = param(None, ge=0)
    prior: Literal["gaussian", "uniform"] | None = None
    loss: Literal["flipped", "minimax"] | None = None
    encoder_norm: Literal["batch", "instance", "none"] | None = None
    d_norm: Literal["spectral", "batch", "none"] | None = None
    d_dropout: float | None = param(None, ge=0, lt=1)
    probe_frames: int | None = param(None, ge=1, le=MAX_FRAMES)
    validation_share: float = param(0.15, ge=0, lt=0.5)

    def __post_init__(self) -> None:
        check(self, "bigan")  # types and ranges
        for name, value in PROFILES[self.profile].items():  # fields left None take the profile's value
            if getattr(self, name) is None:
                setattr(self, name, value)


def resolve(config: BiGANConfig) -> dict[str, Any]:
    """Every field's effective value (the profile is applied when the config is built)."""
    return dataclasses.asdict(config)
