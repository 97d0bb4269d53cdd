"""``mdfl``: the paper's multi-domain feature learning method on the :class:`~vprbench.Method` interface.

Training (:meth:`MDFL.fit`) learns the encoder ``p_θ`` with the feature-separation module of Fig. 3
(decoder, discriminator, re-encoder, condition classifier) under the joint loss of Eq. 14; the
descriptor of a frame is its condition-invariant part ``z_G`` (or all of ``z`` with
``descriptor="z"``). The metric is cosine: the capsule outputs are squashed vectors whose
*direction* encodes the entity's properties while their length saturates near 1, so comparing
directions (scale-free) is the natural choice, and it ignores an overall gain the condition may
put on all capsules.

Choices where the paper leaves the design open (each one a field of :class:`MDFLConfig`):

* stem: two strided 4×4 convolutions (DCGAN blocks, 64×64 → 16×16) — "shallow", as the paper says;
* capsules: ``N = 128`` low-level vectors of length 16 (2 per cell of an 8×8 grid) → ``K = 16``
  capsules of length 16. ``K·D = 256`` float32 is the paper's 1 KB; ``N`` is small because the
  routing holds a ``(B, N, K, D)`` tensor that is memory-bound on a CPU (``N = 512`` made a
  training step ~4× slower);
* squash: Sabour's, with ``W_ik`` initialised so that ``‖s_k‖ ≈ 1`` (a 0.02 init left ``v_k ≈ 0``);
* stem norm: InstanceNorm — the encoder also sees decoded images (re-encoding), which would
  pollute BatchNorm statistics, and a descriptor must not depend on its batch;
* ``L_Feature``: MSE between ``z`` (detached target) and ``ẑ`` — a plain L2 matching the L2 of
  ``L_Image``; detaching stops the encoder from shrinking all ``z`` to make the term vanish;
* classifier: linear softmax on ``z_C`` with a fixed temperature (``cond_scale``), since squashed
  entries lie in (−1, 1);
* ``D_C`` (``n_conditions=0``) defaults to the number of training conditions, as the paper's
  ``D_C = 4`` for four seasons.

Checkpoints (:meth:`MDFL.state_dict`) carry the resolved config, ``D_C``, the condition names, all
weights and the training log, so :meth:`MDFL.load_state_dict` (or :meth:`MDFL.from_checkpoint`)
rebuilds a usable model without :meth:`MDFL.fit`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from vprbench.errors import MethodError
from vprbench.plugins.learned import LearnedTorchMethod
from vprbench.plugins.method import FitReport, TrainSet
from vprbench.plugins.method_registry import register_method
from vprbench.plugins.tensors import batched_inference, frames_to_tensor, resolve_device

from vprbench.plugins import diagnostics as diag
from vprbench.plugins.condition import condition_probe
from vprbench.methods.place_loss import PlaceBatchSampler, require_places

from .config import MDFLConfig, recorded_choices
from .model import MDFLNet
from .objective import as_training_tensors, term_gradients
from .trainer import Trainer

#: Frames of the fixed probe (drawn once from the fitting frames) on which every epoch measures
#: reconstruction and the per-term gradient norms (the latter on its first GRAD_BATCH frames).
PROBE_FRAMES, GRAD_BATCH = 256, 32
#: Validation places shown in the swap figure.
SWAP_PLACES = 6

@register_method("mdfl")
class MDFL(LearnedTorchMethod):
    """Multi-domain feature learning (capsule VLAD encoder + feature separation); descriptor ``z_G``."""

    describe_only_params = ("descriptor",)  # z vs z_G: same weights, same checkpoint

    metric = "cosine"
    config_class = MDFLConfig
    color = "rgb"
    batch_size = 64  # inference batch
    version = 1

    def __init__(self, config: Any = None, *, device: str = "cpu", seed: int = 0) -> None:
        super().__init__(config, device=device, seed=seed)
        self.net: MDFLNet | None = None
        self.condition_names: list[str] = []
        self.d_c = 0

    # ------------------------------------------------------------------------------ properties
    @property
    def input_size(self) -> tuple[int, int]:
        return (64, 64)

    @property
    def choices(self) -> dict[str, Any]:
        """What chose the defaults this config runs with (recorded in ``run.json``): the profile's
        schedule, ``lr`` and the optional terms' picked weights, each with the ``experiments/``
        section that measured it (:func:`~vprbench.methods.mdfl.config.recorded_choices`)."""
        return recorded_choices(self.config.profile)

    @property
    def label(self) -> str:
        cfg = self.config
        off = [f"−L_{t}" for t, w in (("Feature", cfg.w_feature), ("GAN", cfg.w_gan), ("Cond", cfg.w_cond),
                                       ("Image", cfg.w_image)) if w == 0]
        off += [f"+{w:g}·L_{t}" for t, w in (("Adv", cfg.w_adv), ("Place", cfg.w_place),
                                                          ("Swap", cfg.w_swap)) if w > 0]
        if cfg.descriptor != "z_G":
            off.append(f"descriptor {cfg.descriptor}")
        return f"{self.name} ({', '.join(off)})" if off else self.name

    @property
    def descriptor_dim(self) -> int:
        """Length of a descriptor (``K·D − D_C`` for ``z_G``); needs a fitted or loaded model."""
        self._require_model()
        return self.config.z_dim - (self.config.z_c_dims(self.d_c) if self.config.descriptor == "z_G" else 0)

    @property
    def descriptor_bytes(self) -> int:
        """Bytes of one float32 descriptor."""
        return 4 * self.descriptor_dim

    # ----------------------------------------------------------------------------------- build
    def _build(self, n_classes: int) -> None:
        self.d_c = self.config.n_conditions or n_classes
        device = resolve_device(self.device)
        # channels_last: the layout of uint8 frames, and oneDNN's fastest for these small convolutions
        # (measured ~20 % faster forward+backward than NCHW on this CPU); values are unchanged
        self.net = self.seeded(lambda: MDFLNet(self.config, self.d_c, n_classes)).to(
            device, memory_format=torch.channels_last)

    def _require_model(self) -> MDFLNet:
        if self.net is None:
            raise MethodError("method 'mdfl' has no model yet: call fit(train_set) or load_state_dict(checkpoint) "
                              "before describe() (the runner does this; or use `vprbench train mdfl --dataset …`)")
        return self.net

    # ------------------------------------------------------------------------------------- fit
    def fit(self, train: TrainSet, workdir: Path | None = None) -> FitReport:
        """Train on ``train`` (frames ``(N, 64, 64, 3)`` uint8, condition labels) for ``config.epochs``.

        Raises:
            MethodError: frames of the wrong size/colour, or fewer than two conditions.
        """
        if train.frames.shape[1:] != (64, 64, 3):
            raise MethodError(f"mdfl: training frames must be (N, 64, 64, 3) RGB uint8, got {train.frames.shape[1:]}; "
                              "build the TrainSet with dataset.train_set(method.input_size, method.color)")
        if train.n_conditions < 2:
            raise MethodError(f"mdfl needs at least two conditions to separate z_C from z_G; dataset "
                              f"{train.dataset or '?'} has {train.n_conditions} ({train.condition_names})")
        labels = np.asarray(train.conditions, dtype=np.int64)
        if labels.min() < 0 or labels.max() >= train.n_conditions:
            raise MethodError(f"mdfl: condition labels must lie in 0..{train.n_conditions - 1}, got {labels.min()}..{labels.max()}")
        cfg, device = self.config, resolve_device(self.device)
        val = diag.ValidationSlice(train, cfg.validation_share)
        fit_idx = val.fit_idx
        sampler = self._place_sampler(train, fit_idx) if cfg.w_place > 0 or cfg.w_swap > 0 else None
        self.condition_names = list(train.condition_names)
        self._build(train.n_conditions)
        trainer = Trainer(self.net, cfg, device, sampler)
        frames, labels_t = as_training_tensors(train.frames[fit_idx], labels[fit_idx])
        probe = np.random.default_rng(self.seed).choice(len(fit_idx), min(PROBE_FRAMES, len(fit_idx)), replace=False)
        probe_x = frames_to_tensor(train.frames[fit_idx][probe], device, channels_last=True)
        probe_y = torch.from_numpy(labels[fit_idx][probe]).to(device)
        baselines = diag.reconstruction_baselines(probe_x.cpu().numpy(), labels[fit_idx][probe])
        grad_probe = (probe_x[:GRAD_BATCH], probe_y[:GRAD_BATCH], None)
        if sampler is not None:  # the gradient probe is a P×K batch, so that L_Place has pairs in it
            idx, places = next(sampler.batches(torch.Generator().manual_seed(self.seed)))
            keep = max(GRAD_BATCH // sampler.K, 2) * sampler.K
            grad_probe = (frames_to_tensor(train.frames[fit_idx][idx[:keep]], device, channels_last=True),
                          torch.from_numpy(labels[fit_idx][idx[:keep]]).to(device), torch.from_numpy(places[:keep]).to(device))

        def epoch_fn(epoch: int, gen: torch.Generator) -> dict[str, float]:
            row = trainer.epoch(frames, labels_t, gen, epoch)
            if (epoch + 1) % cfg.diagnostics_every == 0 or epoch + 1 == cfg.epochs:
                row.update(self._epoch_health(probe_x, grad_probe, baselines, val, trainer))
            return row

        report = self.run_epochs(train, workdir, modules={"net": self.net},
                                 optimizers={"g": trainer.opt_g, "d": trainer.opt_d}, epochs=cfg.epochs,
                                 epoch_fn=epoch_fn)
        self.net.eval()
        report.diagnostics = self._final_diagnostics(train, val, labels)
        return report

    def _place_sampler(self, train: TrainSet, fit_idx: np.ndarray) -> PlaceBatchSampler:
        """P×K batches over the fitting frames' places (the validation places stay out) for ``L_Place``
        and ``L_Swap``.

        Raises:
            MethodError: the dataset has no places, or a batch would hold fewer than two places.
        """
        cfg = self.config
        owner = "mdfl (w_place > 0)" if cfg.w_place > 0 else "mdfl (w_swap > 0, on the place term's P×K batches)"
        places = require_places(train, owner)
        k = cfg.place_k or train.n_conditions
        if cfg.batch_size // k < 2:
            raise MethodError(f"mdfl: batch_size={cfg.batch_size} holds fewer than 2 places of place_k={k} frames; "
                              f"raise batch_size to at least {2 * k} or lower place_k")
        return PlaceBatchSampler(places[fit_idx], np.asarray(train.conditions)[fit_idx], places_per_batch=cfg.batch_size // k,
                                 frames_per_place=k, owner=owner)

    # ---------------------------------------------------------------------------- diagnostics
    def _epoch_health(self, probe_x: torch.Tensor, grad_probe: tuple, baselines: dict[str, float],
                      val: diag.ValidationSlice, trainer: Trainer) -> dict[str, float]:
        """Per-epoch health on training frames: per-term gradient norms (encoder/decoder) on
        ``grad_probe`` = ``(x, y, places or None)``, image reconstruction of ``probe_x`` vs the
        constant and per-condition-mean predictors, validation AUC."""
        net = self._require_model()
        # term_gradients runs the networks in training mode, which moves the decoder's BatchNorm
        # statistics and the discriminator's spectral-norm vectors: put them back, so that the
        # diagnostics never change the training (nor depend on how often they run)
        kept = {k: b.clone() for k, b in net.named_buffers()}
        gx, gy, gplaces = grad_probe
        out = term_gradients(net, gx, gy, self.config, trainer.extras(gplaces))
        net.zero_grad(set_to_none=True)
        with torch.no_grad():
            for k, b in net.named_buffers():
                b.copy_(kept[k])
        net.eval()
        with torch.no_grad():
            x_hat = torch.cat([net.decoder(net.encoder(b).z) for b in probe_x.split(self.batch_size)])
            out["recon_mse"] = float((x_hat - probe_x).pow(2).mean())
        out.update(baselines)
        if len(val):
            out["val_auc"] = val.score(self.describe(val.frames), self.metric)["seqslam"]
        net.train()
        return out

    def _final_diagnostics(self, train: TrainSet, val: diag.ValidationSlice, labels: np.ndarray) -> dict[str, Any]:
        """End of training: linear probes of the condition from ``z_G`` and ``z_C`` (CV on the
        fitting frames; with places also a fresh probe over disjoint places,
        :func:`vprbench.plugins.condition.condition_probe`, with its chance level), retrieval on
        the validation slice against raw pixels, the swap figure."""
        cfg = self.config
        rng = np.random.default_rng(self.seed)
        pick = val.fit_idx[rng.choice(len(val.fit_idx), min(2000, len(val.fit_idx)), replace=False)]
        z = self.encode(train.frames[pick])
        n_g = cfg.z_dim - cfg.z_c_dims(self.d_c)
        chosen = recorded_choices(cfg.profile)
        out: dict[str, Any] = {
            "probe_condition_from_z_G": diag.linear_probe(z[:, :n_g], labels[pick], seed=self.seed),
            "probe_condition_from_z_C": diag.linear_probe(z[:, n_g:], labels[pick], seed=self.seed),
            "probe_chance": float(np.bincount(labels[pick]).max() / len(pick)),
        }
        if train.places is not None:  # the fresh probe on places it never saw, for both codes
            places = np.asarray(train.places)[pick]
            for name, code in (("z_G", z[:, :n_g]), ("z_C", z[:, n_g:])):
                acc, out["condition_probe_chance"] = condition_probe(code, labels[pick], places, seed=self.seed)
                out[f"condition_probe_from_{name}"] = acc
        out["validation"] = val.record(self.describe(val.frames) if len(val) else None, self.metric,
                                       profile=cfg.profile, profile_choice=chosen["profile"],
                                       weight_choices=chosen["weights"])
        if len(val):
            out["swap_image"] = self._swap_grid(val.frames, val.labels, val.places)
        return out

    def _swap_grid(self, frames: np.ndarray, labels: np.ndarray, places: np.ndarray) -> np.ndarray | None:
        """Rows: condition A frames, B frames, decode(z_A), decode(z_G of A with z_C of B),
        decode(z_B), decode(z_G of B with z_C of A) — the same validation places in each column."""
        a, b = 0, int(labels.max())
        common = np.intersect1d(places[labels == a], places[labels == b])
        if a == b or len(common) == 0:
            return None
        chosen = common[np.linspace(0, len(common) - 1, min(SWAP_PLACES, len(common))).round().astype(int)]
        ia = [int(np.flatnonzero((labels == a) & (places == p))[0]) for p in chosen]
        ib = [int(np.flatnonzero((labels == b) & (places == p))[0]) for p in chosen]
        net, device = self._require_model(), resolve_device(self.device)
        n_c = self.config.z_c_dims(self.d_c)
        with torch.no_grad():
            za = net.encoder(frames_to_tensor(frames[ia], device)).z
            zb = net.encoder(frames_to_tensor(frames[ib], device)).z
            swap_ab = torch.cat([za[:, :-n_c], zb[:, -n_c:]], 1)
            swap_ba = torch.cat([zb[:, :-n_c], za[:, -n_c:]], 1)
            decoded = [diag.to_uint8(net.decoder(z).cpu().numpy()) for z in (za, swap_ab, zb, swap_ba)]
        return diag.image_grid([frames[ia], frames[ib], *decoded])

    # -------------------------------------------------------------------------------- describe
    def _to_tensor(self, frames: np.ndarray) -> torch.Tensor:
        return frames_to_tensor(frames, resolve_device(self.device), channels_last=True)

    def encode(self, frames: np.ndarray) -> np.ndarray:
        """All capsule outputs ``z`` ``(N, K·D)`` float32 of uint8 frames ``(N, 64, 64, 3)``."""
        net = self._require_model()
        frames = self.check_frames(frames, "describe")
        net.eval()
        return batched_inference(lambda x: net.encoder(x).z, frames, batch_size=self.batch_size,
                                 to_tensor=self._to_tensor, desc="mdfl describe")

    def describe(self, frames: np.ndarray) -> np.ndarray:
        """Descriptors ``(N, D)`` float32: ``z_G`` (``D = K·D_property − D_C``) or ``z``."""
        z = self.encode(frames)
        return np.ascontiguousarray(z[:, : self.config.z_dim - self.config.z_c_dims(self.d_c)]
                                    if self.config.descriptor == "z_G" else z)

    def predict_conditions(self, frames: np.ndarray) -> np.ndarray:
        """Condition index ``(N,)`` the softmax classifier on ``z_C`` predicts for each frame."""
        net = self._require_model()
        frames = self.check_frames(frames, "describe")
        net.eval()
        logits = batched_inference(lambda x: net.classifier(net.encoder(x).z_c), frames,
                                   batch_size=self.batch_size, to_tensor=self._to_tensor)
        return logits.argmax(1)

    def test_metrics(self, frames_by_condition: dict[str, np.ndarray]) -> dict[str, float]:
        """Condition classifier accuracy on test frames (overall and per condition).

        A condition is labelled by its index in the training ``condition_names`` when the name is
        there, otherwise by its position in ``frames_by_condition`` (the dataset's order).
        """
        self._require_model()
        out: dict[str, float] = {}
        correct = total = 0
        for pos, (cond, frames) in enumerate(frames_by_condition.items()):
            if len(frames) == 0:
                continue
            label = self.condition_names.index(cond) if cond in self.condition_names else pos
            hits = int((self.predict_conditions(frames) == label).sum())
            out[f"condition_accuracy_{cond}"] = hits / len(frames)
            correct, total = correct + hits, total + len(frames)
        out["condition_accuracy"] = correct / total if total else float("nan")
        return out

    # ----------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild the model: config, ``D_C``, condition names, weights, log."""
        net = self._require_model()
        return self.envelope({k: v.detach().cpu() for k, v in net.state_dict().items()},
                             d_c=self.d_c, condition_names=list(self.condition_names))

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a checkpoint of :meth:`state_dict` into this instance.

        Raises:
            MethodError: not an mdfl checkpoint, or trained with another config (except
                ``descriptor``, which only changes what :meth:`describe` returns).
        """
        state = self.open_envelope(state)
        mine, theirs = self.config.resolved(), dict(state["config"])
        # a field the checkpoint predates is not compared: every field added since defaults to
        # what training did before it existed (e.g. w_adv = 0: no adversary)
        differ = sorted(k for k in mine if k != "descriptor" and k in theirs and mine[k] != theirs[k])
        if differ:
            raise MethodError(
                "mdfl: checkpoint was trained with another config (" +
                ", ".join(f"{k}={theirs.get(k)!r} vs {mine[k]!r}" for k in differ) +
                "); create the method with the checkpoint's config, e.g. MDFL.from_checkpoint(path)")
        self.condition_names = list(state["condition_names"])
        self._build(len(self.condition_names))
        if self.d_c != state["d_c"]:
            raise MethodError(f"mdfl: checkpoint has D_C={state['d_c']} but the config gives {self.d_c}")
        self.net.load_state_dict(state["weights"])
        self.net.eval()

    @classmethod
    def from_checkpoint(cls, state: dict[str, Any] | str | Path, *, device: str = "cpu",
                        descriptor: str | None = None) -> "MDFL":
        """A ready model from a checkpoint dict or file, with the config it was trained with."""
        if not isinstance(state, dict):
            state = torch.load(Path(state), map_location="cpu", weights_only=True)
        config = dict(state["config"])
        if descriptor is not None:
            config["descriptor"] = descriptor
        method = cls(config, device=device, seed=int(state.get("seed", 0)))
        method.load_state_dict(state)
        return method
