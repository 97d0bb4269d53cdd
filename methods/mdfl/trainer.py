"""MDFL's alternating optimisation: a discriminator step, then one step of the joint loss (Eq. 14).

:class:`Trainer` holds the two Adam optimisers and runs epochs over uint8 training frames. Batches
are drawn as the paper does — at random across all conditions — unless the place term is on
(``w_place > 0``) or the swap term (``w_swap > 0``): then a place sampler
(:class:`vprbench.methods.place_loss.PlaceBatchSampler`) makes every batch ``P`` places × ``K``
frames from ``K`` different conditions, so that it holds the positive (or swap) pairs the term
learns from.

Speed (one CPU thread, batch 64, the default network; ``tests/benchmarks/test_training_throughput.py``
measures it against this machine's FLOP rate): the decoded batch ``x̂`` is computed once and
shared by every term (``L_GAN``'s gradient is routed to the decoder by
:func:`.objective.backward_terms`, where the earlier code decoded a detached ``z`` a second time),
the discriminator is frozen in the generator step (no wasted weight gradients), batches are
``channels_last`` and Adam is fused.
"""
from __future__ import annotations

from typing import Any, Iterator

import torch

from vprbench.methods.adversarial import d_loss, discriminator_accuracy
from vprbench.plugins.tensors import frames_to_tensor
from vprbench.plugins.epoch_loop import MeanMeter, fused_if_supported, minibatches

from .adversary import dann_scale
from .config import MDFLConfig
from .model import MDFLNet
from .objective import BatchExtras, active_terms, backward_terms, needs_decoder, terms_from


def adam(params, cfg: MDFLConfig, device: torch.device) -> torch.optim.Adam:
    """Adam at the config's rate and betas, fused where torch has the kernel (:func:`fused_if_supported`)."""
    return torch.optim.Adam(params, lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), **fused_if_supported(device))


def place_loss_for(cfg: MDFLConfig) -> Any:
    """The :class:`~vprbench.methods.place_loss.PlaceLoss` of the config (``None`` without ``w_place``)."""
    if cfg.w_place <= 0:
        return None
    from vprbench.methods.place_loss import PlaceLoss

    return PlaceLoss(epsilon=cfg.place_margin if cfg.place_mining else None)


class Trainer:
    """Alternating Adam steps: discriminator ``D_ω`` (``d_steps`` times), then the joint loss over
    encoder, decoder, classifier (and the adversary, with ``w_adv``).

    Args:
        net: the networks; cfg: resolved configuration; device: where to train.
        sampler: batches of a P×K place sampler (``batches(generator)`` yielding ``(frame
            indices, place labels)``, and ``batch_size``) instead of random batches; needed by
            ``w_place > 0`` and ``w_swap > 0``.
    """

    def __init__(self, net: MDFLNet, cfg: MDFLConfig, device: torch.device, sampler: Any = None) -> None:
        if (cfg.w_place > 0 or cfg.w_swap > 0) and sampler is None:
            raise ValueError("mdfl: w_place > 0 or w_swap > 0 needs a place sampler (P×K batches)")
        self.net, self.cfg, self.device, self.sampler = net, cfg, device, sampler
        self.opt_g = adam(net.generator_parameters(), cfg, device)
        self.opt_d = adam(net.discriminator.parameters(), cfg, device)
        self.place_loss = place_loss_for(cfg)
        #: the gradient reversal's λ at the latest step (DANN's schedule over the training's progress)
        self.adv_scale = 0.0

    def extras(self, places: torch.Tensor | None = None) -> BatchExtras:
        """What the optional terms need at the current step."""
        return BatchExtras(adv_scale=self.adv_scale, places=places, place_loss=self.place_loss)

    def step(self, x: torch.Tensor, y: torch.Tensor, places: torch.Tensor | None = None) -> dict[str, float]:
        """One alternating update on a batch; returns the batch's loss terms and accuracies.

        As in DCGAN, the decoded batch ``x̂`` is computed once: the discriminator steps on
        ``x̂`` detached, then the joint loss (its ``L_GAN`` through the updated ``D_ω``, routed to
        the decoder by :func:`.objective.backward_terms`).
        """
        cfg, net = self.cfg, self.net
        terms = active_terms(cfg)
        out: dict[str, float] = {}
        enc = net.encoder(x)
        x_hat = net.decoder(enc.z) if needs_decoder(terms) else None
        if "gan" in terms:
            for _ in range(cfg.d_steps):
                real, fake = net.discriminator(x), net.discriminator(x_hat.detach())
                loss_d = d_loss(real, fake)
                self.opt_d.zero_grad(set_to_none=True)
                loss_d.backward()
                self.opt_d.step()
            out["disc"] = float(loss_d.detach())
            out["disc_acc"] = discriminator_accuracy(real.detach(), fake.detach())
        losses, extras = terms_from(net, x, y, enc, x_hat, cfg, terms, self.extras(places))
        self.opt_g.zero_grad(set_to_none=True)
        joint = backward_terms(net, losses, cfg)
        self.opt_g.step()
        out.update({k: float(v.detach()) for k, v in losses.items()})
        out["joint"] = float(joint)
        out["cond_acc"] = float((extras["logits"].argmax(1) == y).float().mean())
        if "adv_logits" in extras:
            out["adv_acc"] = float((extras["adv_logits"].argmax(1) == y).float().mean())
            out["adv_scale"] = self.adv_scale
        if "place_active" in extras:
            out["place_active"] = float(extras["place_active"])
        return out

    def batches(self, n: int, generator: torch.Generator) -> Iterator[tuple[torch.Tensor, torch.Tensor | None]]:
        """One epoch's ``(frame indices, place labels or None)`` over ``n`` frames.

        Random batches across conditions (the paper's sampling) with ``max_train_frames`` > 0
        drawing only that many frames (a fresh seeded draw each epoch); or the place sampler's
        P×K batches, as many as ``max_train_frames`` frames allow.
        """
        cfg = self.cfg
        if self.sampler is not None:
            limit = cfg.max_train_frames // self.sampler.batch_size if cfg.max_train_frames > 0 else None
            for i, (idx, places) in enumerate(self.sampler.batches(generator)):
                if limit is not None and i >= max(limit, 1):
                    return
                yield torch.from_numpy(idx), torch.from_numpy(places)
            return
        order = torch.randperm(n, generator=generator)
        if 0 < cfg.max_train_frames < n:
            order = order[: cfg.max_train_frames]
        for idx in minibatches(len(order), min(cfg.batch_size, len(order)), generator):
            yield order[idx], None

    def epoch(self, frames: torch.Tensor, labels: torch.Tensor, generator: torch.Generator,
              epoch: int = 0) -> dict[str, float]:
        """Train epoch ``epoch`` (0-based) on uint8 frames ``(N, 64, 64, 3)`` and labels ``(N,)``.

        Batches go in as ``channels_last`` (the layout of the uint8 frames, and oneDNN's fastest
        for these convolutions). The adversary's ``λ`` follows the progress through all
        ``cfg.epochs`` epochs, step by step.
        """
        meter = MeanMeter()
        plan = list(self.batches(len(frames), generator))
        for i, (pick, places) in enumerate(plan):
            self.adv_scale = dann_scale((epoch + i / max(len(plan), 1)) / self.cfg.epochs)
            x = frames_to_tensor(frames[pick].numpy(), self.device, channels_last=True)
            meter.add(**self.step(x, labels[pick].to(self.device),
                                  places.to(self.device) if places is not None else None))
        return meter.means()

