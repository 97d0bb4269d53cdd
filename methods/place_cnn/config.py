"""Configuration of the trained-here place-recognition baseline: every parameter and three profiles.

As in MDFL's config, a schedule field left at ``None`` takes its value from the chosen profile,
once, in ``__post_init__``: the config the method holds (and its fingerprint hashes) carries
concrete values only. Profiles differ in the schedule, never in the network.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from vprbench.errors import ConfigError
from vprbench.params import MAX_BATCH, MAX_DIM, MAX_EPOCHS, MAX_FRAMES, MAX_WIDTH, check, param

#: Schedule per profile: ``epochs`` passes over the training places, ``places_per_batch`` (P),
#: ``max_batches`` per epoch (0 = all). ``quick``: the default run's (``vprbench run --methods all``
#: has 300 s for everything), ``standard``: the docs' tables on 2 CPU cores, ``paper``: one GPU.
#: What chose each: :data:`CHOSEN_BY` (recorded in every checkpoint's diagnostics and ``run.json``).
PROFILES: dict[str, dict[str, Any]] = {
    "quick": {"epochs": 8, "places_per_batch": 16, "max_batches": 16},
    "standard": {"epochs": 16, "places_per_batch": 16, "max_batches": 0},
    "paper": {"epochs": 30, "places_per_batch": 64, "max_batches": 0},
}

#: Whether a profile scores the validation slice after every epoch (``val_auc`` in the training
#: log) or after the last only. ``quick`` is the default run's, whose budget per-epoch retrieval
#: would spend on a record nobody reads; ``standard``/``paper`` keep the curve. The slice is scored
#: on descriptors in eval mode and every epoch re-seeds its generators (:mod:`vprbench.plugins.epoch_loop`),
#: so the schedule changes no weight: it is not a parameter and not in the fingerprint.
VALIDATE_EVERY_EPOCH: dict[str, bool] = {"quick": False, "standard": True, "paper": True}

#: Whether a profile ends its fit with the linear probe of the condition from the descriptor
#: (``probe_condition_from_z``: 5-fold cross-validated logistic regression on up to 2000 fitting
#: frames, which also describes them). ``quick`` records the validation slice's scores only: the
#: probe (and scikit-learn's import) cost more than its whole fit took in the default run
#: (docs/speed.md); ``standard``/``paper`` keep the full record. The probe draws no random number
#: training uses, so this changes no weight either.
PROBE: dict[str, bool] = {"quick": False, "standard": True, "paper": True}

#: Where each choice was measured (the experiment's README: command, machine, date, every candidate),
#: as a repository path with the section's anchor.
CHOSEN_BY: dict[str, str] = {
    "quick": "experiments/cnn-gem-sweep/README.md#quick",
    "standard": "experiments/cnn-gem-sweep/README.md#standard",
    "paper": "experiments/cnn-gem-sweep/README.md#paper",
    "defaults": "experiments/cnn-gem-sweep/README.md#picked",
}


def profile_choice(profile: str) -> dict[str, Any]:
    """The profile's schedule and the experiment that chose it (recorded in the fit's diagnostics)."""
    return {"name": profile, "schedule": dict(PROFILES[profile]), "chosen_by": CHOSEN_BY[profile]}


@dataclass
class PlaceCNNConfig:
    """Hyper-parameters of the place-trained CNN baseline. ``None`` = take from ``profile``.

    Schedule (profile-dependent):
        epochs: passes over the training places (each eligible place at most once per epoch).
        places_per_batch: ``P`` places per batch, each with ``frames_per_place`` frames.
        max_batches: batches per epoch at most (``0`` = every batch the places give).

    Batches (:class:`~vprbench.methods.place_loss.PlaceBatchSampler`):
        frames_per_place: ``K`` frames of a place, each from a different condition (``0`` = one
            per training condition).
        exclude_within: places within this many places of each other never share a batch.

    Loss (:class:`~vprbench.methods.place_loss.PlaceLoss`, multi-similarity + miner):
        ms_alpha, ms_beta, ms_base: ``α``, ``β``, ``λ`` of the loss (GSV-Cities: 1, 50, 0).
        miner_epsilon: the miner's margin ``ε`` (GSV-Cities: 0.1).
        mining: ``False`` uses every pair of the batch.

    Optimisation: Adam with ``lr`` and decoupled ``weight_decay`` (AdamW).

    Network (64×64×3 input in [-1, 1], as MDFL's):
        width: channels of the first of four conv + BatchNorm + ReLU blocks (``w, 2w, 4w, 4w``: a
            strided 4×4 stem, then 3×3 convs and two 2×2 max-pools: 64×64 → 8×8).
        head: ``"gem"`` (GeM pooling, Radenović et al. 2018, then a linear projection to
            ``descriptor_dim``, as CosPlace) or ``"netvlad"`` (NetVLAD, Arandjelović et al. 2016,
            on local features reduced to ``descriptor_dim // vlad_clusters`` channels).
        descriptor_dim: length of the L2-normalised descriptor.
        gem_p: initial GeM exponent (learned).
        vlad_clusters: NetVLAD's ``K`` clusters.

    Validation:
        validation_share: share of the training places (the last part of the train range) held
            out of training and scored (``val_auc``) every epoch under ``standard``/``paper``, after
            the last epoch under ``quick`` (:data:`VALIDATE_EVERY_EPOCH`); ``0`` trains on everything.
    """

    profile: Literal["quick", "standard", "paper"] = "quick"
    # schedule (profile)
    epochs: int | None = param(None, ge=1, le=MAX_EPOCHS)
    places_per_batch: int | None = param(None, ge=2, le=MAX_BATCH)
    max_batches: int | None = param(None, ge=0, le=MAX_FRAMES)
    # batches
    frames_per_place: int = param(0, ge=0, le=MAX_BATCH)
    exclude_within: int = param(2, ge=0, le=MAX_FRAMES)
    # loss
    ms_alpha: float = param(1.0, gt=0)
    ms_beta: float = param(50.0, gt=0)
    ms_base: float = param(0.0, ge=-1, le=1)
    miner_epsilon: float = param(0.1, ge=0, le=2)
    mining: bool = True
    # optimisation
    lr: float = param(1e-3, gt=0, le=1)
    weight_decay: float = param(1e-4, ge=0)
    # network
    width: int = param(16, ge=1, le=512)
    head: Literal["gem", "netvlad"] = "gem"
    descriptor_dim: int = param(256, ge=2, le=MAX_DIM)
    gem_p: float = param(3.0, ge=1, le=16)
    vlad_clusters: int = param(8, ge=1, le=MAX_WIDTH)
    # validation
    validation_share: float = param(0.15, ge=0, lt=0.5)

    def __post_init__(self) -> None:
        check(self, "cnn-gem")  # types and ranges, also of values set in Python
        for name, value in PROFILES[self.profile].items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        if self.head == "netvlad" and self.descriptor_dim % self.vlad_clusters:
            raise ConfigError(f"cnn-gem: descriptor_dim={self.descriptor_dim} must be a multiple of "
                              f"vlad_clusters={self.vlad_clusters} for the netvlad head (K clusters × D/K channels)")

    def resolved(self) -> dict[str, Any]:
        """All values, profile applied (what the fingerprint hashes and ``run.json`` records)."""
        return dataclasses.asdict(self)


#: The defaults chosen on the validation slices (the last 15 % of the training places, never a test
#: frame), read from the dataclass; the loss's ``ms_*``, ``width`` and ``P`` were not tuned (the
#: experiment's README says why). ``run.json`` records this beside the config (the method's ``choices``).
CHOICES: dict[str, Any] = {
    "picked": {name: {f.name: f.default for f in dataclasses.fields(PlaceCNNConfig)}[name]
               for name in ("head", "lr", "mining", "miner_epsilon")},
    "chosen_by": CHOSEN_BY["defaults"],
}
