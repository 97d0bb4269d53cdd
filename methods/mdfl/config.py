"""MDFL's configuration: every hyper-parameter, and the two training profiles.

A field left at ``None`` takes its value from the chosen *profile* (``quick`` or ``paper``); an
explicit value (from Python, a TOML file or ``--set mdfl.epochs=3``) wins. The profile is resolved
once, in :meth:`MDFLConfig.__post_init__`, so the config object that the method holds — and that
its fingerprint hashes — always carries concrete values: changing a profile's value changes the
fingerprint and therefore every cache key.

Profiles differ only in the training schedule (epochs, batch size, frames per epoch), never in the
architecture, so a ``quick`` and a ``paper`` model are the same network trained for less or more.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from vprbench.errors import ConfigError
from vprbench.params import MAX_BATCH, MAX_EPOCHS, MAX_FRAMES, MAX_WIDTH, check, param

#: Schedule per profile. ``quick``: the default run's; ``standard``: the docs' tables on 2 CPU cores;
#: ``paper``: the paper's protocol (4 seasons × 16,885 frames at 64×64×3) on a GPU (the paper gives
#: no schedule). Each was chosen on the validation slice of the training frames, never a test frame:
#: the measurements are in :data:`CHOSEN_BY` (recorded in every checkpoint and ``run.json``).
PROFILES: dict[str, dict[str, Any]] = {
    "quick": {"epochs": 12, "batch_size": 64, "max_train_frames": 1024, "diagnostics_every": 3},
    "standard": {"epochs": 16, "batch_size": 64, "max_train_frames": 0, "diagnostics_every": 1},
    "paper": {"epochs": 30, "batch_size": 256, "max_train_frames": 0, "diagnostics_every": 1},
}

#: The optional terms' weights chosen on validation: what the ``mdfl[w_adv=10]`` /
#: ``mdfl[w_place=30]`` variants of the measured tables run, and ``w_swap`` (``mdfl[w_swap=1]``, its
#: gain within noise). The defaults stay 0 (the paper's MDFL).
PICKED_WEIGHTS: dict[str, float] = {"w_adv": 10.0, "w_place": 30.0, "w_swap": 1.0}

#: Where each choice was measured (the experiment's README: command, machine, date, every candidate),
#: as a repository path with the section's anchor.
CHOSEN_BY: dict[str, str] = {
    "quick": "experiments/learned-schedules/README.md#mdfl-quick",
    "standard": "experiments/learned-schedules/README.md#mdfl-standard",
    "paper": "experiments/learned-schedules/README.md#mdfl-paper",
    "lr": "experiments/learned-schedules/README.md#mdfl-lr",
    "weights": "experiments/mdfl-weights/README.md#picked",
}


@dataclass
class MDFLConfig:
    """Hyper-parameters of MDFL (section III of the paper). ``None`` = take from ``profile``.

    Schedule (profile-dependent):
        epochs: passes over the (sub-sampled) training frames.
        batch_size: frames per Adam step, drawn at random across all conditions.
        max_train_frames: frames drawn (without replacement, seeded) from the training set each
            epoch; ``0`` = all. Bounds the ``quick`` profile's time on large training sets.
        diagnostics_every: log the per-epoch diagnostics (gradient norms, reconstruction,
            ``val_auc``) every this many epochs, and always after the last; the other epochs log
            their loss terms only. The diagnostics never change the training (they restore every
            buffer they touch), so this changes the log, not the weights.

    Optimisation:
        lr, beta1, beta2: Adam for the encoder/decoder/classifier and the discriminator alike,
            at DCGAN's values (Radford et al. 2016: ``lr=2e-4``, ``β₁=0.5`` against the
            oscillation of alternating GAN updates); ``lr`` equals the earlier 1e-3 on validation
            (``CHOSEN_BY["lr"]``).
        d_steps: discriminator steps per generator step (the alternation of Eq. 11).

    Validation (:mod:`vprbench.plugins.diagnostics`):
        validation_share: share of the training *places* (the last part of the train range) held
            out of training; every epoch the descriptor's SeqSLAM AUC on them is logged
            (``val_auc``), beside raw pixels on the same frames. ``0`` trains on everything.

    Loss weights (Eq. 14; ``0`` switches a term off, e.g. for ablations):
        w_feature: ``L_Feature`` (Eq. 8), feature reconstruction ``z`` vs ``ẑ = p_θ(q_φ(z))``.
        w_gan: ``L_GAN`` (Eq. 9), adversarial loss of decoder against discriminator.
        w_cond: ``L_Cond``, softmax cross-entropy of the condition classifier on ``z_C``.
        w_image: ``L_Image`` (Eq. 12), image reconstruction ``‖x − q_φ(p_θ(x))‖``.
        feature_loss: how ``L_Feature`` compares ``z`` and ``ẑ``: ``"mse"`` (default), ``"l1"`` or
            ``"cosine"`` (1 − cos per sample).
        feature_detach: treat ``z`` as a fixed target in ``L_Feature`` (gradient only through ``ẑ``).
        image_loss: ``L_Image`` per batch: ``"l2"`` (default, the paper's ``‖x − x̂‖``, Eq. 12: the
            Euclidean norm of each image's error, averaged over the batch), ``"sse"`` (its square,
            summed over pixels), ``"mse"`` (per-pixel mean of the square — what earlier versions
            used; its gradient is ~1/12288 of the norm's, so ``L_GAN`` drowned it) or ``"l1"``.
        gan_trains_encoder: ``False`` (default, Eq. 9: ``L_GAN`` is minimised over the decoder
            ``φ`` only; the encoder gets no gradient from it) or ``True`` (earlier versions: the
            adversarial gradient also flowed into ``p_θ`` through ``z``).
        z_c_layout: which part of ``z`` is ``z_C`` — ``"dims"`` (default: the last ``D_C``
            dimensions, the paper's words) or ``"capsules"`` (the last ``D_C`` capsules,
            ``D_C · capsule_dim`` dimensions: one capsule per condition).

    Beyond the paper (``0`` = off = the paper's MDFL; see :mod:`.adversary` and
    :mod:`vprbench.methods.place_loss`):
        w_adv: ``L_Adv``, a condition classifier on ``z_G`` trained through a gradient-reversal
            layer (DANN): the encoder is pushed to make ``z_G`` uninformative of the condition.
        adv_hidden: hidden units of that classifier (``0`` = linear).
        w_place: ``L_Place``, the multi-similarity loss on ``z_G`` over P×K place batches: frames of
            the same place under other conditions are positives, other places negatives. Needs a
            dataset with places (``TrainSet.places``). With it every batch is ``batch_size //
            place_k`` places × ``place_k`` frames, each from a different condition, instead of the
            paper's random mix (which holds almost no positive pair).
        place_k: frames per place in a batch, from as many conditions (``0`` = every condition;
            2 or more, checked against the training set's conditions when training starts).
        place_margin: the pair miner's margin ``ε`` (GSV-Cities: 0.1); ``place_mining=False`` uses
            every pair of the batch.
        w_swap: ``L_Swap``, the cross-condition swap: the decoder fed ``z_G`` of a frame of place
            ``a`` in condition 1 and ``z_C`` of a frame in condition 2 (of another place where the
            batch has one) must reconstruct the frame of place ``a`` in condition 2 (``image_loss``
            per image). Needs places, and trains on the place term's P×K batches (``place_k``).

    Architecture (Eq. 2–5):
        stem_width: channels of the first stem convolution (the second has twice as many).
        primary_types, primary_dim: low-level capsules per 8×8 grid cell and their length; the
            stem yields ``N = 64 · primary_types`` vectors ``x_i`` of length ``primary_dim``.
        n_capsules, capsule_dim: ``K`` higher-level capsules ``v_k`` of length ``D_property``;
            ``z = [v_1 … v_K]`` has ``K · D_property`` dimensions.
        routing_iters: dynamic-routing iterations (Sabour et al. 2017 use 3).
        squash: non-linearity on ``v_k``: ``"sabour"`` (``‖s‖²/(1+‖s‖²) · s/‖s‖``), ``"unit"``
            (``s/‖s‖``) or ``"none"``.
        norm: feature normalisation in the stem (``"instance"``, ``"batch"``, ``"none"``).
        decoder_width, disc_width: base widths of ``q_φ`` and ``D_ω`` (DCGAN blocks).
        n_conditions: ``D_C``, dimensions of ``z_C``; ``0`` = the training set's number of
            conditions (known only at fit time).
        cond_scale: fixed factor on the classifier's logits: ``1`` (default) is the paper's plain
            softmax classifier; earlier versions used ``10``, which made ``L_Cond`` the largest
            encoder gradient long after the conditions were told apart.

    Descriptor:
        descriptor: ``"z_G"`` (the condition-invariant part, the paper's descriptor) or ``"z"``
            (all capsule outputs, for the ablation).
    """

    profile: Literal["quick", "standard", "paper"] = "quick"
    # schedule (profile)
    epochs: int | None = param(None, ge=1, le=MAX_EPOCHS)
    batch_size: int | None = param(None, ge=1, le=MAX_BATCH)
    max_train_frames: int | None = param(None, ge=0, le=MAX_FRAMES)
    diagnostics_every: int | None = param(None, ge=1, le=MAX_EPOCHS)
    # optimisation
    lr: float = param(2e-4, gt=0)
    beta1: float = param(0.5, ge=0, lt=1)
    beta2: float = param(0.999, ge=0, lt=1)
    d_steps: int = param(1, ge=1, le=1000)
    # validation
    validation_share: float = param(0.15, ge=0, lt=0.5)
    # loss weights (Eq. 14)
    w_feature: float = param(1.0, ge=0)
    w_gan: float = param(1.0, ge=0)
    w_cond: float = param(1.0, ge=0)
    w_image: float = param(1.0, ge=0)
    feature_loss: Literal["mse", "cosine", "l1"] = "mse"
    feature_detach: bool = True
    image_loss: Literal["l2", "sse", "mse", "l1"] = "l2"
    gan_trains_encoder: bool = False
    z_c_layout: Literal["dims", "capsules"] = "dims"
    # beyond the paper: condition adversary on z_G, place term on z_G, swap term (below)
    w_adv: float = param(0.0, ge=0)
    adv_hidden: int = param(256, ge=0, le=MAX_WIDTH)
    w_place: float = param(0.0, ge=0)
    place_k: int = param(0, ge=0, le=MAX_BATCH)
    place_margin: float = param(0.1, ge=0)
    place_mining: bool = True
    w_swap: float = param(0.0, ge=0)  # beyond the paper: cross-condition swap reconstruction
    # architecture
    stem_width: int = param(32, ge=1, le=MAX_WIDTH)
    primary_types: int = param(2, ge=1, le=MAX_WIDTH)
    primary_dim: int = param(16, ge=1, le=MAX_WIDTH)
    n_capsules: int = param(16, ge=1, le=MAX_WIDTH)
    capsule_dim: int = param(16, ge=1, le=MAX_WIDTH)
    routing_iters: int = param(3, ge=1, le=1000)
    squash: Literal["sabour", "unit", "none"] = "sabour"
    norm: Literal["instance", "batch", "none"] = "instance"
    decoder_width: int = param(16, ge=1, le=MAX_WIDTH)
    disc_width: int = param(16, ge=1, le=MAX_WIDTH)
    n_conditions: int = param(0, ge=0, le=MAX_WIDTH)
    cond_scale: float = param(1.0, gt=0)
    # descriptor
    descriptor: Literal["z_G", "z"] = "z_G"

    def __post_init__(self) -> None:
        check(self, "mdfl")  # types and ranges (also of values set in Python)
        for name, value in PROFILES[self.profile].items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        if not any(getattr(self, w) > 0 for w in ("w_feature", "w_gan", "w_cond", "w_image", "w_adv", "w_place", "w_swap")):
            raise ConfigError("mdfl: every loss weight is 0, nothing would be trained; keep at least one of "
                              "w_feature, w_gan, w_cond, w_image (or w_adv, w_place, w_swap) above 0")
        if self.n_conditions and self.z_c_dims(self.n_conditions) >= self.z_dim:
            raise ConfigError(
                f"mdfl.n_conditions={self.n_conditions} ({self.z_c_layout}) leaves no room for z_G in "
                f"n_capsules·capsule_dim={self.z_dim} dimensions; raise n_capsules or capsule_dim"
            )

    @property
    def z_dim(self) -> int:
        """Dimensions of ``z = [z_G, z_C]``."""
        return self.n_capsules * self.capsule_dim

    def z_c_dims(self, d_c: int) -> int:
        """Dimensions of ``z_C`` for ``D_C = d_c``: ``d_c`` (``dims``) or ``d_c · capsule_dim`` (``capsules``)."""
        return d_c * (self.capsule_dim if self.z_c_layout == "capsules" else 1)

    def resolved(self) -> dict[str, Any]:
        """All values, profile applied (what the fingerprint hashes and ``run.json`` records)."""
        return dataclasses.asdict(self)


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(MDFLConfig)}


def recorded_choices(profile: str) -> dict[str, Any]:
    """What ``run.json`` and the checkpoint record about the defaults: the profile's schedule, the
    learning rate and the optional terms' picked weights, each with the experiment it came from."""
    return {
        "profile": {"name": profile, "schedule": dict(PROFILES[profile]), "chosen_by": CHOSEN_BY[profile]},
        "lr": {"picked": _DEFAULTS["lr"], "chosen_by": CHOSEN_BY["lr"]},
        "weights": {"picked": dict(PICKED_WEIGHTS), "chosen_by": CHOSEN_BY["weights"]},
    }
