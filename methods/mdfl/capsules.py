"""The VLAD-like capsule layer of MDFL (paper Eq. 2–5), with dynamic routing.

Classic VLAD (Eq. 1) pools local descriptors ``x_i`` into ``v_k = Σ_i q_ik (x_i − μ_k)`` with soft
assignments ``q_ik`` that sum to one over the ``K`` clusters. MDFL makes both parts learnable
(Eq. 2): ``v_k = Σ_i Q_k(x_i) · r(x_i, μ_k)``, where

* the residual (Eq. 3) is built from a per-(input, cluster) linear map
  ``f(x_i, μ_k) = W_ik x_i + b_k`` minus its mean over clusters,
  ``r(x_i, μ_k) = f(x_i, μ_k) − mean_k f(x_i, μ_k)`` (the paper writes ``1/N Σ_k``; the sum runs
  over the clusters, so we divide by ``K``: the mean over what is summed);
* the assignment (Eq. 4) is a softmax over clusters of routing logits,
  ``Q_k(x_i) = exp(b_ik) / Σ_j exp(b_ij)``;
* the logits are found by dynamic routing (Sabour et al. 2017, "Dynamic routing between
  capsules", Procedure 1): start at ``b_ik = 0``; each iteration computes ``v_k`` (Eq. 5) and adds
  the agreement ``⟨r(x_i, μ_k), v_k⟩`` to ``b_ik``.

``v_k`` is passed through a squash non-linearity (Sabour's by default) so that capsule lengths stay
in [0, 1) whatever the number of inputs ``N``.
"""
from __future__ import annotations

import math

import torch
from torch import nn

#: Frames routed together (see :meth:`VladCapsuleLayer.forward`): 16 frames' residuals are 2 MB
#: with the default sizes. Measured fwd+bwd at batch 64 (1 thread, loaded machine): chunks of 16
#: ≈ 45 ms, 8 ≈ 55 ms, 4 ≈ 75 ms, the whole batch ≈ 80 ms (the earlier einsum form: ≈ 115 ms).
ROUTING_CHUNK = 16


def squash(s: torch.Tensor, kind: str = "sabour", dim: int = -1, eps: float = 1e-8) -> torch.Tensor:
    """Capsule non-linearity along ``dim``.

    ``"sabour"``: ``‖s‖² / (1 + ‖s‖²) · s / ‖s‖`` (length in [0, 1), direction kept);
    ``"unit"``: ``s / ‖s‖``; ``"none"``: identity.
    """
    if kind == "none":
        return s
    sq = (s * s).sum(dim=dim, keepdim=True)
    norm = torch.sqrt(sq + eps)
    if kind == "unit":
        return s / norm
    return (sq / (1.0 + sq)) * (s / norm)


class PrimaryCapsules(nn.Module):
    """Convolution turning a stem feature map into ``N`` low-level capsule vectors ``x_i``.

    Input ``(B, in_channels, 16, 16)`` → a 4×4 stride-2 convolution to ``types · dim`` channels on
    an 8×8 grid → ``(B, N, dim)`` with ``N = 64 · types``, each vector squashed (as Sabour's
    primary capsules).
    """

    def __init__(self, in_channels: int, types: int, dim: int, squash_kind: str = "sabour") -> None:
        super().__init__()
        self.types, self.dim, self.squash_kind = types, dim, squash_kind
        self.conv = nn.Conv2d(in_channels, types * dim, 4, stride=2, padding=1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        u = self.conv(h)  # (B, types·dim, H', W')
        b, _, hh, ww = u.shape
        u = u.view(b, self.types, self.dim, hh * ww).permute(0, 1, 3, 2).reshape(b, self.types * hh * ww, self.dim)
        return squash(u, self.squash_kind)


class VladCapsuleLayer(nn.Module):
    """Eq. 2–5: ``N`` inputs of length ``d_in`` → ``K`` capsules of length ``d_out``.

    Args:
        n_inputs: ``N``, number of low-level vectors ``x_i`` (fixed: ``W_ik`` is per input).
        d_in: length of each ``x_i``.
        n_capsules: ``K``, number of clusters / higher-level capsules.
        d_out: ``D_property``, length of each ``v_k``.
        routing_iters: dynamic-routing iterations (≥ 1; 1 = uniform assignment ``1/K``).
        squash_kind: see :func:`squash`.
    """

    def __init__(self, n_inputs: int, d_in: int, n_capsules: int, d_out: int, routing_iters: int = 3,
                 squash_kind: str = "sabour") -> None:
        super().__init__()
        self.n_inputs, self.n_capsules, self.routing_iters, self.squash_kind = n_inputs, n_capsules, routing_iters, squash_kind
        # W_ik: one d_out×d_in matrix per (input i, cluster k); b_k: one bias per cluster (Eq. 3).
        # Init scale: with inputs of length ~1 and Q = 1/K, ‖s_k‖ = ‖Σ_i Q r_ik‖ comes out ~1, the
        # sensitive range of the squash (a DCGAN-like 0.02 would give ‖v_k‖ ≈ 0, a dead layer).
        std = n_capsules / math.sqrt(n_inputs * d_out)
        self.weight = nn.Parameter(torch.randn(n_inputs, n_capsules, d_out, d_in) * std)
        self.bias = nn.Parameter(torch.zeros(n_capsules, d_out))

    def mapping(self, x: torch.Tensor) -> torch.Tensor:
        """``f(x_i, μ_k) = W_ik x_i + b_k``: ``(B, N, d_in)`` → ``(B, N, K, d_out)`` (Eq. 3 written out;
        :meth:`forward` uses :meth:`residuals`, the same residual in one product)."""
        if x.shape[1] != self.n_inputs:
            raise ValueError(f"VladCapsuleLayer expects {self.n_inputs} input vectors, got {x.shape[1]}")
        return torch.einsum("nkoi,bni->bnko", self.weight, x) + self.bias

    @staticmethod
    def residual(f: torch.Tensor) -> torch.Tensor:
        """``r = f − mean_k f`` over the cluster axis (dim 2) of ``(B, N, K, d_out)``."""
        return f - f.mean(dim=2, keepdim=True)

    def residuals(self, x: torch.Tensor) -> torch.Tensor:
        """``r(x_i, μ_k)`` of Eq. 3 in one product, laid out ``(N, B, K, d_out)``.

        ``mean_k f(x_i, μ_k) = (mean_k W_ik) x_i + mean_k b_k``, so the residual is the linear map
        ``r = (W_ik − mean_k W_ik) x_i + (b_k − mean_k b_k)``: one batched product over the inputs
        instead of building ``f`` and subtracting its mean (equal to :meth:`residual` of
        :meth:`mapping`, transposed, up to float rounding). The layout puts the routing's two
        contractions on contiguous axes: the sum over inputs runs over the leading axis, the
        agreement over the trailing one.
        """
        if x.shape[1] != self.n_inputs:
            raise ValueError(f"VladCapsuleLayer expects {self.n_inputs} input vectors, got {x.shape[1]}")
        n, k, d_out, d_in = self.weight.shape
        w = (self.weight - self.weight.mean(dim=1, keepdim=True)).reshape(n, k * d_out, d_in)
        b = (self.bias - self.bias.mean(dim=0, keepdim=True)).reshape(1, 1, k * d_out)
        r = torch.baddbmm(b, x.transpose(0, 1), w.transpose(1, 2))  # (N, B, K·d_out)
        return r.view(n, x.shape[0], k, d_out)

    def route(self, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Dynamic routing on residuals ``r`` ``(N, B, K, d_out)``: ``v`` ``(B, K, d_out)`` and the
        final assignment ``q`` ``(N, B, K)``."""
        k = r.shape[2]
        logits = None  # b_ik, all 0 before the first update
        for it in range(self.routing_iters):
            if logits is None and k & (k - 1) == 0:
                # Q = softmax(0) = 1/K; with K a power of two, scaling by 1/K is exact, so
                # (Σ_i r_i)·(1/K) is Σ_i (1/K)·r_i bit for bit without the (N, B, K, D) product
                q = r.new_full(r.shape[:3], 1.0 / k)
                v = squash(r.sum(0) * (1.0 / k), self.squash_kind)
            else:
                q = torch.softmax(r.new_zeros(r.shape[:3]) if logits is None else logits, dim=2)
                v = squash((q.unsqueeze(-1) * r).sum(0), self.squash_kind)  # Eq. 5: Σ_i Q_k(x_i) r(x_i, μ_k)
            if it + 1 < self.routing_iters:
                agreement = (r * v).sum(-1)  # ⟨r(x_i, μ_k), v_k⟩; 0 + a = a exactly
                logits = agreement if logits is None else logits + agreement
        return v, q

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Route ``x`` ``(B, N, d_in)``.

        The routing holds an ``(N, B, K, d_out)`` residual tensor and reads it twice per
        iteration, forward and backward: it is memory-bound. It runs on :data:`ROUTING_CHUNK`
        frames at a time, whose residuals (2 MB with the default sizes) stay in the core's cache
        — 2–3× faster on a CPU than the whole batch at once, and the same numbers (every frame is
        routed independently).

        Returns:
            ``v``: ``(B, K, d_out)`` capsule outputs (Eq. 5, squashed);
            ``q``: ``(B, N, K)`` final soft assignment ``Q_k(x_i)`` (Eq. 4), sums to 1 over ``K``.
        """
        parts = [self.route(self.residuals(chunk)) for chunk in x.split(ROUTING_CHUNK)]
        v = torch.cat([p[0] for p in parts]) if len(parts) > 1 else parts[0][0]
        q = torch.cat([p[1] for p in parts], dim=1) if len(parts) > 1 else parts[0][1]
        return v, q.transpose(0, 1)
