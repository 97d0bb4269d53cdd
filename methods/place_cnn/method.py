"""``cnn-gem``: a small CNN trained here with the place term alone — the conventional VPR baseline.

What it is for: MDFL's objective (decoder, discriminator, condition classifier, capsules) never uses
the one signal every modern VPR method trains on, that two frames show the same place. This method
uses *only* that signal, on the same 64×64×3 input and the same training frames, with no decoder,
no capsules and no GAN: a plain conv trunk (:mod:`.model`) and a GeM head (NetVLAD selectable,
``head = netvlad``), trained with the multi-similarity loss and miner over P×K place batches
(:mod:`vprbench.methods.place_loss`). Comparing it with MDFL separates what the capsule layer and
the feature-separation objective contribute from what place supervision gives any small CNN.

Metric: cosine (descriptors are L2-normalised; the loss compares cosines).

Diagnostics, as for the other learned methods (training frames only): every epoch the loss, the
mined positive/negative pairs per batch, the share of frames still active (``active``; GSV-Cities'
"b_acc" is ``1 − active``), the gradient norm, GeM's ``p`` and ``val_auc`` (SeqSLAM AUC on the
validation slice, the last ``validation_share`` of the training places; every epoch under the
``standard`` and ``paper`` profiles, the last one under ``quick``); at the end the validation
record beside raw pixels and (``standard``, ``paper``) a linear probe of the condition from the
descriptor.

Checkpoints carry tensors and plain types only (``torch.load(weights_only=True)`` reads them).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from vprbench.plugins import diagnostics as diag
from vprbench.errors import MethodError
from vprbench.plugins.learned import LearnedTorchMethod
from vprbench.plugins.method import FitReport, TrainSet
from vprbench.plugins.method_registry import register_method
from vprbench.plugins.tensors import batched_inference, frames_to_tensor, resolve_device
from vprbench.plugins.epoch_loop import MeanMeter

from ..place_loss import PlaceBatchSampler, PlaceLoss, require_places
from .config import CHOICES, PROBE, VALIDATE_EVERY_EPOCH, PlaceCNNConfig, profile_choice
from .model import PlaceCNN

NAME = "cnn-gem"


@register_method(NAME)
class PlaceCNNMethod(LearnedTorchMethod):
    """Small CNN + GeM head trained here with the multi-similarity place loss only (no decoder, capsules or GAN)."""

    metric = "cosine"
    config_class = PlaceCNNConfig
    color = "rgb"
    batch_size = 64  # inference batch
    version = 1
    #: The defaults chosen on validation and where (``run.json`` records it beside the config).
    choices = CHOICES

    def __init__(self, config: Any = None, *, device: str = "cpu", seed: int = 0) -> None:
        super().__init__(config, device=device, seed=seed)
        self.net: PlaceCNN | None = None
        self.condition_names: list[str] = []

    @property
    def input_size(self) -> tuple[int, int]:
        return (64, 64)

    @property
    def label(self) -> str:
        return self.name if self.config.head == "gem" else f"{self.name} (head {self.config.head})"

    @property
    def descriptor_bytes(self) -> int:
        return 4 * self.config.descriptor_dim

    def _build(self) -> PlaceCNN:
        self.net = self.seeded(lambda: PlaceCNN(self.config)).to(resolve_device(self.device))
        return self.net

    def _require_model(self) -> PlaceCNN:
        if self.net is None:
            raise MethodError(f"method {self.name!r} has no model yet: call fit(train_set) or "
                              f"load_state_dict(checkpoint) before describe() (or `vprbench train {self.name}`)")
        return self.net

    # ------------------------------------------------------------------------------------- fit
    def fit(self, train: TrainSet, workdir: Path | None = None) -> FitReport:
        """Train on ``train`` (``(N, 64, 64, 3)`` uint8 frames, condition labels and places).

        Raises:
            MethodError: wrong frames, fewer than two conditions, no places, or too few places for
                one batch.
        """
        cfg, name = self.config, self.name
        frames = self.check_frames(train.frames, "fit")
        if train.n_conditions < 2:
            raise MethodError(f"{name}: the place term needs at least two conditions (positives cross conditions); "
                              f"dataset {train.dataset or '?'!r} has {train.n_conditions} ({train.condition_names})")
        places = require_places(train, name)
        labels = np.asarray(train.conditions, dtype=np.int64)
        val = diag.ValidationSlice(train, cfg.validation_share)
        fit_idx = val.fit_idx
        sampler = PlaceBatchSampler(places[fit_idx], labels[fit_idx], places_per_batch=cfg.places_per_batch,
                                    frames_per_place=cfg.frames_per_place, exclude_within=cfg.exclude_within, owner=name)
        loss_fn = PlaceLoss(cfg.ms_alpha, cfg.ms_beta, cfg.ms_base, cfg.miner_epsilon if cfg.mining else None)
        self.condition_names = list(train.condition_names)
        net = self._build()
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        device = resolve_device(self.device)
        pixels = torch.from_numpy(np.ascontiguousarray(frames[fit_idx])).to(device)  # uint8, converted per batch
        scored: dict[int, dict[str, float]] = {}  # epoch → the validation slice's scores after it

        def epoch_fn(epoch: int, gen: torch.Generator) -> dict[str, float]:
            meter = MeanMeter()
            for b, (idx, place_labels) in enumerate(sampler.batches(gen)):
                if cfg.max_batches and b >= cfg.max_batches:
                    break
                x = pixels[torch.from_numpy(idx).to(device)].permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
                term = loss_fn(net(x), torch.from_numpy(place_labels))
                opt.zero_grad(set_to_none=True)
                term.loss.backward()
                grad = torch.sqrt(sum((p.grad.detach() ** 2).sum() for p in net.parameters() if p.grad is not None))
                opt.step()
                meter.add(loss=term.loss, pos_pairs=term.positive_pairs, neg_pairs=term.negative_pairs,
                          active=term.active, grad_norm=grad)
            row = meter.means()
            if not row:
                raise MethodError(f"{name}: no batch of {cfg.places_per_batch} places at least {cfg.exclude_within + 1} "
                                  f"places apart could be drawn from {len(sampler.eligible)} places; lower "
                                  f"{name}.places_per_batch or {name}.exclude_within")
            if cfg.head == "gem":
                row["gem_p"] = float(net.head.p.detach())
            if len(val) and (VALIDATE_EVERY_EPOCH[cfg.profile] or epoch == cfg.epochs - 1):
                scored[epoch] = val.score(self.describe(val.frames), self.metric)
                row["val_auc"] = scored[epoch]["seqslam"]
            net.train()
            return row

        report = self.run_epochs(train, workdir, modules={"net": net}, optimizers={"opt": opt},
                                 epochs=cfg.epochs, epoch_fn=epoch_fn)
        net.eval()
        report.diagnostics = self._final_diagnostics(frames[fit_idx], labels[fit_idx], val, scored.get(cfg.epochs - 1))
        return report

    def _final_diagnostics(self, frames: np.ndarray, labels: np.ndarray, val: diag.ValidationSlice,
                           last_scores: dict[str, float] | None = None) -> dict[str, Any]:
        """The validation record (the slice's AUC beside raw pixels, the profile and what chose it;
        ``last_scores``: the last epoch's scores of the same weights, when this fit computed them)
        and, where the profile asks for it (:data:`~.config.PROBE`), a linear probe of the
        condition from the descriptor (CV on the fitting frames)."""
        cfg = self.config
        out: dict[str, Any] = {}
        if PROBE[cfg.profile]:
            pick = np.random.default_rng(self.seed).choice(len(frames), min(2000, len(frames)), replace=False)
            out["probe_condition_from_z"] = diag.linear_probe(self.describe(frames[pick]), labels[pick], seed=self.seed)
            out["probe_chance"] = float(np.bincount(labels[pick]).max() / len(pick))
        described = self.describe(val.frames) if len(val) and not last_scores else None
        out["validation"] = val.record(described, self.metric, scores=last_scores, profile=cfg.profile,
                                       profile_choice=profile_choice(cfg.profile), choices=dict(CHOICES))
        return out

    # -------------------------------------------------------------------------------- describe
    def describe(self, frames: np.ndarray) -> np.ndarray:
        """Descriptors ``(N, descriptor_dim)`` float32, unit length, of ``(N, 64, 64, 3)`` uint8 frames."""
        net = self._require_model()
        frames = self.check_frames(frames, "describe")
        net.eval()
        device = resolve_device(self.device)
        return batched_inference(net, frames, batch_size=self.batch_size, desc=f"{self.name} describe",
                                 to_tensor=lambda f: frames_to_tensor(f, device, channels_last=True))

    # ----------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Resolved config, seed, CPU weights, training log and condition names (tensors and plain types)."""
        net = self._require_model()
        return self.envelope({k: v.detach().cpu() for k, v in net.state_dict().items()},
                             condition_names=list(self.condition_names))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`.

        Raises:
            MethodError: not a checkpoint of this method, or trained with another config.
        """
        state = self.open_envelope(state)
        mine, theirs = self.config.resolved(), dict(state["config"])
        differ = sorted(k for k in mine if mine[k] != theirs.get(k))
        if differ:
            raise MethodError(f"{self.name}: checkpoint was trained with another config (" +
                              ", ".join(f"{k}={theirs.get(k)!r} vs {mine[k]!r}" for k in differ) +
                              f"); create the method from it with {type(self).__name__}.from_checkpoint(path)")
        self.condition_names = list(state.get("condition_names", []))
        self._build().load_state_dict(state["weights"])
        self.net.eval()

    @classmethod
    def from_checkpoint(cls, state: dict[str, Any] | str | Path, *, device: str = "cpu") -> "PlaceCNNMethod":
        """A ready model from a checkpoint dict or file (read with ``weights_only=True``)."""
        if not isinstance(state, dict):
            state = torch.load(Path(state), map_location="cpu", weights_only=True)
        method = cls(dict(state["config"]), device=device, seed=int(state.get("seed", 0)))
        method.load_state_dict(state)
        return method
