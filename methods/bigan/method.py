"""The ``bigan`` method: BiGAN encoder features ``E(x)`` as place descriptors (MDFL paper's 4th baseline).

Model (``model.py``): encoder ``E: x → z``, DCGAN generator ``G: z → x`` and a joint
discriminator ``D(x, z)``, trained with the BiGAN objective (``objective.py``) on the training
frames of *all* conditions mixed, **ignoring the condition labels** — that is the point of this
unsupervised baseline. The descriptor of a 64×64×3 frame is ``E(x)``: ``latent_dim`` float32
values, i.e. ``4·latent_dim`` bytes (256 B with the ``quick`` profile, 800 B with ``paper``).

Choices the BiGAN paper leaves open (all configurable, see :class:`BiGANConfig`):

* **Latent prior** — ``gaussian`` N(0, I) by default, with a linear encoder output. A uniform prior
  (the BiGAN paper's) has a hard support edge: an unbounded encoder is then told apart by range
  alone, and a tanh head to avoid that saturates. ``prior="uniform"`` (with a tanh head) is kept.
* **Non-saturating loss** — ``flipped``: E and G minimise D's loss with the labels swapped (the
  "inverse" objective of the BiGAN paper, §3.4), which keeps gradients strong while D wins early on.
  ``loss="minimax"`` trains on the saturating value of the game itself.
* **Normalisation** — BatchNorm in E and G (DCGAN); *spectral* normalisation and dropout in D.
  BatchNorm in D would mix batch statistics of the all-real and all-generated batches it sees
  separately (a shortcut that tells them apart without looking at the pair); spectral norm bounds
  D's Lipschitz constant, which stabilises short CPU trainings. At inference E runs in eval mode
  (running statistics), so a frame's descriptor never depends on the other frames in its batch.
* **D dropout** — 0.5 in ``quick``, 0.2 (ALI's value) in ``paper``. In the 12-epoch CPU budget a D
  with dropout 0.2 wins from epoch 2 on (training ``d_acc`` 0.84–0.97 on ``synthetic-seasons``,
  ``E(x)`` norms twice the prior's); with 0.5 the game stays balanced (``d_acc`` ≈ 0.6) and
  ``‖E(x)‖`` matches the prior's ``√d``. Chosen from these training-set health measures only.
* **Metric** — ``cosine``. Under an isotropic prior in ``d`` dimensions the norm of ``z``
  concentrates near ``√d`` and carries little information; the direction of ``E(x)`` is what
  ``G`` decodes into an image, and cosine ignores any drift of the encoder's output scale.
* **Optimiser** — Adam (2e-4, β = (0.5, 0.999), weight decay 2.5e-5, BiGAN paper), one D step then
  one E+G step per mini-batch, on the same batch and prior sample.

Determinism: networks are initialised from ``seed`` and every epoch is seeded by
:class:`vprbench.plugins.epoch_loop.EpochLoop`, so a fixed seed gives bit-identical descriptors on CPU *at a
fixed torch thread count* (GAN training amplifies the rounding differences between thread counts).

Training health per epoch (``training_log``): ``d_loss``, ``eg_loss``, ``d_acc`` (D's accuracy on the
training pairs; near 0.5 is a balanced game, near 1.0 means D wins and E/G learn little), and on a
fixed probe of training frames in eval mode ``recon_mse`` = mean squared error of ``G(E(x))`` vs
``x`` (pixels in [-1, 1]), ``recon_rel`` = ``recon_mse`` over the error of predicting the probe's mean
image (< 1: the code ``E(x)`` carries information about ``x`` that G can decode), and ``latent_mse`` = mean squared error of ``E(G(z))`` vs ``z``.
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
from vprbench.plugins.epoch_loop import MeanMeter, fused_if_supported, minibatches

from .config import PROBE, BiGANConfig, recorded_choices, resolve
from .model import build_networks, sample_prior
from .objective import alternating_step

@register_method("bigan")
class BiGAN(LearnedTorchMethod):
    """BiGAN (Donahue et al., ICLR 2017) encoder descriptors; see the module docstring."""

    metric = "cosine"
    config_class = BiGANConfig
    color = "rgb"
    version = 1

    def __init__(self, config: Any = None, *, device: str = "cpu", seed: int = 0) -> None:
        super().__init__(config, device=device, seed=seed)
        self.nets: dict[str, torch.nn.Module] | None = None

    # --------------------------------------------------------------------------- identity
    @property
    def cfg(self) -> dict[str, Any]:
        """The resolved parameters (the profile is applied when the config is built)."""
        return resolve(self.config)

    @property
    def choices(self) -> dict[str, Any]:
        """What chose the defaults this config runs with (recorded in ``run.json``): the profile's
        schedule and prior with the ``experiments/`` section that measured each."""
        return recorded_choices(self.config.profile)

    @property
    def descriptor_bytes(self) -> int:
        """Bytes of one descriptor (``latent_dim`` float32)."""
        return 4 * self.cfg["latent_dim"]

    # --------------------------------------------------------------------------- networks
    def _build(self) -> dict[str, torch.nn.Module]:
        """Fresh networks, initialised from ``seed`` without touching the global RNG state."""
        nets = self.seeded(lambda: build_networks(self.cfg))
        device = resolve_device(self.device)
        # channels_last: the layout the uint8 frames arrive in, and oneDNN's fastest for these
        # convolutions (measured ~10 % faster training steps on this CPU); values are unchanged
        return {k: v.to(device, memory_format=torch.channels_last) for k, v in nets.items()}

    def _require_nets(self) -> dict[str, torch.nn.Module]:
        if self.nets is None:
            raise MethodError("method 'bigan': not trained; call fit(train_set) or load_state_dict(checkpoint) "
                              "before describe()")
        return self.nets

    def _to_input(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        return frames_to_tensor(np.asarray(frames), resolve_device(self.device), channels_last=True)

    # --------------------------------------------------------------------------- training
    def fit(self, train: TrainSet, workdir: Path | None = None) -> FitReport:
        """Train E, G and D on ``train.frames`` (64×64 RGB uint8); ``train.conditions`` is ignored."""
        cfg = self.cfg
        val = diag.ValidationSlice(train, cfg["validation_share"])
        frames = self.check_frames(train.frames, "fit")[val.fit_idx]
        labels = np.asarray(train.conditions)[val.fit_idx]
        if len(frames) < cfg["batch_size"]:
            raise MethodError(f"method 'bigan': {len(frames)} training frames are fewer than one batch "
                              f"({cfg['batch_size']}); lower bigan.batch_size or give more frames")
        self.nets = nets = self._build()
        enc, gen, disc = nets["encoder"], nets["generator"], nets["discriminator"]
        device = resolve_device(self.device)
        adam = dict(lr=cfg["lr"], betas=cfg["betas"], weight_decay=cfg["weight_decay"], **fused_if_supported(device))
        opt_d = torch.optim.Adam(disc.parameters(), **adam)
        opt_eg = torch.optim.Adam([*enc.parameters(), *gen.parameters()], **adam)
        pixels = torch.from_numpy(np.ascontiguousarray(frames)).to(device)  # uint8, converted per batch
        probe_x, probe_z, probe_pick = self._probe(frames)
        probe_var = float(((probe_x - probe_x.mean(0)) ** 2).mean())  # MSE of predicting the mean image
        baselines = diag.reconstruction_baselines(probe_x.cpu().numpy(), labels[probe_pick])
        scored: dict[int, dict[str, float]] = {}  # epoch → the validation slice's scores after it

        def epoch_fn(epoch: int, generator: torch.Generator) -> dict[str, float]:
            meter = MeanMeter()
            order = None
            if 0 < cfg["max_train_frames"] < len(pixels):  # a fresh seeded draw of frames each epoch
                order = torch.randperm(len(pixels), generator=generator)[: cfg["max_train_frames"]]
            for idx in minibatches(len(pixels) if order is None else len(order), cfg["batch_size"], generator):
                idx = idx if order is None else order[idx]
                x = pixels[idx.to(device)].permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
                z = sample_prior(len(idx), cfg["latent_dim"], cfg["prior"], device=device)
                meter.add(**alternating_step(enc, gen, disc, opt_d, opt_eg, x, z, cfg["loss"]))
            row = meter.means()
            if (epoch + 1) % cfg["diagnostics_every"] == 0 or epoch + 1 == cfg["epochs"]:
                row.update({**self._health(probe_x, probe_z, probe_var), **baselines})  # eval mode: no side effects
                if len(val):
                    scored[epoch] = val.score(self.describe(val.frames), self.metric)
                    row["val_auc"] = scored[epoch]["seqslam"]
            return row

        report = self.run_epochs(train, workdir, modules=nets, optimizers={"d": opt_d, "eg": opt_eg},
                                 epochs=cfg["epochs"], epoch_fn=epoch_fn)
        report.diagnostics = self._final_diagnostics(frames, labels, val, scored.get(cfg["epochs"] - 1))
        return report

    def _final_diagnostics(self, frames: np.ndarray, labels: np.ndarray, val: diag.ValidationSlice,
                           last_scores: dict[str, float] | None = None) -> dict[str, Any]:
        """End of training: retrieval on the validation slice against raw pixels (``last_scores``:
        the last epoch's scores of the same weights, when this fit computed them), a reconstruction
        figure and, where the profile asks for it (:data:`~.config.PROBE`), a linear probe of the
        condition from ``E(x)`` (CV on the fitting frames)."""
        out: dict[str, Any] = {}
        if PROBE[self.cfg["profile"]]:
            pick = np.random.default_rng(self.seed).choice(len(frames), min(2000, len(frames)), replace=False)
            out["probe_condition_from_z"] = diag.linear_probe(self.describe(frames[pick]), labels[pick], seed=self.seed)
            out["probe_chance"] = float(np.bincount(labels[pick]).max() / len(pick))
        described = self.describe(val.frames) if len(val) and not last_scores else None
        out["validation"] = val.record(described, self.metric, scores=last_scores, profile=self.cfg["profile"],
                                       profile_choice=recorded_choices(self.cfg["profile"])["profile"])
        shown = val.frames if len(val) else frames
        nets = self._require_nets()
        enc, gen = nets["encoder"].eval(), nets["generator"].eval()
        rows = []
        for c in np.unique(val.labels if len(val) else labels)[:3]:
            sel = np.flatnonzero((val.labels if len(val) else labels) == c)
            sel = sel[np.linspace(0, len(sel) - 1, min(6, len(sel))).round().astype(int)]
            with torch.no_grad():
                decoded = gen(enc(self._to_input(shown[sel]))).cpu().numpy()
            rows += [shown[sel], diag.to_uint8(decoded)]
        out["reconstruction_image"] = diag.image_grid(rows)
        return out

    def _probe(self, frames: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        """Fixed health-probe inputs: up to ``probe_frames`` evenly spaced frames (and their indices)
        and as many prior samples."""
        n = min(self.cfg["probe_frames"], len(frames))
        pick = np.linspace(0, len(frames) - 1, n).round().astype(int)
        z = sample_prior(n, self.cfg["latent_dim"], self.cfg["prior"],
                         generator=torch.Generator().manual_seed(self.seed + 1), device=resolve_device(self.device))
        return self._to_input(frames[pick]), z, pick

    @torch.no_grad()
    def _health(self, x: torch.Tensor, z: torch.Tensor, var: float) -> dict[str, float]:
        """``recon_mse`` of ``G(E(x))``, ``recon_rel`` = that / ``var`` (the mean image's MSE; < 1 means
        ``G(E(x))`` knows more about ``x`` than the average frame does) and ``latent_mse`` of ``E(G(z))``."""
        nets = self._require_nets()
        modes = {k: m.training for k, m in nets.items()}
        for m in nets.values():
            m.eval()
        enc, gen = nets["encoder"], nets["generator"]
        recon, latent = MeanMeter(), MeanMeter()
        for start in range(0, len(x), 256):
            xb, zb = x[start:start + 256], z[start:start + 256]
            recon.add(v=torch.mean((gen(enc(xb)) - xb) ** 2))
            latent.add(v=torch.mean((enc(gen(zb)) - zb) ** 2))
        for k, m in nets.items():
            m.train(modes[k])
        mse = recon.means()["v"]
        return {"recon_mse": mse, "recon_rel": mse / max(var, 1e-12), "latent_mse": latent.means()["v"]}

    # --------------------------------------------------------------------------- inference
    def describe(self, frames: np.ndarray) -> np.ndarray:
        """``(N, 64, 64, 3)`` uint8 RGB → ``(N, latent_dim)`` float32 ``E(x)`` (eval mode, no grad)."""
        enc = self._require_nets()["encoder"].eval()
        frames = self.check_frames(frames, "describe")
        return batched_inference(enc, frames, batch_size=self.batch_size, to_tensor=self._to_input,
                                 desc=None).reshape(len(frames), self.cfg["latent_dim"])

    def test_metrics(self, frames_by_condition: dict[str, np.ndarray]) -> dict[str, float]:
        """``recon_mse/<condition>``: how well ``G(E(x))`` reproduces each condition's test frames."""
        nets = self._require_nets()
        enc, gen = nets["encoder"].eval(), nets["generator"].eval()
        out = {}
        for cond, frames in frames_by_condition.items():
            err = batched_inference(lambda x: ((gen(enc(x)) - x) ** 2).mean(dim=(1, 2, 3)),
                                    self.check_frames(frames, "test_metrics"), batch_size=self.batch_size,
                                    to_tensor=self._to_input)
            out[f"recon_mse/{cond}"] = float(err.mean()) if err.size else float("nan")
        return out

    # --------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Resolved config, seed, weights of E, G, D (CPU tensors) and the training log."""
        nets = self._require_nets()
        return self.envelope({k: {n: t.detach().cpu() for n, t in m.state_dict().items()} for k, m in nets.items()})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (on a fresh instance too; its config and seed are taken over)."""
        state = self.open_envelope(state)
        # Every value is pinned, so the restored model does not depend on today's profile table.
        self.config = BiGANConfig(**state["config"])
        self.nets = self._build()
        for k, m in self.nets.items():
            m.load_state_dict(state["weights"][k])
            m.eval()
