"""The joint loss of MDFL (paper Eq. 14) and its alternating optimisation.

``L_Joint = w_feature·L_Feature + w_gan·L_GAN + w_cond·L_Cond + w_image·L_Image``, where, for a
batch of real images ``x`` with condition labels ``y``:

* ``z = p_θ(x)``, ``x̂ = q_φ(z)`` (decoded image), ``ẑ = p_θ(x̂)`` (re-encoded, Fig. 3);
* ``L_Feature`` (Eq. 8): distance between ``z`` and ``ẑ`` — the upper bound on ``H(z|x)``;
* ``L_GAN`` (Eq. 9), generator side: non-saturating ``−log D_ω(q_φ(z))`` (Goodfellow et al. 2014),
  minimised over the decoder ``φ`` only — Eq. 9 is ``min_φ max_ω``, so by default its gradient is
  accumulated into ``φ`` alone (:func:`backward_terms`) and the encoder gets no adversarial
  gradient (``gan_trains_encoder=True`` restores the earlier routing); the discriminator is
  trained in a separate step on
  ``−[log D_ω(x) + log(1 − D_ω(x̂))]``;
* ``L_Cond``: softmax cross-entropy of a plain linear classifier on ``z_C`` against ``y`` (reduces
  ``H(z_C|x)``);
* ``L_Image`` (Eq. 12): ``‖x − x̂‖``, by default the Euclidean norm of each image's error
  averaged over the batch — the paper's "L2 image reconstruction loss". The earlier per-pixel
  mean of squares has a gradient ~100× smaller at this image size, which let ``L_GAN`` dominate
  the decoder so that it never learned to reconstruct (``image_loss="mse"`` keeps it selectable).

Beyond the paper, three optional terms (weight 0 by default), two on the descriptor ``z_G``:

* ``L_Adv`` (``w_adv``): cross-entropy of the condition adversary on ``z_G`` behind a
  gradient-reversal layer (:mod:`.adversary`): the adversary learns to read the condition from
  ``z_G``, the encoder to hide it;
* ``L_Place`` (``w_place``): the multi-similarity loss of :mod:`vprbench.methods.place_loss` on
  ``z_G`` over a P×K place batch: the same place under other conditions close, other places far;
* ``L_Swap`` (``w_swap``): the paired form of the separation the paper intends, on the same P×K
  batches (frames of one place under several conditions are aligned): the decoder fed ``z_G`` of a
  frame of place ``a`` in condition 1 and ``z_C`` of a frame in condition 2 must reconstruct the
  frame of place ``a`` in condition 2 (:func:`swap_pairs`, :func:`swap_reconstruction`). Its
  gradient reaches the encoder (through both codes) and the decoder, nothing else.

Every term is ≥ 0 and averaged over the batch. A term whose weight is 0 is not computed at all
(ablations are faster and cannot leak gradients). The alternating optimisation that uses them is
:class:`.trainer.Trainer`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vprbench.methods.adversarial import g_loss
from vprbench.methods.adversarial.freeze import frozen

from .config import MDFLConfig
from .model import Encoding, MDFLNet

TERMS = ("feature", "gan", "cond", "image")  # Eq. 14
EXTRA_TERMS = ("adv", "place", "swap")  # beyond the paper: w_adv, w_place, w_swap


def feature_reconstruction(z_hat: torch.Tensor, z: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    """``L_Feature(z, ẑ)``: ``"mse"`` mean squared difference, ``"l1"`` mean absolute, ``"cosine"`` mean ``1 − cos``."""
    if kind == "cosine":
        return (1.0 - F.cosine_similarity(z_hat, z, dim=1, eps=1e-8)).mean()
    if kind == "l1":
        return F.l1_loss(z_hat, z)
    return F.mse_loss(z_hat, z)


def image_reconstruction(x_hat: torch.Tensor, x: torch.Tensor, kind: str = "l2") -> torch.Tensor:
    """``L_Image = ‖x − x̂‖`` for images ``(B, C, H, W)``, averaged over the batch.

    ``"l2"``: Euclidean norm of each image's error (Eq. 12); ``"sse"``: its square (sum over
    pixels); ``"mse"``: per-pixel mean of the square; ``"l1"``: per-pixel mean absolute error.
    """
    diff = (x_hat - x).flatten(1)
    if kind == "l2":
        # sqrt(Σd² + ε): the norm's gradient d/‖d‖ is undefined at d = 0
        return torch.sqrt(diff.pow(2).sum(1) + 1e-8).mean()
    if kind == "sse":
        return diff.pow(2).sum(1).mean()
    return diff.abs().mean() if kind == "l1" else diff.pow(2).mean()


def weights(cfg: MDFLConfig) -> dict[str, float]:
    """Loss weights by term name: Eq. 14's four and the optional ``adv``, ``place``, ``swap``."""
    return {"feature": cfg.w_feature, "gan": cfg.w_gan, "cond": cfg.w_cond, "image": cfg.w_image,
            "adv": cfg.w_adv, "place": cfg.w_place, "swap": cfg.w_swap}


def _next_in_cycle(candidates: torch.Tensor, start: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For each row ``j`` of a boolean ``(B, B)`` mask, the first column ``k`` at or after
    ``start[j] + 1`` (cyclically) that is ``True``; returns ``(index (B,), found (B,) bool)``."""
    b = candidates.shape[1]
    offset = (torch.arange(b, device=candidates.device)[None, :] - start[:, None] - 1) % b
    key = torch.where(candidates, offset, torch.full_like(offset, b))
    first = key.argmin(1)
    return first, key.gather(1, first[:, None])[:, 0] < b


def swap_pairs(y: torch.Tensor, places: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Who is paired with whom in ``L_Swap``, for a batch's condition labels ``y`` and places ``(B,)``.

    For each frame ``j`` (place ``a``, condition ``c1``) with a frame of the same place in another
    condition in the batch: ``target[j]``, the next such frame in batch order (place ``a``,
    condition ``c2``), and ``style[j]``, the frame whose ``z_C`` is used: the next frame of
    condition ``c2`` at *another* place where the batch has one (so the place can come from
    ``z_G`` alone), else the target itself. Returns ``(rows, target, style)``, int64 index tensors
    of one length (the frames that have a partner); deterministic (no randomness).
    """
    same_place = places[:, None] == places[None, :]
    rows_all = torch.arange(len(y), device=y.device)
    target, has = _next_in_cycle(same_place & (y[:, None] != y[None, :]), rows_all)
    rows, target = rows_all[has], target[has]
    style_cand = (y[None, :] == y[target][:, None]) & (places[None, :] != places[rows][:, None])
    style, found = _next_in_cycle(style_cand, target)
    return rows, target, torch.where(found, style, target)


def swap_reconstruction(net: MDFLNet, x: torch.Tensor, enc: Encoding, y: torch.Tensor, places: torch.Tensor,
                        kind: str) -> torch.Tensor:
    """``L_Swap``: ``‖x[target] − q_φ([z_G[rows], z_C[style]])‖`` per image (``image_loss``
    ``kind``), averaged over the pairs of :func:`swap_pairs`; ``x`` ``(B, 3, 64, 64)`` in [-1, 1].

    Raises:
        ValueError: no frame of the batch has its place under another condition.
    """
    rows, target, style = swap_pairs(y, places)
    if len(rows) == 0:
        raise ValueError("L_Swap needs a batch holding some place under two conditions (P×K batches)")
    swapped = net.decoder(torch.cat([enc.z_g[rows], enc.z_c[style]], 1))
    return image_reconstruction(swapped, x[target], kind)


@dataclass
class BatchExtras:
    """What the optional terms need besides images and condition labels.

    Attributes:
        adv_scale: the gradient reversal's ``λ`` for ``L_Adv`` (:func:`.adversary.dann_scale`).
        places: ``(B,)`` place labels of a P×K batch, for ``L_Place``.
        place_loss: the :class:`~vprbench.methods.place_loss.PlaceLoss` to apply.
    """

    adv_scale: float = 1.0
    places: torch.Tensor | None = None
    place_loss: Any = None


def active_terms(cfg: MDFLConfig) -> tuple[str, ...]:
    """Terms with a non-zero weight, in :data:`TERMS` then :data:`EXTRA_TERMS` order."""
    w = weights(cfg)
    return tuple(t for t in TERMS + EXTRA_TERMS if w[t] > 0)


def needs_decoder(terms: tuple[str, ...]) -> bool:
    return bool({"image", "gan", "feature"} & set(terms))


def terms_from(net: MDFLNet, x: torch.Tensor, y: torch.Tensor, enc: Encoding, x_hat: torch.Tensor | None,
               cfg: MDFLConfig, terms: tuple[str, ...], batch: BatchExtras | None = None,
               ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The terms given the encoding ``enc = p_θ(x)`` and the decoded ``x_hat = q_φ(z)``.

    ``L_GAN`` is computed on the same ``x̂`` as ``L_Image`` and ``L_Feature`` (one decoder pass);
    :func:`backward_terms` restricts its gradient to the decoder. ``D_ω`` is frozen while it
    scores ``x̂`` here: the generator step never accumulates gradients in ``ω``.

    ``extras`` also holds ``adv_logits`` (with ``L_Adv``) and ``place_active`` (with ``L_Place``:
    the share of the batch's frames the pair miner kept an anchor pair for).
    """
    batch = batch or BatchExtras()
    losses: dict[str, torch.Tensor] = {}
    extras: dict[str, torch.Tensor] = {"logits": net.classifier(enc.z_c)}
    if "cond" in terms:
        losses["cond"] = F.cross_entropy(extras["logits"], y)
    if "adv" in terms:
        if net.adversary is None:
            raise ValueError("L_Adv needs the network built with w_adv > 0 (it has no adversary)")
        extras["adv_logits"] = net.adversary(enc.z_g, batch.adv_scale)
        losses["adv"] = F.cross_entropy(extras["adv_logits"], y)
    if "place" in terms:
        if batch.places is None or batch.place_loss is None:
            raise ValueError("L_Place needs the batch's place labels and a PlaceLoss (P×K batches)")
        place = batch.place_loss(enc.z_g, batch.places)
        losses["place"] = place.loss
        extras["place_active"] = torch.tensor(place.active)
    if "swap" in terms:
        if batch.places is None:
            raise ValueError("L_Swap needs the batch's place labels (P×K batches)")
        losses["swap"] = swap_reconstruction(net, x, enc, y, batch.places, cfg.image_loss)
    if x_hat is not None:
        extras["x_hat"] = x_hat
        if "image" in terms:
            losses["image"] = image_reconstruction(x_hat, x, cfg.image_loss)
        if "gan" in terms:
            with frozen(net.discriminator):
                losses["gan"] = g_loss(net.discriminator(x_hat))
        if "feature" in terms:
            target = enc.z.detach() if cfg.feature_detach else enc.z
            losses["feature"] = feature_reconstruction(net.encoder(x_hat).z, target, cfg.feature_loss)
    return losses, extras


def trained_by(net: MDFLNet, term: str, cfg: MDFLConfig) -> list[torch.nn.Parameter] | None:
    """The parameters a term is minimised over, where that is fewer than all it reaches.

    ``L_GAN``: the decoder ``φ`` only (Eq. 9's ``min_φ``), unless ``gan_trains_encoder``;
    ``None`` (every parameter the term's graph reaches) for the others.
    """
    if term == "gan" and not cfg.gan_trains_encoder:
        return net.decoder_parameters()
    return None


def backward_terms(net: MDFLNet, losses: dict[str, torch.Tensor], cfg: MDFLConfig) -> torch.Tensor:
    """Accumulate the weighted terms' gradients in ``.grad``, each term only into the parameters
    :func:`trained_by` names; returns the joint loss (Eq. 14, detached).

    A routed term is backpropagated first with ``inputs=`` its parameters (autograd computes no
    gradient outside them: for ``L_GAN`` none at ``θ``, where the earlier code decoded a detached
    ``z`` a second time to the same end), keeping the shared graph for the rest, which follows
    in one pass.
    """
    w = weights(cfg)
    routes = {t: trained_by(net, t, cfg) for t in losses}
    free = [w[t] * loss for t, loss in losses.items() if routes[t] is None]
    routed = [t for t in losses if routes[t] is not None]
    for i, term in enumerate(routed):
        (w[term] * losses[term]).backward(inputs=routes[term], retain_graph=bool(free) or i + 1 < len(routed))
    if free:
        torch.stack(free).sum().backward()
    return joint_loss({k: v.detach() for k, v in losses.items()}, cfg)


def term_gradients(net: MDFLNet, x: torch.Tensor, y: torch.Tensor, cfg: MDFLConfig,
                   batch: BatchExtras | None = None) -> dict[str, float]:
    """Per-term gradient norms at the encoder ``θ`` and the decoder ``φ`` on one batch, and the
    cosine between ``L_GAN``'s and ``L_Image``'s gradients where both reach a module.

    Each term's gradient is taken with its weight applied and routed as in training
    (:func:`trained_by`): what the optimiser sees. Keys: ``grad_<term>_enc``, ``grad_<term>_dec``
    and ``cos_gan_image_enc``/``_dec``. Leaves no gradient in the parameters' ``.grad``.
    """
    terms = active_terms(cfg)
    if batch is None or batch.places is None:
        terms = tuple(t for t in terms if t not in ("place", "swap"))  # need a P×K batch
    enc = net.encoder(x)
    x_hat = net.decoder(enc.z) if needs_decoder(terms) else None
    losses, _ = terms_from(net, x, y, enc, x_hat, cfg, terms, batch)
    w = weights(cfg)
    groups = {"enc": net.encoder_parameters(), "dec": net.decoder_parameters()}
    out: dict[str, float] = {}
    flat: dict[tuple[str, str], torch.Tensor] = {}
    for term, loss in losses.items():
        allowed = trained_by(net, term, cfg)
        allowed_ids = None if allowed is None else {id(p) for p in allowed}
        params = [p for g in groups.values() for p in g if allowed_ids is None or id(p) in allowed_ids]
        grads = dict(zip(map(id, params), torch.autograd.grad(w[term] * loss, params, retain_graph=True,
                                                              allow_unused=True)))
        for g, group in groups.items():  # one backward per term, split by module
            vec = torch.cat([(grads.get(id(p)) if grads.get(id(p)) is not None else torch.zeros_like(p)).flatten()
                             for p in group])
            flat[(term, g)] = vec
            out[f"grad_{term}_{g}"] = float(vec.norm())
    for g in groups:
        a, b = flat.get(("gan", g)), flat.get(("image", g))
        if a is not None and b is not None and float(a.norm()) > 0 and float(b.norm()) > 0:
            out[f"cos_gan_image_{g}"] = float(F.cosine_similarity(a, b, dim=0))
    return out


def joint_loss(losses: dict[str, torch.Tensor], cfg: MDFLConfig) -> torch.Tensor:
    """Eq. 14: weighted sum of the computed terms."""
    w = weights(cfg)
    parts = [w[k] * v for k, v in losses.items()]
    if not parts:
        raise ValueError("joint_loss: no loss term computed (all weights are 0)")
    return torch.stack(parts).sum()


def as_training_tensors(frames: np.ndarray, labels: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 frames ``(N, H, W, 3)`` and labels ``(N,)`` → CPU tensors (frames stay uint8 to save memory)."""
    return torch.from_numpy(np.ascontiguousarray(frames)), torch.from_numpy(np.asarray(labels, dtype=np.int64))
